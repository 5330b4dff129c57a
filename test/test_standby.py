"""Hot standby (issue 21): a second controller process follows state and reference, runs the law, and takes
over when the primary's commands stop.

ROS-free: the role rules of :mod:`vsc_ros.core.redundancy` on hand-made stamp sequences (what N periods
without a command means is counted by hand here), and the plant's term arbitration. With ROS: ``vsc-ros run
tvsc_two_link --mode realtime --standby``, the *active* controller SIGKILLed at ~1.5 s (found from the
controllers' own role lines), and the bag read back with rosbags: the command stream goes on, every
takeover the plant logged is a change of sender in the bag's command stream, the kill's takeover is there
once with the gap the bag shows, and the run ends controlled.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

import helpers
from helpers import VSC, children, reap, vsc
from vsc_ros.core.redundancy import CommandArbiter, ControllerRole, command_tag, parse_tag

MS = 1_000_000   # one 1 kHz period, ns


def _role(redundancy: str, start_ns: int | None = 0, n: int = 3) -> ControllerRole:
    role = ControllerRole(f"ctl_{redundancy}", redundancy, n, MS)
    role.start_ns = start_ns
    return role


def test_tags_round_trip_and_an_untagged_command_has_none():
    assert parse_tag(command_tag("tvsc_controller_standby", 12)) == ("tvsc_controller_standby", 12)
    assert parse_tag("") is None and parse_tag("frame") is None and parse_tag("a#b") is None


def test_primary_commands_from_the_start_the_standby_waits_for_n_periods_without_a_command():
    primary, standby = _role("primary"), _role("standby")
    assert primary.on_state(0) and primary.term == 1
    assert not standby.on_state(0)
    # the primary answers states 0..9; the standby sees each answer before the next state
    for k in range(1, 10):
        standby.on_command((k - 1) * MS, primary.node, 1)
        assert not standby.on_state(k * MS)
    standby.on_command(9 * MS, primary.node, 1)
    # the primary dies after answering state 9: states 10, 11, 12 get no command; state 13 is 3 periods after 10
    assert [standby.on_state(k * MS) for k in (10, 11, 12)] == [False, False, False]
    assert standby.on_state(13 * MS) and standby.term == 2   # the standby's terms are even, the primary's odd
    assert standby.events[-1]["why"] == "no command for 3 periods"


def test_a_burst_of_states_missed_while_stopped_is_no_missing_command_until_our_clock_says_so():
    """A controller that wakes from a stop is handed the states it missed as a burst, ahead of the commands the
    other one sent for them (bench faults controller_stop, 2026-12-23: 41 states in 2 ms, a takeover from that
    stale view). Rule 2 also waits N periods on the node's own clock since the oldest unanswered state came."""
    standby = _role("standby")
    standby.on_state(0, arrived_ns=0)
    standby.on_command(0, "tvsc_controller", 1)
    woke = 500 * MS
    # states 1..41 all arrive within 2 ms of our clock: no takeover, however far their stamps run
    assert [standby.on_state(k * MS, arrived_ns=woke + k * 50_000) for k in range(1, 42)] == [False] * 41
    # the commands for them come right behind: nothing was missing
    standby.on_command(41 * MS, "tvsc_controller", 1)
    assert not standby.active and standby.events[-1]["why"] == "standby"
    # when they really stop, N periods on our clock too: a takeover at the state 3 periods after the first missed
    clock = woke + 3 * MS
    assert [standby.on_state(k * MS, arrived_ns=clock + (k - 42) * MS) for k in (42, 43, 44)] == [False] * 3
    assert standby.on_state(45 * MS, arrived_ns=clock + 3 * MS) and standby.term == 2
    # by stamps alone (no arrival times told) the burst was a takeover: the rule the clock corrects
    blind = _role("standby")
    blind.on_state(0)
    blind.on_command(0, "tvsc_controller", 1)
    assert any(blind.on_state(k * MS) for k in range(1, 42))


def test_a_controller_started_mid_run_listens_before_it_takes_over_even_after_seeing_a_command():
    """A restarted controller took over 6 periods after its first state while the survivor commanded on time
    (its command input had just matched; bench faults, 2026-12-23): one that joins mid-run listens
    JOIN_LISTEN_PERIODS (100) whether or not it has seen a command; then rule 2 as ever."""
    from vsc_ros.core.redundancy import JOIN_LISTEN_PERIODS

    late = _role("primary", start_ns=0)
    first = 5000   # state 5000: five seconds into the run
    assert not late.on_state(first * MS) and late.events[-1]["why"] == "started mid-run: standby"
    late.on_command(first * MS, "tvsc_controller_standby", 2)
    # no command seen for the next 99 states: still listening (the old rule took over at the 4th)
    assert [late.on_state((first + k) * MS) for k in range(1, JOIN_LISTEN_PERIODS)] == [False] * 99
    assert late.on_state((first + JOIN_LISTEN_PERIODS) * MS) and late.term == 3
    assert late.events[-1]["why"] == f"no command for {JOIN_LISTEN_PERIODS - 1} periods"


def test_skipped_periods_and_a_stalled_plant_are_no_missing_command():
    standby = _role("standby")
    standby.on_state(0)
    standby.on_command(0, "p", 1)
    # the plant overran: the next state is 50 periods later, answered at once; no takeover
    assert not standby.on_state(50 * MS)
    standby.on_command(50 * MS, "p", 1)
    assert not standby.on_state(51 * MS)


def test_a_controller_started_mid_run_is_a_standby_and_listens_before_it_may_take_over():
    late = _role("primary")
    assert not late.on_state(5000 * MS)            # a restarted primary: mid-run, so it starts passive
    assert late.events[0]["why"] == "started mid-run: standby"
    # no command seen at all (the active one's commands not discovered yet): it listens 100 periods first
    assert not any(late.on_state((5000 + k) * MS) for k in range(1, 100))
    assert late.on_state(5100 * MS) and late.term == 1
    # a command publisher is known but its commands are not matched yet: it waits (up to 2 s)
    waiting = _role("standby")
    waiting.on_state(0)
    assert waiting.listening
    assert not any(waiting.on_state(k * MS, other_publishers=True) for k in range(1, 2000))
    assert waiting.on_state(2000 * MS, other_publishers=True)
    # having seen the active one (term 4) it still listens its 100 periods (started mid-run), then the plain
    # rule applies, and its next term is odd
    again = _role("primary")
    again.on_state(7000 * MS)
    again.on_command(7000 * MS, "s", 4)
    assert not any(again.on_state((7000 + k) * MS) for k in range(1, 100))
    assert again.on_state(7100 * MS) and again.term == 5
    # at the run's start the standby that has seen the primary's commands needs no listening: the plain rule
    early = _role("standby")
    early.on_state(0)
    early.on_command(0, "p", 1)
    assert not any(early.on_state(k * MS) for k in (1, 2, 3))
    assert early.on_state(4 * MS) and early.term == 2


def test_an_active_controller_yields_to_a_newer_term_and_ignores_an_older_one():
    primary = _role("primary")
    primary.on_state(0)
    assert not primary.on_command(0, "other", 1) and primary.active   # same term, "other" sorts after it
    assert primary.on_command(5 * MS, "other", 2) and not primary.active
    again = _role("standby")
    again.on_state(0)
    again.on_command(0, "p", 3)
    for k in range(1, 5):
        again.on_state(k * MS)
    assert again.active and again.term == 4
    assert not again.on_command(5 * MS, "p", 3) and again.active   # an older term does not take it back


def test_a_controller_that_yielded_takes_over_again_only_after_25_periods_without_a_command():
    primary = _role("primary")
    primary.on_state(0)
    primary.on_command(3 * MS, "ctl_standby", 2)          # the standby took over (the primary was late): yield
    assert not primary.active and primary.yielded
    primary.on_command(10 * MS, "ctl_standby", 2)          # the standby answers up to state 10, then stops
    # 3 periods (the first rule's N) are not enough for a controller that yielded: it waits 25
    assert not any(primary.on_state(k * MS) for k in range(11, 36))
    assert primary.on_state(36 * MS) and primary.term == 3
    assert primary.events[-1]["why"] == "no command for 25 periods"
    # a standby that never yielded still takes over after N = 3
    fresh = _role("standby")
    fresh.on_state(0)
    fresh.on_command(0, "p", 1)
    assert not any(fresh.on_state(k * MS) for k in (1, 2, 3)) and fresh.on_state(4 * MS)


def test_a_plant_stall_is_no_missing_command_but_a_dead_controller_after_it_is():
    """Rule 2 counts states as well as stamps: after an 80 ms stall of the plant the first state's stamp is
    80 periods past the last one, which the active controller may not have answered yet (it stalled too)."""
    standby = _role("standby")
    standby.on_state(0)
    for k in range(1, 200):   # listening is over, the primary answers every state
        standby.on_command((k - 1) * MS, "p", 1)
        assert not standby.on_state(k * MS)
    # state 199 unanswered, then no state for 80 ms: the first after it is no takeover
    assert not standby.on_state(280 * MS)
    standby.on_command(280 * MS, "p", 1)       # the primary answers it (and so 199)
    assert not any(standby.on_state(k * MS) for k in (281, 282))
    standby.on_command(282 * MS, "p", 1)
    # a stall, then the primary is dead: N = 3 more states without a command and it takes over
    assert not standby.on_state(400 * MS)
    assert not standby.on_state(401 * MS) and not standby.on_state(402 * MS)
    assert standby.on_state(403 * MS) and standby.active and standby.term == 2


def test_a_gone_or_stopped_process_is_taken_over_at_the_first_state_that_finds_it_so():
    """Rule 2a: with the kernel's word that the commander's process has ended or is stopped, a passive controller
    takes over at the first state that finds it so, that state included: not after N = 3 periods, and a
    controller that yielded skips its 25. A live (slow) or unknown process is left to rule 2."""
    verdict = {"p": "alive"}
    standby = ControllerRole("s", "standby", 3, MS, peer_state=verdict.get)
    standby.start_ns = 0
    standby.on_state(0)
    for k in range(1, 120):   # listening is over; the primary answers each state before the next
        standby.on_command((k - 1) * MS, "p", 1)
        assert not standby.on_state(k * MS)
    standby.on_command(119 * MS, "p", 1)
    # the primary is slow after answering 119 (alive, running): rule 2 decides (states 120 + 3)
    assert [standby.on_state(k * MS) for k in (120, 121, 122)] == [False, False, False]
    verdict["p"] = None                          # a controller of another host: unknown, rule 2 too
    assert standby.on_state(123 * MS) and standby.events[-1]["why"] == "no command for 3 periods"

    for state in ("gone", "stopped"):
        for killed_after in (119, 120):   # the primary answered 119, then ended or stopped before or after 120 came
            verdict = {"p": "alive"}
            role = ControllerRole("s", "standby", 3, MS, peer_state=verdict.get)
            role.start_ns = 0
            role.on_state(0)
            for k in range(1, 120):
                role.on_command((k - 1) * MS, "p", 1)
                assert not role.on_state(k * MS)      # alive, and answers in time
            role.on_command(119 * MS, "p", 1)
            if killed_after == 119:
                verdict["p"] = state
            assert role.on_state(120 * MS) is (killed_after == 119)   # ended or stopped before 120: 120 is ours
            if killed_after == 120:
                verdict["p"] = state
                assert role.on_state(121 * MS)
            assert role.active and role.term == 2
            assert role.events[-1]["why"] == f"p's process is {state}, no command for {killed_after - 119} periods"

    # a controller that yielded waits 25 periods for a late one (rule 3), not for a gone one
    verdict = {"ctl_standby": "alive"}
    primary = ControllerRole("ctl_primary", "primary", 3, MS, peer_state=verdict.get)
    primary.start_ns = 0
    primary.on_state(0)
    primary.on_command(3 * MS, "ctl_standby", 2)
    assert primary.yielded and not primary.active
    primary.on_command(10 * MS, "ctl_standby", 2)
    assert not any(primary.on_state(k * MS) for k in range(11, 20))   # late: no takeover before 25
    verdict["ctl_standby"] = "gone"
    assert primary.on_state(20 * MS) and primary.term == 3
    assert primary.events[-1]["why"] == "ctl_standby's process is gone, no command for 9 periods"


def test_the_plant_applies_the_newest_term_only_and_logs_the_takeover_with_its_counts():
    arbiter = CommandArbiter(MS)
    efforts = {k: np.array([1.0 + 0.01 * k, -2.0]) for k in range(200)}
    for k in range(150):   # term 1 answers states 0..149, one fresh command per period
        assert arbiter.admit(k * MS, command_tag("p", 1)) == (True, False)
        arbiter.history.append(efforts[k])
    # states 150..153 unanswered; the standby answers 154 in term 2
    for _ in range(4):
        arbiter.history.append(efforts[149])   # the plant held the last command
    assert arbiter.admit(154 * MS, command_tag("s", 2)) == (True, True)
    assert arbiter.awaiting_fresh
    arbiter.on_fresh(5, np.array([1.0 + 0.01 * 149 + 0.004, -2.0]), efforts[149])
    (takeover,) = arbiter.takeovers
    assert takeover["periods_without_command"] == 4 and takeover["periods_without_fresh_command"] == 5
    assert takeover["from"] == "p" and takeover["to"] == "s" and takeover["term"] == 2
    np.testing.assert_allclose(takeover["effort_step_nm"], [0.004, 0.0], atol=1e-12)
    np.testing.assert_allclose(takeover["largest_step_before_nm"], [0.01, 0.0], atol=1e-12)
    assert takeover["step_within_history"]
    # the old primary wakes up and answers: its term is older, never applied
    assert arbiter.admit(155 * MS, command_tag("p", 1)) == (False, False)
    assert arbiter.report()["superseded_commands"] == 1 and arbiter.report()["commanding"] == "s"


# --- real processes ------------------------------------------------------------------------------------------
ENV = helpers.without_domain_id()   # each run reserves a free domain


def _controller_pids(run_pid: int) -> dict[str, int]:
    """node name -> pid of the run's two controller processes (the standby's command line renames it)."""
    pids = {}
    for pid, command in children(run_pid).items():
        if "vsc_ros.ros.nodes.tvsc_controller " in command:
            pids["tvsc_controller_standby" if "__node:=tvsc_controller_standby" in command else "tvsc_controller"] = pid
    return pids


def _node_pids(run_pid: int) -> dict[str, int]:
    """module name -> pid of every node process the run started (the controllers share a module: one of them)."""
    return {command.split("vsc_ros.ros.nodes.")[1].split()[0]: pid for pid, command in children(run_pid).items()
            if "vsc_ros.ros.nodes." in command}


def fast_dds_shared_memory(pid: int) -> list[str]:
    """The Fast DDS shared-memory segments and ports (``/dev/shm/fastrtps_*``) process ``pid`` has mapped."""
    return sorted({line.split()[-1] for line in Path(f"/proc/{pid}/maps").read_text().splitlines()
                   if "/dev/shm/fastrtps" in line})


def _active(log_dir: Path, node: str) -> bool:
    """Whether a controller's last role line says active (:func:`vsc_ros.ros.protocol.roles`)."""
    from vsc_ros.ros import protocol

    path = log_dir / f"{node}.out"
    lines = protocol.roles(path.read_text(errors="replace")) if path.exists() else []
    return bool(lines) and lines[-1][0] == "active"


def _start_time_ns(bag: Path) -> int:
    """The plant's loop start (``start_time_ns`` of the newest ``/run_info`` that has one), read with rosbags."""
    found = []
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/run_info"]
        for connection, _, raw in reader.messages(connections=connections):
            info = json.loads(reader.deserialize(raw, connection.msgtype).data)
            if isinstance(info.get("start_time_ns"), int):
                found.append(info["start_time_ns"])
    assert found, "no /run_info with start_time_ns in the bag"
    return found[-1]


def _commands(bag: Path) -> list[tuple[int, str, list]]:
    """(stamp ns, frame_id, effort) of every recorded command, read with rosbags, in recorded order."""
    out = []
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/effort_command"]
        for connection, _, raw in reader.messages(connections=connections):
            m = reader.deserialize(raw, connection.msgtype)
            out.append((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.header.frame_id,
                        list(m.effort)))
    return out


def _state_stamps(bag: Path) -> list[int]:
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/joint_states"]
        return sorted(reader.deserialize(raw, c.msgtype).header.stamp.sec * 1_000_000_000
                      + reader.deserialize(raw, c.msgtype).header.stamp.nanosec
                      for c, _, raw in reader.messages(connections=connections))


@pytest.mark.ros
def test_standby_takes_over_a_killed_active_controller_and_the_bag_agrees(tmp_path):
    bag = tmp_path / "bag"
    # --allow-degraded: how many periods get a fresh command is this machine's timing (12-34 % on the separate
    # graph here on 2026-12-19, quiet: docs/measurements/README.md), a measurement of bench ros; the degraded reasons
    # that
    # are no timing (zero effort, states without a reference) are checked below
    process = subprocess.Popen(VSC + ["run", "tvsc_two_link", "--mode", "realtime", "--standby", "--duration", "4",
                                      "--out", str(bag), "--no-figures", "--json", "--allow-degraded"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    log_dir = bag / "log"
    try:
        deadline = time.monotonic() + 120
        # the plant's loop start mark, then ~1.5 s of the run
        while time.monotonic() < deadline:
            assert process.poll() is None, process.communicate()
            out = log_dir / "plant_sim.out"
            if out.exists() and "VSC_ROS_LOOP start" in out.read_text(errors="replace"):
                break
            time.sleep(0.05)
        time.sleep(1.5)
        pids = _controller_pids(process.pid)
        assert set(pids) == {"tvsc_controller", "tvsc_controller_standby"}, children(process.pid)
        # a run that must outlive a death keeps Fast DDS off shared memory (plan.transport_environment): no
        # node maps a Fast DDS segment (the environment variable alone did not do it: rmw under LOCALHOST adds it)
        for node, pid in {**pids, **_node_pids(process.pid)}.items():
            assert not fast_dds_shared_memory(pid), (node, fast_dds_shared_memory(pid))
        # exactly one commands, the other follows (during a swap both say active for a moment: wait it out)
        until = time.monotonic() + 1.0
        while len(active := [node for node in pids if _active(log_dir, node)]) != 1 and time.monotonic() < until:
            time.sleep(0.01)
        assert len(active) == 1, active
        (killed,) = active
        survivor = ({"tvsc_controller", "tvsc_controller_standby"} - {killed}).pop()
        os.kill(pids[killed], signal.SIGKILL)
        killed_wall_ns = time.time_ns()
        stdout, stderr = process.communicate(timeout=120)
    finally:
        reap(process)
    assert process.returncode == 0, stderr
    report = json.loads(stdout)
    print(f"\nkilled {killed}; takeovers: {report['takeovers']}\nfaults: {report['faults']}\n"
          f"plant: {report['plant']}\njoints: {report['joints']}\ntiming: {report['timing']}")
    (fault,) = report["faults"]
    assert fault["node"] == killed and fault["signal"] == "SIGKILL" and fault["covered"] and not fault["restarted"]

    # the bag, read with rosbags: the command stream, one sender per term
    commands = _commands(bag)
    senders = [frame.rpartition("#")[0] for _, frame, _ in commands]
    terms = [int(frame.rpartition("#")[2]) for _, frame, _ in commands]
    assert set(senders) <= {"tvsc_controller", "tvsc_controller_standby"}
    # no two controllers share a term; the terms the plant applied (its first, then one per takeover it logged,
    # each newer than the last) are terms of the stream with the senders the plant names, and every other term
    # of the stream is older than one it applied (superseded or never reached the plant)
    by_term = {}
    for sender, term in zip(senders, terms):
        assert by_term.setdefault(term, sender) == sender, (term, sender, by_term[term])
    applied = [report["plant"]["first_term"]] + [t["term"] for t in report["takeovers"]]
    assert report["plant"]["takeover_count"] == len(report["takeovers"])
    assert applied == sorted(set(applied)) and set(applied) <= set(by_term), (applied, by_term)
    assert all(by_term[t["term"]] == t["to"] for t in report["takeovers"])
    assert all(term < applied[-1] for term in set(by_term) - set(applied))
    # the kill's takeover: the newest term, by the survivor, and nothing after it (one controller left)
    last = report["takeovers"][-1]
    assert last["from"] == killed and last["to"] == survivor and last["term"] == max(terms) == terms[-1]
    changes = [(min(stamp for (stamp, _, _), term in zip(commands, terms) if term == last["term"]),)]
    # the commands after the kill are the survivor's, for states after the last of the killed one
    killed_stamps = [stamp for (stamp, _, _), sender in zip(commands, senders) if sender == killed]
    # (rule 2a takes over at the first state that finds the commander gone, that state included: the survivor's
    # first answer may be to the very state the killed one answered last, a rehearsal of 2026-12-23; the plant
    # applies the newer term)
    after = [stamp for (stamp, _, _), sender in zip(commands, senders)
             if sender == survivor and stamp >= max(killed_stamps)]
    # the stream continued to the end of the run: the survivor commanded (over 100 answers), each an answer to a
    # state the plant published, to the end. How MANY of the later states it answered is this machine's timing
    # (a rehearsal on 2026-12-20: 1,022 of 2,236 after a 1 s pause of the survivor), bench faults' figure, not a test's
    states = _state_stamps(bag)
    assert len(after) > 100, len(after)
    assert set(after) <= set(states), sorted(set(after) - set(states))[:5]
    assert max(after) >= states[-2]   # to the end (the last state is never answered: the run ended)
    # the logged gap is the bag's: states between the killed one's last command and the survivor's first
    (first_new,) = changes[-1]
    assert first_new == min(after)
    # the plant's times are since its start (run_info's start_time_ns, in the bag): its first command of the new
    # term is one of the survivor's in the bag, the bag's first or a later one (the plant's realtime input keeps
    # the newest command only, so a newer one can replace the first before the plant takes it); its last command
    # of the killed one is the bag's last of the killed one to within the commands in flight at the kill: each
    # reader gets a sample on its own, so a SIGKILL between two deliveries leaves one reader a command the other
    # never got (the recorder 3 periods more than the plant under a CPU hog here, 2026-12-19; once, on UDP, the
    # plant one the recorder never logged)
    start_ns = _start_time_ns(bag)
    plant_first_ns = start_ns + round(last["t_s"] * 1e9)
    plant_last_ns = start_ns + round(last["last_command_t_s"] * 1e9)
    assert plant_first_ns in set(after) and plant_first_ns >= first_new, (plant_first_ns, first_new)
    assert abs(max(killed_stamps) - plant_last_ns) <= 20 * MS, (plant_last_ns, killed_stamps[-5:])
    assert plant_last_ns % MS == first_new % MS   # on the state grid
    bag_gap = max(0, round((first_new - max(killed_stamps)) / MS) - 1)
    assert abs(last["periods_without_command"] - bag_gap) <= 20, (last["periods_without_command"], bag_gap)
    assert abs(first_new - killed_wall_ns) < 1_000_000_000   # within a second of the kill
    # one command per state after the takeover (no second voice), and never a NaN
    stamps_after = [stamp for (stamp, _, _) in commands if stamp > max(killed_stamps)]
    assert len(stamps_after) == len(set(stamps_after))
    assert all(np.isfinite(effort).all() for _, _, effort in commands)
    # the fresh-command count is at least the plain gap, and the step and its reference are per joint
    assert last["periods_without_fresh_command"] >= last["periods_without_command"]
    assert len(last["effort_step_nm"]) == len(last["largest_step_before_nm"]) == 2
    # controlled at the end: far inside what an uncontrolled arm does (it falls by radians in 2.5 s)
    degraded = report.get("degraded") or []
    assert not [reason for reason in degraded if "fresh command" not in reason], degraded
    if not degraded:   # controlled throughout: it ends on the reference (the 0.01 rad target: bench faults)
        assert max(j["final_abs_error_rad"] for j in report["joints"]) < 0.1, report["joints"]

    # the bag analysis still works on a standby run's bag
    analyze = vsc("analyze", bag, "--no-figures", "--json", "--allow-degraded", env=ENV)
    assert analyze.returncode == 0, analyze.stderr
    assert json.loads(analyze.stdout)["joints"] == report["joints"]


def test_launch_and_run_plan_the_standby_alike_and_refuse_it_where_it_cannot_work():
    from vsc_ros.orchestration import launch_description, plan
    from vsc_ros.ros.interface import spec_of
    from vsc_ros.scenarios import ScenarioError

    _, per_node = launch_description.run_parameters("tvsc_two_link", "realtime", True, "/tmp/bag", standby=True)
    assert per_node == plan.node_parameters("tvsc", "realtime", "/tmp/bag", standby=True)
    assert list(per_node)[1:3] == ["tvsc_controller", "tvsc_controller_standby"]
    assert per_node["tvsc_controller"]["redundancy"] == "primary"
    assert per_node["tvsc_controller_standby"]["redundancy"] == "standby"
    assert spec_of("tvsc_controller_standby").executable == "tvsc_controller" and per_node["plant_sim"]["standby"]
    assert plan.respawnable(per_node) == ["tvsc_controller", "tvsc_controller_standby", "trajectory_publisher"]
    for mode, compose, why in (("lockstep", False, "needs --mode realtime"), ("realtime", True, "separate processes")):
        with pytest.raises(ScenarioError, match=why):
            launch_description.run_parameters("tvsc_two_link", mode, True, "/tmp/bag", standby=True, compose=compose)
    result = vsc("run", "tvsc_two_link", "--standby", "--no-record", timeout=60, env=ENV)
    assert result.returncode == 2 and "a hot standby needs --mode realtime" in result.stderr.strip().splitlines()[-1]


def test_fault_tolerant_runs_keep_fast_dds_off_shared_memory_unless_the_user_chose(tmp_path):
    import xml.etree.ElementTree as ElementTree

    from vsc_ros.orchestration.plan import transport_environment

    localhost = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert transport_environment(False, False, localhost) == {}
    assert transport_environment(True, False, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}) == \
        {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    assert transport_environment(False, True, {}) == {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    # a realtime run of separate processes too (the shared-memory port lock: plan.transport_environment)
    assert transport_environment(False, False, {}, realtime_separate=True) == {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    assert set(transport_environment(False, False, localhost, profile_dir=tmp_path, realtime_separate=True)) == {
        "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE"}
    assert transport_environment(False, False, {**localhost, "FASTDDS_BUILTIN_TRANSPORTS": "DEFAULT"},
                                 realtime_separate=True) == {}
    for chosen in ("FASTDDS_BUILTIN_TRANSPORTS", "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        assert transport_environment(True, True, {**localhost, chosen: "x"}) == {}
    # LOCALHOST (every vsc-ros run): SUBNET discovery over a profile of UDPv4 on the loopback interface alone
    for environ in (localhost, {"ROS_LOCALHOST_ONLY": "1"}):
        env = transport_environment(False, True, environ, profile_dir=tmp_path)
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and set(env) == {
            "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE"}
    namespace = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    profile = ElementTree.parse(env["FASTRTPS_DEFAULT_PROFILES_FILE"]).getroot()
    (participant,) = profile.findall(".//dds:participant", namespace)
    assert participant.get("is_default_profile") == "true"
    assert participant.find(".//dds:useBuiltinTransports", namespace).text == "false"
    (transport,) = profile.findall(".//dds:transport_descriptor", namespace)
    assert transport.find("dds:type", namespace).text == "UDPv4"
    assert [a.text for a in transport.findall(".//dds:interfaceWhiteList/dds:address", namespace)] == ["127.0.0.1"]
    assert [t.text for t in participant.findall(".//dds:userTransports/dds:transport_id", namespace)] == \
        [transport.find("dds:transport_id", namespace).text]


_MAPS_SHARED_MEMORY = ("import rclpy; from std_msgs.msg import String; rclpy.init(); "
                       "node = rclpy.create_node('shm_probe'); node.create_publisher(String, 'probe', 10); "
                       "print(any('/dev/shm/fastrtps' in line for line in open('/proc/self/maps')))")


@pytest.mark.ros
def test_a_rclpy_process_under_the_transport_environment_maps_no_fast_dds_shared_memory(tmp_path):
    """The real effect, in a real rclpy process: the old environment (LOCALHOST + ``FASTDDS_BUILTIN_TRANSPORTS=
    UDPv4``) still mapped Fast DDS's shared memory (rmw_fastrtps 8.4 adds it under LOCALHOST); the new one does
    not, and two such processes still talk."""
    from vsc_ros.orchestration.domain import reserved_domain

    with reserved_domain(None, environ={}) as domain:
        _shared_memory_probe(tmp_path, dict(ENV, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))


def _shared_memory_probe(tmp_path: Path, base: dict) -> None:
    from vsc_ros.orchestration.plan import transport_environment

    for key in ("FASTDDS_BUILTIN_TRANSPORTS", "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        base.pop(key, None)

    def maps_shared_memory(env) -> bool:
        result = subprocess.run([sys.executable, "-c", _MAPS_SHARED_MEMORY], capture_output=True, text=True,
                                timeout=60, env=env)
        assert result.returncode == 0, result.stderr
        # Fast DDS loads the profile whole or not at all: one element it does not know (a misspelt timing),
        # and it says so here and falls back to its defaults, shared memory included
        assert "XMLPARSER" not in result.stderr, result.stderr
        return result.stdout.strip().splitlines()[-1] == "True"

    assert maps_shared_memory(dict(base, FASTDDS_BUILTIN_TRANSPORTS="UDPv4")), \
        ("rmw_fastrtps now honours FASTDDS_BUILTIN_TRANSPORTS under LOCALHOST: "
         "plan.transport_environment's why is stale")
    env = dict(base, **transport_environment(True, True, base, profile_dir=tmp_path))
    assert not maps_shared_memory(env)
    # and a graph still forms on it: a message from one such process to another
    listener = subprocess.Popen([sys.executable, "-c", (
        "import rclpy; from std_msgs.msg import String; rclpy.init(); node = rclpy.create_node('listener'); got = [];"
        "node.create_subscription(String, 'probe', lambda m: got.append(m.data), 10)\n"
        "while not got: rclpy.spin_once(node, timeout_sec=0.1)\n"
        "print(got[0], flush=True)")], stdout=subprocess.PIPE, text=True, env=env)
    talker = subprocess.Popen([sys.executable, "-c", (
        "import rclpy, time; from std_msgs.msg import String; rclpy.init(); node = rclpy.create_node('talker');"
        "pub = node.create_publisher(String, 'probe', 10)\n"
        "while True: pub.publish(String(data='over udp')); time.sleep(0.1)")], env=env)
    try:
        out, _ = listener.communicate(timeout=60)
    finally:
        talker.kill()
        talker.wait()
        reap(listener)
    assert out.strip() == "over udp"


def _lock_holder(directory: Path, name: str, then: str = "pass") -> subprocess.Popen:
    """A real process that takes its liveness lock (as a controller of a pair does) and sleeps; ``then``: code
    it runs once it holds the lock."""
    code = ("import os, sys, time; from pathlib import Path; from vsc_ros.runtime.liveness import ProcessLiveness; "
            f"ProcessLiveness(Path({str(directory)!r}), {name!r}); {then}; print('locked', flush=True)\n"
            "while True: time.sleep(0.001)")
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    return holder


def test_the_kernel_says_at_once_that_a_killed_process_is_gone_and_a_stopped_one_is_not(tmp_path):
    """vsc_ros.runtime.liveness with real processes and real signals: a live holder's lock is held (False), a
    SIGSTOPped one's too, a SIGKILLed one's is free the moment the process is reaped (True, no lease to
    expire); a name with no lock file is unknown (None); a restarted holder is alive again; a second process
    of the same name is refused."""
    from vsc_ros.runtime.liveness import ProcessLiveness, liveness_directory

    assert liveness_directory(7, "/arm/left") == liveness_directory(7, "/") / "arm" / "left"
    directory = tmp_path / "liveness"
    observer = ProcessLiveness(directory, "observer")
    holder = _lock_holder(directory, "primary")
    try:
        assert observer.is_gone("primary") is False
        assert observer.is_gone("nobody") is None and observer.is_gone("observer") is False
        assert observer.state("primary") == "alive" and observer.state("nobody") is None
        os.kill(holder.pid, signal.SIGSTOP)
        until = time.monotonic() + 5.0   # the stop takes effect when the holder next runs
        while observer.state("primary") != "stopped" and time.monotonic() < until:
            time.sleep(0.001)
        assert observer.state("primary") == "stopped"
        assert observer.is_gone("primary") is False     # stopped is not gone: it holds its lock
        os.kill(holder.pid, signal.SIGCONT)
        until = time.monotonic() + 5.0
        while observer.state("primary") != "alive" and time.monotonic() < until:
            time.sleep(0.001)
        assert observer.state("primary") == "alive"
        with pytest.raises(RuntimeError, match="locked by another live process"):
            ProcessLiveness(directory, "primary")
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait(timeout=10)
        assert observer.is_gone("primary") is True
        assert observer.is_gone("primary") is True      # the probe gave the lock back
        restarted = _lock_holder(directory, "primary")  # the same file, locked again
        try:
            assert observer.is_gone("primary") is False
        finally:
            restarted.kill()
            restarted.wait(timeout=10)
        assert observer.is_gone("primary") is True
    finally:
        reap(holder)
        observer.close()


def test_a_killed_process_that_has_not_run_since_is_gone_already(tmp_path):
    """SIGKILL is queued on the victim before kill(2) returns, while the victim marks itself exiting only once
    it gets a CPU: a holder starved on its CPU (SCHED_IDLE beside a busy loop) is still running, unmarked, and
    holds its lock right after the kill, and ``is_gone`` says True already (the pending-signal word of its
    /proc stat). Without that it said False for as long as the victim waited (2.9-3.8 ms here, 2026-12-23,
    docs/measurements/process_liveness.py)."""
    from vsc_ros.runtime.liveness import PF_EXITING, ProcessLiveness

    cpu = max(os.sched_getaffinity(0))
    directory = tmp_path / "liveness"
    observer = ProcessLiveness(directory, "observer")
    hog = subprocess.Popen([sys.executable, "-c", f"import os; os.sched_setaffinity(0, {{{cpu}}})\nwhile True: pass"])
    caught = []   # attempts in which the victim had not begun to end when is_gone answered
    try:
        # the victim usually waits for its CPU for milliseconds; under load it may run at once and mark itself
        # exiting before the probe (seen once in a CI rehearsal, 2026-12-23): such an attempt shows nothing, so
        # try again, up to five times
        for attempt in range(5):
            holder = _lock_holder(directory, "primary",
                                  then=f"os.sched_setaffinity(0, {{{cpu}}}); "
                                       "os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))")
            try:
                assert observer.is_gone("primary") is False
                time.sleep(0.2)
                os.kill(holder.pid, signal.SIGKILL)
                gone = observer.is_gone("primary")
                data = Path(f"/proc/{holder.pid}/stat").read_bytes()
                fields = data[data.rindex(b")") + 2:].split()
                state, flags = fields[0].decode(), int(fields[6])
                assert gone is True   # gone in any case; the attempt counts if the victim had not begun to end
                if state not in ("Z", "X") and not flags & PF_EXITING:
                    caught.append(attempt)
                    break
            finally:
                holder.kill()
                holder.wait(timeout=10)
        assert caught, "the victim began to end before every probe: no attempt showed the queued SIGKILL alone"
    finally:
        hog.kill()
        hog.wait(timeout=10)
        observer.close()
