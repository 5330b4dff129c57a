"""``bench ros --load N``'s busy loops: they spin, they end with the ``with`` (also on an error), and each ends by
itself at its deadline. Checked from the kernel (/proc: CPU time, state), not from the code under test."""
from __future__ import annotations

import os
import time

import pytest

from vsc_ros.bench.load import busy_loops


def _cpu_s(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")   # utime + stime


def _gone(pid: int) -> bool:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def test_the_busy_loops_spin_and_are_gone_after_the_block_even_on_an_error():
    with pytest.raises(RuntimeError, match="the bench failed"):
        with busy_loops(2, limit_s=60.0) as pids:
            assert len(set(pids)) == 2
            time.sleep(0.3)   # the interpreter's start-up, then spinning
            before = {pid: _cpu_s(pid) for pid in pids}
            time.sleep(0.5)
            for pid in pids:
                # a spinning process gets CPU: more than a tenth of the wall time even on a busy 2-core machine
                assert _cpu_s(pid) - before[pid] > 0.05, pid
            raise RuntimeError("the bench failed")
    assert all(_gone(pid) for pid in pids), pids


def test_a_busy_loop_ends_by_itself_at_its_deadline():
    with busy_loops(1, limit_s=0.5) as pids:
        started = time.monotonic()
        while not _gone(pids[0]) and time.monotonic() - started < 10.0:
            time.sleep(0.05)
        assert _gone(pids[0]) and time.monotonic() - started < 10.0
    with busy_loops(0, limit_s=1.0) as none:
        assert none == []


@pytest.mark.parametrize("bad", ["-1", "two", "65"])
def test_a_bad_load_is_one_line_and_exit_2(bad):
    from helpers import vsc

    result = vsc("bench", "ros", "--load", bad, "--duration", "1", timeout=60)
    assert result.returncode == 2 and result.stdout == "", result
    errors = [line for line in result.stderr.splitlines() if line.startswith("vsc-ros bench: error:")]
    assert len(errors) == 1 and "--load" in errors[0] and "0-64" in errors[0], result.stderr   # after argparse's usage
    assert "Traceback" not in result.stderr


@pytest.mark.ros
def test_ctrl_c_during_a_loaded_bench_leaves_no_busy_loop():
    """SIGINT to ``vsc-ros bench ros --load 2`` while its first entry runs: it ends (130, one line) and its busy
    loops are gone with it."""
    import signal
    import subprocess

    from helpers import VSC, children, clean_env, reap, wait_for

    bench = subprocess.Popen([*VSC, "bench", "ros", "--load", "2", "--realtime-only", "--duration", "2"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=clean_env(),
                             # as a terminal's Ctrl-C finds it (a background job may have inherited SIGINT ignored)
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        def loops():
            return [pid for pid, command in children(bench.pid).items() if "time.monotonic() < end" in command]

        assert wait_for(lambda: len(loops()) == 2, timeout=30), children(bench.pid)
        started = loops()
        import time as clock

        clock.sleep(3.0)   # inside the entry's run, not its start-up
        bench.send_signal(signal.SIGINT)
        _, err = bench.communicate(timeout=60)
    finally:
        reap(bench)
    assert bench.returncode == 130 and "interrupted" in err, err
    assert all(_gone(pid) for pid in started), started
