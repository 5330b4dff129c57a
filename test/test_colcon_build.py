"""``colcon build`` of the package into a temporary install, and what lands where.

The checkout (without .venv, .venv-jazzy, .git, runs/, build/, install/, log/, egg-info) is copied into a temporary
directory first, so the build does not touch the work tree. colcon comes from the venv (colcon-core +
colcon-ros, which identifies the package by ``package.xml``'s ``<build_type>ament_python</build_type>``
and runs ``setup.py`` with ``setup.cfg``'s ``install_scripts=$base/lib/vsc_ros``). No
``--symlink-install`` (that needs a develop-mode setuptools path; the copy is what ``ros2 run`` /
``ros2 launch`` use in a deployment). ``AMENT_PREFIX_PATH`` is the venv prefix, where the ROS wheels'
ament index lives; colcon warns that it holds no ``local_setup.*`` (harmless).

Checked: the build succeeds with the ament_python build type; every executable of setup.py's
the node table (``vsc_ros.ros.interface.EXECUTABLES``) and ``vsc-ros`` is an executable file in
``install/lib/vsc_ros/`` (where ``ros2 run vsc_ros <exe>`` looks); config/*.yaml, urdf/*.urdf, launch/*.launch.py
and package.xml are in ``install/share/vsc_ros/``; the ament index marker is there; and, from the install alone
(``PYTHONPATH`` = its site-packages, ``AMENT_PREFIX_PATH`` = the install), the package imports from the
install, ament_index finds its share and prefix, the installed entry points match setup.py, and
``vsc-ros --help`` runs. It does not run the nodes (that needs the ROS graph).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "vsc_ros"
COLCON = Path(sys.executable).parent / "colcon"
#: top-level entries of the checkout not copied into the build source
EXCLUDED = {".venv", ".venv-jazzy", ".git", "runs", "build", "install", "log", ".pytest_cache", "__pycache__"}
TIMEOUT = 600  # s; the build takes a few seconds


def _node_executables() -> dict[str, str]:
    """Every executable of the node table (vsc_ros/ros/interface.py), which setup.py must install."""
    from vsc_ros.ros.interface import EXECUTABLES as TABLE

    return {spec.executable: f"{spec.module}:main" for spec in TABLE}


NODE_EXECUTABLES = _node_executables()
EXECUTABLES = sorted(NODE_EXECUTABLES) + ["vsc-ros"]


def _ignore(directory, names):
    ignored = {n for n in names if n.endswith(".egg-info") or n == "__pycache__"}
    if Path(directory) == REPO:
        ignored |= EXCLUDED & set(names)
    return ignored


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory):
    """Run colcon build once for the module; the install base."""
    # colcon is a pinned test dependency (requirements.txt): its absence is a setup error, not a skip
    assert COLCON.is_file(), f"colcon not installed in this environment ({COLCON})"
    work = tmp_path_factory.mktemp("colcon")
    src = work / "src" / PACKAGE
    shutil.copytree(REPO, src, ignore=_ignore, symlinks=True)
    env = dict(os.environ)
    env.update(AMENT_PREFIX_PATH=sys.prefix,
               PATH=os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")]),
               COLCON_HOME=str(work / "colcon_home"))  # no user defaults.yaml / mixins
    env.pop("PYTHONPATH", None)
    command = [str(COLCON), "--log-base", str(work / "log"), "build",
               "--base-paths", str(work / "src"),
               "--build-base", str(work / "build"), "--install-base", str(work / "install"),
               "--merge-install"]
    result = subprocess.run(command, cwd=work, env=env, capture_output=True, text=True, timeout=TIMEOUT)
    log = work / "log" / "latest_build" / "logger_all.log"
    output = f"$ {' '.join(command)}\n{result.stdout}\n{result.stderr}"
    assert result.returncode == 0, output
    assert f"Finished <<< {PACKAGE}" in result.stdout, output
    assert f"Package '{src}' with type 'ros.ament_python' and name '{PACKAGE}'" in log.read_text(), \
        "colcon did not identify the package as ros.ament_python (colcon-ros missing?)\n" + output
    return work / "install"


def _stems(directory: Path, suffix: str) -> list[str]:
    return sorted(p.name for p in directory.glob(f"*{suffix}"))


@pytest.mark.parametrize("executable", EXECUTABLES)
def test_executable_installed(colcon_install, executable):
    path = colcon_install / "lib" / PACKAGE / executable
    assert path.is_file(), sorted(p.name for p in (colcon_install / "lib" / PACKAGE).glob("*"))
    assert os.access(path, os.X_OK)
    assert path.read_text().startswith("#!") and "python" in path.read_text().splitlines()[0]


@pytest.mark.parametrize("subdir, suffix", [("config", ".yaml"), ("urdf", ".urdf"), ("launch", ".launch.py")])
def test_share_files_installed(colcon_install, subdir, suffix):
    expected = _stems(REPO / subdir, suffix)
    assert expected, f"nothing in {subdir}/ to install"
    installed = colcon_install / "share" / PACKAGE / subdir
    assert _stems(installed, suffix) == expected
    for name in expected:
        assert (installed / name).read_bytes() == (REPO / subdir / name).read_bytes()
        assert not (installed / name).is_symlink()


def test_package_xml_and_ament_index_marker(colcon_install):
    assert (colcon_install / "share" / PACKAGE / "package.xml").is_file()
    assert (colcon_install / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()


def test_install_is_usable_on_its_own(colcon_install):
    """From the install alone: import, ament index lookups (as ros2 run / launch do), entry points, CLI."""
    purelib = sysconfig.get_path("purelib", vars={"base": str(colcon_install)})
    site = Path(purelib)
    assert (site / PACKAGE / "__init__.py").is_file(), purelib
    assert (site / PACKAGE / "orchestration" / "launch_description.py").is_file()
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(colcon_install))
    probe = """
import importlib.metadata, json
import vsc_ros
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from vsc_ros.orchestration.launch_description import available_scenarios
dist = importlib.metadata.distribution("vsc_ros")
print(json.dumps({
    "file": vsc_ros.__file__,
    "prefix": get_package_prefix("vsc_ros"),
    "share": get_package_share_directory("vsc_ros"),
    "scenarios": available_scenarios(),
    "entry_points": {e.name: e.value for e in dist.entry_points if e.group == "console_scripts"},
}))
"""
    # cwd outside the checkout: `python -c` puts the cwd first on sys.path
    result = subprocess.run([sys.executable, "-c", probe], env=env, cwd=colcon_install.parent,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout.splitlines()[-1])
    assert Path(found["file"]).resolve().is_relative_to(colcon_install.resolve()), found["file"]
    assert Path(found["prefix"]) == colcon_install
    assert Path(found["share"]) == colcon_install / "share" / PACKAGE
    assert found["scenarios"] == sorted(p.stem for p in (REPO / "config").glob("*.yaml"))
    assert found["entry_points"] == {**NODE_EXECUTABLES, "vsc-ros": "vsc_ros.cli.main:main"}

    cli = subprocess.run([str(colcon_install / "lib" / PACKAGE / "vsc-ros"), "--help"], env=env,
                         cwd=colcon_install.parent, capture_output=True, text=True, timeout=60)
    assert cli.returncode == 0, cli.stderr
    assert "usage: vsc-ros" in cli.stdout
