"""Safe stop (issue 21): when commands stop, the plant can lock the joints instead of letting the arm fall.

ROS-free: a braked period holds the position, zeroes the velocity and reports the torque the brakes take,
checked against the two-link arm's gravity written out by hand (l1 = 0.6 m, m = 2 kg per link, centre of
mass at 0.3 m, g = 9.81; urdf/two_link.urdf through Pinocchio). With ROS: a realtime run whose controller is
killed mid-run, restarted (``--respawn``, brake by default): the bag (read with rosbags) shows the arm held
still from the brakes' engagement to their release, and the run ends on the reference.
"""
from __future__ import annotations

import json
import math
import os
import signal

import numpy as np
import pytest
from test_faults import Run, by_topic, stamp_ns
from vsc_ros.analysis.run_data import load_run
from vsc_ros.core.models import make_arm
from vsc_ros.core.simulation import Disturbance, PlantIntegrator


def _gravity_by_hand(q1: float, q2: float) -> np.ndarray:
    g, m, l1, lc = 9.81, 2.0, 0.6, 0.3
    return np.array([(m * lc + m * l1) * g * math.cos(q1) + m * lc * g * math.cos(q1 + q2),
                     m * lc * g * math.cos(q1 + q2)])


def test_braked_period_holds_the_arm_and_the_brakes_take_gravity_minus_disturbance():
    arm = make_arm("two_link_urdf")
    constant = np.array([1.5, -0.5])
    plant = PlantIntegrator(arm, 1e-3, 1, initial_position=[0.3, 0.5], initial_velocity=[1.0, -2.0],
                            disturbance=Disturbance(constant, np.zeros(2), np.zeros(2)))
    torque = plant.advance_braked()
    np.testing.assert_array_equal(plant.q, [0.3, 0.5])
    np.testing.assert_array_equal(plant.q_dot, [0.0, 0.0])
    np.testing.assert_allclose(torque, _gravity_by_hand(0.3, 0.5) - constant, rtol=1e-12, atol=1e-12)
    assert plant.step_index == 1 and math.isclose(plant.time, 1e-3)
    for _ in range(99):
        plant.advance_braked()
    np.testing.assert_array_equal(plant.q, [0.3, 0.5])
    # released: the arm falls from rest again under zero effort (gravity acts: it moves)
    plant.advance(np.zeros(2))
    assert np.all(np.abs(plant.q_dot) > 0)


@pytest.mark.ros
def test_killed_controller_respawn_brakes_hold_the_arm_until_control_resumes(tmp_path):
    run = Run(tmp_path, "--respawn", "--json", duration=12.0)
    run.wait_for_states(1500)
    os.kill(run.node_pid("tvsc_controller"), signal.SIGKILL)
    code, stdout, stderr = run.finish()
    assert code == 0, stderr
    report = json.loads(stdout)
    brakes = report["plant"]["brakes"]
    print(f"\nbrakes: {brakes}\nmetrics: {report['joints']}")
    assert report["plant"]["on_command_timeout"] == "brake"
    assert brakes["engaged"] >= 1 and brakes["braked_samples"] > 100, (   # a restart takes > 0.1 s
        brakes, report["faults"], report["plant"], report["timing"])
    # the outage of the kill is the longest braking (a loaded machine can stall a controller for 20 periods too)
    event = max(brakes["events"], key=lambda e: (e["released_at_s"] or 1e9) - e["engaged_at_s"])
    assert event["released_at_s"] is not None and event["released_at_s"] > event["engaged_at_s"]
    # the bag, read independently: every state stamped while braked sits at the engagement position
    states = [m for _, m in by_topic(run.bag, "/joint_states")["/joint_states"]]
    t0 = stamp_ns(states[0])
    held = [m for m in states if event["engaged_at_s"] + 1e-3 <= (stamp_ns(m) - t0) / 1e9 <= event["released_at_s"]]
    # how many states the plant published while braked is its loop's timing: a period it skips (overrun) has no
    # state, and the restarting process starves it (96 states in 2,530 braked periods once, CI rehearsal
    # 2026-12-20); at least 20, so that the holding below is checked on something
    assert len(held) >= 20, (len(held), report["timing"])
    position = np.array(event["position"])
    moved = max(float(np.max(np.abs(np.array(m.position) - position))) for m in held)
    assert moved < 0.01, f"the arm moved {moved} rad while braked"
    assert all(max(abs(v) for v in m.velocity) == 0.0 for m in held)
    # ... and no zero-effort fall before it: at most brake_timeout_periods (50) periods without a command
    assert report["plant"]["zero_effort_samples"] == report["plant"][
        "zero_effort_before_first_command"]
    # control resumed from the held state: the error shrinks after the release (how far it gets by the end
    # depends on how long the restart took on this machine: `vsc-ros bench faults` measures that)
    run_data = load_run(run.bag)
    error = np.max(np.abs(run_data.q - run_data.q_ref), axis=1)
    at_release = float(error[np.searchsorted(run_data.t, event["released_at_s"])])
    final = max(j["final_abs_error_rad"] for j in report["joints"])
    assert final < 0.5 * at_release, (final, at_release, report["joints"], report["timing"])


def test_both_engines_hold_and_release_the_arm_alike():
    """MuJoCo's state is held too: after 50 braked periods and 100 free ones both engines are where the
    other one is (rk4 and MuJoCo agree to integrator precision on this arm, test_mujoco_plant)."""
    from vsc_ros.core.simulation import make_integrator

    plants = [make_integrator(make_arm("two_link_urdf"), engine, control_period=1e-3,
                              initial_position=[0.3, 0.5], initial_velocity=[1.0, -2.0])
              for engine in ("rk4", "mujoco")]
    for plant in plants:
        for _ in range(50):
            plant.advance_braked()
        np.testing.assert_array_equal(plant.q, [0.3, 0.5])
        for _ in range(100):
            plant.advance(np.zeros(2))
    np.testing.assert_allclose(plants[1].q, plants[0].q, atol=1e-9)
    np.testing.assert_allclose(plants[1].q_dot, plants[0].q_dot, atol=1e-9)
    assert float(np.max(np.abs(plants[0].q - [0.3, 0.5]))) > 1e-3   # it fell after the release
