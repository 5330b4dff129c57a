"""Realtime runs schedule their loop by default (issue 33): which threads the kernel runs at SCHED_FIFO, at which
priority, that the recorder still gets every message, and one warning where the machine refuses.

The priorities expected are the documented ones (docs/realtime-and-faults.md, "Scheduling": plant 60,
controller 50, the recorder's taking thread 10), the policies read from the kernel (``os.sched_getscheduler`` of
each thread id in /proc), the threads named by the kernel's /proc/<pid>/task/<tid>/comm.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time

import pytest
from helpers import VSC, children, clean_env, reap, wait_for
from test_standby import fast_dds_shared_memory

from vsc_ros.orchestration import realtime

#: node module -> the SCHED_FIFO priority of its loop threads (docs/realtime-and-faults.md); absent: none at all
DOCUMENTED = {"plant_sim": 60, "tvsc_controller": 50, "mcap_recorder": 10, "trajectory_publisher": None}
#: what a loop thread is: the process's main thread (it spins the executor) and the middleware's receive threads
RECEIVE = re.compile(r"dds\.(udp|shm)\.\d+")


def _threads(pid: int) -> dict[int, tuple[str, int, int]]:
    """tid -> (name, policy without SCHED_RESET_ON_FORK, priority), from the kernel."""
    found = {}
    for tid in map(int, os.listdir(f"/proc/{pid}/task")):
        try:
            name = open(f"/proc/{pid}/task/{tid}/comm").read().strip()
            policy = os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK
            found[tid] = (name, policy, os.sched_getparam(tid).sched_priority)
        except OSError:
            pass
    return found


#: the CPUs this machine gives the run, and where the loop nodes' threads go (docs: the last two, one each)
ALLOWED = sorted(os.sched_getaffinity(0))
PINNED = {"plant_sim": {ALLOWED[-2]}, "tvsc_controller": {ALLOWED[-1]}} if len(ALLOWED) >= 2 else {}


def _affinities(pid: int) -> dict[int, set]:
    """tid -> the CPUs the kernel lets it run on."""
    found = {}
    for tid in map(int, os.listdir(f"/proc/{pid}/task")):
        try:
            found[tid] = os.sched_getaffinity(tid)
        except OSError:
            pass
    return found


def _nodes(run_pid: int) -> dict[str, int]:
    """node module name -> pid, of the run's node processes."""
    found = {}
    for pid, command in children(run_pid).items():
        for module in DOCUMENTED:
            if f"vsc_ros.ros.nodes.{module} " in command + " ":
                found[module] = pid
    return found


def _fifo_main(pid: int) -> bool:
    try:
        return os.sched_getscheduler(pid) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
    except OSError:
        return False


@pytest.mark.ros
@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE here")
def test_a_realtime_run_puts_exactly_the_loop_threads_on_fifo_and_records_everything(tmp_path):
    before = _cpu_dma_latency()
    assert before > 0, before   # the premise: nothing else holds the idle CPUs at 0 here
    run = subprocess.Popen([*VSC, "run", "tvsc_two_link", "--mode", "realtime", "--duration", "2", "--no-figures",
                            "--out", str(tmp_path / "bag")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=clean_env())
    try:
        assert wait_for(lambda: len(_nodes(run.pid)) == 4 and all(
            _fifo_main(pid) for module, pid in _nodes(run.pid).items() if DOCUMENTED[module]), timeout=60), \
            f"the node processes did not all come up FIFO: {_nodes(run.pid)}"
        snapshots = []
        for _ in range(2):   # at the start of the loop and a second later: threads started meanwhile count too
            snapshots.append({module: (pid, _threads(pid)) for module, pid in _nodes(run.pid).items()})
            affinities = {module: _affinities(pid) for module, pid in _nodes(run.pid).items()}
            # the idle CPUs' wake-up latency: 0 while the loop nodes hold it (the kernel's PM QoS target)
            held = {module for module, pid in _nodes(run.pid).items()
                    if "/dev/cpu_dma_latency" in {os.path.realpath(f"/proc/{pid}/fd/{fd}")
                                                  for fd in os.listdir(f"/proc/{pid}/fd")}}
            assert held == {"plant_sim", "tvsc_controller"} and _cpu_dma_latency() == 0, (held, _cpu_dma_latency())
            # and off Fast DDS's shared memory, whose port lock a normal-priority thread can hold against the loop
            # (plan.transport_environment)
            mapped = {module: fast_dds_shared_memory(pid) for module, pid in _nodes(run.pid).items()}
            assert not any(mapped.values()), mapped
            time.sleep(1.0)
        out, err = run.communicate(timeout=120)
    finally:
        reap(run)
    assert run.returncode == 0, err
    for snapshot in snapshots:
        for module, (pid, threads) in snapshot.items():
            loop = {tid for tid, (name, _, _) in threads.items() if tid == pid or RECEIVE.fullmatch(name)}
            assert len(loop) >= 3 and len(threads) > len(loop), (module, threads)
            for tid, (name, policy, priority) in threads.items():
                if DOCUMENTED[module] is not None and tid in loop:
                    assert (policy, priority) == (os.SCHED_FIFO, DOCUMENTED[module]), (module, name, pid)
                else:
                    assert policy == os.SCHED_OTHER, (module, name, policy, priority)
            # the loop's threads on the CPU of their own; a thread the node starts after the pinning inherits it
            # (the kernel's rule, as in the runs measured), the other nodes' threads are free
            for tid, cpus in affinities[module].items():
                if module in PINNED:
                    assert cpus == PINNED[module] if tid in loop else cpus in (PINNED[module], set(ALLOWED)), \
                        (module, threads.get(tid), cpus)
                else:
                    assert cpus == set(ALLOWED), (module, threads.get(tid), cpus)
    assert "(every published message recorded)" in out, out
    assert "warning" not in err, err
    assert wait_for(lambda: _cpu_dma_latency() == before, timeout=10), (_cpu_dma_latency(), before)   # let go


def _cpu_dma_latency() -> int:
    """The kernel's present PM QoS target for the CPUs' wake-up latency (us): reading the file gives it."""
    import struct

    with open("/dev/cpu_dma_latency", "rb") as qos:
        return struct.unpack("i", qos.read(4))[0]


@pytest.mark.ros
@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("setpriv") or not shutil.which("prlimit"),
                    reason="needs root, setpriv and prlimit to take CAP_SYS_NICE away")
def test_refused_fifo_is_one_warning_line_and_the_run_completes(tmp_path):
    """Without CAP_SYS_NICE (dropped from the bounding set) and with RLIMIT_RTPRIO 0 the kernel refuses SCHED_FIFO
    (EPERM): one warning naming both and how to grant them, the run at normal priority to its end, exit 0."""
    probe = subprocess.run(["prlimit", "--rtprio=0", "setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice",
                            sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
                            "os.sched_param(10))"], capture_output=True, text=True)
    assert probe.returncode != 0 and "PermissionError" in probe.stderr, probe   # the premise: a real EPERM
    done = subprocess.run(["prlimit", "--rtprio=0", "setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice",
                           *VSC, "run", "tvsc_two_link", "--mode", "realtime", "--duration", "1", "--no-figures",
                           # at normal priority on a loaded machine the run can be degraded (12 % fresh seen beside
                           # load 7): the point here is that it runs to its end
                           "--allow-degraded", "--out", str(tmp_path / "bag")],
                          capture_output=True, text=True, timeout=120, env=clean_env())
    assert done.returncode == 0, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    warnings = [line for line in lines if "warning" in line and "degraded" not in line]
    assert len(warnings) == 1, lines
    for needed in ("SCHED_FIFO", "refused", "no CAP_SYS_NICE", "RLIMIT_RTPRIO 0", "/etc/security/limits.d", "setcap"):
        assert needed in warnings[0], warnings[0]
    assert "ROS realtime run" in done.stdout and "(every published message recorded)" in done.stdout, done.stdout
    # the nodes were told: none of them tried (and warned) again
    logs = "".join(path.read_text() for path in (tmp_path / "bag" / "log").glob("*.err"))
    assert "SCHED_FIFO" not in logs, logs


def test_launch_priorities_are_checked_and_passed_on():
    """``plant_priority:=`` / ``controller_priority:=`` / ``lock_memory:=`` become the nodes' parameters; a bad
    value is one line."""
    scheduling = realtime.launch_scheduling({"plant_priority": "70", "controller_priority": "0",
                                             "lock_memory": "false"}, "lockstep")
    assert scheduling == {"plant": {"thread_priority": 70, "lock_memory": False, "cpu_dma_latency": 0},
                          "controller": {"thread_priority": 0, "lock_memory": False, "cpu_dma_latency": 0}}
    assert realtime.launch_scheduling({"cpu_dma_latency": "-1"}, "lockstep")["plant"]["cpu_dma_latency"] == -1
    for bad in ("-2", "none", "0.5"):
        with pytest.raises(ValueError, match="cpu_dma_latency"):
            realtime.launch_scheduling({"cpu_dma_latency": bad}, "realtime")
    for bad in ("100", "-2", "high", "1.5"):
        with pytest.raises(ValueError, match="plant_priority"):
            realtime.launch_scheduling({"plant_priority": bad}, "realtime")
    allowed = sorted(os.sched_getaffinity(0))
    pinned = realtime.launch_scheduling({"plant_cpu": "-1", "controller_cpu": str(allowed[0])}, "lockstep")
    assert (pinned["plant"]["cpu_affinity"], pinned["controller"]["cpu_affinity"]) == (-1, allowed[0])
    assert "cpu_affinity" not in realtime.launch_scheduling({"plant_cpu": "auto"}, "lockstep")["plant"]
    for bad in ("two", str(max(allowed) + 1), "1.0"):
        with pytest.raises(ValueError, match="controller_cpu"):
            realtime.launch_scheduling({"controller_cpu": bad}, "realtime")


def test_each_loop_node_gets_a_cpu_of_its_own_by_default_in_realtime_separate_runs():
    """The documented rule (docs/realtime-and-faults.md): the plant on the next-to-last CPU this process may use,
    the controller on the last; not in lockstep, composed, with a hot standby, or where it was set; none on one
    CPU."""
    from vsc_ros.orchestration import plan
    from vsc_ros.runtime.scheduling import default_cpu_affinity

    assert default_cpu_affinity([0, 1]) == {"plant": 0, "controller": 1}
    assert default_cpu_affinity([5, 2, 7, 3]) == {"plant": 5, "controller": 7}
    assert default_cpu_affinity([3]) == {}
    allowed = sorted(os.sched_getaffinity(0))

    def cpus(**options):
        nodes = plan.node_parameters("tvsc", options.pop("mode", "realtime"), "/tmp/bag", **options)
        return nodes["plant_sim"].get("cpu_affinity"), nodes["tvsc_controller"].get("cpu_affinity")

    expected = (allowed[-2], allowed[-1]) if len(allowed) >= 2 else (None, None)
    assert cpus() == expected
    assert cpus(mode="lockstep") == cpus(compose=True) == cpus(standby=True) == (None, None)
    assert cpus(scheduling={"plant": {"cpu_affinity": -1}}) == (-1, expected[1])


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("setpriv") or not shutil.which("prlimit"),
                    reason="needs root, setpriv and prlimit to take CAP_SYS_NICE away")
def test_a_launch_where_fifo_is_refused_warns_once_and_asks_for_normal_scheduling():
    """What ``ros2 launch ... mode:=realtime`` does before starting the nodes, without CAP_SYS_NICE and with
    RLIMIT_RTPRIO 0: one warning on stderr, the loop nodes told thread_priority 0 (they do not warn again)."""
    code = ("from vsc_ros.orchestration.realtime import launch_scheduling; "
            "print(launch_scheduling({}, 'realtime'))")
    done = subprocess.run(["prlimit", "--rtprio=0", "setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice",
                           sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vsc_ros launch: warning: SCHED_FIFO 60 refused"), done.stderr
    assert "no CAP_SYS_NICE and RLIMIT_RTPRIO 0" in lines[0] and "/etc/security/limits.d" in lines[0]
    assert done.stdout.strip() == str({"plant": {"thread_priority": 0, "lock_memory": True, "cpu_dma_latency": 0},
                                       "controller": {"thread_priority": 0, "lock_memory": True,
                                                      "cpu_dma_latency": 0}})


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE here")
def test_a_delivery_thread_started_after_the_node_gets_the_loop_priority_and_cpu_where_the_graph_is_up():
    """``runtime.schedule_late_delivery_threads``: a thread that the kernel names as Fast DDS names its receive
    threads (``dds.udp.<port>``, set with prctl), started after the scheduling was applied, is at normal scheduling
    until the call and at the applied priority after; a thread of another name stays as it is. Run in a child
    process (the FIFO priority must not stay on pytest's threads)."""
    code = r'''
import ctypes, json, os, threading
from vsc_ros.ros.runtime import schedule_late_delivery_threads
libc = ctypes.CDLL(None)
ready, done, tids = threading.Event(), threading.Event(), {}
def thread(name):
    libc.prctl(15, name.encode(), 0, 0, 0)   # PR_SET_NAME: what /proc/<pid>/task/<tid>/comm shows
    tids[name] = threading.get_native_id()
    if len(tids) == 2:
        ready.set()
    done.wait()
for name in ("dds.udp.7411", "dds.ev.0"):
    threading.Thread(target=thread, args=(name,), daemon=True).start()
ready.wait(10)
policy = lambda tid: (os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK, os.sched_getparam(tid).sched_priority)
before = {name: policy(tid) for name, tid in tids.items()}
cpu = max(os.sched_getaffinity(0))
moved = schedule_late_delivery_threads(None, {"thread_priority": 37, "cpu_affinity": cpu})
cpus = {name: sorted(os.sched_getaffinity(tid)) for name, tid in tids.items()}
print(json.dumps([before, {name: policy(tid) for name, tid in tids.items()}, moved == [tids["dds.udp.7411"]], cpus,
                  sorted(os.sched_getaffinity(0)), cpu]))
done.set()
'''
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=clean_env())
    assert done.returncode == 0, done.stderr
    import json

    before, after, moved, cpus, allowed, cpu = json.loads(done.stdout)
    assert before == {"dds.udp.7411": [os.SCHED_OTHER, 0], "dds.ev.0": [os.SCHED_OTHER, 0]}
    assert after == {"dds.udp.7411": [os.SCHED_FIFO, 37], "dds.ev.0": [os.SCHED_OTHER, 0]}
    assert cpus == {"dds.udp.7411": [cpu], "dds.ev.0": allowed}   # the loop's CPU too, the other one untouched
    assert moved is True
