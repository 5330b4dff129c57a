"""A realtime run's scheduling, as ``vsc-ros run`` and ``ros2 launch`` start it: one check that the machine grants
SCHED_FIFO (one warning line if not, and the nodes told to run at normal priority, so that they do not each warn
again), and the launch arguments that set or turn off each loop node's priority, CPU and locked memory.

The priorities themselves are :data:`vsc_ros.runtime.scheduling.DEFAULT_THREAD_PRIORITY` (the nodes'
``thread_priority`` -1); here only what a run passes on top.
"""
from __future__ import annotations

from typing import Callable

from vsc_ros.runtime.scheduling import (AUTO_PRIORITY, DEFAULT_THREAD_PRIORITY, check_cpu_affinity, fifo_refusal,
                                       resolve_priority)

#: the loop nodes whose priority a run sets (the manager's is the manager's parameter)
LOOP_ROLES = ("plant", "controller")
#: launch argument -> (role, node parameter)
LAUNCH_ARGUMENTS = {"plant_priority": ("plant", "thread_priority"),
                    "controller_priority": ("controller", "thread_priority")}
#: launch argument -> role whose ``cpu_affinity`` it sets: ``auto`` (default: each loop node on a CPU of its own,
#: :func:`vsc_ros.runtime.scheduling.default_cpu_affinity`), -1 (any CPU) or a CPU
AFFINITY_ARGUMENTS = {"plant_cpu": "plant", "controller_cpu": "controller"}
AUTO_AFFINITY = "auto"


def granted_scheduling(mode: str, scheduling: dict | None, manager: dict | None,
                       warn: Callable[[str], None] | None) -> tuple[dict | None, dict | None]:
    """(``scheduling``, ``manager``) of :func:`vsc_ros.orchestration.plan.node_parameters` as the machine allows:
    unchanged unless a realtime run would ask for SCHED_FIFO (a priority -1 or above 0) that this machine
    refuses (:func:`~vsc_ros.runtime.scheduling.fifo_refusal`); then ``warn`` hears the one line of what is
    missing and how to grant it, and the plant, the controller (or the manager's loop) get ``thread_priority``
    0, normal scheduling, the run going on."""
    if mode != "realtime":
        return scheduling, manager
    if manager is not None:
        wanted = resolve_priority(manager.get("thread_priority", AUTO_PRIORITY), "manager")
    else:
        wanted = max(resolve_priority((scheduling or {}).get(role, {}).get("thread_priority", AUTO_PRIORITY), role)
                     for role in LOOP_ROLES)
    refusal = fifo_refusal(wanted) if wanted > 0 else None
    if refusal is None:
        return scheduling, manager
    if warn is not None:
        warn(refusal)
    if manager is not None:
        return scheduling, {**manager, "thread_priority": 0}
    scheduling = {role: dict(values) for role, values in (scheduling or {}).items()}
    for role in LOOP_ROLES:
        scheduling.setdefault(role, {})["thread_priority"] = 0
    return scheduling, manager


def launch_arguments() -> list:
    """``plant_priority``, ``controller_priority`` (-1 default, 0 off, 1-99), ``plant_cpu``, ``controller_cpu``
    (auto | -1 | CPU), ``lock_memory`` (true | false) and ``cpu_dma_latency`` (us; -1 off)."""
    from launch.actions import DeclareLaunchArgument

    priority = ("mode:=realtime: SCHED_FIFO priority of the {role}'s loop thread (its thread_priority): -1: "
                "its default, {default}; 0: normal scheduling; 1-99")
    return [*(DeclareLaunchArgument(name, default_value=str(AUTO_PRIORITY),
                                    description=priority.format(role=role, default=DEFAULT_THREAD_PRIORITY[role]))
              for name, (role, _) in LAUNCH_ARGUMENTS.items()),
            *(DeclareLaunchArgument(name, default_value=AUTO_AFFINITY,
                                    description=f"mode:=realtime: the CPU the {role}'s loop threads are pinned to "
                                                f"(its cpu_affinity): auto: the plant and the controller each on a "
                                                f"CPU of its own, the last two this machine gives; -1: any CPU")
              for name, role in AFFINITY_ARGUMENTS.items()),
            DeclareLaunchArgument("lock_memory", default_value="true", choices=["true", "false"],
                                  description="mode:=realtime: mlockall in the plant and the controller"),
            DeclareLaunchArgument("cpu_dma_latency", default_value="0",
                                  description="mode:=realtime: the idle CPUs' longest wake-up (us) the plant and the "
                                              "controller hold while they run (their cpu_dma_latency); -1: the "
                                              "machine's own")]


def launch_scheduling(values: dict[str, str], mode: str) -> dict:
    """The ``scheduling`` the launch arguments ``values`` (argument -> text) ask for; ValueError (one line) for a
    priority that is not an integer in -1..99. A refused SCHED_FIFO: :func:`granted_scheduling`, the warning on
    stderr."""
    import sys

    scheduling: dict[str, dict] = {role: {} for role in LOOP_ROLES}
    for name, (role, key) in LAUNCH_ARGUMENTS.items():
        text = values.get(name, str(AUTO_PRIORITY)).strip()
        if not text.lstrip("-").isdigit() or not AUTO_PRIORITY <= int(text) <= 99:
            raise ValueError(f"{name}:={text!r}: give an integer, -1 (default), 0 (normal scheduling) or 1-99")
        scheduling[role][key] = int(text)
    for name, role in AFFINITY_ARGUMENTS.items():
        text = values.get(name, AUTO_AFFINITY).strip()
        if text == AUTO_AFFINITY:
            continue   # plan.node_parameters gives the default
        if not text.lstrip("-").isdigit():
            raise ValueError(f"{name}:={text!r}: give auto, -1 (any CPU) or a CPU number")
        try:
            check_cpu_affinity(int(text))
        except ValueError as error:
            raise ValueError(f"{name}:={text}: {error}") from None
        scheduling[role]["cpu_affinity"] = int(text)
    latency = values.get("cpu_dma_latency", "0").strip()
    if not latency.lstrip("-").isdigit() or int(latency) < -1:
        raise ValueError(f"cpu_dma_latency:={latency!r}: give -1 (the machine's own) or microseconds >= 0")
    for role in LOOP_ROLES:
        scheduling[role]["lock_memory"] = values.get("lock_memory", "true") == "true"
        scheduling[role]["cpu_dma_latency"] = int(latency)
    scheduling, _ = granted_scheduling(mode, scheduling, None,
                                       lambda text: print(f"vsc_ros launch: warning: {text}", file=sys.stderr,
                                                          flush=True))
    return scheduling
