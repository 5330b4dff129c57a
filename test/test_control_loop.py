"""The one-thread control loop (core/control_loop): lockstep equals ``simulate`` (a separate code path),
switches are bumpless and land on the new law, the deadline schedule keeps to its grid."""
import numpy as np
import pytest

from vsc_ros import scenarios
from vsc_ros.analysis.metrics import result_metrics
from vsc_ros.core.control_loop import DeadlineSchedule, run_lockstep


def _simulated(params):
    return scenarios.run_simulation(scenarios.build(params))


@pytest.mark.parametrize("name,duration,extra", [("tvsc_two_link", 3.0, []), ("ivsc_puma560", 1.0, []),
                                                ("computed_torque_two_link", 1.0, []),
                                                ("tvsc_two_link_urdf", 0.5, ["plant.engine=mujoco"])])
def test_lockstep_equals_simulate(name, duration, extra):
    params = scenarios.apply_overrides(scenarios.load(name), [f"duration={duration}", *extra])
    expected = _simulated(params)
    loop = scenarios.build_control_loop(params)
    got = run_lockstep(loop, scenarios.sample_count(params))
    for field in ("t", "q", "q_dot", "q_ref", "effort", "commanded_effort"):
        a, b = getattr(got, field), getattr(expected, field)
        assert a.shape == b.shape, field
        assert np.max(np.abs(a - b)) <= 1e-9 * max(1.0, np.max(np.abs(b))), field
    for mine, theirs in zip(result_metrics(got), result_metrics(expected)):
        for key, value in theirs.items():
            if isinstance(value, float):
                assert mine[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
            else:
                assert mine[key] == value, key


def _switched(name, to, at_s, duration):
    params = scenarios.apply_overrides(scenarios.load(name), [f"duration={duration}"])
    loop = scenarios.build_control_loop(params, [params["controller"], to])
    k_s = int(round(at_s / params["control_period"]))
    result = run_lockstep(loop, scenarios.sample_count(params), switch_at={k_s: to})
    return params, loop, result, k_s


@pytest.mark.parametrize("name,to,final_tolerance", [("tvsc_two_link", "model_smc", 0.01),
                                                     ("ivsc_puma560", "computed_torque", 0.01)])
def test_switch_is_bumpless_and_lands_on_the_new_law(name, to, final_tolerance):
    params, loop, result, k_s = _switched(name, to, 1.5, 3.0 if name.startswith("tvsc") else 2.0)
    (record,) = loop.switches
    assert (record.from_controller, record.to_controller) == (params["controller"], to)
    assert record.t == pytest.approx(1.5)
    u = result.commanded_effort
    before = np.abs(np.diff(u[k_s - 100:k_s], axis=0)).max(axis=0)   # the 100 ms before the switch
    step = np.abs(u[k_s] - u[k_s - 1])
    assert np.all(step <= before), (step, before)
    assert np.allclose(record.effort_before, u[k_s - 1]) and np.allclose(record.effort_after, u[k_s])
    final = np.abs(result.q - result.q_ref)[-100:].max(axis=0)
    assert np.all(final <= final_tolerance), final
    # once the offset has faded the command is the new law itself: an independent instance of it, fed
    # the same states from the switch on (and the old one's velocity history), gives the same effort
    independent = scenarios.build_controller(scenarios.controller_params(params, to),
                                             scenarios.build_arm(params, nominal=True))
    independent.reset()
    ref = scenarios.build_reference(params, result.q.shape[1])
    if getattr(independent, "velocity", None) is not None and independent.velocity.source == "difference":
        independent.velocity.restore({"previous_q": result.q[k_s - 1]})
    for k in range(k_s, len(result.t)):
        own = independent.update(result.q[k], result.q_dot[k], *ref(result.t[k])).effort
    assert np.allclose(own, u[-1], rtol=1e-9, atol=1e-9)


def test_switch_back_and_forth_and_unknown_controller():
    params = scenarios.apply_overrides(scenarios.load("tvsc_two_link"), ["duration=1.0"])
    loop = scenarios.build_control_loop(params, ["tvsc", "model_smc"])
    with pytest.raises(ValueError, match="not loaded"):
        loop.switch("ivsc")
    run_lockstep(loop, 1000, switch_at={300: "model_smc", 600: "tvsc"})
    assert [(s.from_controller, s.to_controller) for s in loop.switches] == [("tvsc", "model_smc"),
                                                                            ("model_smc", "tvsc")]
    assert [round(s.t, 6) for s in loop.switches] == [0.3, 0.6]


def test_controller_params_takes_a_missing_law_from_the_arms_scenario():
    params = scenarios.load("ivsc_puma560")
    merged = scenarios.controller_params(params, "computed_torque")
    shipped = scenarios.load("computed_torque_puma560")
    assert merged["computed_torque.kp"] == shipped["computed_torque.kp"]
    assert merged["ivsc.pole_real"] == params["ivsc.pole_real"] and merged["controller"] == "computed_torque"
    # no donor scenario on this arm: a law whose every parameter has a default is built from its defaults; one
    # with a parameter that has none (sliding_mode.c: per joint, no universal value) is refused, naming it
    own_arm = scenarios.load("computed_torque_two_link") | {"arm": "urdf", "urdf_file": "two_link.urdf"}
    defaults = scenarios.controller_params(own_arm, "ivsc")
    assert not any(name.startswith("ivsc.") for name in defaults)
    law = scenarios.build_controller(defaults, scenarios.build_arm(defaults, nominal=True))
    assert law.position_gain.tolist() == [-500.0, -500.0]   # paper 003 (31a), the spec's default
    with pytest.raises(scenarios.ScenarioError, match="no scenario model_smc_urdf .*sliding_mode.c"):
        scenarios.controller_params(own_arm, "model_smc")


class _FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.now += seconds + 1e-5   # every wake-up 10 us late


def test_deadline_schedule_keeps_the_grid_and_skips_after_an_overrun():
    clock = _FakeClock()
    schedule = DeadlineSchedule(1e-3, start=100.0, clock=clock, sleep=clock.sleep)
    lateness, advanced = schedule.wait()
    assert advanced == 1 and lateness == 0.0   # deadline 0 is now
    lateness, advanced = schedule.wait()
    assert advanced == 1 and lateness == pytest.approx(1e-5)
    clock.now += 3.5e-3   # a 3.5 ms overrun (now 4.51 ms): deadlines 2 and 3 are more than a period gone,
    lateness, advanced = schedule.wait()   # 4 is due since 0.51 ms: it runs at once, 3 periods on
    assert advanced == 3 and schedule.index == 4 and lateness == pytest.approx(0.51e-3)
    lateness, advanced = schedule.wait()   # and the grid goes on from there
    assert advanced == 1 and schedule.index == 5 and lateness == pytest.approx(1e-5)


def test_held_periods_give_the_controller_the_elapsed_time():
    """After two periods without an update the backward difference spans 3 Ts, not Ts: its velocity equals
    the one of an undisturbed controller fed the same two states with elapsed = 3 Ts."""
    params = scenarios.apply_overrides(scenarios.load("tvsc_two_link"), ["duration=1.0"])
    loop = scenarios.build_control_loop(params)
    for _ in range(100):
        last = loop.update()
    q_before = last.q   # the last sampled state (t_99): the backward difference's previous sample
    loop.hold_period()
    loop.hold_period()
    period = loop.update()
    ts = params["control_period"]
    expected = (period.q - q_before) / (3 * ts)
    # TVSC's error_rate = q_dot - q_ref_dot (paper 000, sigma = c e + e_dot)
    assert np.allclose(period.signals["error_rate"] + period.reference[1], expected, rtol=1e-12, atol=1e-12)
    assert loop.k == 103 and period.t == pytest.approx(102 * ts)


def test_hold_position_keeps_the_arm_where_it_was_and_resume_returns_to_the_reference():
    """Deactivate's rule: the arm, moving at up to 2 rad/s when held, stops and comes back to the position of
    that moment (under gravity), and after resume it follows the reference again."""
    params = scenarios.apply_overrides(scenarios.load("tvsc_two_link"), ["duration=3.0"])
    loop = scenarios.build_control_loop(params)
    for _ in range(1000):
        loop.update()
    held = loop.hardware.read()[1].copy()
    loop.hold_position()
    assert loop.holding
    periods = [loop.update() for _ in range(1000)]
    deviation = np.abs(np.array([p.q for p in periods]) - held).max(axis=1)
    assert deviation.max() < 0.1                       # it stops within a few degrees of where it was held
    assert deviation[-1] < 0.01 and deviation[-1] < 0.3 * deviation.max()   # ... and returns there
    assert np.abs(periods[-1].q_dot).max() < 0.05      # at rest
    reference_now = loop.reference(loop.hardware.read()[0])[0]
    assert np.abs(reference_now - held).max() > 0.05   # the reference went on: holding is not tracking
    loop.resume()
    last = [loop.update() for _ in range(1500)][-1]
    assert np.abs(last.q - last.reference[0]).max() <= 0.01
