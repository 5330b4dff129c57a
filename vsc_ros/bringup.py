"""``vsc-ros run``: start a scenario's nodes as separate processes (as ``ros2 launch`` would), or
composed in one process (``--compose``: :mod:`vsc_ros.nodes.container`, as a component container).

Each run is isolated (its own ROS_DOMAIN_ID unless one is given, localhost-only discovery), waits for
the graph to connect (the plant does), runs to the scenario's duration, stops every process with
SIGINT (then SIGTERM, SIGKILL if a node hangs), and fails naming the node that failed and why.
What each node publishes is picked per mode: in realtime only ``joint_states`` and one effort command
form per step, ``~/signals`` every ``REALTIME_SIGNALS_EVERY``-th sample, no ``/clock``; the recorder is
given the exact topic list, so it is ready only when it hears every one of them.
"""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import yaml

from vsc_ros import scenarios, topics

NODE_MODULES = {"plant_sim": "vsc_ros.nodes.plant_sim", "trajectory_publisher": "vsc_ros.nodes.trajectory_publisher",
                "tvsc_controller": "vsc_ros.nodes.tvsc_controller", "ivsc_controller": "vsc_ros.nodes.ivsc_controller",
                "baseline_controller": "vsc_ros.nodes.baseline_controller",
                "mcap_recorder": "vsc_ros.nodes.mcap_recorder"}


#: ``signals_every`` of the controller per mode: every sample in lockstep (the papers' figures), every
#: 10th in realtime (at 1 kHz a signals message per sample costs as much as the loop's own messages)
SIGNALS_EVERY = {"lockstep": 1, "realtime": 10}
CONTAINER = "vsc_container"


class RunError(RuntimeError):
    """A run that failed; the message names the node and the reason."""


@dataclass
class RunOutcome:
    scenario: str
    mode: str
    bag: Path | None
    reports: dict = field(default_factory=dict)   # node -> its shutdown report
    log_dir: Path | None = None
    wall_s: float = 0.0
    cpu_cores: float | None = None   # CPU seconds of all the run's processes per wall second of its loop

    @property
    def timing(self) -> dict:
        return self.reports.get(topics.PLANT_NODE, {}).get("timing", {})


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


def recorded_topics(mode: str, controller_node: str, signals_every: int, clock_every: int) -> list[str]:
    """What the graph of one run publishes (the recorder records, and waits for, exactly these)."""
    names = [topics.JOINT_STATES, topics.REFERENCE, topics.EFFORT_COMMAND, topics.APPLIED_EFFORT,
             topics.RUN_INFO, topics.DIAGNOSTICS]
    if signals_every:
        names.append(topics.signals_topic(controller_node))
    if mode == "lockstep" and clock_every:
        names.append(topics.CLOCK)
    return names


def isolated_environment(domain_id: int | None) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else random.randint(1, 100))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def default_bag_dir(scenario: str) -> Path:
    return Path("runs") / f"{scenario}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"


def process_cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of a live process (``/proc/<pid>/stat``), ``None`` once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Graph:
    """The node processes of one run."""

    def __init__(self, log_dir: Path, env: dict):
        self.log_dir = log_dir
        self.env = env
        self.processes: dict[str, subprocess.Popen] = {}
        self.driver = topics.PLANT_NODE   # the process whose output carries progress and loop marks

    def start(self, name: str, params_path: Path, extra: dict | None = None, module: str | None = None,
              arguments=()) -> None:
        """Start one process; ``extra`` parameters go on its command line (``-p``), so ``ps`` shows them."""
        command = [sys.executable, "-m", module or NODE_MODULES[name], *arguments,
                   "--ros-args", "--params-file", str(params_path)]
        for key, value in (extra or {}).items():
            text = json.dumps(value) if not isinstance(value, str) else value
            command += ["-p", f"{key}:={text}"]
        out = open(self.log_dir / f"{name}.out", "w")
        err = open(self.log_dir / f"{name}.err", "w")
        self.processes[name] = subprocess.Popen(command, stdout=out, stderr=err, env=self.env,
                                                stdin=subprocess.DEVNULL)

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

    def error_text(self, node: str, lines: int = 5) -> str:
        text = (self.log_dir / f"{node}.err").read_text(errors="replace").strip().splitlines()
        useful = [line for line in text if line.strip()][-lines:]
        return " | ".join(useful) if useful else "(no error output)"

    def reports(self) -> dict:
        reports = {}
        for node in self.processes:
            for line in (self.log_dir / f"{node}.out").read_text(errors="replace").splitlines():
                if line.startswith("VSC_ROS_REPORT "):
                    record = json.loads(line[len("VSC_ROS_REPORT "):])
                    reports[record["node"]] = record
        return reports

    def _driver_lines(self, prefix: str) -> list[list[str]]:
        path = self.log_dir / f"{self.driver}.out"
        return [line.split()[1:] for line in path.read_text(errors="replace").splitlines()
                if line.startswith(prefix)]

    def progress(self) -> tuple[float, float] | None:
        lines = self._driver_lines("VSC_ROS_PROGRESS ")
        if not lines:
            return None
        now, total = lines[-1]
        return float(now), float(total)

    def loop_marks(self) -> dict:
        """The driver's loop start/end marks: event -> (its process CPU s, monotonic s)."""
        return {event: (float(cpu), float(wall)) for event, cpu, wall in self._driver_lines("VSC_ROS_LOOP ")}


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

    def poll(self) -> None:
        marks = self.graph.loop_marks()
        for event in marks:
            if event not in self.others:
                self.others[event] = {name: process_cpu_seconds(process.pid)
                                      for name, process in self.graph.processes.items() if name != self.graph.driver}

    def cores(self) -> float | None:
        marks = self.graph.loop_marks()
        if not {"start", "end"} <= marks.keys() or not {"start", "end"} <= self.others.keys():
            return None
        wall = marks["end"][1] - marks["start"][1]
        cpu = marks["end"][0] - marks["start"][0]
        for name, start in self.others["start"].items():
            end = self.others["end"].get(name)
            if start is not None and end is not None:
                cpu += end - start
        return cpu / wall if wall > 0 else None


def run(scenario: str, duration: float | None = None, mode: str = "lockstep", out: str | None = None,
        overrides=(), domain_id: int | None = None, record: bool = True, progress=None,
        start_timeout: float = 30.0, compose: bool = False) -> RunOutcome:
    """Run a scenario through ROS; returns the outcome or raises :class:`RunError`/``ScenarioError``."""
    if mode not in ("lockstep", "realtime"):
        raise scenarios.ScenarioError(f"mode must be lockstep or realtime, got {mode!r}")
    params = scenarios.apply_overrides(scenarios.load(scenario), list(overrides))
    if duration is not None:
        params = scenarios.apply_overrides(params, [f"duration={float(duration)}"])
    if params.get("urdf_file") and os.path.isfile(params["urdf_file"]):
        params["urdf_file"] = os.path.abspath(params["urdf_file"])  # the nodes may run elsewhere
    scenarios.build(params)  # every parameter error surfaces here, before any process starts
    controller_node = topics.CONTROLLER_NODES[params["controller"]]
    log_dir = Path(tempfile.mkdtemp(prefix=f"vsc_ros-{params['scenario']}-"))
    bag = None
    if record:
        bag = Path(out) if out else default_bag_dir(params["scenario"])
        if bag.exists() and any(bag.iterdir()):
            raise RunError(f"output directory {bag} exists and is not empty")
        bag.parent.mkdir(parents=True, exist_ok=True)
    # lockstep: every node on the plant's simulated time; realtime: on wall time, no /clock at all
    sim_time = mode == "lockstep"
    signals_every = SIGNALS_EVERY[mode]
    clock_every = 10
    per_node = {
        controller_node: {"mode": mode, "use_sim_time": sim_time, "command_interface": "stamped",
                          "signals_every": signals_every},
        topics.TRAJECTORY_NODE: {"use_sim_time": sim_time},
        topics.PLANT_NODE: {"mode": mode, "wait_for_recorder": record, "start_timeout": start_timeout,
                            "progress": True, "clock_every": clock_every, "use_sim_time": False},
    }
    if record:
        per_node[topics.RECORDER_NODE] = {
            "bag_dir": str(bag.resolve()), "controller": params["controller"], "use_sim_time": False,
            "topics": recorded_topics(mode, controller_node, signals_every, clock_every)}
    # composed: one process, so the per-node values go into per-node sections of its parameter file
    path = params_file(params, log_dir / "params.yaml", per_node if compose else None)
    graph = Graph(log_dir, isolated_environment(domain_id))
    meter = CpuMeter(graph)
    started = time.monotonic()
    try:
        if compose:
            graph.driver = CONTAINER
            graph.start(CONTAINER, path, module="vsc_ros.nodes.container", arguments=list(per_node))
        else:
            for node in reversed(list(per_node)):   # the recorder first, the plant last
                graph.start(node, path, per_node[node])
        driver = graph.processes[graph.driver]
        last_progress = None
        while driver.poll() is None:
            failure = graph.failed()
            if failure:
                node, code = failure
                raise RunError(f"node {node} exited with status {code}: {graph.error_text(node)}")
            meter.poll()
            if progress is not None:
                state = graph.progress()
                if state and state != last_progress:
                    progress(*state)
                    last_progress = state
            time.sleep(CpuMeter.POLL_S)
        meter.poll()
        if driver.returncode != 0:
            raise RunError(f"node {graph.driver} exited with status {driver.returncode}: "
                           f"{graph.error_text(graph.driver)}")
    finally:
        graph.stop()
    failure = graph.failed()
    if failure and failure[1] not in (-signal.SIGINT, -signal.SIGTERM, 130):
        node, code = failure
        raise RunError(f"node {node} exited with status {code} at shutdown: {graph.error_text(node)}")
    outcome = RunOutcome(params["scenario"], mode, bag, graph.reports(), log_dir, time.monotonic() - started)
    outcome.cpu_cores = meter.cores()
    return outcome


def count_check(reports: dict) -> dict:
    """Per topic: messages the nodes say they published against messages the recorder received."""
    recorded = reports.get(topics.RECORDER_NODE, {}).get("received", {})
    published = {}
    plant = reports.get(topics.PLANT_NODE, {}).get("published", {})
    published["/" + topics.JOINT_STATES] = plant.get("joint_states")
    published["/" + topics.APPLIED_EFFORT] = plant.get("applied_effort")
    published[topics.CLOCK] = plant.get("clock") or None
    published["/" + topics.REFERENCE] = reports.get(topics.TRAJECTORY_NODE, {}).get("published", {}).get("reference")
    for node in set(topics.CONTROLLER_NODES.values()):
        if node in reports:
            sent = reports[node]["published"]
            published["/" + topics.EFFORT_COMMAND] = sent.get("effort_command") or None
            published["/" + topics.EFFORT_COMMANDS_ROS2_CONTROL] = sent.get("effort_controller/commands") or None
            published["/" + topics.signals_topic(node)] = sent.get("signals") or None
    lost = reports.get(topics.RECORDER_NODE, {}).get("lost", {})
    return {topic: {"published": count, "recorded": recorded.get(topic, 0), "lost": lost.get(topic, 0)}
            for topic, count in published.items() if count is not None}
