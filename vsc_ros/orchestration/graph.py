"""The node processes of one run (:class:`Graph`) and what they cost (:class:`CpuMeter`): started as ``ros2
launch`` would start them, with the run's parameter file and an environment of their own.

The nodes' lives are tied to the bring-up: each gets the Linux parent-death signal (SIGTERM, which every node
takes as an orderly shutdown, the recorder closing its bag) so that even a ``kill -9`` of ``vsc-ros run`` leaves
no node behind, and all run in one process group of their own (a terminal's Ctrl-C reaches the bring-up only,
which stops them in order). :mod:`vsc_ros.orchestration.bringup` runs a scenario with them; ``vsc-ros bench ros``
starts its floor graph with them.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import yaml

from vsc_ros.ros import interface as topics
from vsc_ros.ros import protocol
from vsc_ros.runtime.process import end_with_parent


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
    env[protocol.VARIABLE] = protocol.STDOUT   # the bring-up reads the nodes' protocol lines from their stdout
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
