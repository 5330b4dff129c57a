"""What every vsc_ros node shares: scenario parameters with descriptors, message checks, diagnostics.

No control math here; nodes translate messages and parameters and hand off to the core.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from collections import Counter

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from vsc_ros import scenarios
from vsc_ros.ros.interface import stamp_to_ns  # noqa: F401  (re-exported for the nodes)
from vsc_ros.scenarios.schema import PARAMETERS, ParameterSpec

_ROS_TYPES = {"double": ParameterType.PARAMETER_DOUBLE, "double_array": ParameterType.PARAMETER_DOUBLE_ARRAY,
              "integer": ParameterType.PARAMETER_INTEGER, "string": ParameterType.PARAMETER_STRING,
              "string_array": ParameterType.PARAMETER_STRING_ARRAY, "bool": ParameterType.PARAMETER_BOOL}
_RCLPY_TYPES = {"double": Parameter.Type.DOUBLE, "double_array": Parameter.Type.DOUBLE_ARRAY,
                "integer": Parameter.Type.INTEGER, "string": Parameter.Type.STRING,
                "string_array": Parameter.Type.STRING_ARRAY, "bool": Parameter.Type.BOOL}
_BIG = 1e300
#: a repeated log line (same place in the code) at most once per this many seconds (wall time); the
#: events themselves are counted in the node's diagnostics
LOG_THROTTLE_S = 1.0


def constraint_text(spec: ParameterSpec) -> str:
    """The bounds of ``spec`` in words (``every element > 0``), for ``additional_constraints``: a
    descriptor's ranges hold one scalar each, so an array's bounds (and an exclusive bound) live here."""
    bounds = []
    if spec.minimum is not None:
        bounds.append(f"{'>' if spec.exclusive_minimum else '>='} {spec.minimum:g}")
    if spec.maximum is not None:
        bounds.append(f"<= {spec.maximum:g}")
    text = " and ".join(bounds)
    if text and spec.kind.endswith("_array"):
        text = f"every element {text}"
    if spec.choices:
        text = "; ".join(filter(None, [text, f"one of: {', '.join(spec.choices)}"]))
    return text


def descriptor_for(spec: ParameterSpec) -> ParameterDescriptor:
    extra = f" (one of: {', '.join(spec.choices)})" if spec.choices else ""
    descriptor = ParameterDescriptor(type=_ROS_TYPES[spec.kind], description=spec.description + extra,
                                     read_only=spec.read_only, additional_constraints=constraint_text(spec))
    low = -_BIG if spec.minimum is None else spec.minimum
    high = _BIG if spec.maximum is None else spec.maximum
    if spec.kind == "double" and (spec.minimum is not None or spec.maximum is not None):
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high))]
    if spec.kind == "integer" and (spec.minimum is not None or spec.maximum is not None):
        descriptor.integer_range = [IntegerRange(from_value=int(max(low, -2 ** 62)),
                                                 to_value=int(min(high, 2 ** 62)), step=1)]
    return descriptor


_KIND_OF = {bool: "bool", int: "integer", float: "double", str: "string"}


def declare_node_parameter(node: Node, name: str, default, description: str, minimum=None, maximum=None,
                           choices: tuple[str, ...] = (), read_only: bool = True):
    """Declare a node's own (non-scenario) parameter with a descriptor that carries its range or choices;
    returns its value, checked (a value out of range ends the node with one line saying why)."""
    spec = ParameterSpec(name, _KIND_OF[type(default)], description, minimum=minimum, maximum=maximum,
                         choices=tuple(choices), read_only=read_only)
    return declare_checked(node, spec, default)


def parameter_overrides(node: Node) -> dict:
    """name -> value of the parameters given to ``node`` (``--params-file``, ``-p``), declared or not.

    rclpy keeps them in ``Node._parameter_overrides`` and has no public accessor (rclcpp's is
    ``NodeOptions::parameter_overrides()``).
    """
    return {name: parameter.value for name, parameter in node._parameter_overrides.items()}


def declare_checked(node: Node, spec: ParameterSpec, default=None):
    """Declare ``spec`` with its given value, checked and converted as the CLI converts it (``60`` for a
    double is fine), else ``default``; returns the value. A given value of the wrong type or out of
    range ends the node with one line naming the parameter (rclpy would raise InvalidParameterType)."""
    value = default
    given = parameter_overrides(node)
    if spec.name in given:
        value = given[spec.name]
        if value is None and spec.kind.endswith("_array"):
            value = []  # how rclpy reads `name: []` from a parameter file
        try:
            value = spec.check(value)
        except ValueError as error:
            raise SystemExit(f"{node.get_name()}: parameter {error}") from None
    if value is None or (isinstance(value, list) and not value):  # empty list: no type to declare with
        node.declare_parameter(spec.name, _RCLPY_TYPES[spec.kind], descriptor_for(spec), ignore_override=True)
        return None
    node.declare_parameter(spec.name, value, descriptor_for(spec), ignore_override=True)
    return value


#: parameter groups of the arm model itself, declared by every node with scenario parameters
ARM_GROUPS = ("puma560",)


class ScenarioParameters:
    """Declares the scenario parameters a node uses, validates changes, and reads them as a dict.

    Values come from ``--ros-args --params-file config/<scenario>.yaml`` (or any file ``vsc-ros
    simulate`` accepts); with only ``-p scenario:=NAME`` the shipped scenario file supplies the
    defaults. Given values are checked and converted as the CLI does it (:func:`declare_checked`), and
    a duration that is no whole number of control periods ends the node with one line too.
    """

    def __init__(self, node: Node, groups: tuple[str, ...]):
        self.node = node
        name = declare_checked(node, PARAMETERS["scenario"], "")
        defaults = {}
        if name:
            try:
                defaults = scenarios.load(name)
            except scenarios.ScenarioError as error:
                # a user's own scenario file, passed whole (vsc-ros run my_arm.yaml): its name is a label
                given = parameter_overrides(node)
                if not all(required in given for required in scenarios.REQUIRED_PARAMETERS):
                    raise SystemExit(f"{node.get_name()}: {error}") from None
        groups = tuple(groups) + ARM_GROUPS   # every node that builds the arm needs how it is built
        self.names = [n for n in PARAMETERS if n != "scenario" and (
            "." not in n or n.split(".", 1)[0] in groups)]
        missing = []
        for full in self.names:
            declare_checked(node, PARAMETERS[full], defaults.get(full))
        for full in self.names:
            try:
                node.get_parameter(full).value
            except rclpy.exceptions.ParameterUninitializedException:
                missing.append(full)
        self.optional_missing = missing
        try:
            _check_run_length(self.values())
        except scenarios.ScenarioError as error:
            raise SystemExit(f"{node.get_name()}: {error}") from None

    def values(self) -> dict:
        params = {"scenario": self.node.get_parameter("scenario").value or "custom"}
        for full in self.names:
            try:
                value = self.node.get_parameter(full).value
            except rclpy.exceptions.ParameterUninitializedException:
                continue
            params[full] = list(value) if PARAMETERS[full].kind.endswith("_array") else value
        return params

    @staticmethod
    def merged(current: dict, changes) -> dict:
        """``current`` with rclpy ``Parameter`` changes applied and checked against the spec table."""
        merged = dict(current)
        for parameter in changes:
            if parameter.name not in PARAMETERS:
                continue
            value = parameter.value
            if PARAMETERS[parameter.name].kind.endswith("_array"):
                value = list(value)
            merged[parameter.name] = PARAMETERS[parameter.name].check(value)
        if any(p.name in ("duration", "control_period") for p in changes):
            _check_run_length(merged)
        return merged


def _check_run_length(params: dict) -> None:
    """ScenarioError unless the run is a whole number (>= 1) of control periods."""
    if "duration" in params and "control_period" in params:
        scenarios.sample_count(params)


def refuse_unknown_parameters(node: Node) -> None:
    """Exit with one line if ``node`` was given a parameter that neither it nor the scenario table knows
    (as ros2_control nodes do), naming the nearest known name; call once every parameter is declared.

    Scenario parameters the node does not use are fine: every node gets the whole scenario file.
    """
    from difflib import get_close_matches

    known = set(PARAMETERS) | {name for name in node._parameters}
    unknown = sorted(name for name in parameter_overrides(node) if name not in known)
    if not unknown:
        return
    by_leaf = {}
    for name in sorted(known):
        by_leaf.setdefault(name.rsplit(".", 1)[-1], name)
    hints = []
    for name in unknown:
        close = get_close_matches(name, sorted(known), n=1) or [
            by_leaf[leaf] for leaf in get_close_matches(name.rsplit(".", 1)[-1], sorted(by_leaf), n=1)]
        hints.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    raise SystemExit(f"{node.get_name()}: unknown parameter{'s' if len(unknown) > 1 else ''} "
                     f"{', '.join(hints)}: `vsc-ros params <scenario>` lists the scenario's parameters")


def require(params: dict, names, node_name: str) -> None:
    """Exit with one clear line if the node lacks parameters it cannot run without."""
    missing = [n for n in names if n not in params]
    if missing:
        raise SystemExit(f"{node_name}: missing parameters {missing}: pass --ros-args --params-file "
                         f"config/<scenario>.yaml or -p scenario:=<name>")


def ns_to_stamp(ns: int, stamp) -> None:
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def joint_order(model, names) -> np.ndarray | None:
    """Indices that put a message's joints in ``model``'s order; ``None`` when they already are.

    ValueError (from :meth:`ArmModel.joint_index`) names unknown, missing or duplicate joints.
    """
    names = list(names)
    return None if names == list(model.joint_names) else model.joint_index(names)


def finite_vector(values, expected: int, what: str) -> np.ndarray:
    """``values`` as a float array of length ``expected``; ValueError naming what is wrong.

    On the per-sample path: for a handful of joints, ``math.isfinite`` over the message's own sequence
    costs a fraction of numpy's reductions.
    """
    if len(values) != expected:
        raise ValueError(f"{what} has {len(values)} values, expected {expected}")
    try:
        finite = all(map(math.isfinite, values))
    except TypeError:
        raise ValueError(f"{what} is not a list of numbers: {list(values)!r}") from None
    if not finite:
        raise ValueError(f"{what} contains NaN or Inf: {list(values)}")
    return np.array(values, dtype=float)


def finite_matrix(rows, expected: int, what: str) -> np.ndarray:
    """A sequence of ``expected``-long rows (e.g. a trajectory's points) as a (len, expected) float array."""
    lengths = {len(row) for row in rows}
    if lengths != {expected}:
        bad = next(i for i, row in enumerate(rows) if len(row) != expected)
        raise ValueError(f"{what} of point {bad} has {len(rows[bad])} values, expected {expected}")
    array = np.array(rows, dtype=float).reshape(len(rows), expected)
    if not np.isfinite(array).all():
        bad = int(np.nonzero(~np.isfinite(array).all(axis=1))[0][0])
        raise ValueError(f"{what} of point {bad} contain NaN or Inf: {array[bad].tolist()}")
    return array


class RejectCounter:
    """Counts rejected messages by reason and logs them throttled (at most once a second per reason)."""

    def __init__(self, node: Node, period_s: float = 1.0):
        self.node = node
        self.counts: Counter = Counter()
        self._last_log: dict[str, float] = {}
        self._period = period_s

    def reject(self, topic: str, reason: str) -> None:
        key = f"{topic}: {reason.split(':')[0]}"
        self.counts[key] += 1
        now = time.monotonic()
        if now - self._last_log.get(key, -math.inf) >= self._period:
            self._last_log[key] = now
            self.node.get_logger().warning(f"rejected message on {topic}: {reason} "
                                           f"({self.counts[key]} so far)")

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class ExclusiveGraph:
    """Ends the node when another graph shares its ROS domain: a topic with more publishers than one run
    has (``limits``: topic -> publishers of one run). Two runs on one domain mix their messages (a
    plant taking another run's commands of the same stamp) into results that look plausible."""

    def __init__(self, node: Node, limits: dict[str, int], period_s: float = 1.0):
        self.node = node
        self.limits = {node.resolve_topic_name(topic): allowed for topic, allowed in limits.items()}
        self.period_s = period_s
        self._next = 0.0

    def check(self, force: bool = False) -> None:
        """SystemExit naming the foreign publishers; at most once per ``period_s`` unless ``force``."""
        now = time.monotonic()
        if not force and now < self._next:
            return
        self._next = now + self.period_s
        for topic, allowed in self.limits.items():
            if self.node.count_publishers(topic) > allowed:
                # rmw names a node it has not yet matched to its endpoints _NODE_NAME_UNKNOWN_
                names = sorted(info.node_name.replace("_NODE_NAME_UNKNOWN_", "a node not yet identified")
                               for info in self.node.get_publishers_info_by_topic(topic))
                raise SystemExit(
                    f"{self.node.get_name()}: another ROS graph shares domain {self.node.context.get_domain_id()}: "
                    f"{len(names)} publishers of {topic} ({', '.join(names)}) where one run has {allowed}; "
                    f"their messages would mix with this run's: give each run its own ROS_DOMAIN_ID")


class DurationStats:
    """Per-step durations (microseconds) in an ``array('d')`` (appending is cheap, no list of floats):
    statistics over the last ``window`` for diagnostics, or over everything kept for the shutdown report.
    A 1 Hz diagnostics call over 100,000 values took milliseconds inside the control loop; over the last
    2,000 it takes tens of microseconds. At most ``keep`` values are kept (then the older half goes), so a
    run of hours holds about 1 MB per statistic, and its report covers its last 60,000-120,000 samples
    (measured: keeping all of a 10-minute run grew the controller by 9.6 MB, two statistics of 600,000)."""

    WINDOW = 2000

    def __init__(self, keep: int = 120_000):
        from array import array

        # numpy imports a module on the first percentile (18 ms, measured): at start-up, not in the loop
        np.percentile(np.zeros(2), (50, 99))
        self._values = array("d")
        self.keep = keep
        self.count = 0

    @property
    def values(self) -> np.ndarray:
        return np.frombuffer(self._values, dtype=float) if len(self._values) else np.empty(0)

    def add(self, value_us: float) -> None:
        self.count += 1
        self._values.append(value_us)
        if len(self._values) > self.keep:   # a long run: keep the newest half
            del self._values[: self.keep // 2]

    def summary(self, window: int | None = WINDOW) -> dict:
        """mean, p50, p99, max over the last ``window`` values (``None``: all of them)."""
        data = self.values if window is None else self.values[-window:]
        if not data.size:
            return {}
        p50, p99 = np.percentile(data, (50, 99))
        return {"mean_us": float(data.mean()), "p50_us": float(p50), "p99_us": float(p99),
                "max_us": float(data.max())}


def declare_realtime_priority(node: Node) -> None:
    """``realtime_priority`` (0 = normal scheduling; 1-99 = SCHED_FIFO, as ros2_control's ``thread_priority``).

    Applied at once to the whole process; a refusal (no permission) is logged, not fatal. Not set by
    ``vsc-ros run``: on the 2-core machine here, SCHED_FIFO for plant and controller starved the recorder
    (3,533 of 5,000 samples lost) and raised the p99 latency to 41 ms; it is for machines with cores to spare.
    """
    import os

    node.declare_parameter("realtime_priority", 0, ParameterDescriptor(
        description="0: normal scheduling; 1-99: SCHED_FIFO priority for the real-time loop",
        read_only=True, integer_range=[IntegerRange(from_value=0, to_value=99, step=1)]))
    priority = node.get_parameter("realtime_priority").value
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (PermissionError, OSError) as error:
            node.get_logger().warning(f"realtime_priority {priority} not applied: {error}")


def steady_clock() -> Clock:
    """Wall-time clock for watchdogs and 1 Hz diagnostics, independent of /clock (sim time)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


class DiagnosticsPublisher:
    """Publishes one DiagnosticStatus for the node on /diagnostics at 1 Hz (wall time)."""

    def __init__(self, node: Node, collect, period_s: float = 1.0):
        self.node = node
        self.collect = collect  # () -> (level, message, dict of key -> value)
        self.publisher = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.published = 0
        # the first conversion of a DiagnosticArray loads its type support (about 9 ms, measured): do it
        # now, not one second into the run
        from rclpy.serialization import serialize_message

        serialize_message(DiagnosticArray(status=[DiagnosticStatus(values=[KeyValue(key="k", value="v")])]))
        self.timer = node.create_timer(period_s, self.publish, clock=steady_clock())

    def publish(self) -> None:
        level, message, values = self.collect()
        status = DiagnosticStatus(level=level, name=f"{self.node.get_fully_qualified_name()}",
                                  message=message, hardware_id="vsc_ros")
        status.values = [KeyValue(key=str(k), value=_format_value(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(array)
        self.published += 1


def _format_value(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return json.dumps(value)
    return str(value)


def report_counts(node_name: str, published: dict, received: dict | None = None, extra: dict | None = None):
    """The shutdown report: one JSON line on stdout that ``vsc-ros run`` collects."""
    record = {"node": node_name, "published": published, "received": received or {}}
    if extra:
        record.update(extra)
    print("VSC_ROS_REPORT " + json.dumps(record), flush=True)


#: executors a node process can run on (environment variable ``VSC_ROS_EXECUTOR``; default ``events``)
EXECUTORS = ("events", "single")


def executor_kind() -> str:
    kind = os.environ.get("VSC_ROS_EXECUTOR", "events") or "events"
    if kind not in EXECUTORS:
        raise SystemExit(f"VSC_ROS_EXECUTOR must be one of {EXECUTORS}, got {kind!r}")
    return kind


def make_executor(context=None):
    """The process's executor: rclpy's EventsExecutor (default) or the SingleThreadedExecutor.

    Measured here (rclpy 7.1, two nodes answering each other in one process): EventsExecutor p50 0.038 ms
    per round trip against 0.27 ms. Its ``spin()`` busy-spins on an idle node and does not return after
    shutdown, so nodes never call it: :func:`spin_until_shutdown` loops on ``spin_once(timeout)``.
    """
    if executor_kind() == "events":
        from rclpy.experimental import EventsExecutor

        # it calls faulthandler.enable(), which needs a real stderr (not, say, pytest's capture)
        saved = sys.stderr
        try:
            sys.stderr.fileno()
        except (AttributeError, OSError, ValueError):
            sys.stderr = sys.__stderr__
        try:
            return EventsExecutor(context=context)
        finally:
            sys.stderr = saved
    return rclpy.executors.SingleThreadedExecutor(context=context)


def spin_until_shutdown(executor, context=None, timeout_s: float = 0.1) -> None:
    """``spin_once`` until the context shuts down (SIGINT/SIGTERM, or a node's request)."""
    context = context or rclpy.get_default_context()
    while context.ok():
        executor.spin_once(timeout_sec=timeout_s)


def _tight_timer_slack() -> None:
    """Linux wakes a thread from a timed wait up to its timer slack late (50 us by default); 1 us lets
    a deadline loop's ``spin_once(timeout)`` return on time. Not fatal where prctl is missing."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(29, 1000, 0, 0, 0)   # PR_SET_TIMERSLACK, ns
    except (OSError, AttributeError):
        pass


def _drain(executor, nodes, seconds: float = 0.3) -> None:
    """The loop is over: no node acts on its own any more (timers cancelled: watchdogs, diagnostics), and
    what is still in flight reaches its subscribers (a recorder in this process or another) before the
    process ends, so every message published is also recorded."""
    for node in nodes:
        if not getattr(node, "records", False):
            for timer in node.timers:
                timer.cancel()
    end = time.monotonic() + seconds
    while rclpy.ok() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)


def run_nodes(node_factories, args=None) -> int:
    """Init, run the nodes on one executor until shutdown or Ctrl-C, clean up: every ``main()``.

    One factory is a node process (``ros2 run vsc_ros plant_sim``); several are a composed process
    (:mod:`vsc_ros.ros.nodes.container`), each still its own ROS node. A node with a ``drive(executor)``
    method (``plant_sim``) owns the loop: the process spins the shared executor inside it and ends when it
    returns; otherwise the process spins until shutdown. SIGINT/SIGTERM end the spin through rclpy's own
    handler (an orderly shutdown of the context) instead of a KeyboardInterrupt that could land between a
    publish and its counter.
    """
    import signal

    import gc

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: None)  # rclpy's handler, installed by init, does the shutdown
    # a thread holding the GIL (the recorder's bag writer) hands it to the loop within 0.5 ms, not 5 ms
    sys.setswitchinterval(5e-4)
    _tight_timer_slack()
    rclpy.init(args=args)
    nodes = []
    code = 0
    executor = None
    try:
        executor = make_executor()
        for factory in node_factories:
            node = factory()
            nodes.append(node)
            refuse_unknown_parameters(node)
            executor.add_node(node)
        # what start-up made stays: the collector no longer walks it (shorter pauses in the loop)
        gc.freeze()
        drivers = [node for node in nodes if hasattr(node, "drive")]
        if len(drivers) > 1:
            raise SystemExit("one process can hold one loop-driving node (plant_sim), got "
                             + ", ".join(node.get_name() for node in drivers))
        if drivers:
            drivers[0].drive(executor)
            _drain(executor, nodes)
        else:
            spin_until_shutdown(executor)
        code = max((getattr(node, "exit_code", 0) for node in nodes), default=0)
    except KeyboardInterrupt:
        pass
    except rclpy.exceptions.ParameterException as error:  # rclpy's own checks (e.g. a wrong type for a range)
        text = " ".join(str(error).split())
        print(f"{os.path.basename(sys.argv[0]).removesuffix('.py')}: parameter error: {text}",
              file=sys.stderr, flush=True)
        code = 1
    except SystemExit as error:
        if isinstance(error.code, str):
            print(error.code, file=sys.stderr, flush=True)
            code = 1
        else:
            code = error.code or 0
    except rclpy.executors.ExternalShutdownException:
        pass
    except RuntimeError:
        # rclpy's SIGINT handler shuts the context down from another thread; a spin that creates its
        # wait set just then raises RCLError "the given context is not valid": that is a shutdown too
        if rclpy.ok():
            raise
    finally:
        for node in nodes:
            try:
                node.on_shutdown()
            except Exception as error:  # noqa: BLE001 - still destroy the node
                print(f"{node.get_name()}: shutdown report failed: {error}", file=sys.stderr)
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


def run_node(node_factory, args=None) -> int:
    """The ``main()`` of a one-node executable: :func:`run_nodes` with that node."""
    return run_nodes([node_factory], args)
