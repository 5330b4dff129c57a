"""``vsc-ros run``: start a scenario's nodes as separate processes, as ``ros2 launch`` would.

Each run is isolated (its own ROS_DOMAIN_ID unless one is given, localhost-only discovery), waits for
the graph to connect (the plant does), runs to the scenario's duration, stops every process with
SIGINT (then SIGTERM, SIGKILL if a node hangs), and fails naming the node that failed and why.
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


def params_file(params: dict, path: Path) -> Path:
    """Write flattened parameters as a ROS 2 parameter file."""
    path.write_text(yaml.safe_dump(parameter_tree(params), sort_keys=False))
    return path


def isolated_environment(domain_id: int | None) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else random.randint(1, 100))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def default_bag_dir(scenario: str) -> Path:
    return Path("runs") / f"{scenario}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"


class Graph:
    """The node processes of one run."""

    def __init__(self, log_dir: Path, env: dict):
        self.log_dir = log_dir
        self.env = env
        self.processes: dict[str, subprocess.Popen] = {}

    def start(self, node: str, params_path: Path, extra: dict) -> None:
        command = [sys.executable, "-m", NODE_MODULES[node], "--ros-args", "--params-file", str(params_path)]
        for key, value in extra.items():
            text = json.dumps(value) if not isinstance(value, str) else value
            command += ["-p", f"{key}:={text}"]
        out = open(self.log_dir / f"{node}.out", "w")
        err = open(self.log_dir / f"{node}.err", "w")
        self.processes[node] = subprocess.Popen(command, stdout=out, stderr=err, env=self.env,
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

    def progress(self) -> tuple[float, float] | None:
        path = self.log_dir / f"{topics.PLANT_NODE}.out"
        lines = [l for l in path.read_text(errors="replace").splitlines() if l.startswith("VSC_ROS_PROGRESS ")]
        if not lines:
            return None
        _, now, total = lines[-1].split()
        return float(now), float(total)


def run(scenario: str, duration: float | None = None, mode: str = "lockstep", out: str | None = None,
        overrides=(), domain_id: int | None = None, record: bool = True, progress=None,
        start_timeout: float = 30.0) -> RunOutcome:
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
    path = params_file(params, log_dir / "params.yaml")
    graph = Graph(log_dir, isolated_environment(domain_id))
    started = time.monotonic()
    try:
        if record:
            graph.start(topics.RECORDER_NODE, path, {"bag_dir": str(bag.resolve()),
                                                     "controller": params["controller"]})
        # lockstep: every node on the plant's simulated time; realtime: the plant runs on wall time,
        # so sim time would only add a /clock callback per period to every node
        sim_time = mode == "lockstep"
        graph.start(controller_node, path, {"mode": mode, "use_sim_time": sim_time})
        graph.start(topics.TRAJECTORY_NODE, path, {"use_sim_time": sim_time})
        graph.start(topics.PLANT_NODE, path, {"mode": mode, "wait_for_recorder": record,
                                              "start_timeout": start_timeout, "progress": True})
        plant = graph.processes[topics.PLANT_NODE]
        last_progress = None
        while plant.poll() is None:
            failure = graph.failed()
            if failure:
                node, code = failure
                raise RunError(f"node {node} exited with status {code}: {graph.error_text(node)}")
            if progress is not None:
                state = graph.progress()
                if state and state != last_progress:
                    progress(*state)
                    last_progress = state
            time.sleep(0.2)
        if plant.returncode != 0:
            raise RunError(f"node {topics.PLANT_NODE} exited with status {plant.returncode}: "
                           f"{graph.error_text(topics.PLANT_NODE)}")
    finally:
        graph.stop()
    failure = graph.failed()
    if failure and failure[1] not in (-signal.SIGINT, -signal.SIGTERM, 130):
        node, code = failure
        raise RunError(f"node {node} exited with status {code} at shutdown: {graph.error_text(node)}")
    return RunOutcome(params["scenario"], mode, bag, graph.reports(), log_dir, time.monotonic() - started)


def count_check(reports: dict) -> dict:
    """Per topic: messages the nodes say they published against messages the recorder received."""
    recorded = reports.get(topics.RECORDER_NODE, {}).get("received", {})
    published = {}
    plant = reports.get(topics.PLANT_NODE, {}).get("published", {})
    published["/" + topics.JOINT_STATES] = plant.get("joint_states")
    published["/" + topics.APPLIED_EFFORT] = plant.get("applied_effort")
    published[topics.CLOCK] = plant.get("clock")
    published["/" + topics.REFERENCE] = reports.get(topics.TRAJECTORY_NODE, {}).get("published", {}).get("reference")
    for node in set(topics.CONTROLLER_NODES.values()):
        if node in reports:
            sent = reports[node]["published"]
            published["/" + topics.EFFORT_COMMAND] = sent.get("effort_command")
            published["/" + topics.EFFORT_COMMANDS_ROS2_CONTROL] = sent.get("effort_controller/commands")
            published["/" + topics.signals_topic(node)] = sent.get("signals")
    lost = reports.get(topics.RECORDER_NODE, {}).get("lost", {})
    return {topic: {"published": count, "recorded": recorded.get(topic, 0), "lost": lost.get(topic, 0)}
            for topic, count in published.items() if count is not None}
