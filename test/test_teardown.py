"""A node process ends after its shutdown report even when rclpy's teardown hangs
(vsc_ros.runtime.teardown.bounded_teardown).

Real rclpy processes on a domain of their own, ended with SIGINT as launch ends them. The hang is made by
hand: the executor's ``shutdown`` (a SingleThreadedExecutor's; the EventsExecutor is a C++ class) replaced
by one that never returns, once releasing the GIL (a C++ wait
that released it) and once holding it (a C call that keeps it: ``ctypes.PyDLL``), the two ways a hang in
rclpy's bindings can look (the one hang caught in a rehearsal held it, in ``destroy_node``). Without the
bound each of these processes runs until SIGKILL.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time

import pytest

from helpers import reap
from vsc_ros.orchestration.domain import reserved_domain

pytestmark = pytest.mark.ros   # real rclpy node processes

NODE = r"""
import ctypes, sys, time
import rclpy.executors
from rclpy.node import Node
from vsc_ros.ros import runtime

def hang(self, *args, **kwargs):
    print("HANGING", flush=True)
    if sys.argv[1] == "gil_held":
        ctypes.PyDLL(None).sleep(120)   # libc sleep with the GIL held: no Python thread can run
    elif sys.argv[1] == "gil_free":
        time.sleep(120)

class Hanging(rclpy.executors.SingleThreadedExecutor):
    shutdown = hang

if sys.argv[1] != "none":   # run_nodes takes its executor from make_executor
    runtime.make_executor = lambda context=None: Hanging(context=context)

class Idle(Node):
    exit_code = 0
    def __init__(self):
        super().__init__("idle")
        self.timer = self.create_timer(0.05, self.spinning)
    def spinning(self):
        print("SPINNING", flush=True)
        self.timer.cancel()
    def on_shutdown(self):
        print("REPORT", flush=True)

sys.exit(runtime.run_node(Idle))
"""


def _run_and_interrupt(how: str, domain: int, **extra: str) -> tuple[int, str, str, float]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", **extra)
    process = subprocess.Popen([sys.executable, "-c", NODE, how], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=env)
    try:
        line = process.stdout.readline()
        assert line.strip() == "SPINNING", (line, process.stderr.read() if process.poll() is not None else "")
        os.kill(process.pid, signal.SIGINT)
        interrupted = time.monotonic()
        stdout, stderr = process.communicate(timeout=30)   # launch would SIGKILL at 15 s
        return process.returncode, line + stdout, stderr, time.monotonic() - interrupted
    finally:
        reap(process)


@pytest.mark.parametrize("how", ["none", "gil_free", "gil_held"])
def test_a_node_whose_teardown_hangs_still_ends_after_its_report_with_its_own_status(how):
    from vsc_ros.runtime.teardown import TEARDOWN_EXIT_AFTER_DUMP_S, TEARDOWN_TIMEOUT_S

    with reserved_domain(None, environ={}) as domain:
        code, stdout, stderr, took = _run_and_interrupt(how, domain)
    print(f"\n{how}: exit {code} {took:.2f} s after SIGINT; stderr tail: {stderr.strip().splitlines()[-1:]}")
    assert "REPORT" in stdout, (stdout, stderr)
    if how == "none":   # the ordinary end: clean, at once, no stack dump
        assert code == 0 and "Timeout" not in stderr, stderr
        assert took < TEARDOWN_TIMEOUT_S, took
        return
    assert "HANGING" in stdout, stdout
    # the GIL free (a C++ wait that released it) or held (then no Python thread runs): either way the
    # node's own status, after faulthandler's dump of every thread names the hung call
    assert code == 0, (code, stderr)
    assert "Timeout (0:00:03)!" in stderr and re.search(r'File "<string>", line \d+ in hang', stderr), stderr
    assert "in run_nodes" in stderr, stderr
    assert TEARDOWN_TIMEOUT_S + TEARDOWN_EXIT_AFTER_DUMP_S <= took < 15.0, took   # launch's SIGKILL comes at 15 s


def _gdb_attaches_to_its_parent() -> bool:
    """gdb is installed and may attach to the process that started it (the hung node runs it through ``system``):
    Yama's ptrace_scope 1 (Ubuntu's default) forbids that, a container without ptrace too."""
    gdb = shutil.which("gdb")
    if gdb is None:
        return False
    probe = ("import os, subprocess, sys; print(subprocess.run([sys.argv[1], '-p', str(os.getpid()), '-batch', "
             "'-nx', '-ex', 'info threads'], capture_output=True, text=True, timeout=60).stdout)")
    out = subprocess.run([sys.executable, "-c", probe, gdb], capture_output=True, text=True, timeout=90).stdout
    return re.search(r"^\*?\s*1\s+Thread ", out, re.MULTILINE) is not None


def test_a_hung_teardown_prints_every_threads_native_stack_before_its_exit():
    """The native stacks of the hung process, printed by a command that libc's ``system`` runs on a timer's
    thread while the main thread holds the GIL: here a stand-in command that reads the process's own threads
    from /proc (what it prints is the hung process's, not a copy's), and gdb's backtrace where gdb is installed
    (.ci/run installs it) and may attach."""
    from vsc_ros.runtime.teardown import NATIVE_STACKS_S, NATIVE_STACKS_VARIABLE, TEARDOWN_TIMEOUT_S

    stand_in = "echo NATIVE-STACKS-OF {pid}: $(ls /proc/{pid}/task | wc -l) threads"
    with reserved_domain(None, environ={}) as domain:
        code, stdout, stderr, took = _run_and_interrupt("gil_held", domain, **{NATIVE_STACKS_VARIABLE: stand_in})
    assert code == 0, (code, stderr)
    found = re.search(r"NATIVE-STACKS-OF (\d+): (\d+) threads", stderr)
    assert found and int(found[2]) > 1, stderr   # rclpy's and Fast DDS's threads beside the main one
    assert stderr.index("Timeout (0:00:03)!") < found.start(), stderr   # after the Python stacks
    assert TEARDOWN_TIMEOUT_S + NATIVE_STACKS_S <= took < 15.0, took
    if not _gdb_attaches_to_its_parent():
        print("\nno gdb here that may attach to its parent process: its backtrace not checked")
        return
    with reserved_domain(None, environ={}) as domain:
        code, stdout, stderr, took = _run_and_interrupt("gil_held", domain)
    assert code == 0, (code, stderr)
    # gdb's backtrace of the main thread names the C call it hangs in (libc's sleep, called with the GIL held)
    assert re.search(r"Thread 1 .*\n(#\d+ .*\n)*#\d+ .*sleep", stderr), stderr[-4000:]
    assert took < 15.0, took
