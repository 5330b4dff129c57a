"""What a controller node reports: its ``/diagnostics`` status and the fields of its shutdown report.

Read from the counters of :class:`vsc_ros.ros.nodes.controller_node.ControllerNode` (and of its reference buffer
and standby role), so the node itself stays its set-up and the path state -> step -> publish.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticStatus


def controller_diagnostics(node):
    """(level, message, values) of the node's ``/diagnostics`` status."""
    elapsed = time.monotonic() - node.started_wall
    grown = node.diagnostics.new_since_last
    nonfinite = grown("nonfinite_efforts", node.nonfinite_efforts)
    rejected = grown("rejected", node.rejects.total)
    # states before any reference came are the start of a run (none_yet: counted, not a fault); states before the
    # reference's start or past its end are a reference that does not span the run
    missed = grown("uncovered", node.reference.uncovered["before_start"] + node.reference.uncovered["after_end"])
    level, message = DiagnosticStatus.OK, "running"
    # what happened in the last second first, then the standing condition (a stale input)
    if nonfinite:
        level, message = DiagnosticStatus.ERROR, f"{nonfinite} non-finite efforts in the last second (sent zero)"
    elif rejected:
        level, message = DiagnosticStatus.WARN, f"{rejected} rejected messages in the last second"
    elif missed:
        level, message = DiagnosticStatus.WARN, f"{missed} states the reference did not cover in the last second"
    elif node.stale:
        # no joint_states within the stale limit: the plant stopped (the end of a run) or the link broke
        level, message = DiagnosticStatus.STALE, "stale joint_states: not commanding the law's effort"
    return level, message, {
        "controller": node.params["controller"], "mode": node.mode,
        "rate_hz": node.compute.count / elapsed if elapsed > 0 else 0.0,
        "steps": node.compute.count, "compute_time": node.compute.summary(),
        "step_time": node.step_time.summary(), "reference_not_covering": dict(node.reference.uncovered),
        "reference_span_s": node.reference.span(),
        "rejected_total": node.rejects.total, "rejected": dict(node.rejects.counts),
        "stale_events": node.stale_events, "nonfinite_efforts": node.nonfinite_efforts,
        **({} if node.standby is None else node.standby.diagnostics()),
        # TVSC: look-ups outside the table grid, clamped to its edge (a grid that does not span the arm's motion)
        "table_clamped_lookups": getattr(getattr(node.controller, "tables", None), "clamped_lookups", 0)}


def controller_report(node) -> dict:
    """The shutdown report's fields beyond the message counts."""
    return {"rejected": dict(node.rejects.counts), "compute_time": node.compute.summary(None),
            "step_time": node.step_time.summary(None), "reference_not_covering": dict(node.reference.uncovered),
            "stale_events": node.stale_events,
            # a run with any fails (vsc_ros.orchestration.bringup): zero was sent instead of the law's effort
            "nonfinite_efforts": node.nonfinite_efforts, "first_nonfinite_s": node.first_nonfinite_s,
            # stale at shutdown: the plant stopped first (the end of the run, no fault)
            "stale_events_recovered": node.stale_events - int(node.stale),
            "stale_action": node.get_parameter("stale_action").value,
            "scheduling": node.scheduling, **({} if node.standby is None else node.standby.report())}
