"""A process that ends with its own status soon after its work, even when its teardown hangs in a C call.

OS-facing, no rclpy: a POSIX timer's own thread calls ``_exit`` (no GIL needed), faulthandler dumps the stacks
first. :func:`vsc_ros.ros.runtime.run_nodes` wraps the middleware's teardown in :func:`bounded_teardown`.
"""
from __future__ import annotations

import ctypes
import faulthandler
import os
import shlex
import shutil
import sys
from contextlib import contextmanager

from vsc_ros.runtime.process import LIBC


#: how long the middleware's teardown (executor, nodes, context) may take once the nodes have reported
TEARDOWN_TIMEOUT_S = 3.0
#: from faulthandler's stack dump to the process's exit, when the teardown hangs
TEARDOWN_EXIT_AFTER_DUMP_S = 0.3
#: the time given to the native stacks' command (gdb attaching, every thread's backtrace) before the exit
NATIVE_STACKS_S = 4.0
#: the command that prints every thread's native stack when the teardown hangs ({pid}: this process);
#: unset: gdb where installed; empty: none
NATIVE_STACKS_VARIABLE = "VSC_ROS_NATIVE_STACKS"
_GDB_STACKS = "{gdb} -p {pid} -batch -nx -ex 'info threads' -ex 'thread apply all bt'"
#: <linux/prctl.h>: who may ptrace this process under Yama's ptrace_scope 1 (Ubuntu's default); ANY: any of its user's
_PR_SET_PTRACER, _PR_SET_PTRACER_ANY = 0x59616D61, ctypes.c_ulong(-1)
#: the commands of armed timers, kept for the process's life: a timer that fired reads them on its own thread
_COMMANDS: list = []


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


class _Sigevent(ctypes.Structure):
    """glibc's ``struct sigevent`` (64 bytes on 64-bit Linux), the ``SIGEV_THREAD`` member of its union."""
    _fields_ = [("sigev_value", ctypes.c_void_p), ("sigev_signo", ctypes.c_int), ("sigev_notify", ctypes.c_int),
                ("sigev_notify_function", ctypes.c_void_p), ("sigev_notify_attributes", ctypes.c_void_p),
                ("_pad", ctypes.c_byte * 32)]


def _c_call_timer(function, argument: int | None, after_s: float):
    """A POSIX timer whose expiry calls the C ``function(argument)`` on a thread of its own (``SIGEV_THREAD``):
    it needs no GIL, so it acts in a process whose main thread hangs in a C call that holds it. The timer
    (``timer_delete`` disarms it), or None where the C library has none (then nothing is armed)."""
    try:
        event = _Sigevent(sigev_value=argument or None, sigev_notify=2,   # SIGEV_THREAD: call the function
                          sigev_notify_function=ctypes.cast(function, ctypes.c_void_p).value)
        timer = ctypes.c_void_p()
        if LIBC.timer_create(1, ctypes.byref(event), ctypes.byref(timer)) != 0:   # CLOCK_MONOTONIC
            return None
        whole = int(after_s)
        spec = _Itimerspec(_Timespec(0, 0), _Timespec(whole, int(round((after_s - whole) * 1e9))))
        if LIBC.timer_settime(timer, 0, ctypes.byref(spec), None) != 0:
            LIBC.timer_delete(timer)
            return None
        return timer
    except (OSError, AttributeError):
        return None


def _exit_timer(code: int, after_s: float):
    """``_exit(code)`` after ``after_s`` (:func:`_c_call_timer`)."""
    return _c_call_timer(LIBC._exit, code, after_s)


def native_stacks_command() -> str | None:
    """The shell command that prints this process's native stacks to its stderr (``VSC_ROS_NATIVE_STACKS`` with
    ``{pid}``; unset: gdb's backtrace of every thread where gdb is installed), or None."""
    command = os.environ.get(NATIVE_STACKS_VARIABLE)
    if command is None:
        gdb = shutil.which("gdb")
        command = _GDB_STACKS.format(gdb=shlex.quote(gdb), pid="{pid}") if gdb else ""
    if not command.strip():
        return None
    # the command's own output to our stderr, its diagnostics (gdb's chatter) dropped
    return f"( {command.format(pid=os.getpid())} ) 1>&2 2>/dev/null"


def _let_the_stacks_command_attach() -> None:
    """gdb, run by this process (a descendant), may attach to it under Yama's ptrace_scope 1, which otherwise lets
    a process be traced by its ancestors only: the native stacks would be empty where they are needed most (CI
    machines). For the teardown only (seconds before the exit); what any process of the same user may do under the
    kernel's default ptrace_scope 0 anyway. A kernel without Yama refuses the call (EINVAL): nothing to allow."""
    try:
        LIBC.prctl(_PR_SET_PTRACER, _PR_SET_PTRACER_ANY, 0, 0, 0)
    except (OSError, AttributeError):
        pass


@contextmanager
def bounded_teardown(code: int, timeout_s: float = TEARDOWN_TIMEOUT_S,
                     exit_after_dump_s: float = TEARDOWN_EXIT_AFTER_DUMP_S):
    """The process ends with ``code`` soon after its nodes' reports even if rclpy's teardown hangs.

    Why: in fresh-clone rehearsals a node under ``ros2 launch`` printed its shutdown report on SIGINT and then
    never exited, SIGTERM included, until launch's SIGKILL 15 s later (docs/measurements/README.md, "Incidents
    behind the code"). The one stack caught: the main thread inside rclpy's ``Node.destroy_node``, at
    ``destroy_when_not_in_use()`` of
    the node's handle (rcl/rmw's node teardown), holding the GIL, so no Python thread could run. Cause not
    found. The node's work is done by then (reports printed, the bag closed), so: after ``timeout_s``
    faulthandler dumps every thread's Python stack to stderr (no GIL needed), then the native stacks of every
    thread (:func:`native_stacks_command`, run by libc's ``system`` on a timer's thread: the Python stacks end
    in the C call that hangs, the native ones say on which lock and who holds it; for whoever looks next), and
    ``exit_after_dump_s`` later (plus :data:`NATIVE_STACKS_S` with native stacks) a POSIX timer's own thread
    calls ``_exit(code)``: the node's own status.
    """
    dumping = False
    try:
        faulthandler.dump_traceback_later(timeout_s, exit=False, file=sys.__stderr__)
        dumping = True
    # no stderr (a daemon, an embedding host): the exit alone
    except (AttributeError, OSError, RuntimeError, ValueError):
        pass
    command = native_stacks_command() if dumping else None
    command_buffer = ctypes.create_string_buffer(command.encode()) if command else None
    if command_buffer is not None:
        _COMMANDS.append(command_buffer)
        _let_the_stacks_command_attach()
    stacks_timer = (_c_call_timer(LIBC.system, ctypes.addressof(command_buffer), timeout_s + 0.05)
                    if command_buffer is not None else None)
    timer = _exit_timer(code, timeout_s + exit_after_dump_s + (NATIVE_STACKS_S if stacks_timer else 0.0))
    try:
        yield
    finally:
        for armed in (timer, stacks_timer):
            if armed is not None:
                LIBC.timer_delete(armed)
        if dumping:
            faulthandler.cancel_dump_traceback_later()
