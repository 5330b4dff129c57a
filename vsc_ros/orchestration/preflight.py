"""What ``vsc-ros run`` refuses before any node process starts, beyond the scenario's own parameters
(``scenarios.build``): options that would otherwise be accepted and then dropped, ignored or refused late.

* ``--switch`` (the manager's ``switch_schedule``): at the run's start, after its end, or two in one period
  (:func:`vsc_ros.core.control_loop.parse_switch_schedule` with the run's period and periods);
* ``--manager --respawn``: the manager is one process (arm, controllers and reference): nothing restarts it;
* a ``cpu_affinity`` of any role that this process may not run on (``os.sched_getaffinity``), in every layout
  (the manager and a composed process included): the node would refuse it only once started.

Each is one ``ValueError`` line; :func:`vsc_ros.orchestration.bringup.run` raises it as a ``ScenarioError`` (exit
2 at the command line).
"""
from __future__ import annotations

from vsc_ros.core.control_loop import parse_switch_schedule
from vsc_ros.runtime.scheduling import check_cpu_affinity


def check_run(params: dict, manager: dict | None, respawn: bool, scheduling: dict | None) -> None:
    """ValueError naming the first option of a run that cannot act as asked (see the module docstring)."""
    if manager is not None and respawn:
        raise ValueError("--respawn restarts a node of the separate graph (a controller, the trajectory node); "
                         "the manager (--manager) is one process and is not restarted: drop one of them")
    if manager:
        period = float(params["control_period"])
        steps = int(round(float(params["duration"]) / period))
        try:
            parse_switch_schedule(manager.get("switch_schedule", ()), period, steps)
        except ValueError as error:
            raise ValueError(f"--switch: {error}") from None
    for role, values in (scheduling or {}).items():
        try:
            check_cpu_affinity(int(values.get("cpu_affinity", -1)))
        except ValueError as error:
            raise ValueError(f"--cpu-affinity {role}: {error}") from None
