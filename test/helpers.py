"""What several test modules share: running ``vsc-ros``, the environments its runs and nodes get, child processes.

A plain module (``from helpers import vsc``): conftest.py puts test/ on ``sys.path``.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

#: ``vsc-ros`` as the package's module, run by this interpreter (the checkout on ``PYTHONPATH``)
VSC = [sys.executable, "-m", "vsc_ros"]
#: the console script the install put beside this interpreter (as a user runs it)
VSC_SCRIPT = [str(Path(sys.executable).parent / "vsc-ros")]


def default_sigint() -> None:
    """``preexec_fn`` of a child a test will stop with SIGINT: SIGINT's default action, whatever this process has.

    Why: a process started with SIGINT ignored (a background job of a non-interactive shell, many CI runners)
    hands the ignore on to its children, and Python then keeps SIGINT ignored: the test's SIGINT would do nothing
    (``vsc-ros run`` keeps an ignored SIGINT as every Python program does; it still stops on SIGTERM)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


#: ``subprocess.Popen`` keyword arguments of such a child
SIGINT_DEFAULT = {"preexec_fn": default_sigint}


def reap(process: subprocess.Popen) -> None:
    """A test's child gone for good (a ``finally``): killed if it still runs, then waited for and its pipes
    drained, so no test leaves a process or a zombie behind, whether it passed or failed."""
    if process.poll() is None:
        process.kill()
    process.communicate()


def vsc(*args, timeout: float = 120, env: dict | None = None, cwd=None, command: list[str] = VSC):
    """``vsc-ros ARGS`` in its own process, output captured as text; ``env`` None: this process's environment."""
    return subprocess.run(command + [str(a) for a in args], capture_output=True, text=True, timeout=timeout,
                          env=env, cwd=cwd)


def without_domain_id(**extra: str) -> dict:
    """This process's environment without ROS_DOMAIN_ID (each run then reserves a free domain), plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env.update(extra)
    return env


def clean_env(**extra: str) -> dict:
    """The environment of a user who exported no ROS_DOMAIN_ID (the ROS wheels' prefix as AMENT_PREFIX_PATH)."""
    return without_domain_id(AMENT_PREFIX_PATH=sys.prefix, **extra)


def graph_env(domain: int, **extra: str) -> dict:
    """The environment of a node process on ROS domain ``domain``, discovery on this host only, unbuffered."""
    return clean_env(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1",
                     **extra)


def children(pid: int) -> dict[int, str]:
    """Child processes of ``pid``: pid -> command line."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                found[int(stat.parent.name)] = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue
    return found


def wait_for(predicate, timeout: float = 30.0) -> bool:
    """Whether ``predicate()`` came true within ``timeout`` s (asked every 0.2 s)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.2)
    return False


def assert_one_line_refusal(result, *words) -> str:
    """Bad input's answer: exit 2, one stderr line (no traceback) holding every one of ``words``; the line."""
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]
