"""A control-loop process that died mid-run (:meth:`vsc_ros.runtime.loop_process.LoopProcess.death`): the one line
that names it, and the exit status of the process that ran it (``vsc_manager``).

A run whose loop ended early did not finish as asked: never exit 0. ``vsc-ros run`` turns the manager's report
(``loop_death``) into its own one-line error, exit 2 (:mod:`vsc_ros.orchestration.bringup`).
"""
from __future__ import annotations

#: the manager's exit status when its loop process died mid-run (a failed run: ``vsc-ros run`` exits 2 too)
LOOP_DEATH_EXIT = 2


def loop_death_line(death: dict) -> str:
    """One line: the loop process that died (``pid``), how (``signal`` name or ``exit_code``) and at which
    period (``period`` of ``periods``: the periods it completed of the run's)."""
    how = (f"was killed ({death['signal']})" if death.get("signal")
           else f"exited with status {death.get('exit_code')} without its end report")
    return (f"the control-loop process (vsc_ros.runtime.loop_process, pid {death['pid']}) {how} at period "
            f"{death['period']} of {death['periods']}: the run ended early")
