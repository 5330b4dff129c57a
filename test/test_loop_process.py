"""The control loop in a process of its own (:mod:`vsc_ros.runtime.loop_process`), ROS-free: the same periods as
the loop run here, commands at the right period, the ring's counting, and nothing left behind."""
import functools
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from vsc_ros import scenarios
from vsc_ros.core.control_loop import Period, run_lockstep
from vsc_ros.runtime.loop_process import DROPPED, READ, WRITTEN, LoopProcess, PeriodRing


def _drain(loop, steps, timeout=120.0):
    periods, end = [], time.monotonic() + timeout
    while len(periods) < steps and time.monotonic() < end:
        periods += loop.take()
        loop.poll(0.001)
    return periods


def _params(name="tvsc_two_link", duration=1.0):
    params = scenarios.load(name)
    params["duration"] = duration
    return params


def test_lockstep_in_a_process_equals_the_loop_run_here_bit_for_bit():
    params = _params(duration=1.0)
    steps = scenarios.sample_count(params)
    here = run_lockstep(scenarios.build_control_loop(params), steps)
    loop = LoopProcess(functools.partial(scenarios.build_control_loop, params), steps, params["control_period"],
                       realtime=False, capacity=64)   # a small ring: the loop waits for the reader many times
    try:
        loop.start(time.monotonic())
        periods = _drain(loop, steps)
    finally:
        loop.stop()
    assert [p.k for p in periods] == list(range(steps))
    np.testing.assert_array_equal(np.array([p.q for p in periods]), here.q)
    np.testing.assert_array_equal(np.array([p.applied for p in periods]), here.effort)
    np.testing.assert_array_equal(np.array([p.reference[0] for p in periods]), here.q_ref)
    np.testing.assert_array_equal(np.array([p.signals["sliding_surface"] for p in periods]),
                                  here.signals["sliding_surface"])
    assert loop.result["counts"] == {"periods": steps, "updated": steps, "skipped": 0, "dropped": 0}
    assert loop.process.returncode == 0


def test_a_switch_sent_to_the_process_lands_as_in_the_loop_here():
    params = _params(duration=0.6)
    steps = scenarios.sample_count(params)
    here = run_lockstep(scenarios.build_control_loop(params, ["tvsc", "model_smc"]), steps,
                        switch_at={300: "model_smc"})
    loop = LoopProcess(functools.partial(scenarios.build_control_loop, params, ["tvsc", "model_smc"]), steps,
                       params["control_period"], realtime=False, switch_at={300: "model_smc"})
    try:
        loop.start(time.monotonic())
        periods = _drain(loop, steps)
    finally:
        loop.stop()
    np.testing.assert_array_equal(np.array([p.applied for p in periods]), here.effort)
    assert [p.controller for p in periods[299:301]] == ["tvsc", "model_smc"]
    (record,) = loop.switches
    assert (record.from_controller, record.to_controller) == ("tvsc", "model_smc")
    assert record.t == pytest.approx(0.3)


def test_a_bad_loop_fails_at_construction_with_the_reason():
    params = _params()
    with pytest.raises(RuntimeError, match="not among the loaded"):
        LoopProcess(functools.partial(scenarios.build_control_loop, params, ["model_smc"]), 10,
                    params["control_period"], realtime=False)


def test_the_ring_drops_and_counts_when_full_and_keeps_order(tmp_path):
    path = str(tmp_path / "ring")
    ring = PeriodRing(path, capacity=3, n_joints=2, signal_width=2, create=True)
    n = np.zeros(2)

    def period(k):
        return Period(k, k * 1e-3, n + k, n, (n, n, n), n - k, n, {"s": np.array([k, -k])}, "c")

    written = [ring.write(period(k), 0) for k in range(5)]
    assert written == [True, True, True, False, False]   # three rows, then full: two dropped
    assert (ring.header[WRITTEN], ring.header[DROPPED]) == (3, 2)
    rows = ring.take(limit=2)
    assert rows[:, 0].tolist() == [0.0, 1.0] and ring.header[READ] == 2
    assert ring.write(period(7), 0)                       # room again: row 3 goes to slot 0
    assert ring.take()[:, 0].tolist() == [2.0, 7.0]
    assert ring.take().shape[0] == 0


def test_realtime_in_a_process_counts_add_up_and_leaves_nothing_in_dev_shm():
    params = _params(duration=0.5)
    steps = scenarios.sample_count(params)
    before = set(os.listdir("/dev/shm"))
    loop = LoopProcess(functools.partial(scenarios.build_control_loop, params), steps, params["control_period"],
                       realtime=True, scheduling={"thread_priority": 0})
    assert not {f for f in set(os.listdir("/dev/shm")) - before if f.startswith("vsc_ros_loop")}
    try:
        loop.start(time.monotonic() + 0.1)
        taken = 0
        end = time.monotonic() + 30
        while not loop.done and time.monotonic() < end:
            taken += len(loop.take())
            loop.poll(0.001)
        taken += len(loop.take())
    finally:
        loop.stop()
    counts = loop.result["counts"]
    assert counts["periods"] == steps == counts["updated"] + counts["skipped"]
    assert taken == counts["updated"] - counts["dropped"]
    assert len(loop.result["lateness_us"]) == counts["updated"]   # one tick per update, skipped ones included in it


def test_the_loop_process_ends_with_its_parent():
    parent = subprocess.Popen([sys.executable, "-c", """
import functools, sys, time
from vsc_ros import scenarios
from vsc_ros.runtime.loop_process import LoopProcess
params = scenarios.load("tvsc_two_link")
loop = LoopProcess(functools.partial(scenarios.build_control_loop, params), 3000, 1e-3, realtime=True)
loop.start(time.monotonic() + 0.1)
print(loop.process.pid, flush=True)
time.sleep(60)
"""], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        assert _alive(child)
    finally:
        parent.kill()
        parent.wait(timeout=10)
    end = time.monotonic() + 10
    while _alive(child) and time.monotonic() < end:
        time.sleep(0.05)
    assert not _alive(child), "the loop process outlived its SIGKILLed parent"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False
