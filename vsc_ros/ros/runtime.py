"""The process a node runs in: rclpy init, the executor, spinning until shutdown, clean exit (every ``main()``).

Also the scheduling knobs of a real-time loop (priority, timer slack) and the steady clock its watchdogs use.
"""

from __future__ import annotations

import ctypes
import faulthandler
import os
import sys
import time
from contextlib import contextmanager

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from vsc_ros.ros.params import refuse_unknown_parameters


#: the C library, for what Python's os module lacks (mlockall, prctl, POSIX timers)
_libc = ctypes.CDLL(None, use_errno=True)
#: the CPUs this process may run on, as it started (a composed node pinning it first does not narrow the check)
_START_AFFINITY = sorted(os.sched_getaffinity(0))


def _process_threads() -> list[int]:
    """The thread ids this process has now (Linux /proc; elsewhere 0, the calling thread)."""
    return [int(tid) for tid in os.listdir("/proc/self/task")] if os.path.isdir("/proc/self/task") else [0]


def apply_realtime_settings(node: Node, own: dict) -> dict:
    """A loop node's scheduling parameters, as ros2_control's controller_manager offers them for its loop:
    ``realtime_priority`` (0 = normal scheduling; 1-99 = SCHED_FIFO at that priority), ``cpu_affinity``
    (-1 = any CPU; else the CPU to pin to) and ``lock_memory`` (mlockall). Applied to every thread the process
    has at that moment (the executor's and the middleware's, which delivers the loop's messages; threads
    started later inherit them); in a composed process the last node's settings win. A CPU this process may
    not run on is refused (SystemExit, one line); a refusal by the kernel (no permission) is one warning, and
    the node runs on with normal scheduling. Returns what was applied (the shutdown report's ``scheduling``).
    """
    name = node.get_name()
    priority, cpu, lock = own.get("realtime_priority", 0), own.get("cpu_affinity", -1), own.get("lock_memory", False)
    allowed = _START_AFFINITY
    if cpu >= 0 and cpu not in allowed:
        raise SystemExit(f"{name}: cpu_affinity {cpu} is not a CPU this process may run on "
                         f"(allowed: {', '.join(map(str, allowed))}; -1 for any)")
    applied = {"realtime_priority": 0, "cpu_affinity": -1, "lock_memory": False}
    threads = _process_threads()
    try:
        if cpu >= 0:
            for tid in threads:
                os.sched_setaffinity(tid, {cpu})
            applied["cpu_affinity"] = cpu
        if priority > 0:
            for tid in threads:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            applied["realtime_priority"] = priority
    except (PermissionError, OSError) as error:
        node.get_logger().warning(f"{name}: realtime scheduling (realtime_priority {priority}, cpu_affinity {cpu}) "
                                  f"not applied: {error}; running with normal scheduling")
    if lock:
        if _libc.mlockall(3) != 0:   # MCL_CURRENT | MCL_FUTURE
            node.get_logger().warning(f"{name}: lock_memory not applied: {os.strerror(ctypes.get_errno())}")
        else:
            applied["lock_memory"] = True
    return applied


def apply_niceness(nodes) -> None:
    """A background node's ``nice`` (recorder, trajectory node) for every thread of its process (the
    executor's, the middleware's, a writer's; threads started later inherit it). Only where the node has the
    process to itself: in a composed process it would slow the loop's node too (one warning there)."""
    wanted = [(node, node.get_parameter("nice").value) for node in nodes if node.has_parameter("nice")]
    wanted = [(node, value) for node, value in wanted if value > 0]
    if not wanted:
        return
    if len(nodes) > 1:
        for node, value in wanted:
            node.get_logger().warning(f"nice {value} not applied: this process holds {len(nodes)} nodes, and "
                                      "the loop's would be slowed with it")
        return
    node, value = wanted[0]
    threads = _process_threads()
    try:
        for tid in threads:   # Linux: a thread's niceness is its own; PRIO_PROCESS with a TID sets that thread's
            os.setpriority(os.PRIO_PROCESS, tid, value)
    except OSError as error:
        node.get_logger().warning(f"nice {value} not applied: {error}")


def steady_clock() -> Clock:
    """Wall-time clock for watchdogs and 1 Hz diagnostics, independent of /clock (sim time)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


#: executors a node process can run on (environment variable ``VSC_ROS_EXECUTOR``; default ``events``)
EXECUTORS = ("events", "single")


def executor_kind() -> str:
    kind = os.environ.get("VSC_ROS_EXECUTOR", "events") or "events"
    if kind not in EXECUTORS:
        raise SystemExit(f"VSC_ROS_EXECUTOR must be one of {EXECUTORS}, got {kind!r}")
    return kind


def make_executor(context=None):
    """The process's executor: rclpy's EventsExecutor (default) or the SingleThreadedExecutor.

    Measured here (rclpy 7.1, two nodes answering each other in one process): EventsExecutor p50 0.038 ms
    per round trip against 0.27 ms. Its ``spin()`` busy-spins on an idle node and does not return after
    shutdown, so nodes never call it: :func:`spin_until_shutdown` loops on ``spin_once(timeout)``.
    """
    if executor_kind() == "events":
        from rclpy.experimental import EventsExecutor

        # it calls faulthandler.enable(), which needs a real stderr (not, say, pytest's capture)
        saved = sys.stderr
        try:
            sys.stderr.fileno()
        except (AttributeError, OSError, ValueError):
            sys.stderr = sys.__stderr__
        try:
            return EventsExecutor(context=context)
        finally:
            sys.stderr = saved
    return rclpy.executors.SingleThreadedExecutor(context=context)


def spin_until_shutdown(executor, context=None, timeout_s: float = 0.1) -> None:
    """``spin_once`` until the context shuts down (SIGINT/SIGTERM, or a node's request)."""
    context = context or rclpy.get_default_context()
    while context.ok():
        executor.spin_once(timeout_sec=timeout_s)


def _tight_timer_slack() -> None:
    """Linux wakes a thread from a timed wait up to its timer slack late (50 us by default); 1 us lets
    a deadline loop's ``spin_once(timeout)`` return on time. Not fatal where prctl is missing."""
    try:
        _libc.prctl(29, 1000, 0, 0, 0)   # PR_SET_TIMERSLACK, ns
    except (OSError, AttributeError):
        pass


def _drain(executor, nodes, seconds: float = 0.3) -> None:
    """The loop is over: no node acts on its own any more (timers cancelled: watchdogs, diagnostics), and
    what is still in flight reaches its subscribers (a recorder in this process or another) before the
    process ends, so every message published is also recorded."""
    for node in nodes:
        if not getattr(node, "records", False):
            for timer in node.timers:
                timer.cancel()
    end = time.monotonic() + seconds
    while rclpy.ok() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)


#: how long the middleware's teardown (executor, nodes, context) may take once the nodes have reported
TEARDOWN_TIMEOUT_S = 3.0
#: from faulthandler's stack dump to the process's exit, when the teardown hangs
TEARDOWN_EXIT_AFTER_DUMP_S = 0.3


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


class _Sigevent(ctypes.Structure):
    """glibc's ``struct sigevent`` (64 bytes on 64-bit Linux), the ``SIGEV_THREAD`` member of its union."""
    _fields_ = [("sigev_value", ctypes.c_void_p), ("sigev_signo", ctypes.c_int), ("sigev_notify", ctypes.c_int),
                ("sigev_notify_function", ctypes.c_void_p), ("sigev_notify_attributes", ctypes.c_void_p),
                ("_pad", ctypes.c_byte * 32)]


def _exit_timer(code: int, after_s: float):
    """A POSIX timer whose expiry calls ``_exit(code)`` on a thread of its own (``SIGEV_THREAD``): it needs no
    GIL, so it ends a process whose main thread hangs in a C call that holds it. The timer (``timer_delete``
    disarms it), or None where the C library has none (then nothing is armed)."""
    try:
        event = _Sigevent(sigev_value=code or None, sigev_notify=2,   # SIGEV_THREAD: call the function
                          sigev_notify_function=ctypes.cast(_libc._exit, ctypes.c_void_p).value)
        timer = ctypes.c_void_p()
        if _libc.timer_create(1, ctypes.byref(event), ctypes.byref(timer)) != 0:   # CLOCK_MONOTONIC
            return None
        whole = int(after_s)
        spec = _Itimerspec(_Timespec(0, 0), _Timespec(whole, int(round((after_s - whole) * 1e9))))
        if _libc.timer_settime(timer, 0, ctypes.byref(spec), None) != 0:
            _libc.timer_delete(timer)
            return None
        return timer
    except (OSError, AttributeError):
        return None


@contextmanager
def bounded_teardown(code: int, timeout_s: float = TEARDOWN_TIMEOUT_S,
                     exit_after_dump_s: float = TEARDOWN_EXIT_AFTER_DUMP_S):
    """The process ends with ``code`` soon after its nodes' reports even if rclpy's teardown hangs.

    Why: in the fresh-clone rehearsals a node under ``ros2 launch`` (an ``ivsc_controller`` 2026-12-20, a
    ``trajectory_publisher`` and a ``tvsc_controller`` 2026-12-24) printed its shutdown report on SIGINT and
    then never exited, SIGTERM included, until launch's SIGKILL 15 s later. The one stack caught
    (2026-12-24): the main thread inside rclpy's ``Node.destroy_node``, at ``destroy_when_not_in_use()`` of
    the node's handle (rcl/rmw's node teardown), holding the GIL, so no Python thread could run. Cause not
    found. The node's work is done by then (reports printed, the bag closed), so: after ``timeout_s``
    faulthandler dumps every thread's stack to stderr (C-level, no GIL needed; for whoever looks next), and
    ``exit_after_dump_s`` later a POSIX timer's own thread calls ``_exit(code)``: the node's own status.
    """
    dumping = False
    try:
        faulthandler.dump_traceback_later(timeout_s, exit=False, file=sys.__stderr__)
        dumping = True
    except (AttributeError, OSError, RuntimeError, ValueError):
        pass   # no stderr (a daemon, an embedding host): the exit alone
    timer = _exit_timer(code, timeout_s + exit_after_dump_s)
    try:
        yield
    finally:
        if timer is not None:
            _libc.timer_delete(timer)
        if dumping:
            faulthandler.cancel_dump_traceback_later()


def run_nodes(node_factories, args=None) -> int:
    """Init, run the nodes on one executor until shutdown or Ctrl-C, clean up: every ``main()``.

    One factory is a node process (``ros2 run vsc_ros plant_sim``); several are a composed process
    (:mod:`vsc_ros.ros.nodes.container`), each still its own ROS node. A node with a ``drive(executor)``
    method (``plant_sim``) owns the loop: the process spins the shared executor inside it and ends when it
    returns; otherwise the process spins until shutdown. SIGINT/SIGTERM end the spin through rclpy's own
    handler (an orderly shutdown of the context) instead of a KeyboardInterrupt that could land between a
    publish and its counter.
    """
    import gc
    import signal

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: None)  # rclpy's handler, installed by init, does the shutdown
    # a thread holding the GIL (the recorder's bag writer) hands it to the loop within 0.5 ms, not 5 ms
    sys.setswitchinterval(5e-4)
    _tight_timer_slack()
    rclpy.init(args=args)
    nodes = []
    code = 0
    executor = None
    try:
        executor = make_executor()
        for factory in node_factories:
            node = factory()
            nodes.append(node)
            refuse_unknown_parameters(node)
            executor.add_node(node)
        apply_niceness(nodes)
        # what start-up made stays: the collector no longer walks it (shorter pauses in the loop)
        gc.freeze()
        drivers = [node for node in nodes if hasattr(node, "drive")]
        if len(drivers) > 1:
            raise SystemExit("one process can hold one loop-driving node (plant_sim), got "
                             + ", ".join(node.get_name() for node in drivers))
        if drivers:
            drivers[0].drive(executor)
            _drain(executor, nodes)
        else:
            spin_until_shutdown(executor)
        code = max((getattr(node, "exit_code", 0) for node in nodes), default=0)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    # NotInitializedException: a node that creates a node of its own (the recorder's inbox) after a SIGINT
    except (rclpy.exceptions.ParameterException, SystemExit, RuntimeError,
            rclpy.exceptions.NotInitializedException) as error:
        code = _exit_code(error)
    finally:
        for node in nodes:
            try:
                node.on_shutdown()
            except Exception as error:  # noqa: BLE001 - still destroy the node
                print(f"{node.get_name()}: shutdown report failed: {error}", file=sys.stderr)
        sys.stdout.flush()
        with bounded_teardown(code):
            if executor is not None:
                executor.shutdown()
            for node in nodes:
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
    return code


def _exit_code(error: BaseException) -> int:
    """The process's exit status for what ended it, its one line on stderr where it has one."""
    if isinstance(error, rclpy.exceptions.ParameterException):   # rclpy's own checks (a wrong type for a range)
        text = " ".join(str(error).split())
        print(f"{os.path.basename(sys.argv[0]).removesuffix('.py')}: parameter error: {text}",
              file=sys.stderr, flush=True)
        return 1
    if isinstance(error, SystemExit):
        if isinstance(error.code, str):
            print(error.code, file=sys.stderr, flush=True)
            return 1
        return error.code or 0
    # rclpy's SIGINT handler shuts the context down from another thread; a spin that creates its wait set
    # just then raises RCLError "the given context is not valid", a Node() NotInitializedException: that is a
    # shutdown too
    if rclpy.ok():
        raise error
    return 0


def run_node(node_factory, args=None) -> int:
    """The ``main()`` of a one-node executable: :func:`run_nodes` with that node."""
    return run_nodes([node_factory], args)
