"""The discrete-time limit of the sampled boundary-layer loop (vsc_ros.studies.design_discrete) against a
simulation of the sampled scalar loop, written here from scratch, and its use in the gain proposal."""
import numpy as np
import pytest

from vsc_ros import scenarios
from vsc_ros.studies import design, design_discrete

TS = 0.001


def _sampled_scalar_loop(lambda_ts, difference_velocity, periods=400, substeps=20, drift=0.0):
    """A double integrator e'' = u / m (m = 2 kg m^2), held torque u = -mu beta sat(sigma / Phi) with mu = 1.5
    (so K = mu / m = 0.75), sigma = c e + e_dot (c = 4), sampled every TS, integrated exactly between samples
    in ``substeps`` pieces; the gain beta is chosen for K beta TS / Phi = ``lambda_ts``. Returns sigma at the
    samples (from the true velocity)."""
    m, mu, c, phi = 2.0, 1.5, 4.0, 0.05
    beta = lambda_ts * phi / ((mu / m) * TS)
    e, v, e_previous = 0.04, 0.0, 0.04
    out = []
    for _ in range(periods):
        v_measured = (e - e_previous) / TS if difference_velocity else v
        sigma_measured = c * e + v_measured
        u = -mu * beta * np.clip(sigma_measured / phi, -1.0, 1.0) + drift
        e_previous = e
        h = TS / substeps
        for _ in range(substeps):
            e += v * h + 0.5 * (u / m) * h * h
            v += (u / m) * h
        out.append(c * e + v)
    return np.array(out)


@pytest.mark.parametrize("difference_velocity", [False, True])
def test_the_sampled_loop_holds_below_the_limit_and_chatters_above(difference_velocity):
    for lambda_ts in (0.5, 1.0, 1.6, 1.9):      # below 2: sigma decays into the layer and stays
        sigma = _sampled_scalar_loop(lambda_ts, difference_velocity)
        assert np.max(np.abs(sigma[-50:])) < 1e-3, lambda_ts
        assert design_discrete.verdict([lambda_ts])[0] != "cannot hold"
    for lambda_ts in (2.05, 2.2, 3.0, 5.0):    # above 2: sigma leaves the layer (Phi = 0.05) and never settles
        sigma = _sampled_scalar_loop(lambda_ts, difference_velocity)
        tail = sigma[-50:]
        assert np.max(np.abs(tail)) > 0.05, lambda_ts
        if not difference_velocity:              # a sign flip every sample (with differences: a 4-sample cycle)
            assert np.all(np.sign(tail[1:]) != np.sign(tail[:-1])), lambda_ts
        assert design_discrete.verdict([lambda_ts]) == ["cannot hold"]


def test_layer_for_is_the_hand_computation():
    # K = 0.75, beta = 200, Ts = 1 ms: lambda Ts = 1 at Phi = 0.75 * 200 * 0.001 = 0.15, the limit at 0.075
    assert design_discrete.layer_for([0.75], [200.0], TS) == pytest.approx([0.15])
    assert design_discrete.layer_for([0.75], [200.0], TS, design_discrete.STABILITY_LIMIT) == pytest.approx([0.075])
    assert design_discrete.sampled_gain([0.75], [200.0], TS, [0.05]) == pytest.approx([3.0])


def test_the_proposal_widens_a_layer_the_sampled_loop_cannot_hold():
    """The issue's feasible box: the proposed beta2 = 128.2 gives lambda Ts = 2.62 at Phi = 0.05 (it chatters:
    effort TV 2.5e5); the proposal takes the layer for lambda Ts = 1, 2.62 x 0.05 = 0.131, and keeps joint 1's."""
    base = scenarios.load("tvsc_two_link")
    report = design.design(base, ("mass_scale[2]=uniform(1,3)", "gyration_scale[2]=uniform(1,1.03)"), samples=8)
    loop = report["sampled_loop"]
    assert loop["proposed"][1] == pytest.approx(2.62, rel=0.01)
    assert loop["proposed_verdict"] == ["holds", "cannot hold"]
    assert report["layer"]["proposed"] == pytest.approx([0.05, 2.62 * 0.05], rel=0.01)
    assert "cannot hold" in report["layer"]["reason"]
    effort = report["effort"]
    tv_kept = effort["proposed, scenario's layer"][1]["effort_total_variation"]
    tv_widened = effort["proposed"][1]["effort_total_variation"]
    assert tv_kept > 100 * tv_widened        # the chattering the widened layer removes
    kept = design.design(base, ("mass_scale[2]=uniform(1,3)", "gyration_scale[2]=uniform(1,1.03)"), samples=8,
                         keep_layer=True)
    assert kept["layer"] is None
