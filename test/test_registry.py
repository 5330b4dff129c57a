"""The controller registry (entry points ``vsc_ros.controllers``) and the one definition of each parameter default.

Registrations are real distributions (a ``.dist-info`` with ``entry_points.txt`` in a temporary directory on
``PYTHONPATH`` of a fresh interpreter), not a patched ``importlib.metadata``.
"""
from __future__ import annotations

import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from vsc_ros import scenarios
from vsc_ros.core.control import registry
from vsc_ros.core.control.tables import TorqueTables
from vsc_ros.scenarios.schema import PARAMETERS, acting_parameters

REPO = Path(__file__).resolve().parents[1]
SHIPPED = {"tvsc", "ivsc", "model_smc", "computed_torque"}


def distribution(root: Path, name: str, entry_points: str, modules: dict[str, str]) -> Path:
    """A distribution ``name`` in ``root`` (its modules and its entry points); ``root`` goes on PYTHONPATH."""
    for module, source in modules.items():
        (root / f"{module}.py").write_text(source)
    info = root / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[vsc_ros.controllers]\n{entry_points}\n")
    return root


def python(code: str, path: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(path), os.environ.get("PYTHONPATH")])))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)


def test_the_shipped_laws_are_registered_by_entry_point_and_listed_nowhere_else():
    assert SHIPPED <= set(registry.names())
    # the list of controller kinds is written once, in setup.py's CONTROLLER_PLUGINS
    listing = re.compile(r"""["'](tvsc|ivsc|model_smc|computed_torque)["'],\s*"""
                         r"""["'](tvsc|ivsc|model_smc|computed_torque)["'],"""
                         r"""\s*["'](tvsc|ivsc|model_smc|computed_torque)["']""")
    found = subprocess.run(["git", "grep", "-n", "-E", listing.pattern, "--", "vsc_ros", "launch", "setup.py"],
                           cwd=REPO, capture_output=True, text=True).stdout
    assert found == "", f"a list of controller kinds outside the registry:\n{found}"
    assert PARAMETERS["controller"].choices == registry.names()


def test_a_broken_plugin_is_reported_and_the_others_still_load(tmp_path):
    path = distribution(tmp_path, "broken_law", "broken = broken_law:Law", {"broken_law": "raise ImportError('no')\n"})
    result = python("from vsc_ros.core.control import registry; print(' '.join(registry.names()))", path)
    assert result.returncode == 0, result.stderr
    assert set(result.stdout.split()) == set(registry.names())
    assert "controller plugin 'broken' (broken_law:Law) not loaded: ImportError: no" in result.stderr


def test_one_name_registered_twice_differently_is_one_line_and_exit_2(tmp_path):
    path = distribution(tmp_path, "other_tvsc", "tvsc = vsc_ros.core.control.ivsc:IVSC", {})
    result = subprocess.run([sys.executable, "-m", "vsc_ros", "params", "tvsc_two_link"], capture_output=True,
                            text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(path)))
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert "controller 'tvsc' is registered twice" in result.stderr


def test_two_laws_declaring_one_parameter_differently_are_refused(tmp_path):
    law = ("from vsc_ros.core.control.baselines import ComputedTorque\n"
           "from vsc_ros.core.parameters import ParameterSpec\n"
           "class Clash(ComputedTorque):\n"
           "    PARAMETERS = (ParameterSpec('sliding_mode.beta', 'double_array', 'another beta', default=[1.0]),)\n")
    path = distribution(tmp_path, "clash_law", "clash = clash_law:Clash", {"clash_law": law})
    result = subprocess.run([sys.executable, "-m", "vsc_ros", "params", "tvsc_two_link"], capture_output=True,
                            text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(path)))
    assert result.returncode == 2, result.stderr
    assert "declare the parameter 'sliding_mode.beta' differently" in result.stderr
    assert "Traceback" not in result.stderr


def _constructor_defaults(function) -> dict:
    return {name: p.default for name, p in inspect.signature(function).parameters.items()
            if p.default is not inspect.Parameter.empty}


def _as_scalar(value):
    return value[0] if isinstance(value, list) and len(value) == 1 else value


@pytest.mark.parametrize("kind", sorted(SHIPPED))
def test_constructor_defaults_equal_the_parameter_specs(kind):
    """A law's keyword defaults and its specs' defaults are one value (the spec whose last name part is the
    keyword): building a law from parameters that leave one out cannot differ from calling the class."""
    law = registry.law(kind)
    by_leaf = {spec.name.rsplit(".", 1)[1]: spec for spec in law.PARAMETERS}
    checked = 0
    for keyword, default in _constructor_defaults(law.__init__).items():
        spec = by_leaf.get(keyword)
        if spec is None:
            continue
        checked += 1
        assert _as_scalar(spec.default) == pytest.approx(default) if isinstance(default, float) else \
            _as_scalar(spec.default) == default, (kind, keyword, spec.default, default)
    assert checked >= 2, f"{kind}: no keyword of its constructor matched a spec"


def test_table_build_defaults_equal_the_table_specs():
    defaults = _constructor_defaults(TorqueTables.build)
    assert PARAMETERS["table.step_deg"].default == defaults["step_deg"]
    assert _as_scalar(PARAMETERS["table.mean_velocity"].default) == pytest.approx(defaults["mean_velocity"])


def test_the_factories_read_defaults_from_the_specs_only():
    """No ``params.get("<parameter>", <literal>)`` beside the spec's default in the code that builds a run."""
    pattern = re.compile(r"""params\.get\(\s*["']([\w.]+)["']\s*,""")
    offenders = []
    for path in [REPO / "vsc_ros/scenarios/factories.py", *sorted((REPO / "vsc_ros/core/control").glob("*.py"))]:
        offenders += [f"{path.name}: {name}" for name in pattern.findall(path.read_text()) if name in PARAMETERS]
    assert offenders == []


@pytest.mark.parametrize("name", scenarios.scenario_names())
def test_a_built_law_equals_the_law_built_from_the_file_with_defaults_filled_in(name):
    """Filling every default into a shipped scenario changes nothing: the law reads the same values."""
    params = scenarios.load(name)
    filled = {key: value for key, (value, _) in acting_parameters(params).items()}
    model = scenarios.build_arm(params, nominal=True)
    law, law_filled = (scenarios.build_controller(p, model) for p in (params, filled))
    import numpy as np

    q = np.full(model.n_joints, 0.3)
    step, step_filled = (c.update(q, np.zeros_like(q), q * 0, q * 0, q * 0) for c in (law, law_filled))
    assert np.array_equal(step.effort, step_filled.effort)
