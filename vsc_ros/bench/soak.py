"""``vsc-ros bench soak``: the full graph in real time for a long run, recorded; does anything grow or get lost?

One run of ``tvsc_two_link`` in realtime mode (1 kHz, plant, trajectory, controller and recorder in separate
processes, as ``vsc-ros run --mode realtime``), its bag split every ``max_bag_duration`` seconds, measures:

* per node process, the resident set size (psutil; the kernel's ``VmRSS``) at the first poll after
  the plant's loop started and at the last poll before it ended (the bring-up polls every 50 ms; RSS is
  read once a second), and the growth in between, next to the limit ``RSS_GROWTH_LIMIT_MB``;
* messages published (the nodes' own counts), received by the recorder, and in the bag (read back as one,
  every split file), per topic and in total;
* the plant's period counts (:func:`vsc_ros.ros.health.period_counts`): the fresh-command ratio, stale periods
  (deadline misses) and skipped periods (after overruns), and the overruns; how far the simulated arm fell
  behind wall time (about zero: after an overrun the plant skips to the next tick of the wall-time grid);
* RSS of every process every 30 s of the loop (``rss_series_mb``: growth that levels off or keeps on);
* the machine's 1-minute load average before and after (the figures depend on what else runs).
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import psutil

#: the issue's acceptance: RSS growth per node over a 10-minute run at 1 kHz
RSS_GROWTH_LIMIT_MB = 10.0
SCENARIO = "tvsc_two_link"


def process_rss_mb(pid: int) -> float | None:
    """Resident set size of a live process in MiB, ``None`` once it is gone."""
    try:
        return psutil.Process(pid).memory_info().rss / 2 ** 20
    except psutil.Error:
        return None


class RssSampler:
    """A ``monitor`` (:class:`vsc_ros.orchestration.bringup.RunOptions`): RSS of every node process while the
    plant's loop runs."""

    def __init__(self, every_s: float = 1.0, series_every_s: float = 30.0):
        self.every_s = every_s
        self.series_every_s = series_every_s
        self.start: dict[str, float] = {}
        self.end: dict[str, float] = {}
        self.series: list[dict] = []   # {"t_s", node: MB} every series_every_s of the loop
        self._next = 0.0
        self._loop_start = None

    def __call__(self, graph) -> None:
        now = time.monotonic()
        if now < self._next:
            return
        marks = graph.loop_marks()
        if "start" not in marks or "end" in marks:
            return
        self._next = now + self.every_s
        if self._loop_start is None:
            self._loop_start = now
        sample = {}
        for name, process in graph.processes.items():
            rss = process_rss_mb(process.pid)
            if rss is not None:
                self.start.setdefault(name, rss)
                self.end[name] = rss
                sample[name] = round(rss, 2)
        t_s = now - self._loop_start
        if not self.series or t_s - self.series[-1]["t_s"] >= self.series_every_s:
            self.series.append({"t_s": round(t_s, 1), **sample})


def soak(duration: float, out: str | None = None, max_bag_duration: float = 60.0, max_bag_size: int = 0,
         domain_id: int | None = None) -> dict:
    """Run the soak; returns the report (the ``--json`` schema of ``vsc-ros bench soak``)."""
    from vsc_ros import scenarios
    from vsc_ros.bag.reader import open_bag
    from vsc_ros.orchestration import bringup

    sampler = RssSampler()
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="vsc_ros-soak-") as tmp:
        bag_dir = Path(out) if out else Path(tmp) / "bag"
        outcome = bringup.run(bringup.RunOptions(
            SCENARIO, duration=duration, mode="realtime", out=str(bag_dir), domain_id=domain_id, monitor=sampler,
            recorder_parameters={"max_bag_duration": float(max_bag_duration), "max_bag_size": int(max_bag_size)}))
        counts = bringup.count_check(outcome.reports)
        bag = open_bag(outcome.bag)
        in_bag = {name: info.count for name, info in bag.topics.items()}
        bag_files = len(bag.files)
        bag_closed = bag.closed
    load_after = os.getloadavg()[0]
    timing = outcome.timing
    period = float(scenarios.load(SCENARIO)["control_period"])
    nodes = {}
    for name in sampler.start:
        start, end = sampler.start[name], sampler.end[name]
        nodes[name] = {"rss_start_mb": round(start, 2), "rss_end_mb": round(end, 2),
                       "rss_growth_mb": round(end - start, 2)}
    per_topic = {topic: {**c, "in_bag": in_bag.get(topic, 0)} for topic, c in counts.items()}
    published = sum(c["published"] for c in counts.values())
    recorded = sum(c["recorded"] for c in counts.values())
    lost = {topic: c["published"] - c["in_bag"] for topic, c in per_topic.items()
            if c["in_bag"] != c["published"] or c["recorded"] != c["published"]}
    return {
        "scenario": SCENARIO, "mode": "realtime", "duration_s": duration,
        "rate_hz": 1.0 / period,
        "steps": timing.get("steps"), "loop_wall_s": timing.get("loop_wall_s"),
        # after an overrun the plant skips to the next tick of the wall-time grid (skipped_periods go by
        # without a state), so the simulated arm stays on wall time: this is about zero
        "plant_behind_wall_s": ((timing["loop_wall_s"] - timing["steps"] * period)
                                if timing.get("loop_wall_s") and timing.get("steps") else None),
        "rss_series_mb": sampler.series,
        "nodes": nodes,
        "published": published, "recorded": recorded, "in_bag": sum(c["in_bag"] for c in per_topic.values()),
        "per_topic": per_topic, "lost": lost,
        # the plant's period counts (vsc_ros.ros.health.period_counts): fresh + stale + skipped = steps
        **{key: timing.get(key) for key in ("fresh_command_ratio", "fresh_periods", "stale_periods",
                                            "skipped_periods", "deadline_miss_ratio", "skipped_ratio")},
        "overruns": timing.get("overruns"),
        "latency_ms": timing.get("latency_ms"), "cpu_cores": outcome.cpu_cores,
        "bag": str(outcome.bag) if out else None, "bag_files": bag_files, "bag_closed": bag_closed,
        "max_bag_duration_s": max_bag_duration, "max_bag_size": max_bag_size,
        "load_avg_1min": {"before": load_before, "after": load_after, "cpus": os.cpu_count()},
        "rss_growth_limit_mb": RSS_GROWTH_LIMIT_MB,
        "within_limits": (not lost and bag_closed and bool(nodes)
                          and all(n["rss_growth_mb"] <= RSS_GROWTH_LIMIT_MB for n in nodes.values())),
    }


def format_soak(report: dict) -> str:
    lines = [f"soak: {report['scenario']} realtime at {report['rate_hz']:g} Hz for {report['duration_s']:g} s "
             f"({report['steps']} steps in {report['loop_wall_s'] or 0:.1f} s of loop), load average "
             f"{report['load_avg_1min']['before']:.2f} -> {report['load_avg_1min']['after']:.2f} on "
             f"{report['load_avg_1min']['cpus']} CPUs",
             f"{'node process':<22}{'RSS start MB':>14}{'RSS end MB':>12}{'growth MB':>11}{'limit MB':>10}"]
    for name, n in report["nodes"].items():
        flag = "" if n["rss_growth_mb"] <= report["rss_growth_limit_mb"] else "  EXCEEDS"
        lines.append(f"{name:<22}{n['rss_start_mb']:>14.1f}{n['rss_end_mb']:>12.1f}{n['rss_growth_mb']:>11.2f}"
                     f"{report['rss_growth_limit_mb']:>10.0f}{flag}")
    lines.append(f"{'topic':<30}{'published':>11}{'recorded':>10}{'in bag':>10}")
    for topic, c in report["per_topic"].items():
        lines.append(f"{topic:<30}{c['published']:>11}{c['recorded']:>10}{c['in_bag']:>10}")
    lines.append(f"{'total':<30}{report['published']:>11}{report['recorded']:>10}{report['in_bag']:>10}  "
                 + ("nothing lost" if not report["lost"] else f"LOST: {report['lost']}"))
    latency = report.get("latency_ms") or {}
    lines.append(f"fresh commands {report['fresh_command_ratio'] or 0:.4%} of periods, stale (deadline misses) "
                 f"{report['deadline_miss_ratio'] or 0:.4%}, skipped {report['skipped_ratio'] or 0:.4%}, "
                 f"overruns {report['overruns']}, "
                 f"state-to-command latency p50 {latency.get('p50') or 0:.2f} ms, p99 {latency.get('p99') or 0:.2f} ms,"
                 f" max {latency.get('max') or 0:.2f} ms; graph CPU {report['cpu_cores'] or 0:.2f} cores")
    if report.get("plant_behind_wall_s") is not None:
        lines.append(f"the simulated arm ended {report['plant_behind_wall_s']:.1f} s behind wall time (an overrun "
                     f"skips the periods it overran, skipped_periods: the plant stays on the wall-time grid)")
    lines.append(f"bag: {report['bag_files']} file(s) (split every {report['max_bag_duration_s']:g} s), "
                 f"{'closed' if report['bag_closed'] else 'NOT closed'}"
                 + (f", kept in {report['bag']}" if report["bag"] else ", removed"))
    lines.append("within limits" if report["within_limits"] else "NOT within limits")
    return "\n".join(lines)
