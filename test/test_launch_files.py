"""The launch files without the launch API: what ``ros2 launch`` itself (test_ros2_launch.py, with the
real Jazzy launch / launch_ros) cannot show, or shows only where it is installed.

One launch file per scenario; each parses, defines ``generate_launch_description()`` and imports where
launch is not installed (launch is imported inside functions only); and the ROS arguments the launch
gives a node process (``launch_description.ros_arguments``: the scenario file, then the run parameters
as node-name-prefixed ``-p`` rules) give every node, through the real rcl argument parser, exactly the
parameters ``vsc_ros.orchestration.plan`` plans for it, the run parameters winning over the file.
(The tests against a hand-made launch API that were here are gone: ``ros2 launch`` runs in CI.)
"""
from __future__ import annotations

import ast
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from vsc_ros.core.control import registry

REPO = Path(__file__).resolve().parents[1]
LAUNCH_DIR = REPO / "launch"
CONFIG_DIR = REPO / "config"
GENERIC = "vsc_scenario"

SCENARIOS = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
LAUNCH_FILES = sorted(LAUNCH_DIR.glob("*.launch.py"))
SCENARIO_LAUNCH_FILES = [p for p in LAUNCH_FILES if p.name != f"{GENERIC}.launch.py"]

#: the controller parameter values there are: the registered laws
CONTROLLERS = set(registry.names())


def _load(path: Path):
    """Load a launch file by path, as ``ros2 launch`` does."""
    spec = importlib.util.spec_from_file_location(f"_launch_{path.name.replace('.', '_')}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# --------------------------------------------------------------------------------------------------
# files, without running anything


def test_one_launch_file_per_scenario():
    assert SCENARIOS, "no config/*.yaml"
    assert sorted(p.name[: -len(".launch.py")] for p in SCENARIO_LAUNCH_FILES) == SCENARIOS
    assert (LAUNCH_DIR / f"{GENERIC}.launch.py").is_file()
    assert GENERIC not in SCENARIOS


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_parses_and_defines_generate_launch_description(path):
    source = path.read_text()
    tree = ast.parse(source, filename=str(path))
    compile(tree, str(path), "exec")
    functions = {stmt.name: stmt for stmt in tree.body if isinstance(stmt, ast.FunctionDef)}
    assert "generate_launch_description" in functions
    args = functions["generate_launch_description"].args
    assert not args.args and not args.posonlyargs and not args.kwonlyargs, "must be callable without arguments"
    for stmt in tree.body:  # launch is imported inside functions only
        if isinstance(stmt, ast.Import):
            names = [alias.name for alias in stmt.names]
        elif isinstance(stmt, ast.ImportFrom):
            names = [stmt.module or ""]
        else:
            continue
        assert not any(n.split(".")[0] in {"launch", "launch_ros"} for n in names), ast.unparse(stmt)


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_imports_without_launch_installed(path, monkeypatch):
    for name in ("launch", "launch_ros"):
        monkeypatch.setitem(sys.modules, name, None)  # `import launch` raises ImportError
    assert callable(_load(path).generate_launch_description)


def test_config_scenario_parameter_matches_file_name():
    for scenario in SCENARIOS:
        params = yaml.safe_load((CONFIG_DIR / f"{scenario}.yaml").read_text())["/**"]["ros__parameters"]
        assert params["scenario"] == scenario
        assert params["controller"] in CONTROLLERS


# --------------------------------------------------------------------------------------------------
# the run parameters through the real rcl argument parser


@pytest.mark.ros
@pytest.mark.parametrize("scenario, mode, respawn", [("tvsc_two_link", "realtime", False),
                                                     ("ivsc_puma560", "lockstep", True)])
def test_ros_arguments_give_each_node_its_planned_parameters(scenario, mode, respawn, monkeypatch):
    import rclpy
    from rclpy.node import Node

    from vsc_ros.orchestration import launch_description, plan
    from vsc_ros.orchestration.domain import reserved_domain

    parameter_file, per_node = launch_description.run_parameters(scenario, mode, True, "/tmp/a bag: here",
                                                                 respawn, "0.5")
    expected = plan.node_parameters(scenarios_controller(scenario), mode, "/tmp/a bag: here", respawn=respawn)
    assert set(per_node) == set(expected)
    arguments = ["vsc_container", *per_node, "--ros-args", *launch_description.ros_arguments(parameter_file, per_node)]
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    with reserved_domain() as domain:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
        context = rclpy.Context()
        rclpy.init(args=arguments, context=context)
        try:
            for name, values in expected.items():
                node = Node(name, context=context, allow_undeclared_parameters=True,
                            automatically_declare_parameters_from_overrides=True)
                got = {key: node.get_parameter(key).value for key in values}
                assert got == values, name
                if name != "mcap_recorder":   # the scenario file, and the duration given after it
                    assert node.get_parameter("scenario").value == scenario
                    assert node.get_parameter("duration").value == 0.5
                node.destroy_node()
        finally:
            rclpy.shutdown(context=context)


def scenarios_controller(scenario: str) -> str:
    return yaml.safe_load((CONFIG_DIR / f"{scenario}.yaml").read_text())["/**"]["ros__parameters"]["controller"]



def test_only_the_recorder_is_niced_and_only_in_a_realtime_graph_of_separate_processes():
    """The trajectory node's reference is the controller's input: at nice 10 beside other busy processes it fell
    behind its horizon (2026-12-20); the recorder only writes later."""
    from vsc_ros.orchestration import plan

    separate = plan.node_parameters("tvsc", "realtime", "/tmp/bag")
    assert separate["mcap_recorder"]["nice"] == plan.BACKGROUND_NICE == 10
    assert "nice" not in separate["trajectory_publisher"] and "nice" not in separate["tvsc_controller"]
    for compose, mode in ((True, "realtime"), (False, "lockstep")):
        assert all("nice" not in values for values in
                   plan.node_parameters("tvsc", mode, "/tmp/bag", compose=compose).values()), (compose, mode)


# --------------------------------------------------------------------------------------------------
# params_file:= / set:= / controllers:=, and where the protocol lines go


def test_launch_overrides_merge_in_rcl_order_and_refuse_bad_input_with_one_line(tmp_path):
    from vsc_ros.orchestration import launch_description
    from vsc_ros.scenarios import ScenarioError

    gains = tmp_path / "gains.yaml"
    gains.write_text("/**:\n  ros__parameters:\n    sliding_mode:\n      beta: [60.0, 60.0]\n      c: [5.0, 5.0]\n"
                     "/tvsc_controller:\n  ros__parameters:\n    stale_action: hold\n")
    leading, per_node = launch_description.run_parameters("tvsc_two_link", params_file=str(gains),
                                                          assignments=["beta=[70.0,70.0]", "duration=0.5"])
    assert leading == ["--params-file", str(CONFIG_DIR / "tvsc_two_link.yaml"), "--params-file", str(gains)]
    for name, values in per_node.items():   # set:= after both files: node-prefixed rules, as the run parameters
        expected = {} if name == "mcap_recorder" else {"sliding_mode.beta": [70.0, 70.0], "duration": 0.5}
        assert {k: values[k] for k in expected} == expected and "sliding_mode.c" not in values, name
    for kwargs, line in (({"assignments": ["betta=1"]}, "unknown parameter 'betta'"),
                         ({"assignments": ["beta=[1,2,3]"]}, "beta needs 2 values"),
                         ({"params_file": str(tmp_path / "none.yaml")}, "does not exist"),
                         ({"manager": True, "controllers": "tvsc,nope"}, "nope: not a registered controller"),
                         ({"controllers": "model_smc"}, "needs manager:=true")):
        with pytest.raises(ScenarioError, match=re.escape(line)):
            launch_description.run_parameters("tvsc_two_link", **kwargs)
    gains.write_text("/**:\n  ros__parameters:\n    stale_actoin: hold\n")
    with pytest.raises(ScenarioError, match="unknown parameter stale_actoin"):
        launch_description.run_parameters("tvsc_two_link", params_file=str(gains))
    _, managed = launch_description.run_parameters("tvsc_two_link", manager=True, controllers="model_smc")
    assert managed["vsc_manager"]["controllers"] == ["tvsc", "model_smc"]   # the scenario's is always loaded


@pytest.mark.parametrize("where", ["stdout", "file", ""])
def test_protocol_lines_go_where_vsc_ros_protocol_says(tmp_path, where):
    file = tmp_path / "protocol.txt"
    env = {**os.environ, "VSC_ROS_PROTOCOL": {"stdout": "stdout", "file": str(file), "": ""}[where]}
    code = ("from vsc_ros.ros import protocol; protocol.write_active(); protocol.write_report({'node': 'plant_sim', "
            "'status': 'done', 'published': {'joint_states': 500, 'clock': 0}, 'timing': {'steps': 500, "
            "'fresh_command_ratio': 1.0}})")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60).stdout
    human = "plant_sim: done; 500 periods, fresh commands 100.00%; published joint_states 500"
    machine = out if where == "stdout" else file.read_text() if where == "file" else ""
    assert [line.split()[0] for line in machine.splitlines()] == (["VSC_ROS_ACTIVE", "VSC_ROS_REPORT"] if where
                                                                   else [])
    assert (human in out) == (where != "stdout") and ("VSC_ROS_" in out) == (where == "stdout"), out
