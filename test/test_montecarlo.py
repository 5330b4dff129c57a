"""Plant uncertainty, the batch axis, and Monte Carlo studies on a real Dask cluster."""
import functools
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import helpers
from vsc_ros import scenarios
from vsc_ros.studies import montecarlo
from vsc_ros.studies.engine import Engine, EngineError, evaluate_batch
from vsc_ros.core.models import make_arm
from vsc_ros.core.models.uncertainty import PAPER_LOAD_POINT, JointFriction, PlantUncertainty, uncertain_plant

BIN = Path(sys.executable).parent
#: the installed console script, as a user runs it
vsc = functools.partial(helpers.vsc, command=helpers.VSC_SCRIPT)


def _rows(name, assignments):
    base = scenarios.load(name)
    return [scenarios.apply_overrides(base, a) for a in assignments]


@pytest.mark.parametrize("name, assignments", [
    ("tvsc_two_link", [["mass_scale=[1,2.5]", "coulomb_friction=0.5"], ["gyration_scale=[1,4]"],
                       ["payload_mass=1", "payload_position=[0.6,0,0]", "initial_position_deg=[5,0]"]]),
    ("ivsc_puma560", [["mass_scale=[1,1,2.9]", "gyration_scale=[1,1,5]"], ["com_scale=[1,0.8,1.2]"],
                      ["armature_scale=[1,1,2]", "viscous_friction=[0,0,3]"]]),
])
def test_batch_rows_are_the_single_runs_bit_for_bit(name, assignments):
    rows = _rows(name, assignments)
    batch = scenarios.run_simulation(scenarios.build_batch(rows), 0.25)
    assert batch.q.shape == (250, 3, len(batch.joint_names))
    for b, row in enumerate(rows):
        single = scenarios.run_simulation(scenarios.build(row), 0.25)
        assert np.array_equal(batch.q[:, b], single.q) and np.array_equal(batch.effort[:, b], single.effort)
    assert not np.array_equal(batch.q[:, 0], batch.q[:, 1])  # the rows really are different plants


def test_paper_load_is_a_named_point_of_the_uncertainty_space():
    """With k^2 about the centre of mass (the reading in which the scales are Table 1's own)."""
    loaded = make_arm("puma560", load="paper", inertia_reference="com")
    point = uncertain_plant(make_arm("puma560", inertia_reference="com"), PAPER_LOAD_POINT)
    q, q_dot = np.array([0.2, 0.9, -0.5]), np.array([0.4, -1.0, 2.0])
    assert np.allclose(point.mass_matrix(q), loaded.mass_matrix(q), rtol=1e-14, atol=1e-14)
    assert np.allclose(point.bias(q, q_dot), loaded.bias(q, q_dot), rtol=1e-14, atol=1e-13)
    com = "puma560.inertia_reference=com"
    by_name = scenarios.run_simulation(scenarios.build(scenarios.apply_overrides(
        scenarios.load("ivsc_puma560_loaded"), [com])), 0.3)
    by_scale = scenarios.run_simulation(scenarios.build(scenarios.apply_overrides(
        scenarios.load("ivsc_puma560"), [com, "mass_scale=[1,1,3]", "gyration_scale=[1,1,6]"])), 0.3)
    assert np.allclose(by_name.q, by_scale.q, rtol=0, atol=1e-12)


def test_uncertain_two_link_closed_form_equals_pinocchio_on_the_urdf_arm():
    point = PlantUncertainty(mass_scale=(1.3, 0.7), com_scale=(0.9, 1.2), gyration_scale=(2.0, 0.5),
                             payload_mass=1.5, payload_position=(0.6, 0.0, 0.0))
    closed = uncertain_plant(make_arm("two_link"), point)
    pinocchio = uncertain_plant(make_arm("two_link_urdf"), point)
    rng = np.random.default_rng(3)
    for q, q_dot in zip(rng.uniform(-3, 3, (5, 2)), rng.uniform(-2, 2, (5, 2))):
        assert np.allclose(closed.mass_matrix(q), pinocchio.mass_matrix(q), atol=1e-12)
        assert np.allclose(closed.bias(q, q_dot), pinocchio.bias(q, q_dot), atol=1e-12)
    # nominal: the printed Appendix arm itself, untouched
    nominal = make_arm("two_link")
    assert uncertain_plant(nominal, PlantUncertainty()) is nominal


def test_friction_opposes_the_motion():
    arm = make_arm("puma560")
    rough = uncertain_plant(arm, PlantUncertainty(viscous_friction=(2.0,), coulomb_friction=(0.0, 5.0, 0.0)))
    assert isinstance(rough, JointFriction)
    q, q_dot, tau = np.zeros(3), np.array([1.0, -1.0, 0.0]), np.zeros(3)
    assert np.allclose(rough.bias(q, q_dot) - arm.bias(q, q_dot), [2.0, -7.0, 0.0])
    expected = np.linalg.solve(arm.mass_matrix(q), tau - rough.bias(q, q_dot))
    assert np.allclose(rough.forward_dynamics(q, q_dot, tau), expected)


def test_samples_drawn_up_front_from_the_seed_and_bad_input_refused():
    base = montecarlo.study_rows_base("ivsc_puma560", (), 0.2)
    terms = [montecarlo.parse_variation(t) for t in base["montecarlo.vary"]]
    first = montecarlo.draw_samples(base, terms, 50, seed=7)
    assert list(first) == ["plant.mass_scale[3]", "plant.gyration_scale[3]"]
    assert all(np.array_equal(first[c], montecarlo.draw_samples(base, terms, 50, seed=7)[c]) for c in first)
    other_seed = montecarlo.draw_samples(base, terms, 50, 8)
    assert not np.array_equal(first["plant.mass_scale[3]"], other_seed["plant.mass_scale[3]"])
    assert 1 <= first["plant.mass_scale[3]"].min() and first["plant.gyration_scale[3]"].max() <= 6
    for text, message in [("no_such=uniform(1,2)", "unknown parameter"), ("beta=uniform(1,2)", "not a plant parameter"),
                          ("mass_scale[3]=lognormal(1,2)", "unknown distribution"),
                          ("mass_scale[3]=uniform(2,1)", "a < b"), ("mass_scale[0]=uniform(1,2)", "from 1"),
                          ("mass_scale", "expected NAME=")]:
        with pytest.raises(montecarlo.StudyError, match=message):
            montecarlo.parse_variation(text)
    for text, message in [("mass_scale[3]=normal(1,1)", "mass must be positive"),
                          ("gyration_scale[2]=uniform(-1,1)", "non-positive-definite inertia")]:
        columns = montecarlo.draw_samples(base, [montecarlo.parse_variation(text)], 40, 0)
        with pytest.raises(montecarlo.StudyError, match=f"of 40 drawn samples are not physical.*{message}"):
            montecarlo.sample_rows(base, columns, 40)


def test_cli_refuses_bad_studies_before_any_work():
    for args, message in [(["--samples", "0"], "--samples must be >= 1"),
                          (["--samples", "100000000"], "refused before starting"),
                          (["--samples", "5", "--vary", "beta=uniform(1,2)"], "not a plant parameter"),
                          (["--samples", "5", "--vary", "mass_scale[3]=normal(1,2)"], "not physical")]:
        started = time.monotonic()
        result = vsc("montecarlo", "ivsc_puma560", *args)
        assert result.returncode == 2 and message in result.stderr, result.stderr
        assert time.monotonic() - started < 15  # no cluster was started, no sample simulated
    result = vsc("montecarlo", "ivsc_puma560", "--samples", "2", "--scheduler", "tcp://127.0.0.1:9")
    assert result.returncode == 2 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_cli_study_outputs_and_the_worst_sample_reruns_alone(tmp_path):
    out = tmp_path / "study"
    result = vsc("montecarlo", "ivsc_puma560", "--samples", "6", "--seed", "3", "--duration", "0.4",
                 "--workers", "1", "--out", str(out), "--json", "--format", "csv")
    assert result.returncode == 0, result.stderr
    study = json.loads(result.stdout)
    for key in ("scenario", "samples", "seed", "workers", "wall_s", "simulated_s_per_wall_s", "runs", "summary"):
        assert key in study
    assert study["samples"] == len(study["runs"]) == 6 and study["workers"] == 1
    run = study["runs"][0]
    assert set(run["parameters"]) == {"plant.mass_scale[3]", "plant.gyration_scale[3]"}
    assert {"settling_time_s", "final_abs_error_rad", "max_ideal_deviation_rad"} <= set(run["joints"][2])
    assert "6/6 samples" in result.stderr  # progress
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert files == ["figures/ivsc_puma560_distributions.png", "figures/ivsc_puma560_responses.png",
                     "figures/ivsc_puma560_vs_parameters.png", "ivsc_puma560.json", "ivsc_puma560_runs.csv"]
    import pyarrow.csv
    table = pyarrow.csv.read_csv(out / "ivsc_puma560_runs.csv")
    assert table.num_rows == 6 and "puma_joint3.max_ideal_deviation_rad" in table.column_names
    joint3 = study["summary"]["joints"][2]
    values = [r["joints"][2]["max_ideal_deviation_rad"] for r in study["runs"]]
    assert joint3["worst"]["value"] == max(values)
    assert joint3["success_fraction"] == np.mean(np.array(values) <= 0.01)
    rerun = vsc(*shlex.split(joint3["worst"]["command"])[1:], "--json")
    alone = json.loads(rerun.stdout)["joints"][2]
    in_study = study["runs"][joint3["worst"]["sample"]]["joints"][2]
    assert {k: alone[k] for k in alone} == {k: in_study[k] for k in alone}  # bit for bit


def _start(args, log):
    return subprocess.Popen([str(BIN / "dask"), *args], stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def test_study_on_a_real_cluster_survives_a_killed_worker(tmp_path):
    """A dask scheduler and two workers as separate processes on loopback; one worker is killed after
    the first batch is back: the study finishes on the other, rows identical to one in-process batch."""
    scheduler_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "dask.log", "w")
    processes = [_start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                         "--scheduler-file", str(scheduler_file)], log)]
    try:
        deadline = time.monotonic() + 30
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        workers = [_start(["worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                           "--host", "127.0.0.1"], log) for _ in range(2)]
        processes += workers
        killed = []

        def kill_one(done, total, elapsed):
            if not killed:
                assert done < total
                os.kill(workers[0].pid, signal.SIGKILL)
                killed.append(done)

        with Engine(scheduler=address) as engine:
            engine.wait_for_workers(2)
            study = montecarlo.run_study("ivsc_puma560", 40, seed=5, duration=1.5, engine=engine, progress=kill_one)
            assert killed and engine.workers == 1
        assert workers[0].wait(timeout=10) == -signal.SIGKILL
        base = montecarlo.study_rows_base("ivsc_puma560", (), 1.5)
        terms = [montecarlo.parse_variation(t) for t in base["montecarlo.vary"]]
        rows = montecarlo.sample_rows(base, montecarlo.draw_samples(base, terms, 40, 5), 40)
        in_process = evaluate_batch(rows, 1.5)  # all 40 rows as one batch, no Dask
        assert [r["joints"] for r in study["runs"]] == [r["joints"] for r in in_process]
    finally:
        for process in processes:
            if process.poll() is None:
                process.terminate()
        for process in processes:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
        log.close()


def test_engine_rejects_zero_workers():
    with pytest.raises(EngineError, match="--workers must be >= 1"):
        Engine(workers=0)
