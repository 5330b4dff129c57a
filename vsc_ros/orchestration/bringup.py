"""``vsc-ros run``: start a scenario's nodes as separate processes (as ``ros2 launch`` would), or
composed in one process (``--compose``: :mod:`vsc_ros.ros.nodes.container`, as a component container).

Each run is isolated: a ROS domain of its own for as long as it lasts (:mod:`vsc_ros.orchestration.domain`:
``--domain-id``, else an exported ROS_DOMAIN_ID, else a free one; refused if another run holds it),
localhost-only discovery. It waits for the graph to connect (the plant does), runs to the scenario's
duration, stops every process with SIGINT (then SIGTERM, SIGKILL if a node hangs), and fails naming
the node that failed, why, and where its logs are.

What to run comes as one :class:`RunOptions`. The node processes are a :class:`vsc_ros.orchestration.graph.Graph`,
their lives tied to the bring-up's (the parent-death signal, one process group). Their logs (stdout, stderr and ROS's
own log files, ``ROS_LOG_DIR``) go to ``<out>/log/`` next to the bag; a run without a bag keeps them
in a temporary directory that is removed unless the run fails (the error names it). A refused run
(bad parameters, output not empty, domain in use) creates nothing.
What each node publishes is picked per mode (:mod:`vsc_ros.orchestration.plan`, shared with the launch
files): in realtime only ``joint_states`` and one effort command
form per step, ``~/signals`` every ``plan.SIGNALS_EVERY["realtime"]``-th sample, no ``/clock``; the recorder is
given the exact topic list, so it is ready only when it hears every one of them.
"""
from __future__ import annotations

import os
import shutil
import signal
import tempfile
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from vsc_ros import scenarios
from vsc_ros.bag.writer import RUN_LOG_DIR
from vsc_ros.orchestration import domain as ros_domain
from vsc_ros.orchestration import plan, preflight, realtime
from vsc_ros.orchestration.graph import CpuMeter, Graph, isolated_environment, params_file
from vsc_ros.orchestration.supervisor import Supervisor, bag_state, ended_early, fault_message, fault_summary
from vsc_ros.ros import interface as topics

#: after a node died mid-run, the rest runs on this long past the plant's command timeout (the plant
#: then applies zero effort, the controller its stale action), so the bag shows the fail-safe state
FAULT_GRACE_S = 0.5
#: ... and when the dead node is a controller, until the plant says it entered its fail-safe action (its
#: ``VSC_ROS_FAILSAFE`` line) and ``FAULT_GRACE_S`` after, but no longer than this past the timeout and grace: the
#: plant's own loop stalled 1-2.3 s after a controller's SIGKILL on shared memory (plan.transport_environment),
#: and a fixed 2.5 s could stop a run before the plant's first zeroed period (docs/measurements/README.md,
#: "Incidents behind the code")
FAILSAFE_WAIT_S = 10.0


class RunError(RuntimeError):
    """A run that failed; the message names the node and the reason."""


@dataclass
class RunOutcome:
    scenario: str
    mode: str
    bag: Path | None
    reports: dict = field(default_factory=dict)   # node -> its shutdown report
    log_dir: Path | None = None                   # None: removed after a clean run without a bag
    wall_s: float = 0.0
    cpu_cores: float | None = None   # CPU seconds of all the run's processes per wall second of its loop
    cpu_s_by_process: dict = field(default_factory=dict)   # process -> CPU seconds over the loop
    driver_thread_cpu_s: dict = field(default_factory=dict)   # the driver's executor thread vs its other threads
    domain_id: int | None = None
    faults: list = field(default_factory=list)   # Fault.to_dict() of each death, stall or restart
    fault_lines: list = field(default_factory=list)   # what happened, one line each, for the summary
    plant_engine: str = "rk4"   # the plant's integrator (scenario parameter plant.engine)

    @property
    def restarted_nodes(self) -> set:
        return {fault["node"] for fault in self.faults if fault.get("restarted")}

    @property
    def unreported_nodes(self) -> set:
        """Nodes a process of which ended mid-run (restarted, or covered by a standby): it never reported."""
        return {fault["node"] for fault in self.faults if fault.get("restarted") or fault.get("covered")}

    @property
    def takeovers(self) -> list:
        """The hot standby's takeovers as the plant logged them (:class:`vsc_ros.core.redundancy.CommandArbiter`)."""
        return (self.reports.get(topics.PLANT_NODE, {}).get("redundancy") or {}).get("takeovers", [])

    @property
    def timing(self) -> dict:
        driver = topics.MANAGER_NODE if topics.MANAGER_NODE in self.reports else topics.PLANT_NODE
        return self.reports.get(driver, {}).get("timing", {})


def _check_run_dir(path: Path) -> None:
    """RunError unless ``path`` can become the run's directory (absent or empty, creatable; not a symlink)."""
    if path.is_symlink():   # not followed: the bag would land wherever it points (vsc_ros.core.output_files)
        raise RunError(f"output {path}: is a symlink, not a directory; nothing written")
    if path.exists() and not path.is_dir():
        raise RunError(f"output {path} exists and is not a directory")
    if path.is_dir() and any(path.iterdir()):
        raise RunError(f"output directory {path} exists and is not empty")
    ancestor = path.absolute()
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise RunError(f"output {path}: {ancestor} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise RunError(f"output {path}: cannot create it in {ancestor} (permission denied)")


def _check_standby_locks(domain: int, pair) -> None:
    """RunError naming why the pair's liveness locks cannot be taken (:func:`vsc_ros.runtime.liveness.check_locks`)."""
    from vsc_ros.runtime import liveness

    try:
        liveness.check_locks(liveness.liveness_directory(domain, "/"), pair)
    except (liveness.LockHeld, liveness.UnsafeDirectory) as error:
        raise RunError(f"standby: {error}") from None
    except OSError as error:
        raise RunError(f"standby: cannot open the liveness locks: {error.strerror or error}") from None


@dataclass
class RunOptions:
    """What :func:`run` runs and how: one options object, as rosbag2 takes its storage and record options.

    ``scenario``: a name (``config/NAME.yaml``) or a YAML file; ``duration`` (s), ``overrides``
    (``NAME=VALUE``) on top of it; ``mode``: lockstep | realtime; ``out``: the run's directory (default
    ``runs/<scenario>-<timestamp>/`` when recording); ``record``: start the recorder (a bag and figures).
    ``domain_id``: see :func:`vsc_ros.orchestration.domain.reserved_domain`; ``start_timeout``: s the plant waits
    for the graph. ``compose``: the nodes in one process; ``manager``: run the one-thread ``vsc_manager`` instead
    of plant, trajectory and controller nodes, with these of its parameters (``controllers``,
    ``switch_schedule``); ``standby``: a hot-standby controller beside the primary
    (:mod:`vsc_ros.core.redundancy`; realtime, separate processes): a controller's death is then covered while
    the other one lives, restarted with ``respawn``; ``respawn``: a controller or trajectory node that dies
    mid-run is started again (:mod:`vsc_ros.orchestration.supervisor`); ``on_command_timeout``: what the plant
    does when commands stop (zero | hold | brake; brake by default with ``respawn``); ``scheduling``: role ->
    thread_priority / cpu_affinity / lock_memory (:func:`plan.node_parameters`); ``recorder_parameters``: more
    parameters of ``mcap_recorder`` (``max_bag_size``, ``max_bag_duration``); ``node_prefix``: node -> command
    prefix (``["ip", "netns", "exec", "hostA"]`` puts it on another network); ``discovery_range``:
    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` of every node (``SUBNET`` across hosts).

    Hooks: ``progress(now, total)`` as the run goes; ``warn(text)`` hears about a requested domain that other
    processes use too; ``monitor(graph)`` is called at every poll of the running graph (every
    ``CpuMeter.POLL_S``).
    """

    scenario: str
    duration: float | None = None
    mode: str = "lockstep"
    out: str | None = None
    overrides: Sequence[str] = ()
    record: bool = True
    domain_id: int | None = None
    start_timeout: float = 30.0
    compose: bool = False
    manager: dict | None = None
    standby: bool = False
    respawn: bool = False
    on_command_timeout: str | None = None
    scheduling: dict | None = None
    recorder_parameters: dict | None = None
    node_prefix: dict | None = None
    discovery_range: str = "LOCALHOST"
    progress: Callable | None = None
    warn: Callable | None = None
    monitor: Callable | None = None


def run(options: RunOptions) -> RunOutcome:
    """Run a scenario through ROS (:class:`RunOptions`); returns the outcome or raises :class:`RunError` /
    ``ScenarioError``. Any death mid-run but those ``respawn`` or ``standby`` cover ends the run after the plant's
    command timeout (+ ``FAULT_GRACE_S``), with a :class:`RunError` naming the node and the time (the bag is
    closed).
    """
    mode, record = options.mode, options.record
    try:
        plan.check_mode(mode)
        if options.standby:
            plan.check_standby(mode, options.compose, options.manager is not None)
    except ValueError as error:
        raise scenarios.ScenarioError(str(error)) from None
    params = scenarios.apply_overrides(scenarios.load(options.scenario), list(options.overrides))
    if options.duration is not None:
        params = scenarios.apply_overrides(params, [f"duration={float(options.duration)}"])
    for name in ("urdf_file", "table.file"):  # the nodes may run elsewhere
        if params.get(name) and os.path.isfile(params[name]):
            params[name] = os.path.abspath(params[name])
    scenarios.build(params)  # every parameter error surfaces here, before any process starts
    try:   # and the options that would be dropped or refused only once the nodes run
        preflight.check_run(params, options.manager, options.respawn, options.scheduling)
    except ValueError as error:
        raise scenarios.ScenarioError(str(error)) from None
    run_dir = Path(options.out) if options.out else (plan.default_bag_dir(params["scenario"]) if record else None)
    if run_dir is not None:
        _check_run_dir(run_dir)
    with ExitStack() as stack:
        try:
            domain = stack.enter_context(ros_domain.reserved_domain(options.domain_id, warn=options.warn))
        except ros_domain.DomainError as error:
            raise RunError(str(error)) from None
        if options.standby:   # a planted lock directory or a foreign holder: one line, before any node or log
            node = topics.CONTROLLER_NODES.get(params["controller"])
            _check_standby_locks(domain, [node, topics.standby_name(node)] if node else [])
        try:
            if run_dir is not None:
                log_dir = run_dir / RUN_LOG_DIR
                log_dir.mkdir(parents=True)
            else:
                log_dir = Path(tempfile.mkdtemp(prefix=f"vsc_ros-{params['scenario']}-log-"))
        except OSError as error:
            raise RunError(f"cannot create the run directory {run_dir}: {error.strerror or error}") from None
        try:
            outcome = _run_graph(params, options, run_dir if record else None, log_dir, domain)
        except RunError:
            raise  # the logs stay: the error names them
        except BaseException:
            if run_dir is None:
                shutil.rmtree(log_dir, ignore_errors=True)
            raise
        if run_dir is None:
            shutil.rmtree(log_dir, ignore_errors=True)
            outcome.log_dir = None
        return outcome


def _run_graph(params: dict, options: RunOptions, bag: Path | None, log_dir: Path, domain: int) -> RunOutcome:
    mode, compose, manager, respawn = options.mode, options.compose, options.manager, options.respawn
    # a machine that refuses SCHED_FIFO: one warning here, the nodes at normal priority
    scheduling, manager = realtime.granted_scheduling(mode, options.scheduling, manager, options.warn)
    per_node = plan.node_parameters(params["controller"], mode, None if bag is None else bag.resolve(),
                                    respawn=respawn, start_timeout=options.start_timeout, progress=True,
                                    recorder_parameters=options.recorder_parameters,
                                    on_command_timeout=options.on_command_timeout, manager=manager,
                                    allow_degraded=True, standby=options.standby, scheduling=scheduling,
                                    compose=compose)
    # composed: one process, so the per-node values go into per-node sections of its parameter file
    path = params_file(params, log_dir / "params.yaml", per_node if compose else None)
    environment = isolated_environment(domain, log_dir, options.discovery_range)
    environment.update(plan.transport_environment(respawn, options.standby, environment, profile_dir=log_dir,
                                                  realtime_separate=mode == "realtime" and not (compose or manager)))
    graph = Graph(log_dir, environment)
    meter = CpuMeter(graph)
    started = time.monotonic()

    def failed(node: str, code: int, when: str = "") -> RunError:
        how = f"was killed ({signal.Signals(-code).name})" if -code in signal.valid_signals() else \
            f"exited with status {code}"
        reached = graph.progress()   # how far the run got (the driver's last progress line)
        if reached and not when:
            when = f" at simulated t = {reached[0]:.2f} s of {reached[1]:g} s"
        return RunError(f"node {node} {how}{when}: {graph.error_text(node)} (ROS domain {domain}; logs in {log_dir})")

    try:
        if manager is not None and not compose:
            graph.driver = topics.MANAGER_NODE
        if compose:
            graph.driver = topics.CONTAINER.executable
            graph.start(graph.driver, path, module=topics.CONTAINER.module, arguments=list(per_node))
        else:
            for node in per_node:   # the node table's order: the recorder first, the plant last
                graph.start(node, path, per_node[node], prefix=(options.node_prefix or {}).get(node, ()))
        driver = graph.processes[graph.driver]
        supervisor = Supervisor(graph, respawn, respawnable=plan.respawnable(per_node),
                                max_restarts=plan.MAX_RESTARTS, pair=plan.controller_pair(per_node))
        fatal = _watch(graph, driver, supervisor, meter, options.monitor, options.progress)
        if fatal is not None and (fatal.event == "exited" and fatal.status != 0 or "start" not in graph.loop_marks()):
            raise failed(fatal.node, graph.dead[fatal.node].returncode)
        supervisor.poll(restart=False)
        meter.poll()
        if fatal is None and driver.returncode not in (None, 0):
            fatal = supervisor.driver_fault()
            if fatal is None and not ended_early(graph.reports()):
                raise failed(graph.driver, driver.returncode)
    finally:
        graph.stop()
    early = ended_early(graph.reports()) if fatal is None else None
    if early:   # the driver's loop died mid-run (vsc_manager's loop process): a failed run, never exit 0
        raise RunError(f"{early}; {bag_state(bag)} (ROS domain {domain}; logs in {log_dir})")
    if fatal is not None:
        raise RunError(f"{fault_message(fatal, supervisor.faults, graph.reports(), bag)} "
                       f"(ROS domain {domain}; logs in {log_dir})")
    failure = graph.failed()
    if failure and failure[1] not in (-signal.SIGINT, -signal.SIGTERM, 130):
        raise failed(*failure, " at shutdown")
    diverged = nonfinite_effort_failure(graph.reports())
    if diverged:
        raise RunError(f"{diverged} (bag: {bag}; ROS domain {domain}; logs in {log_dir})")
    outcome = RunOutcome(params["scenario"], mode, bag, graph.reports(), log_dir, time.monotonic() - started,
                         domain_id=domain, plant_engine=params.get("plant.engine", "rk4"))
    outcome.cpu_cores = meter.cores()
    outcome.cpu_s_by_process = meter.per_process()
    outcome.driver_thread_cpu_s = meter.driver_thread_split()
    outcome.faults = [fault.to_dict() for fault in supervisor.faults]
    outcome.fault_lines = fault_summary(supervisor.faults, outcome.reports)
    return outcome


def _watch(graph: Graph, driver, supervisor: Supervisor, meter: CpuMeter, monitor, progress):
    """Poll the running graph until the driver (the plant) exits, or a node dies: then the rest runs on
    into its fail-safe state (zero effort after the command timeout) for ``FAULT_GRACE_S`` and the fault is
    returned. ``monitor(graph)`` and ``progress(now, total)`` are called as the run goes."""
    last_progress = None
    while driver.poll() is None:
        fatal = supervisor.poll()
        if fatal is not None:
            if fatal.event == "exited" and fatal.status != 0 or "start" not in graph.loop_marks():
                return fatal
            _run_into_failsafe(graph, driver, supervisor, fatal)
            return fatal
        meter.poll()
        if monitor is not None:
            monitor(graph)
        if progress is not None:
            state = graph.progress()
            if state and state != last_progress:
                progress(*state)
                last_progress = state
        time.sleep(CpuMeter.POLL_S)
    return None


def _run_into_failsafe(graph: Graph, driver, supervisor: Supervisor, fatal) -> None:
    """Let the rest of the graph run on after ``fatal`` until the bag shows the fail-safe state: the plant's
    command timeout and ``FAULT_GRACE_S`` for any node; for a controller, until the plant has announced its
    fail-safe action (after the fault) and ``FAULT_GRACE_S`` more, ``FAILSAFE_WAIT_S`` at most beyond that."""
    now = time.monotonic()
    until = now + plan.PLANT_COMMAND_TIMEOUT_S + FAULT_GRACE_S
    wait_for_plant = topics.spec_of(fatal.node).role == "controller"
    latest = until + FAILSAFE_WAIT_S
    while driver.poll() is None and time.monotonic() < until:
        supervisor.poll(restart=False)
        time.sleep(CpuMeter.POLL_S)
        if wait_for_plant:
            entered = [at for _, _, at in graph.failsafe_marks() if at >= fatal.at_monotonic]
            if entered:
                until, wait_for_plant = entered[0] + FAULT_GRACE_S, False
            elif time.monotonic() >= until:
                until = latest


def nonfinite_effort_failure(reports: dict) -> str | None:
    """Why the run failed if a controller's law produced non-finite efforts (it sent zero instead, so the
    arm went on unactuated): ``vsc-ros simulate`` calls the same run diverged."""
    for node, report in reports.items():
        count = report.get("nonfinite_efforts") or 0
        if count:
            return (f"the control law diverged: {node} produced {count} non-finite efforts (first at "
                    f"t = {report.get('first_nonfinite_s') or 0.0:.4f} s) and sent zero effort instead")
    return None


def count_check(reports: dict, restarted=()) -> dict:
    """Per topic: messages the nodes say they published against messages the recorder received.

    ``restarted``: nodes restarted mid-run; the process that died never reported its counts, so their
    topics say ``"published_by_last_process": true`` (the recorder then holds more).
    """
    recorded = reports.get(topics.RECORDER_NODE, {}).get("received", {})
    published = {}
    owners = {}
    plant = reports.get(topics.PLANT_NODE, {}).get("published", {})
    published["/" + topics.JOINT_STATES] = plant.get("joint_states")
    published["/" + topics.APPLIED_EFFORT] = plant.get("applied_effort")
    published[topics.CLOCK] = plant.get("clock") or None
    published["/" + topics.REFERENCE] = reports.get(topics.TRAJECTORY_NODE, {}).get("published", {}).get("reference")
    owners["/" + topics.REFERENCE] = topics.TRAJECTORY_NODE
    for node in topics.CONTROLLER_EXECUTABLES:
        # a standby's on the same topics
        pair = [name for name in (node, topics.standby_name(node)) if name in reports]
        if pair:
            for topic, key in ((topics.EFFORT_COMMAND, "effort_command"),
                               (topics.EFFORT_COMMANDS_ROS2_CONTROL, "effort_controller/commands"),
                               (topics.signals_topic(node), "signals")):
                published["/" + topic] = sum(reports[name]["published"].get(key) or 0 for name in pair) or None
                owners["/" + topic] = {node, topics.standby_name(node)}
    if topics.MANAGER_NODE in reports:   # a --manager run: one process publishes them all
        sent = reports[topics.MANAGER_NODE]["published"]
        for topic, key in ((topics.JOINT_STATES, "joint_states"), (topics.APPLIED_EFFORT, "applied_effort"),
                           (topics.REFERENCE, "reference"), (topics.EFFORT_COMMAND, "effort_command"),
                           (topics.EFFORT_COMMANDS_ROS2_CONTROL, "effort_controller/commands"),
                           (topics.signals_topic(topics.MANAGER_NODE), "signals"),
                           (f"{topics.MANAGER_NODE}/switches", "switches")):
            published["/" + topic] = sent.get(key) or None
    lost = reports.get(topics.RECORDER_NODE, {}).get("lost", {})
    counts = {topic: {"published": count, "recorded": recorded.get(topic, 0), "lost": lost.get(topic, 0)}
              for topic, count in published.items() if count is not None}
    for topic, entry in counts.items():
        owner = owners.get(topic)
        if owner is not None and ({owner} if isinstance(owner, str) else owner) & set(restarted):
            entry["published_by_last_process"] = True
    return counts
