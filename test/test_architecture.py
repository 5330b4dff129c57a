"""The package's architecture, read from its imports: layers, no cycles, a ROS-free core, declared dependencies.

The import graph is read from the source (``ast``: every import, also those inside functions), so a lazy
import that breaks a rule is caught as well as a top-level one.
"""
from __future__ import annotations

import ast
import importlib.metadata
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "vsc_ros"

#: package -> the vsc_ros packages it may import (besides itself): lower layers only
ALLOWED = {
    "core": set(),
    "runtime": {"core"},
    "scenarios": {"core"},
    "bag": set(),
    "ros": {"core", "runtime", "scenarios", "bag"},
    "analysis": {"core", "scenarios", "bag", "ros"},
    "studies": {"core", "scenarios", "analysis"},
    "orchestration": {"core", "runtime", "scenarios", "ros", "bag"},
    "bench": {"core", "runtime", "scenarios", "ros", "bag", "analysis", "studies", "orchestration"},
    "cli": {"core", "runtime", "scenarios", "ros", "bag", "analysis", "studies", "orchestration", "bench"},
}
#: modules of ``ros`` that the layers above may read without rclpy (tables and conversions, no node)
ROS_WITHOUT_RCLPY = {"vsc_ros.ros.interface", "vsc_ros.ros.messages", "vsc_ros.ros.node_parameters",
                     "vsc_ros.ros.protocol", "vsc_ros.ros.health"}


def _modules() -> dict[str, Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        modules[name.removesuffix(".__init__")] = path
    return modules


def _imports(path: Path, package: str) -> set[str]:
    """Every module name an import in ``path`` names (``from a import b``: ``a`` and ``a.b``)."""
    targets = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + [base]).strip(".")
            targets.update([base] + [f"{base}.{alias.name}" for alias in node.names])
    return targets


MODULES = _modules()
GRAPH = {name: _imports(path, name if path.name == "__init__.py" else name.rsplit(".", 1)[0])
         for name, path in MODULES.items()}


def _internal(name: str) -> set[str]:
    return {t for t in GRAPH[name] if t in MODULES and t != name and t != "vsc_ros"}


def test_vsc_ros_holds_only_packages():
    loose = sorted(p.name for p in PACKAGE.glob("*.py") if p.name not in ("__init__.py", "__main__.py"))
    assert loose == [], f"modules outside a layer package: {loose}"
    assert {p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__"} == set(ALLOWED)


def test_no_import_cycles_in_the_package():
    """Every import between vsc_ros modules (also those inside functions) forms no cycle."""
    def reaches(start, goal, seen):
        return any(t == goal or (t not in seen and not seen.add(t) and reaches(t, goal, seen))
                   for t in _internal(start))

    cycles = sorted(name for name in GRAPH if reaches(name, name, set()))
    assert cycles == [], f"modules in an import cycle: {cycles}"


def test_every_package_imports_only_lower_layers():
    wrong = []
    for name in GRAPH:
        layer = name.split(".")[1] if name.count(".") else None
        if layer not in ALLOWED:
            continue
        for target in _internal(name):
            other = target.split(".")[1]
            if other != layer and other not in ALLOWED[layer]:
                wrong.append(f"{name} -> {target}")
            if (layer in ("analysis", "studies") and other == "ros"
                    and target not in ROS_WITHOUT_RCLPY | {"vsc_ros.ros"}):
                wrong.append(f"{name} -> {target} (a module that needs rclpy)")
    assert wrong == [], "imports against the layers:\n" + "\n".join(sorted(wrong))


def test_every_package_says_what_it_is_for_and_what_it_may_import():
    for init in sorted(PACKAGE.rglob("__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc and len(doc) > 60, f"{init.relative_to(ROOT)} has no docstring saying what the package is for"
        if init.parent.parent == PACKAGE:
            assert "import" in doc.lower(), f"{init.relative_to(ROOT)}: say what the package may import"


@pytest.mark.parametrize("modules", [
    "vsc_ros.core.models, vsc_ros.core.control.tvsc, vsc_ros.core.control.ivsc, vsc_ros.core.control.baselines, "
    "vsc_ros.core.simulation, vsc_ros.core.reference",
    "vsc_ros.scenarios",
    "vsc_ros.analysis.run_data, vsc_ros.analysis.metrics, vsc_ros.analysis.figures, vsc_ros.analysis.compare, "
    "vsc_ros.analysis.recorded, vsc_ros.analysis.fresh_periods, vsc_ros.analysis.command_stream",
    "vsc_ros.bag.reader, vsc_ros.bag.writer, vsc_ros.bag.recover, vsc_ros.bag.metadata, vsc_ros.bag.mcap_scan",
    "vsc_ros.studies.montecarlo, vsc_ros.studies.sweep, vsc_ros.studies.engine",
    "vsc_ros.runtime.loop_process, vsc_ros.runtime.liveness, vsc_ros.runtime.scheduling, vsc_ros.runtime.teardown",
    "vsc_ros.ros.reference_buffer",
])
def test_ros_free_layers_import_without_rclpy(modules):
    """Importing them loads no rclpy (a fresh interpreter, so nothing else loaded it first)."""
    code = f"import sys; import {modules}; bad = sorted(m for m in sys.modules if m.split('.')[0] in " \
           "('rclpy', 'rosidl_parser', 'launch', 'launch_ros')); print(bad); raise SystemExit(1 if bad else 0)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


# --- declared dependencies ----------------------------------------------------------------------
#: import name -> the PyPI distribution that provides it, where importlib.metadata cannot tell
#: (pinocchio's wheel installs its module outside the distribution's top-level list)
PROVIDED_BY = {"pinocchio": "pin", "mujoco": "mujoco"}  # mujoco-studio (a dependency) ships a mujoco module too
#: PyPI distribution -> its package.xml key (rosdep's Debian key, or the ROS package itself)
ROSDEP_KEY = {"numpy": "python3-numpy", "pyyaml": "python3-yaml", "matplotlib": "python3-matplotlib",
              "pin": "pinocchio", "mcap": "python3-mcap", "mcap-ros2-support": "python3-mcap-ros2-support",
              "rosbags": "python3-rosbags", "dask": "python3-dask", "distributed": "python3-distributed",
              "pyarrow": "python3-pyarrow", "psutil": "python3-psutil", "mujoco": "python3-mujoco",
              "pillow": "python3-pil", "scipy": "python3-scipy"}
#: ROS packages that are not installable from PyPI (launch and launch_ros: ros2 launch brings them)
ROS_ONLY = {"launch", "launch_ros"}


def _third_party_imports() -> set[str]:
    top = set()
    for name in GRAPH:
        top |= {t.split(".")[0] for t in GRAPH[name]}
    return {t for t in top if t and t not in sys.stdlib_module_names and t not in ("vsc_ros", "__future__")}


def _declared():
    tree = ET.parse(ROOT / "package.xml")
    xml = {e.text.strip() for tag in ("exec_depend", "depend") for e in tree.getroot().iter(tag)}
    setup = ast.parse((ROOT / "setup.py").read_text())
    requires = set()
    for node in ast.walk(setup):
        if isinstance(node, ast.keyword) and node.arg in ("install_requires", "extras_require"):
            value = ast.literal_eval(node.value)
            for item in (value if isinstance(value, list) else [r for group in value.values() for r in group]):
                requires.add(item.split(">")[0].split("=")[0].split("<")[0].split("[")[0].strip().lower())
    return xml, requires


def test_every_imported_dependency_is_declared():
    """Every third-party module the package imports is an exec_depend of package.xml and, when it comes
    from PyPI, in setup.py's install_requires (or an extra); ROS packages come through package.xml."""
    distributions = importlib.metadata.packages_distributions()
    xml, requires = _declared()
    missing = []
    for module in sorted(_third_party_imports()):
        if module in ROS_ONLY:
            if module not in xml:
                missing.append(f"{module}: package.xml exec_depend")
            continue
        dists = [PROVIDED_BY[module]] if module in PROVIDED_BY else distributions.get(module, [])
        assert dists, f"{module} is imported but no installed distribution provides it"
        if any(d.startswith("ros-") for d in dists):      # a ROS 2 package (the Jazzy wheels)
            if module not in xml:
                missing.append(f"{module}: package.xml exec_depend (ROS package)")
            continue
        dist = dists[0].lower()
        if dist not in requires:
            missing.append(f"{module} ({dist}): setup.py install_requires")
        if ROSDEP_KEY.get(dist) not in xml:
            missing.append(f"{module} ({dist}): package.xml exec_depend {ROSDEP_KEY.get(dist, '?')}")
    assert missing == [], "undeclared dependencies:\n" + "\n".join(missing)


# --- the documented layout matches the tree ---------------------------------------------------------
def _layout_section() -> str:
    """The "## Code layout" section of docs/architecture.md (to the next "## " heading or the end)."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    start = text.index("## Code layout")
    end = text.find("\n## ", start)
    return text[start:] if end < 0 else text[start:end]


def test_code_layout_names_every_module_and_only_existing_paths():
    section = _layout_section()
    unnamed = sorted(str(p.relative_to(ROOT)) for p in PACKAGE.rglob("*.py")
                     if p.name not in ("__init__.py", "__main__.py") and f"`{p.name}`" not in section
                     and f"{p.stem}.py" not in section)
    assert unnamed == [], f"docs/architecture.md's code layout does not name: {unnamed}"
    import re

    for path in re.findall(r"vsc_ros/[\w/]+(?:\.py)?", section + (ROOT / "docs" / "architecture.md").read_text()):
        assert (ROOT / path.rstrip("/")).exists(), f"documented path {path} does not exist"


def test_architecture_picture_shows_every_layer_and_its_allowed_imports():
    text = (ROOT / "docs" / "architecture.md").read_text()
    picture = text[text.index("```mermaid"):text.index("```", text.index("```mermaid") + 3)]
    for layer, allowed in ALLOWED.items():
        assert f'{layer}["{layer}/' in picture, f"the picture has no box for {layer}/"
        arrows = [line.strip() for line in picture.splitlines() if line.strip().startswith(f"{layer} -->")]
        drawn = {target.strip() for line in arrows for target in line.split("-->", 1)[1].split("&")}
        assert drawn == allowed, f"{layer}: the picture draws {sorted(drawn)}, the rule is {sorted(allowed)}"
