"""The launch files: one per scenario, and each names only executables and parameter files that exist.

The real launch API (``launch``, ``launch_ros``; ``ros2 launch``) is not on PyPI, so it is not
installable here. These tests stand in for it with a tiny fake ``launch`` / ``launch_ros`` module tree,
put into ``sys.modules`` for the duration of a test, whose classes record the arguments they are given
(``Node(...)`` keyword arguments, ``DeclareLaunchArgument``, ``IfCondition``, ...). Each launch file
is loaded by path, as ``ros2 launch`` loads it, and its ``generate_launch_description()`` is called:
the real code path (``vsc_ros.orchestration.launch_description``) runs, and the executables and parameter files it
names are checked against ``setup.py``'s entry points and ``config/``. The fake ``Node`` accepts only
keyword arguments the real ``launch_ros.actions.Node`` accepts, so a misspelt argument fails here too.
The share directory is found by the real ``ament_index_python``, through a temporary ament prefix
that holds the package marker and this checkout's ``config/``.

What this does not test: that the real launch API accepts the description (types of substitutions,
condition evaluation), that the nodes start and that the plant's exit ends the launch; that needs
launch / launch_ros (``ros2 launch``), which are not on PyPI.
"""
from __future__ import annotations

import ast

import importlib.util
import sys
import types
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
LAUNCH_DIR = REPO / "launch"
CONFIG_DIR = REPO / "config"
GENERIC = "vsc_scenario"

SCENARIOS = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
LAUNCH_FILES = sorted(LAUNCH_DIR.glob("*.launch.py"))
SCENARIO_LAUNCH_FILES = [p for p in LAUNCH_FILES if p.name != f"{GENERIC}.launch.py"]

#: the controller parameter -> executable, as the package documents it (vsc_ros/topics.py)
EXPECTED_CONTROLLER = {"tvsc": "tvsc_controller", "ivsc": "ivsc_controller",
                       "model_smc": "baseline_controller", "computed_torque": "baseline_controller"}
ALWAYS = {"plant_sim", "trajectory_publisher", "mcap_recorder"}


def _setup_py_executables() -> set[str]:
    """The console scripts the installed vsc_ros distribution declares (setup.py's entry points, as pip
    installed them), but ``vsc-ros``."""
    from importlib.metadata import distribution

    scripts = {e.name for e in distribution("vsc_ros").entry_points if e.group == "console_scripts"}
    assert "vsc-ros" in scripts, scripts
    return scripts - {"vsc-ros"}


EXECUTABLES = _setup_py_executables()


# --------------------------------------------------------------------------------------------------
# the fake launch API


class _Recorded:
    """Base of the fakes: keeps its arguments."""

    def __repr__(self):
        return f"{type(self).__name__}({self.__dict__})"


class LaunchDescription(_Recorded):
    def __init__(self, initial_entities=None, *, deprecated_reason=None):
        self.entities = list(initial_entities or [])


class DeclareLaunchArgument(_Recorded):
    def __init__(self, name, *, default_value=None, description=None, choices=None, **kwargs):
        assert not kwargs, kwargs
        self.name, self.default_value, self.description, self.choices = name, default_value, description, choices
        if choices is not None and default_value is not None:
            # the real class raises too
            assert default_value in choices, (name, default_value, choices)


class OpaqueFunction(_Recorded):
    def __init__(self, *, function, args=None, kwargs=None, **action_kwargs):
        assert callable(function)
        self.function, self.args, self.kwargs = function, args or [], kwargs or {}


class RegisterEventHandler(_Recorded):
    def __init__(self, event_handler, **kwargs):
        assert isinstance(event_handler, OnProcessExit), event_handler
        self.event_handler = event_handler


class OnProcessExit(_Recorded):
    def __init__(self, *, target_action=None, on_exit, **kwargs):
        self.target_action, self.on_exit = target_action, on_exit


class Shutdown(_Recorded):
    def __init__(self, *, reason="reason not given", **kwargs):
        assert isinstance(reason, str)
        self.reason = reason


class LaunchConfiguration(_Recorded):
    def __init__(self, variable_name, *, default=None):
        self.variable_name, self.default = variable_name, default

    def perform(self, context):
        try:
            return context.launch_configurations[self.variable_name]
        except KeyError:
            if self.default is None:
                raise
            return self.default

    def __eq__(self, other):
        return isinstance(other, LaunchConfiguration) and other.variable_name == self.variable_name

    __hash__ = None


class IfCondition(_Recorded):
    def __init__(self, predicate_expression):
        self.predicate_expression = predicate_expression


class UnlessCondition(IfCondition):
    pass


#: what launch_ros.actions.Node passes on to ExecuteProcess / Action (the **kwargs of Node)
_EXECUTE_PROCESS_KWARGS = {"output", "condition", "emulate_tty", "respawn", "respawn_delay", "additional_env",
                           "cwd", "env", "prefix", "sigterm_timeout", "sigkill_timeout", "on_exit",
                           "log_cmd", "cached_output", "shell", "output_format"}


class Node(_Recorded):
    def __init__(self, *, executable, package=None, name=None, namespace=None, exec_name=None,
                 parameters=None, remappings=None, ros_arguments=None, arguments=None, **kwargs):
        unknown = set(kwargs) - _EXECUTE_PROCESS_KWARGS
        assert not unknown, f"launch_ros Node takes no {sorted(unknown)}"
        self.executable, self.package, self.name, self.namespace = executable, package, name, namespace
        self.parameters, self.remappings, self.arguments = parameters, remappings, arguments
        self.output, self.condition = kwargs.get("output"), kwargs.get("condition")
        self.respawn = kwargs.get("respawn")


class FakeContext:
    def __init__(self, **configurations):
        self.launch_configurations = dict(configurations)


def _module(name, **attrs):
    module = types.ModuleType(name)
    module.__dict__.update(attrs)
    module.__fake__ = True
    return module


@pytest.fixture
def fake_launch(monkeypatch):
    """The fake launch / launch_ros tree in sys.modules (removed after the test)."""
    actions = _module("launch.actions", DeclareLaunchArgument=DeclareLaunchArgument, OpaqueFunction=OpaqueFunction,
                      RegisterEventHandler=RegisterEventHandler, Shutdown=Shutdown)
    substitutions = _module("launch.substitutions", LaunchConfiguration=LaunchConfiguration)
    conditions = _module("launch.conditions", IfCondition=IfCondition, UnlessCondition=UnlessCondition)
    event_handlers = _module("launch.event_handlers", OnProcessExit=OnProcessExit)
    launch = _module("launch", LaunchDescription=LaunchDescription, actions=actions,
                     substitutions=substitutions, conditions=conditions, event_handlers=event_handlers,
                     __path__=[])
    ros_actions = _module("launch_ros.actions", Node=Node)
    launch_ros = _module("launch_ros", actions=ros_actions, __path__=[])
    for module in (launch, actions, substitutions, conditions, event_handlers, launch_ros, ros_actions):
        monkeypatch.setitem(sys.modules, module.__name__, module)


@pytest.fixture
def share(tmp_path, monkeypatch):
    """An ament prefix whose share/vsc_ros/config is this checkout's config/ (found by ament_index)."""
    prefix = tmp_path / "prefix"
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    (index / "vsc_ros").write_text("")
    share = prefix / "share" / "vsc_ros"
    share.mkdir(parents=True)
    (share / "config").symlink_to(CONFIG_DIR, target_is_directory=True)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    return share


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
        assert params["controller"] in EXPECTED_CONTROLLER


# --------------------------------------------------------------------------------------------------
# generate_launch_description() on the fake launch API


def _arguments(description) -> dict:
    return {e.name: e for e in description.entities if isinstance(e, DeclareLaunchArgument)}


def _check_arguments(arguments):
    assert arguments["mode"].default_value == "lockstep"
    assert set(arguments["mode"].choices) == {"lockstep", "realtime"}
    assert arguments["record"].default_value == "true"
    assert set(arguments["record"].choices) == {"true", "false"}
    assert arguments["compose"].default_value == "false"
    assert set(arguments["compose"].choices) == {"true", "false"}
    assert "bag_dir" in arguments
    assert arguments["respawn"].default_value == "false"
    assert set(arguments["respawn"].choices) == {"true", "false"}


def _check_actions(entities, scenario, share, bag_dir, mode="lockstep", respawn=False):
    """The scenario's nodes, and one handler that shuts the launch down when the plant exits (issue 8, 7:
    the plant finished its steps and the launch ran on until Ctrl-C)."""
    nodes = [e for e in entities if isinstance(e, Node)]
    handlers = [e for e in entities if isinstance(e, RegisterEventHandler)]
    assert len(nodes) + len(handlers) == len(entities), entities
    _check_nodes(nodes, scenario, share, bag_dir, mode, respawn)
    assert len(handlers) == 1, handlers
    handler = handlers[0].event_handler
    plant = next(n for n in nodes if n.executable == "plant_sim")
    assert handler.target_action is plant
    assert len(handler.on_exit) == 1 and isinstance(handler.on_exit[0], Shutdown)
    assert "plant_sim" in handler.on_exit[0].reason


def _check_run_parameters(name, overrides, mode, record, bag_dir, controller):
    """What a node gets beyond the scenario file, as ``vsc-ros run`` gives it: sim time only in lockstep
    (where the plant publishes /clock; in realtime nothing does, and a node on sim time never sees time
    pass), never for the plant (it makes the time) or the recorder (its ready timer must tick before the
    first /clock); ``mode`` for the nodes that declare it; the plant waits for the recorder iff recording."""
    assert overrides["use_sim_time"] is (mode == "lockstep" and name not in ("plant_sim", "mcap_recorder")), name
    assert ("mode" in overrides) == (name in ("plant_sim", controller)), name
    if "mode" in overrides:
        assert overrides["mode"] == mode
    if name == "plant_sim":
        assert overrides["wait_for_recorder"] is record
        assert overrides["command_timeout"] == 2.0 and overrides["clock_every"] == 10
    if name == controller:
        assert overrides["signals_every"] == (1 if mode == "lockstep" else 10)
        assert overrides["command_interface"] == "stamped"
    if name == "mcap_recorder":
        assert overrides["bag_dir"] == bag_dir
        assert ("/clock" in overrides["topics"]) == (mode == "lockstep")


def _check_nodes(nodes, scenario, share, bag_dir, mode, respawn):
    assert all(isinstance(n, Node) for n in nodes), nodes
    params = yaml.safe_load((CONFIG_DIR / f"{scenario}.yaml").read_text())["/**"]["ros__parameters"]
    controller = EXPECTED_CONTROLLER[params["controller"]]
    executables = [n.executable for n in nodes]
    assert sorted(executables) == sorted(ALWAYS | {controller})
    assert set(executables) <= EXECUTABLES, f"not in setup.py entry points: {set(executables) - EXECUTABLES}"
    assert executables[0] == "mcap_recorder" and executables[-1] == "plant_sim"   # start order
    for node in nodes:
        assert node.package == "vsc_ros"
        assert node.output == "screen"
        assert len(node.parameters) == 2, node.parameters
        parameter_file, overrides = node.parameters
        assert Path(parameter_file).name == f"{scenario}.yaml"   # found as vsc-ros run finds it
        assert Path(parameter_file).resolve() == (CONFIG_DIR / f"{scenario}.yaml").resolve()
        assert node.name == node.executable  # the node names of vsc_ros/ros/interface.py
        _check_run_parameters(node.executable, overrides, mode, True, bag_dir, controller)
        assert node.condition is None, node
        # respawn:=true restarts what may be restarted mid-run (as vsc-ros run --respawn): not the plant,
        # which owns the run, nor the recorder, whose bag would need a new file
        restartable = node.executable not in ("plant_sim", "mcap_recorder")
        assert node.respawn is (respawn and restartable), node.executable


def _check_composed(actions, scenario, share, mode, record, bag_dir):
    """compose:=true: one vsc_container naming the scenario's nodes, the scenario file for all of them and
    per-node sections for the per-node values; the launch ends when the container does."""
    containers = [e for e in actions if isinstance(e, Node)]
    handlers = [e for e in actions if isinstance(e, RegisterEventHandler)]
    assert len(containers) == 1 and len(handlers) == 1 and len(actions) == 2, actions
    container = containers[0]
    assert container.executable == "vsc_container" and container.executable in EXECUTABLES
    assert container.name is None   # a name would remap every node of the process to it
    params = yaml.safe_load((CONFIG_DIR / f"{scenario}.yaml").read_text())["/**"]["ros__parameters"]
    controller = EXPECTED_CONTROLLER[params["controller"]]
    expected_nodes = {"plant_sim", "trajectory_publisher", controller} | ({"mcap_recorder"} if record else set())
    assert set(container.arguments) == expected_nodes
    parameter_file, sections_file = container.parameters
    assert Path(parameter_file).resolve() == (CONFIG_DIR / f"{scenario}.yaml").resolve()
    sections = yaml.safe_load(Path(sections_file).read_text())
    assert set(sections) == expected_nodes
    for name, section in sections.items():
        _check_run_parameters(name, section["ros__parameters"], mode, record, bag_dir, controller)
    assert handlers[0].event_handler.target_action is container


@pytest.mark.parametrize("path", SCENARIO_LAUNCH_FILES, ids=lambda p: p.name)
def test_scenario_launch_description(path, fake_launch, share):
    scenario = path.name[: -len(".launch.py")]
    description = _load(path).generate_launch_description()
    assert isinstance(description, LaunchDescription)
    _check_arguments(_arguments(description))
    opaque = [e for e in description.entities if isinstance(e, OpaqueFunction)]
    assert len(opaque) == 1 and len(description.entities) == len(_arguments(description)) + 1
    default_bag = Path(_arguments(description)["bag_dir"].default_value)
    assert default_bag.is_absolute() and default_bag.parent.name == "runs"
    assert default_bag.name.startswith(f"{scenario}-")
    for mode, respawn in (("lockstep", "false"), ("realtime", "true")):
        context = FakeContext(mode=mode, record="true", bag_dir=str(default_bag), compose="false", respawn=respawn)
        _check_actions(opaque[0].function(context, *opaque[0].args, **opaque[0].kwargs), scenario, share,
                       str(default_bag), mode, respawn == "true")
    for record in ("true", "false"):
        context = FakeContext(mode="realtime", record=record, bag_dir="/tmp/given", compose="true", respawn="false")
        _check_composed(opaque[0].function(context, *opaque[0].args, **opaque[0].kwargs), scenario, share,
                        "realtime", record == "true", "/tmp/given")


def test_generic_launch_description_every_scenario(fake_launch, share):
    description = _load(LAUNCH_DIR / f"{GENERIC}.launch.py").generate_launch_description()
    assert isinstance(description, LaunchDescription)
    arguments = _arguments(description)
    _check_arguments(arguments)
    assert sorted(arguments["scenario"].choices) == SCENARIOS
    assert arguments["scenario"].default_value in SCENARIOS
    opaque = [e for e in description.entities if isinstance(e, OpaqueFunction)]
    assert len(opaque) == 1 and len(description.entities) == len(arguments) + 1
    assert arguments["bag_dir"].default_value == ""
    for scenario in SCENARIOS:
        context = FakeContext(scenario=scenario, mode="lockstep", record="true", bag_dir="/tmp/given", compose="false",
                              respawn="false")
        actions = opaque[0].function(context, *opaque[0].args, **opaque[0].kwargs)
        _check_actions(actions, scenario, share, "/tmp/given")
    # no bag_dir given: runs/<scenario>-<time> under the cwd
    actions = opaque[0].function(FakeContext(scenario="ivsc_puma560", mode="realtime", record="true", bag_dir="",
                                             compose="false", respawn="false"))
    bag_dir = next(n for n in actions if getattr(n, "executable", None) == "mcap_recorder").parameters[1]["bag_dir"]
    assert Path(bag_dir).parent == Path.cwd() / "runs" and Path(bag_dir).name.startswith("ivsc_puma560-")


def test_unknown_scenario_names_the_known_ones(fake_launch, share):
    from vsc_ros.orchestration.launch_description import scenario_launch_description

    with pytest.raises(ValueError, match="tvsc_two_link"):   # ScenarioError, as vsc-ros run says it
        scenario_launch_description("no_such_scenario")

