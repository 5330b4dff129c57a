"""The process a node runs in: rclpy init, the executor, spinning until shutdown, clean exit (every ``main()``).

The rclpy side of it; what the process asks of the kernel is :mod:`vsc_ros.runtime` (scheduling, timer slack,
the bounded teardown), applied here to a node's process. Also the steady clock its watchdogs use.
"""

from __future__ import annotations

import os
import sys
import time

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from vsc_ros.ros.params import refuse_unknown_parameters
from vsc_ros.runtime.process import process_threads, tight_timer_slack
from vsc_ros.runtime.scheduling import apply_scheduling, check_cpu_affinity, delivery_threads, resolve_priority
from vsc_ros.runtime.teardown import bounded_teardown


def node_scheduling(node: Node, own: dict, role: str) -> dict:
    """A loop node's scheduling parameters (``thread_priority``, ``cpu_affinity``, ``lock_memory``:
    :func:`vsc_ros.runtime.scheduling.apply_scheduling`) in a realtime run (``own["mode"]``; lockstep: none),
    ``thread_priority`` -1 as ``role``'s default (:func:`~vsc_ros.runtime.scheduling.resolve_priority`). Called
    from the thread that spins the executor (the loop's: the main thread), for that thread and the middleware's
    threads that deliver its messages (:func:`~vsc_ros.runtime.scheduling.delivery_threads`): rclpy's and the
    middleware's other threads, started before or later, stay at normal scheduling. In a composed
    process the last node's settings win. A CPU this process may not run on is refused (SystemExit, one line); a
    refusal by the kernel (no permission) is one warning, and the node runs on with normal scheduling. Returns
    what was applied (the shutdown report's ``scheduling``).
    """
    name = node.get_name()
    try:   # a wrong value is wrong in either mode
        check_cpu_affinity(own.get("cpu_affinity", -1))
    except ValueError as error:
        raise SystemExit(f"{name}: {error}") from None
    if own.get("mode") != "realtime":
        return apply_scheduling({})[0]
    options = {**own, "thread_priority": resolve_priority(own.get("thread_priority", 0), role)}
    # the loop's thread (this one) and the middleware's threads that deliver its messages (they wake it)
    applied, warnings = apply_scheduling(options, (0, *delivery_threads()))
    for warning in warnings:
        node.get_logger().warning(f"{name}: {warning}")
    return applied


def schedule_late_delivery_threads(node: Node, applied: dict) -> list[int]:
    """The priority and CPU :func:`node_scheduling` (or :func:`taker_scheduling`) applied (``applied``, its return)
    for the middleware's delivery threads started since, where the graph is up (the plant at its loop's start, the
    controller at ``run_info``, the recorder once ready). Why: Fast DDS can open a receive thread after the node's
    constructor; a fresh-clone rehearsal found the plant's ``dds.udp.<port>`` at normal scheduling in its loop.
    Returns the thread ids moved (a refusal: one warning); their CPU too where the loop's is pinned."""
    priority, cpu = applied.get("thread_priority", 0), applied.get("cpu_affinity", -1)
    if priority <= 0 and cpu < 0:
        return []
    late = []
    for tid in delivery_threads():
        try:
            if (priority > 0 and os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK != os.SCHED_FIFO
                    or cpu >= 0 and os.sched_getaffinity(tid) != {cpu}):
                late.append(tid)
        except OSError:   # the thread ended meanwhile
            pass
    if late:
        _, warnings = apply_scheduling({"thread_priority": priority, "cpu_affinity": cpu}, late)
        for warning in warnings:
            node.get_logger().warning(f"{node.get_name()}: {warning}")
    return late


def taker_scheduling(node: Node, priority: int, role: str = "recorder") -> dict:
    """A background node's ``thread_priority`` (the recorder's: -1 its default,
    :data:`~vsc_ros.runtime.scheduling.DEFAULT_THREAD_PRIORITY`) for the calling thread (the one that takes its
    messages) and the middleware's that deliver them; its other threads (the bag writer's) keep their niceness.
    A refusal is one warning. Returns what was applied."""
    applied, warnings = apply_scheduling({"thread_priority": resolve_priority(priority, role)},
                                         (0, *delivery_threads()))
    for warning in warnings:
        node.get_logger().warning(f"{node.get_name()}: {warning}")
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
    threads = process_threads()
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


def until_shutdown(node, callback):
    """``callback`` of a timer or subscription of ``node``, ended quietly once the process shuts down.

    rclpy's SIGINT/SIGTERM handler shuts the context down from its own thread, while the executor may be running
    a callback it had dispatched: that callback's publish then raises RCLError ("publisher's context is
    invalid"), which the EventsExecutor logs as FATAL with a traceback on a clean Ctrl-C (seen in 1 of 3
    `ros2 launch ... mode:=realtime` runs here: the recorder's take timer). An error while the context is still
    valid is raised as before. Every timer of the nodes is made by :func:`create_timer`, which applies this.
    """
    def guarded(*args):
        try:
            return callback(*args)
        except Exception:
            if not shutting_down(node):
                raise
            return None
    return guarded


def shutting_down(node) -> bool:
    """Whether an error just caught in ``node``'s callback or thread comes from the process's shutdown: its
    context is no longer valid (a publish then raises RCLError or InvalidHandle). Otherwise it is a real error."""
    return not node.context.ok()


def create_timer(node, period_s: float, callback, **kwargs):
    """``node.create_timer`` with the callback :func:`until_shutdown` guards (the same timer object)."""
    return node.create_timer(period_s, until_shutdown(node, callback), **kwargs)


def spin_until_shutdown(executor, context=None, timeout_s: float = 0.1) -> None:
    """``spin_once`` until the context shuts down (SIGINT/SIGTERM, or a node's request)."""
    context = context or rclpy.get_default_context()
    while context.ok():
        executor.spin_once(timeout_sec=timeout_s)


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
    tight_timer_slack()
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
