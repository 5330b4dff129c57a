"""``plant_sim``'s safe stop: what the plant applies over a period without a fresh command (realtime), per
``on_command_timeout``: the last command until ``command_timeout``, then zero effort (``zero``), the last
command still (``hold``), or the brakes (``brake``, after ``brake_timeout_periods``), and the brakes' log.

A mixin of :class:`vsc_ros.ros.nodes.plant_sim.PlantSim`: the per-period path (its ``tick``) calls these as the
node's own methods on the node's own state (the latest command and when it came, the periods missed in a row).
"""
from __future__ import annotations

import time

import numpy as np

from vsc_ros.ros import protocol


class PlantSafeStop:
    """The command-timeout actions of the plant node that inherits it."""

    def reset_safe_stop(self) -> None:
        """The safe stop's state and counts, as at the start of a run."""
        self.failsafe_for = None   # the latest_command_wall of the outage whose fail-safe was announced
        self.zeroed_samples = 0
        self.braked = False
        self.brakes = {"engaged": 0, "samples": 0, "max_torque": np.zeros(self.n), "events": []}
        self.zeroed_before_first_command = 0   # of those, before any command came (the start of a run)

    def on_missing_command(self, timeout: float):
        """The effort of a period that got no fresh command (realtime), per ``on_command_timeout``:
        the last command until the timeout, then zero effort (``zero``), the last command still (``hold``),
        or the brakes (``brake``; returns None: no motor effort) once ``brake_timeout_periods`` periods went by
        without a fresh command *and* without any command: a controller whose answers come but late (each a
        period or two after its state, on a loaded machine) still drives the arm with its latest command; braking
        on lateness alone engaged the brakes in every hot-standby run and spoilt the tracking
        (docs/measurements/README.md, "Incidents behind the code"). Once engaged, only a fresh command releases them."""
        if self.brake_due():
            if not self.braked:
                self.engage_brakes()
            return None
        effort = self.latest_command
        expired = self.latest_command_wall is None or time.monotonic() - self.latest_command_wall > timeout
        if expired and self.latest_command_wall is not None and self.failsafe_for != self.latest_command_wall:
            self.mark_failsafe(self.on_command_timeout)   # once per outage (a command after it starts another)
        if self.on_command_timeout == "zero" and expired:
            effort = np.zeros(self.n)  # ros2_control convention: stop when commands stop
            self.zeroed_samples += 1
            self.zeroed_before_first_command += self.latest_command_wall is None
        return effort

    def mark_failsafe(self, action: str) -> None:
        """Tell the bring-up that the plant has entered its fail-safe action (after a controller's death it
        waits for this, not a fixed time: the plant's own loop can stall for seconds after a SIGKILL)."""
        self.failsafe_for = self.latest_command_wall
        # the ERROR status at once, not up to a second later: the bring-up may end the run on the line below
        self.diagnostics.publish()
        if self.progress:
            protocol.write_failsafe(action, self.integrator.time)

    def brake_due(self, periods_before_now: int = 0) -> bool:
        """``brake``: whether the period ``periods_before_now`` periods before the current one is braked: after
        ``brake_timeout_periods`` periods without a fresh command, as long without any command by then (a plant
        loop that stalled took none in meanwhile), or already braked (only a fresh command releases)."""
        if self.on_command_timeout != "brake" or self.missed_in_a_row < self.brake_timeout_periods:
            return False
        if self.braked or self.latest_command_wall is None:
            return True
        period = self.period_ns / 1e9
        silence = time.monotonic() - self.latest_command_wall - periods_before_now * period
        return silence >= self.brake_timeout_periods * period

    def engage_brakes(self) -> None:
        self.braked = True
        self.brakes["engaged"] += 1
        self.brakes["events"].append({"engaged_at_s": round(self.integrator.time, 6),
                                      "position": self.integrator.q.tolist()})
        self.loop_log.warning(f"no command for {self.brake_timeout_periods} periods: brakes engaged at "
                              f"t = {self.integrator.time:.3f} s")
        self.mark_failsafe("brake")

    def release_brakes(self) -> None:
        """A fresh command came: the joints are free again, from the held position at rest."""
        self.braked = False
        event = self.brakes["events"][-1]
        event["released_at_s"] = round(self.integrator.time, 6)
        event["moved_while_braked_rad"] = float(np.max(np.abs(self.integrator.q - np.asarray(event["position"]))))
        self.loop_log.info(f"fresh command: brakes released at t = {self.integrator.time:.3f} s")

    def apply_braked(self, stamp_ns: int, _effort=None) -> tuple:
        """One period braked: no motor effort; the torque the brakes hold is counted (max per joint)."""
        record = (stamp_ns, self.integrator.q, self.integrator.q_dot, np.zeros(self.n))
        brake_torque = self.integrator.advance_braked()
        self.brakes["samples"] += 1
        self.brakes["max_torque"] = np.maximum(self.brakes["max_torque"], np.abs(brake_torque))
        self.last_applied = np.zeros(self.n)
        self.last_applied_stamp = stamp_ns
        self.arbiter.history.append(self.last_applied)
        return record

    def brake_report(self) -> dict:
        """How often the brakes engaged, how many periods they held, the largest torque they took, and per
        engagement when, until when and how far the arm moved while braked (0 by construction)."""
        if self.braked:   # still braked at the end of the run
            self.brakes["events"][-1]["released_at_s"] = None
        return {"engaged": self.brakes["engaged"], "braked_samples": self.brakes["samples"],
                "max_brake_torque_nm": self.brakes["max_torque"].tolist(), "events": self.brakes["events"]}
