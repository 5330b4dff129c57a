"""``vsc-ros bench controllers --arm ur5|panda``: every law's step cost next to the model evaluations it needs,
measured in the same run."""
from __future__ import annotations

import json

import pytest
from helpers import vsc


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_bench_controllers_on_a_real_arm_times_the_model_beside_the_laws(arm):
    result = vsc("bench", "controllers", "--arm", arm, "--samples", "200", "--rounds", "1", "--json", timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["arm"] == arm
    assert set(report["per_step_us"]) == {"tvsc", "model_smc", "ivsc", "computed_torque"}
    model = report["model_us"]
    assert set(model) == {"M(q)", "h+g", "pin.crba", "pin.rnea"} and all(v > 0 for v in model.values())
    # the model-based laws evaluate M(q) and h + g at every step: a step cannot cost less than the bare algorithms
    for law in ("model_smc", "computed_torque"):
        assert report["per_step_us"][law] > model["pin.crba"] + model["pin.rnea"]


def test_bench_controllers_refuses_an_unknown_arm():
    result = vsc("bench", "controllers", "--arm", "kuka")
    assert result.returncode == 2 and "kuka" in result.stderr and "Traceback" not in result.stderr
