"""Paper 000 (11) with tables chosen for the box (vsc_ros.studies.design_lp): the LP against a hand
computation, the reach and the robust epsilons against the issue's independent check (own numpy model of
the Appendix, LP over every 2x2 mu^, plant grids 9x9 to 201x201)."""
import functools

import numpy as np
import pytest

from vsc_ros import scenarios
from vsc_ros.core.control.tables import TorqueTables
from vsc_ros.studies import design, design_lp

M2 = "mass_scale[2]=uniform(1,3)"


def test_the_lp_is_the_hand_computation_on_a_scalar_and_a_diagonal_case():
    # one joint, plants m = 1 and m = 3: max(|mu/1 - 1|, |mu/3 - 1|) is least where mu - 1 = 1 - mu/3,
    # mu = 1.5, t = 0.5 (the harmonic mean 2 m1 m2 / (m1 + m2))
    t, mu = design_lp.min_worst_row_sum(np.array([[[1.0]], [[1 / 3]]]))
    assert t == pytest.approx(0.5, abs=1e-7) and mu == pytest.approx(np.array([[1.5]]), abs=1e-6)
    # two joints, M = diag(m, 1), m in {1, 3}: the first row as above, the second needs mu_22 = 1 and no
    # coupling; any mu_2j with |mu_21| / m + |mu_22 - 1| <= 0.5 is optimal too, the second stage picks the
    # one nearest the preferred identity
    inverses = np.array([np.diag([1.0, 1.0]), np.diag([1 / 3, 1.0])])
    t, mu = design_lp.min_worst_row_sum(inverses, prefer=np.eye(2))
    assert t == pytest.approx(0.5, abs=2e-6)      # within the second stage's slack of t*
    assert mu == pytest.approx(np.diag([1.5, 1.0]), abs=1e-5)
    # mu = 0 always gives t = 1: a box beyond any table's reach has t* = 1 exactly
    far = np.linalg.inv(np.array([np.eye(2), [[1.0, 3.0], [3.0, 10.0]]]))
    assert design_lp.min_worst_row_sum(far)[0] <= 1.0 + 1e-9


@functools.lru_cache(maxsize=None)
def _reach():
    return design_lp.reach(scenarios.load("tvsc_two_link"), (M2, "gyration_scale[2]=uniform(1,6)"),
                           ["gyration_scale[2]"])


def test_reach_with_any_table_and_with_the_nominal_tables_is_the_issues():
    result = _reach()
    # the issue: no table satisfies (11) from k2^2 x 3.856 up (m2 in [1, 3]); the nominal tables up to 1.040
    assert result["any"]["upper"]["plant.gyration_scale[2]"] == pytest.approx(3.856, rel=0.01)
    assert result["tables"]["upper"]["plant.gyration_scale[2]"] == pytest.approx(1.040, rel=0.01)
    # the blocking pair: the nominal plant against m2 x 3, k2^2 x 3.857 at q2 = 0, row (-0.002, -1.88)
    blocking = result["any"]["blocking"]
    assert blocking["cell_deg"][1] == pytest.approx(0.0)
    pair = sorted(tuple(p.values()) for p in (blocking["plant_a"], blocking["plant_b"]))
    assert pair[0] == (1.0, 1.0) and pair[1] == (3.0, pytest.approx(3.856, rel=0.01))
    assert blocking["row"][1] == pytest.approx(-1.88, abs=0.01) and abs(blocking["row"][0]) < 0.003
    assert "3.856" in design_lp.format_reach(result)


def test_reach_of_the_nominal_tables_in_m2_alone():
    # the issue: with k2^2 fixed, the nominal tables hold (11) up to m2 x 3.37
    result = design_lp.reach(scenarios.load("tvsc_two_link"), ("mass_scale[2]=uniform(1,6)",), None, points=5)
    assert result["tables"]["upper"]["plant.mass_scale[2]"] == pytest.approx(3.37, rel=0.01)
    assert result["any"]["reach"] is None         # any table: beyond 64 x the width


@pytest.mark.parametrize("k_high, issue_epsilon, rel", [(2.0, 0.105, 0.01), (3.0, 0.026, 0.10)])
def test_robust_tables_widen_the_theorems_reach(tmp_path, k_high, issue_epsilon, rel):
    """(11) with the LP tables, evaluated by the design along the reference path (nearest cell, as TVSC picks
    it): the issue's epsilon 0.105 on [1,3] x [1,2]; on [1,3] x [1,3] the issue says 0.026, this gives 0.0243
    (7 % off: the issue does not say on which states it measured; at the cells' grid points the LP gives 0.035)."""
    base = scenarios.load("tvsc_two_link")
    vary = (M2, f"gyration_scale[2]=uniform(1,{k_high:g})")
    tables, summary = design_lp.robust_tables(base, vary)
    path = tmp_path / "robust.npz"
    tables.save(path)
    loaded = TorqueTables.load(path)
    assert np.array_equal(loaded.mu, tables.mu) and np.array_equal(loaded.tau, scenarios.build_tables(
        base, scenarios.build_arm(base, nominal=True)).tau)
    assert min(summary["epsilon"]) > 0 > min(summary["nominal_epsilon"])
    params = scenarios.apply_overrides(base, [f"table.file={path}"])
    report = design.design(params, vary, samples=8, tube_rad=0.0, tube_velocity=0.0, tube_samples=0)
    assert report["conditions"]["condition_11"]
    assert report["conditions"]["epsilon"] == pytest.approx(issue_epsilon, rel=rel)


def test_design_with_robust_tables_verifies_three_gain_sets_and_keeps_the_tables(tmp_path):
    """design --robust-tables --verify K: beta = 45 with the nominal tables, the designed gains with the nominal
    tables and with the robust ones, on the same plants; the designed scenario loads the kept table file."""
    import json

    from test_design import _vsc

    tables, out = tmp_path / "robust.npz", tmp_path / "designed.yaml"
    result = _vsc("design", "tvsc_two_link", "--vary", M2, "--vary", "gyration_scale[2]=uniform(1,2)",
                  "--samples", "2", "--robust-tables", "--tables-out", str(tables), "--out", str(out),
                  "--verify", "2", "--workers", "1", "--set", "duration=0.5", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    labels = [s["controller"] for s in report["verification"]]
    assert labels == ["tvsc (current gains)", "tvsc (proposed gains, nominal tables)",
                      "tvsc (proposed gains, robust tables)"]
    runs = [[r["parameters"] for r in s["runs"]] for s in report["verification"]]
    assert runs[0] == runs[1] == runs[2]
    assert f"table.file={tables.resolve()}" in report["verification"][2]["set"]
    assert not any(s.startswith("table.file") for s in report["verification"][1]["set"])
    designed = scenarios.load(str(out))
    assert designed["table.file"] == str(tables.resolve())
    assert np.array_equal(TorqueTables.load(designed["table.file"]).mu, TorqueTables.load(tables).mu)
    assert report["robust_tables"]["epsilon"] and report["conditions"]["condition_11"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["designed.yaml", "robust.npz"]


def test_the_table_term_lp_is_the_hand_computation():
    # one joint, plants m = 1 with tau* = 0 and m = 3 with tau* = 6: max(|tau^|, |6 - tau^| / 3) is least at
    # tau^ = 6 / 4 = 1.5, t = 1.5 (the nominal plant's tau^ = 0 would give 2)
    t, tau = design_lp.min_worst_table_term(np.array([[[1.0]], [[1 / 3]]]), np.array([[0.0], [6.0]]))
    assert tau == pytest.approx([1.5], abs=1e-7) and t == pytest.approx([1.5], abs=1e-7)


def test_robust_tau_lowers_the_table_term_and_keeps_mu():
    base = scenarios.apply_overrides(scenarios.load("tvsc_two_link"), ["table.step_deg=30"])  # 13 x 13 cells
    vary = (M2, "gyration_scale[2]=uniform(1,1.5)")
    plain, _ = design_lp.robust_tables(base, vary, points=3)
    both, summary = design_lp.robust_tables(base, vary, points=3, tau=True)
    assert np.array_equal(plain.mu, both.mu) and not np.array_equal(plain.tau, both.tau)
    term = summary["table_term"]
    assert all(r < n for r, n in zip(term["robust"], term["nominal"]))
