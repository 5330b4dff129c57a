"""``vsc-ros run``: start a scenario's nodes as separate processes (as ``ros2 launch`` would), or
composed in one process (``--compose``: :mod:`vsc_ros.ros.nodes.container`, as a component container).

Each run is isolated: a ROS domain of its own for as long as it lasts (:mod:`vsc_ros.orchestration.domain`:
``--domain-id``, else an exported ROS_DOMAIN_ID, else a free one; refused if another run holds it),
localhost-only discovery. It waits for the graph to connect (the plant does), runs to the scenario's
duration, stops every process with SIGINT (then SIGTERM, SIGKILL if a node hangs), and fails naming
the node that failed, why, and where its logs are.

The nodes' lives are tied to the bring-up: each gets the Linux parent-death signal (SIGTERM, which
every node takes as an orderly shutdown, the recorder closing its bag) so that even a ``kill -9`` of
``vsc-ros run`` leaves no node behind, and all run in one process group of their own (a terminal's
Ctrl-C reaches the bring-up only, which stops them in order). Their logs (stdout, stderr and ROS's
own log files, ``ROS_LOG_DIR``) go to ``<out>/log/`` next to the bag; a run without a bag keeps them
in a temporary directory that is removed unless the run fails (the error names it). A refused run
(bad parameters, output not empty, domain in use) creates nothing.
What each node publishes is picked per mode (:mod:`vsc_ros.orchestration.plan`, shared with the launch
files): in realtime only ``joint_states`` and one effort command
form per step, ``~/signals`` every ``plan.SIGNALS_EVERY["realtime"]``-th sample, no ``/clock``; the recorder is
given the exact topic list, so it is ready only when it hears every one of them.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import psutil
import yaml

from vsc_ros import scenarios
from vsc_ros.bag.writer import RUN_LOG_DIR
from vsc_ros.orchestration import domain as ros_domain
from vsc_ros.orchestration import plan
from vsc_ros.orchestration.supervisor import Supervisor, fault_message, fault_summary
from vsc_ros.ros import interface as topics
from vsc_ros.ros import protocol
from vsc_ros.runtime.process import end_with_parent

#: after a node died mid-run, the rest runs on this long past the plant's command timeout (the plant
#: then applies zero effort, the controller its stale action), so the bag shows the fail-safe state
FAULT_GRACE_S = 0.5
#: ... and when the dead node is a controller, until the plant says it entered its fail-safe action (its
#: ``VSC_ROS_FAILSAFE`` line) and ``FAULT_GRACE_S`` after, but no longer than this past the timeout and grace: the
#: plant's own loop stalled 1-2.3 s after a controller's SIGKILL on shared memory (plan.fault_tolerant_environment),
#: and a fixed 2.5 s had stopped a run before the plant's first zeroed period (CI, 2026-12-20)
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


def parameter_tree(params: dict) -> dict:
    """Flattened parameters back in ROS 2 parameter-file form (nested groups under ``/**``)."""
    tree: dict = {}
    for name, value in params.items():
        node = tree
        parts = name.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return {"/**": {"ros__parameters": tree}}


def params_file(params: dict, path: Path, per_node: dict | None = None) -> Path:
    """Write flattened parameters as a ROS 2 parameter file (``/**``), then ``per_node`` sections."""
    tree = parameter_tree(params)
    for node, values in (per_node or {}).items():
        tree[node] = {"ros__parameters": values}
    path.write_text(yaml.safe_dump(tree, sort_keys=False))
    return path


def isolated_environment(domain_id: int, log_dir: Path, discovery_range: str = "LOCALHOST") -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
    env["ROS_LOG_DIR"] = str(log_dir)  # rcl's own log files too, instead of ~/.ros/log
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _tie_to(parent_pid: int, group: int):
    """``preexec_fn`` of a node: SIGTERM when the bring-up dies, and the run's process group."""
    def in_child() -> None:
        end_with_parent(signal.SIGTERM)
        if os.getppid() != parent_pid:  # the bring-up died before prctl took effect
            os._exit(1)
        try:
            os.setpgid(0, group)
        except OSError:  # the group's processes have all exited: start a new one
            os.setpgid(0, 0)
    return in_child


def process_cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of a live process, ``None`` once it is gone."""
    try:
        times = psutil.Process(pid).cpu_times()
    except psutil.Error:
        return None
    return times.user + times.system


class Graph:
    """The node processes of one run."""

    def __init__(self, log_dir: Path, env: dict):
        self.log_dir = log_dir
        self.env = env
        self.processes: dict[str, subprocess.Popen] = {}
        self.dead: dict[str, subprocess.Popen] = {}   # ended mid-run, not restarted
        self.driver = topics.PLANT_NODE   # the process whose output carries progress and loop marks
        self.group = 0  # process group of the nodes: the first node's pid
        self._launches: dict[str, dict] = {}
        self._incarnation: dict[str, int] = {}

    def start(self, name: str, params_path: Path, extra: dict | None = None, module: str | None = None,
              arguments=(), prefix=()) -> None:
        """Start one process; ``extra`` parameters go on its command line (``-p``), so ``ps`` shows them;
        ``prefix`` goes before the command (as launch's ``prefix``: e.g. ``ip netns exec NAME``)."""
        self._launches[name] = dict(params_path=params_path, extra=extra, module=module, arguments=arguments,
                                    prefix=prefix)
        spec = None if module else topics.spec_of(name)
        command = [*prefix, sys.executable, "-m", module or spec.module, *arguments,
                   "--ros-args", "--params-file", str(params_path)]
        if spec is not None and name != spec.executable:   # a standby: its primary's executable, its own name
            command += ["-r", f"__node:={name}"]
        for key, value in (extra or {}).items():
            text = json.dumps(value) if not isinstance(value, str) else value
            command += ["-p", f"{key}:={text}"]
        with open(self.log_dir / f"{name}.out", "w") as out, open(self.log_dir / f"{name}.err", "w") as err:
            process = subprocess.Popen(command, stdout=out, stderr=err, env=self.env, stdin=subprocess.DEVNULL,
                                       preexec_fn=_tie_to(os.getpid(), self.group))
        self.processes[name] = process
        self.group = self.group or process.pid

    def restart(self, name: str) -> None:
        """Start a node again with its command; the ended one's logs are kept as ``<name>.<n>.out/.err``."""
        n = self._incarnation[name] = self._incarnation.get(name, 0) + 1
        for suffix in (".out", ".err"):
            (self.log_dir / f"{name}{suffix}").replace(self.log_dir / f"{name}.{n}{suffix}")
        self.start(name, **self._launches[name])

    def active_since(self, name: str) -> float | None:
        """When the node's process first published (its ``VSC_ROS_ACTIVE`` line) or, a controller of a
        hot-standby pair, first took a role (following the state, its ``VSC_ROS_ROLE`` line), on CLOCK_MONOTONIC."""
        marks = [float(mark[0]) for mark in self._lines(name, protocol.ACTIVE)[:1]]
        marks += [at for _, _, at in self.roles(name)[:1]]
        return min(marks) if marks else None

    def roles(self, name: str) -> list[tuple[str, int, float]]:
        """The role changes of a controller of a hot-standby pair (:func:`vsc_ros.ros.protocol.roles`)."""
        return protocol.roles((self.log_dir / f"{name}.out").read_text(errors="replace"))

    def _lines(self, name: str, mark: str) -> list[list[str]]:
        return protocol.fields((self.log_dir / f"{name}.out").read_text(errors="replace"), mark)

    def failed(self) -> tuple[str, int] | None:
        for node, process in self.processes.items():
            code = process.poll()
            if code not in (None, 0):
                return node, code
        return None

    def stop(self, grace_s: float = 5.0) -> None:
        """SIGINT in reverse start order, the recorder last so it sees every node's final messages."""
        for node in reversed(list(self.processes)):
            process = self.processes[node]
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                process.terminate()
                try:
                    process.wait(timeout=2)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
        if self.group:
            try:
                os.killpg(self.group, signal.SIGKILL)  # anything a node left in the group
            except (ProcessLookupError, PermissionError):
                pass

    def error_text(self, node: str, lines: int = 5) -> str:
        text = (self.log_dir / f"{node}.err").read_text(errors="replace").strip().splitlines()
        useful = [line for line in text if line.strip()][-lines:]
        return " | ".join(useful) if useful else "(no error output)"

    def reports(self) -> dict:
        reports = {}
        for node in self.processes:
            for record in protocol.reports((self.log_dir / f"{node}.out").read_text(errors="replace")):
                reports[record["node"]] = record
        return reports

    def _driver_lines(self, prefix: str) -> list[list[str]]:
        return self._lines(self.driver, prefix)

    def progress(self) -> tuple[float, float] | None:
        lines = self._driver_lines(protocol.PROGRESS)
        if not lines:
            return None
        now, total = lines[-1]
        return float(now), float(total)

    def failsafe_marks(self) -> list[tuple[str, float, float]]:
        """The driver's fail-safe announcements: (action, simulated s, monotonic s), in order."""
        return [(action, float(simulated), float(wall)) for action, simulated, wall in
                self._driver_lines(protocol.FAILSAFE)]

    def loop_marks(self) -> dict:
        """The driver's loop start/end marks: event -> (its process CPU s, monotonic s)."""
        return {event: (float(cpu), float(wall)) for event, cpu, wall in self._driver_lines(protocol.LOOP)}


class CpuMeter:
    """CPU seconds of every process of a run between the loop's start and end marks, per wall second.

    The driver (plant or container) marks the loop with its own CPU time; the other processes are read
    from ``/proc`` when the bring-up sees each mark (it polls every ``POLL_S``, so a mark is read late by
    at most that, while the nodes are idle or steady).
    """

    POLL_S = 0.05

    def __init__(self, graph: Graph):
        self.graph = graph
        self.others: dict[str, dict[str, float | None]] = {}
        self.driver_threads: dict[str, dict[int, float] | None] = {}   # event -> thread id -> CPU s

    def poll(self) -> None:
        marks = self.graph.loop_marks()
        for event in marks:
            if event not in self.others:
                self.others[event] = {name: process_cpu_seconds(process.pid)
                                      for name, process in self.graph.processes.items() if name != self.graph.driver}
                self.driver_threads[event] = thread_cpu_seconds(self.graph.processes[self.graph.driver].pid)

    def cores(self) -> float | None:
        used = self.per_process()
        if not used:
            return None
        marks = self.graph.loop_marks()
        wall = marks["end"][1] - marks["start"][1]
        return sum(used.values()) / wall if wall > 0 else None

    def per_process(self) -> dict[str, float]:
        """CPU seconds of each process of the run over its loop (the driver's from its own marks)."""
        marks = self.graph.loop_marks()
        if not {"start", "end"} <= marks.keys() or not {"start", "end"} <= self.others.keys():
            return {}
        used = {self.graph.driver: marks["end"][0] - marks["start"][0]}
        for name, start in self.others["start"].items():
            end = self.others["end"].get(name)
            if start is not None and end is not None:
                used[name] = end - start
        return used

    def driver_thread_split(self) -> dict[str, float]:
        """The driver process's CPU seconds over the loop by thread: ``executor_thread`` (its main thread,
        which runs every composed node's callbacks and the plant's loop) and ``other_threads`` (DDS, the
        recorder's writer), read from ``/proc`` at the polls that saw the loop marks."""
        start, end = self.driver_threads.get("start"), self.driver_threads.get("end")
        if not start or not end:
            return {}
        main = self.graph.processes[self.graph.driver].pid
        split = {"executor_thread": 0.0, "other_threads": 0.0}
        for tid, cpu in end.items():
            split["executor_thread" if tid == main else "other_threads"] += cpu - start.get(tid, 0.0)
        return split


def thread_cpu_seconds(pid: int) -> dict[int, float] | None:
    """User + system CPU seconds of each thread of a live process, ``None`` once it is gone."""
    try:
        return {t.id: t.user_time + t.system_time for t in psutil.Process(pid).threads()}
    except psutil.Error:
        return None


def _check_run_dir(path: Path) -> None:
    """RunError unless ``path`` can become the run's directory (absent or empty, creatable)."""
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


def run(scenario: str, duration: float | None = None, mode: str = "lockstep", out: str | None = None,
        overrides=(), domain_id: int | None = None, record: bool = True, progress=None,
        start_timeout: float = 30.0, compose: bool = False, warn=None, recorder_parameters: dict | None = None,
        monitor=None, node_prefix: dict | None = None, discovery_range: str = "LOCALHOST",
        respawn: bool = False, on_command_timeout: str | None = None, manager: dict | None = None,
        standby: bool = False, scheduling: dict | None = None) -> RunOutcome:
    """Run a scenario through ROS; returns the outcome or raises :class:`RunError`/``ScenarioError``.

    ``domain_id``: see :func:`vsc_ros.orchestration.domain.reserved_domain`; ``warn(text)`` hears about a
    requested domain that other processes use too. ``recorder_parameters``: more parameters of
    ``mcap_recorder`` (``max_bag_size``, ``max_bag_duration``); ``monitor(graph)`` is called at every poll
    of the running graph (every ``CpuMeter.POLL_S``); ``node_prefix``: node -> command prefix
    (``["ip", "netns", "exec", "hostA"]`` puts it on another network); ``discovery_range``:
    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` of every node (``SUBNET`` across hosts); ``respawn``: a controller
    or trajectory node that dies mid-run is started again (:mod:`vsc_ros.orchestration.supervisor`);
    ``on_command_timeout``: what the plant does when commands stop (zero | hold | brake; brake by default with
    ``respawn``). Any other death mid-run
    ends the run after the plant's command timeout (+ ``FAULT_GRACE_S``), with a :class:`RunError` naming
    the node and the time (the bag is closed). ``manager``: run the one-thread ``vsc_manager`` instead of
    plant, trajectory and controller nodes, with these of its parameters (``controllers``, ``switch_schedule``).
    ``standby``: a hot-standby controller beside the primary (:mod:`vsc_ros.core.redundancy`; realtime, separate
    processes): a controller's death is then covered while the other one lives, restarted with ``respawn``.
    ``scheduling``: role -> thread_priority / cpu_affinity / lock_memory (:func:`plan.node_parameters`).
    """
    try:
        plan.check_mode(mode)
        if standby:
            plan.check_standby(mode, compose, manager is not None)
    except ValueError as error:
        raise scenarios.ScenarioError(str(error)) from None
    params = scenarios.apply_overrides(scenarios.load(scenario), list(overrides))
    if duration is not None:
        params = scenarios.apply_overrides(params, [f"duration={float(duration)}"])
    for name in ("urdf_file", "table.file"):  # the nodes may run elsewhere
        if params.get(name) and os.path.isfile(params[name]):
            params[name] = os.path.abspath(params[name])
    scenarios.build(params)  # every parameter error surfaces here, before any process starts
    run_dir = Path(out) if out else (plan.default_bag_dir(params["scenario"]) if record else None)
    if run_dir is not None:
        _check_run_dir(run_dir)
    with ExitStack() as stack:
        try:
            domain = stack.enter_context(ros_domain.reserved_domain(domain_id, warn=warn))
        except ros_domain.DomainError as error:
            raise RunError(str(error)) from None
        try:
            if run_dir is not None:
                log_dir = run_dir / RUN_LOG_DIR
                log_dir.mkdir(parents=True)
            else:
                log_dir = Path(tempfile.mkdtemp(prefix=f"vsc_ros-{params['scenario']}-log-"))
        except OSError as error:
            raise RunError(f"cannot create the run directory {run_dir}: {error.strerror or error}") from None
        try:
            outcome = _run_graph(params, mode, run_dir if record else None, log_dir, domain, progress,
                                 start_timeout, compose,
                                 recorder_parameters=recorder_parameters, monitor=monitor,
                                 node_prefix=node_prefix, discovery_range=discovery_range, respawn=respawn,
                                 on_command_timeout=on_command_timeout, manager=manager, standby=standby,
                                 scheduling=scheduling)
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


def _run_graph(params: dict, mode: str, bag: Path | None, log_dir: Path, domain: int, progress,
               start_timeout: float, compose: bool, recorder_parameters: dict | None = None,
               monitor=None, node_prefix: dict | None = None, discovery_range: str = "LOCALHOST",
               respawn: bool = False, on_command_timeout: str | None = None,
               manager: dict | None = None, standby: bool = False,
               scheduling: dict | None = None) -> RunOutcome:
    per_node = plan.node_parameters(params["controller"], mode, None if bag is None else bag.resolve(),
                                    respawn=respawn, start_timeout=start_timeout, progress=True,
                                    recorder_parameters=recorder_parameters, on_command_timeout=on_command_timeout,
                                    manager=manager, allow_degraded=True, standby=standby,
                                    scheduling=scheduling, compose=compose)
    # composed: one process, so the per-node values go into per-node sections of its parameter file
    path = params_file(params, log_dir / "params.yaml", per_node if compose else None)
    environment = isolated_environment(domain, log_dir, discovery_range)
    environment.update(plan.fault_tolerant_environment(respawn, standby, environment, profile_dir=log_dir))
    graph = Graph(log_dir, environment)
    meter = CpuMeter(graph)
    started = time.monotonic()

    def failed(node: str, code: int, when: str = "") -> RunError:
        return RunError(f"node {node} exited with status {code}{when}: {graph.error_text(node)} "
                        f"(ROS domain {domain}; logs in {log_dir})")

    try:
        if manager is not None and not compose:
            graph.driver = topics.MANAGER_NODE
        if compose:
            graph.driver = topics.CONTAINER.executable
            graph.start(graph.driver, path, module=topics.CONTAINER.module, arguments=list(per_node))
        else:
            for node in per_node:   # the node table's order: the recorder first, the plant last
                graph.start(node, path, per_node[node], prefix=(node_prefix or {}).get(node, ()))
        driver = graph.processes[graph.driver]
        supervisor = Supervisor(graph, respawn, respawnable=plan.respawnable(per_node),
                                max_restarts=plan.MAX_RESTARTS, pair=plan.controller_pair(per_node))
        fatal = _watch(graph, driver, supervisor, meter, monitor, progress)
        if fatal is not None and (fatal.event == "exited" and fatal.status != 0 or "start" not in graph.loop_marks()):
            raise failed(fatal.node, graph.dead[fatal.node].returncode)
        supervisor.poll(restart=False)
        meter.poll()
        if fatal is None and driver.returncode not in (None, 0):
            fatal = supervisor.driver_fault()
            if fatal is None:
                raise failed(graph.driver, driver.returncode)
    finally:
        graph.stop()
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
                         domain_id=domain)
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
