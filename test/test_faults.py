"""Faults in a running graph: real node processes of ``vsc-ros run --mode realtime``, real signals, real time.

Each test starts a run, waits until the plant's loop has run a while (states in the bag), then signals one
node process (SIGKILL, SIGSTOP/SIGCONT) found among the run's own children, and checks what ``vsc-ros run``
says (message, ``faults`` in the JSON, printed summary) against what the bag holds, read back independently.
"""
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from helpers import VSC, children, vsc
from vsc_ros.bag.reader import open_bag
from vsc_ros.ros import protocol

pytestmark = pytest.mark.ros   # every test: a realtime `vsc-ros run`
_domain = iter(range(102, 116))   # apart from every other test's fixed domains and the free ones (1-101)
PERIOD_NS = 1_000_000   # tvsc_two_link: 1 kHz
COMMAND_TIMEOUT_S = 2.0   # the plant's in a run (bringup.PLANT_COMMAND_TIMEOUT_S)


class Run:
    """``vsc-ros run tvsc_two_link --mode realtime`` in the background."""

    def __init__(self, tmp_path, *extra, duration=8.0):
        self.bag = tmp_path / "bag"
        self.process = subprocess.Popen(
            VSC + ["run", "tvsc_two_link", "--mode", "realtime", "--duration", str(duration), "--out", str(self.bag),
                   "--domain-id", str(next(_domain)), "--no-figures", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def wait_for_states(self, count: int, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            assert self.process.poll() is None, self.process.communicate()
            try:
                if "/joint_states" in (bag := open_bag(self.bag)).topics and bag.topics["/joint_states"].count >= count:
                    return
            except ValueError:
                pass   # not created yet
            time.sleep(0.2)
        raise AssertionError(f"fewer than {count} states recorded within {timeout} s")

    def node_pid(self, node: str) -> int:
        pids = [pid for pid, command in children(self.process.pid).items() if f"vsc_ros.ros.nodes.{node} " in command]
        assert len(pids) == 1, children(self.process.pid)
        return pids[0]

    def finish(self, timeout: float = 120.0):
        stdout, stderr = self.process.communicate(timeout=timeout)
        return self.process.returncode, stdout, stderr


def stamp_ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def by_topic(bag: Path, *topics) -> dict:
    """Decoded messages per topic, read with rosbags (metadata.yaml + MCAP summary), as (log time, message)."""
    out = {topic: [] for topic in topics}
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic in out]
        for connection, log_time, raw in reader.messages(connections=connections):
            out[connection.topic].append((log_time, reader.deserialize(raw, connection.msgtype)))
    return out


def test_controller_killed_plant_zeroes_effort_and_the_run_ends_naming_it(tmp_path):
    run = Run(tmp_path, duration=20.0)
    run.wait_for_states(1500)
    os.kill(run.node_pid("tvsc_controller"), signal.SIGKILL)
    killed_ns = time.time_ns()
    code, stdout, stderr = run.finish()
    assert code == 2, stderr
    error = stderr.strip().splitlines()[-1]
    print("\n" + error)
    assert re.search(r"error: tvsc_controller was killed \(SIGKILL\) at t = \d+\.\d{3} s \(not restarted\)", error)
    zeroed = int(re.search(r"plant_sim applied zero effort on (\d+) samples", error).group(1))
    assert f"bag closed: {run.bag}" in error and "Traceback" not in stderr
    t_s = float(re.search(r"at t = (\d+\.\d+) s", error).group(1))
    assert 1.0 < t_s < 10.0
    # the plant announced its fail-safe action once, and the run went on until it had (not a fixed time after
    # the kill: the plant's loop can stall after it)
    marks = protocol.fields((run.bag / "log" / "plant_sim.out").read_text(), protocol.FAILSAFE)
    assert [action for action, _, _ in marks] == ["zero"], marks

    # the bag, read by rosbags: closed, and the plant's applied effort (in the next state) is exactly zero
    # from its command timeout after the last command on
    assert open_bag(run.bag).closed
    messages = by_topic(run.bag, "/joint_states", "/effort_command")
    last_command_ns = max(log_time for log_time, _ in messages["/effort_command"])
    # log time is the recorder's receive time: a command sent just before the kill may land a little later
    assert last_command_ns <= killed_ns + 50_000_000
    states = messages["/joint_states"]
    # counts that must add up: the plant zeroes once per tick (skipped periods after an overrun reuse that
    # tick's effort and publish no state) and each zeroed tick publishes one state whose effort field says
    # so; after the kill no command comes, so the run ends with one block of zero-effort states, exactly the
    # plant's count (zero-effort states before it, if any, are the controller's own zero commands: its
    # stale action under load; the plant does not count those)
    efforts = [list(m.effort) for _, m in states]
    first_zero = len(states)
    while first_zero > 0 and efforts[first_zero - 1] == [0.0, 0.0]:
        first_zero -= 1
    earlier = sum(e == [0.0, 0.0] for e in efforts[1:first_zero])
    # (less one when the end of the run, SIGINT to the plant, fell inside the last tick: counted, no state
    # published; seen once, 342 states for 343)
    assert zeroed - 1 <= len(states) - first_zero <= zeroed, (len(states) - first_zero, zeroed, earlier)
    # ... that starts only after the timeout: the plant zeroes at a tick more than COMMAND_TIMEOUT_S after it
    # received its last command, received after every command's state was published (at its stamp or
    # later), and the recorder logs the zeroed state after that tick: log time - the newest command stamp >
    # the timeout, whatever the delays in between. How much later is a measurement (load: the plant's
    # stalls), printed with how long the plant held the command (the last held state's stamp against it)
    newest_ns = max(stamp_ns(m) for _, m in messages["/effort_command"])
    zeroed_log_ns, held_stamp_ns = states[first_zero][0], stamp_ns(states[first_zero - 1][1])
    print(f"first zeroed state logged {(zeroed_log_ns - newest_ns) / 1e6:.1f} ms after the newest command's "
          f"stamp, the last held state stamped {(held_stamp_ns - newest_ns) / 1e6:.1f} ms after it; {zeroed} "
          f"zeroed samples; {earlier} zero-effort state(s) before, from commands")
    assert zeroed_log_ns - newest_ns > COMMAND_TIMEOUT_S * 1e9


def test_respawn_restarts_the_controller_and_the_run_completes(tmp_path):
    # 12 s: under load a restart took 2.6 s and the new process then discovered the plant a second before the
    # trajectory node (CI, 2026-12-19: its first 560 commands were all zero, no reference yet), with 8 s too late
    run = Run(tmp_path, "--respawn", "--json", duration=12.0)
    run.wait_for_states(1500)
    os.kill(run.node_pid("tvsc_controller"), signal.SIGKILL)
    killed_ns = time.time_ns()
    code, stdout, stderr = run.finish()
    assert code == 0, stderr
    report = json.loads(stdout)
    print(f"\nfaults: {report['faults']}")
    (fault,) = report["faults"]
    assert {k: fault[k] for k in ("node", "event", "signal", "restarted")} == {
        "node": "tvsc_controller", "event": "killed", "signal": "SIGKILL", "restarted": True}
    # restarts = kills: one kill, one fault, restarted once
    assert 1.0 < fault["t_s"] < 11.0
    assert report["timing"]["steps"] == 12000   # the run completed
    assert report["counts"]["/effort_command"]["published_by_last_process"]
    # the command stream resumed: in the bag, commands stop at the kill and come again from the restarted
    # process; the gap across the kill is the outage, and there is no other (a second outage would be a
    # second gap; restarts = kills). How long the outage is, is this machine's start-up time: 0.38 s in a
    # rehearsal of 2026-12-23 on UDP, so it is found at the kill, not as the one gap over 0.5 s
    commands = by_topic(run.bag, "/effort_command")["/effort_command"]
    times = [log_time for log_time, _ in commands]
    before = max(i for i, log_time in enumerate(times) if log_time <= killed_ns + 50_000_000)
    assert before + 1 < len(times), "no command after the kill"
    assert killed_ns - times[before] < 500_000_000, (killed_ns - times[before]) / 1e9   # commanding up to the kill
    gaps = [(b - a, i) for i, (a, b) in enumerate(zip(times, times[1:])) if b - a > 500_000_000 and i != before]
    assert not gaps, gaps
    later = [m for _, m in commands[before + 1:]]
    # how many is this machine's timing (402 once here under load, with most periods skipped): that it came
    # again, and commanded, is what is asserted
    assert later and any(list(m.effort) != [0.0, 0.0] for m in later)
    # the restart time is a measurement (printed; how long a Python process takes to start here); what must
    # hold is causality between the run's figure and the bag: the recorder cannot log the new process's first
    # command before the process sent it (death is seen within the bring-up's 50 ms poll). How much later it
    # logs it is the recorder's discovery of a new publisher: 0.8 s once under load, so no upper bound
    in_bag_s = (times[before + 1] - killed_ns) / 1e9
    print(f"restarted after {fault['restarted_after_s']:.3f} s (run); first new command {in_bag_s:.3f} s "
          "after the kill (bag)")
    assert in_bag_s >= fault["restarted_after_s"] - 0.05, (fault, in_bag_s)
    assert open_bag(run.bag).closed


def test_controller_stall_and_trajectory_node_stall_and_kill_are_handled_and_reported(tmp_path):
    run = Run(tmp_path, "--respawn", duration=10.0)
    run.wait_for_states(1500)
    controller = run.node_pid("tvsc_controller")
    os.kill(controller, signal.SIGSTOP)
    time.sleep(0.2)
    os.kill(controller, signal.SIGCONT)
    time.sleep(1.0)
    # the reference runs out: the trajectory node stopped for longer than its chunks reach ahead (0.5 s). A
    # stop, not a kill, makes the outage this test's own: a killed node was back after 0.38-1.0 s here
    # (2026-12-23), sometimes before the held reference ran out, and then there was nothing to hold (a CI run
    # failed on it). Its writer stays matched, so its chunks reach the controller as soon as it runs again
    trajectory = run.node_pid("trajectory_publisher")
    os.kill(trajectory, signal.SIGSTOP)
    stopped_ns = time.time_ns()
    time.sleep(1.5)
    resumed_ns = time.time_ns()   # before the signal: whatever is logged from here on was sent after it
    os.kill(trajectory, signal.SIGCONT)
    time.sleep(1.0)
    os.kill(trajectory, signal.SIGKILL)   # and then it dies: respawned
    killed_ns = time.time_ns()
    code, stdout, stderr = run.finish()
    assert code == 0, stderr
    print("\n" + stdout)
    faults = [line for line in stdout.splitlines() if line.startswith("fault: ")]
    stall = re.fullmatch(r"fault: tvsc_controller was stopped \(SIGSTOP\) at t = (\d+\.\d+) s, resumed after "
                         r"(\d+\.\d+) s", faults[0])
    assert stall and 0.15 <= float(stall.group(2)) <= 0.6, faults
    trajectory_stall = re.fullmatch(r"fault: trajectory_publisher was stopped \(SIGSTOP\) at t = (\d+\.\d+) s, "
                                    r"resumed after (\d+\.\d+) s", faults[1])
    assert trajectory_stall and 1.4 <= float(trajectory_stall.group(2)) <= 1.9, faults
    killed = re.fullmatch(r"fault: trajectory_publisher was killed \(SIGKILL\) at t = (\d+\.\d+) s, restarted, "
                          r"publishing again after (\d+\.\d+) s", faults[2])
    assert killed and float(killed.group(1)) > float(trajectory_stall.group(1)) > float(stall.group(1)), faults
    # the controller says what it did without a reference: its stale action in a --respawn run, hold (the
    # reference's end; with zero effort the arm fell 10-11 rad meanwhile, bench faults 2026-12-23). The stop
    # alone leaves 1.5 s - 0.5 s of reach = ~1,000 states without one (the kill may add some)
    uncovered = re.search(r"fault: tvsc_controller: (\d+) states without a reference, given the stale action "
                          r"\(hold\)", stdout)
    assert uncovered and int(uncovered.group(1)) > 700, faults
    # what the bag shows: the arm held at the last point of the reference the controller had, then control again
    topics_ = by_topic(run.bag, "/effort_command", "/joint_states", "/reference")
    commands, states, chunks = topics_["/effort_command"], topics_["/joint_states"], topics_["/reference"]
    # the last chunk the stopped trajectory node sent, its last point: where the reference ended; the hold lasts
    # until its next chunk. Split at the resume, not the stop: a chunk sent just before the stop can be logged
    # just after it; a stopped node sends none (none logged from 0.1 s after the stop to the resume)
    assert not [log_time for log_time, _ in chunks if stopped_ns + 100_000_000 < log_time < resumed_ns]
    last_chunk = [m for log_time, m in chunks if log_time < resumed_ns][-1]
    end = last_chunk.points[-1]
    end_ns = stamp_ns(last_chunk) + end.time_from_start.sec * 1_000_000_000 + end.time_from_start.nanosec
    hold_end_ns = min(log_time for log_time, _ in chunks if log_time >= resumed_ns)
    held = np.asarray(end.positions)
    # states by their stamps over the hold: the arm stopped there (a reference that stops dead at up to
    # ~2 rad/s: 0.041 rad of transient here), and from 0.7 s on it holds the point (0.004 rad at 0.7 s,
    # 0.002 from 0.9 s, 2026-12-23)
    deviation = [(stamp_ns(m) - end_ns, float(np.max(np.abs(np.asarray(m.position) - held))))
                 for _, m in states if end_ns <= stamp_ns(m) < hold_end_ns]
    settled = [d for after_ns, d in deviation if after_ns >= 700_000_000]
    print(f"held {held}: largest deviation {max(d for _, d in deviation):.4f} rad over {len(deviation)} states, "
          f"{max(settled, default=float('nan')):.4f} rad over the {len(settled)} from 0.7 s on")
    assert len(deviation) > 700 and max(d for _, d in deviation) < 0.1, deviation[::100]
    assert len(settled) >= 50 and max(settled) < 0.01, deviation[::100]
    hold = [m for log_time, m in commands if end_ns < log_time < hold_end_ns]
    assert sum(list(m.effort) != [0.0, 0.0] for m in hold) > 500   # holding against gravity, not letting go
    back_ns = killed_ns + int(float(killed.group(2)) * 1e9)
    assert sum(list(m.effort) != [0.0, 0.0] for log_time, m in commands if log_time > back_ns) > 500
    # the plant held the last command through the stall: deadline misses, no zero effort (0.2 s < 2 s)
    assert "applied zero effort" not in stdout
    assert open_bag(run.bag).closed


def test_recorder_killed_the_run_says_so_and_recover_makes_the_bag_whole(tmp_path):
    run = Run(tmp_path, duration=20.0)
    run.wait_for_states(2000)
    os.kill(run.node_pid("mcap_recorder"), signal.SIGKILL)
    code, _, stderr = run.finish()
    assert code == 2
    error = stderr.strip().splitlines()[-1]
    assert "mcap_recorder was killed (SIGKILL) at t = " in error
    assert f"bag NOT closed: `vsc-ros bag recover {run.bag}` makes it whole" in error
    readable = open_bag(run.bag).message_count
    with pytest.raises(Exception, match="magic"):
        by_topic(run.bag, "/joint_states")
    result = vsc("bag", "recover", run.bag)
    assert result.returncode == 0, result.stderr
    assert f"recovered {readable} messages" in result.stdout
    recovered = by_topic(run.bag, "/joint_states", "/run_info", "/diagnostics")
    states = recovered["/joint_states"]
    stamps = [stamp_ns(m) for _, m in states]
    assert len(states) >= 2000 and stamps == sorted(stamps)
    # every state up to the kill's chunk: one period apart, or whole periods where an overrun skipped some
    assert all(b > a and (b - a) % PERIOD_NS == 0 for a, b in zip(stamps, stamps[1:]))
    # counts that must add up: each overrun skips to the next tick of the grid, one gap in the stamps; the
    # plant's /diagnostics (recovered with the rest) give its overruns when its loop had published the state
    # of step `steps` (published between ticks, after the overrun check of the last one): so the gaps that
    # start at or before that state are exactly that many
    # run_info: at start without t_0 (None), then once the loop's t_0 is set
    (t0,) = {json.loads(info.data)["start_time_ns"] for _, info in recovered["/run_info"]} - {None}
    steps = [(s - t0) // PERIOD_NS for s in stamps]
    assert all((s - t0) % PERIOD_NS == 0 for s in stamps) and steps[0] == 0
    gap_starts = [a for a, b in zip(steps, steps[1:]) if b - a > 1]
    checked = 0
    for _, array in recovered["/diagnostics"]:
        for status in array.status:
            if status.name.lstrip("/") != "plant_sim":
                continue
            values = {kv.key: kv.value for kv in status.values}
            at_step, overruns = int(values["steps"]), int(values["overruns"])
            if 0 < at_step < steps[-1]:   # that state and the next one are in the recovered bag
                assert sum(a <= at_step for a in gap_starts) == overruns, (at_step, overruns, gap_starts)
                checked += 1
    print(f"\n{len(gap_starts)} overrun gap(s) in {len(states)} states; {checked} plant diagnostics agree")
    assert checked >= 1


@pytest.mark.parametrize("allowed", [False, True])
def test_a_run_left_without_commands_ends_degraded_with_its_reason(tmp_path, allowed):
    """The controller stopped (SIGSTOP) for longer than the plant's command timeout: the plant applies zero
    effort, the run still goes to its end, and ``vsc-ros run`` says so in one line and exits 3 (0 with
    --allow-degraded, the reason then a warning); ``vsc-ros analyze`` of the bag gives the same verdict."""
    run = Run(tmp_path, *(["--allow-degraded"] if allowed else []), duration=6.0)
    # 500, not 1500: a loaded machine's plant skips most periods (1,500 states were the whole 6 s run once here)
    run.wait_for_states(500)
    controller = run.node_pid("tvsc_controller")
    os.kill(controller, signal.SIGSTOP)
    time.sleep(COMMAND_TIMEOUT_S + 0.6)
    os.kill(controller, signal.SIGCONT)
    code, stdout, stderr = run.finish()
    lines = [line for line in stderr.splitlines() if "degraded run" in line or "(allowed)" in line]
    assert len(lines) == 1, stderr
    assert re.search(r"(\d+) sample\(s\) at zero effort on every joint after the first command", lines[0]), lines
    assert code == (0 if allowed else 3), stderr
    assert ("exit status 3" in lines[0]) is not allowed
    analyze = vsc("analyze", run.bag, "--no-figures")
    assert analyze.returncode == 3, analyze.stderr
    said = [line for line in analyze.stderr.splitlines() if "degraded run" in line]
    zeroed_run = re.search(r"(\d+) sample\(s\) at zero effort", lines[0]).group(1)
    assert len(said) == 1 and f"{zeroed_run} sample(s) at zero effort" in said[0], (lines, said)
