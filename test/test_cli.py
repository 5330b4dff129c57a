"""The vsc-ros command line: outputs in their documented schemas, and one-line errors."""
import csv
import json

import pytest

from helpers import vsc


def test_table_text_shows_paper_layout():
    result = vsc("table", "--arm", "two_link")
    assert result.returncode == 0, result.stderr
    assert "Table 1" in result.stdout and "Table 2" in result.stdout
    assert "-21.76" in result.stdout and "0.69" in result.stdout   # (q1, q2) = (-180, -180) deg


def test_table_json_schema_and_options():
    result = vsc("table", "--arm", "two_link", "--c", "4", "3", "--velocity", "1.5708", "1.5708",
                 "--step-deg", "20", "--format", "json")
    data = json.loads(result.stdout)
    assert len(data["grid_deg"]) == 2 and len(data["grid_deg"][0]) == 19
    assert len(data["tau"]) == 19 and len(data["tau"][0]) == 19 and len(data["tau"][0][0]) == 2
    assert len(data["mu"][0][0]) == 2 and len(data["mu"][0][0][0]) == 2
    puma = json.loads(vsc("table", "--arm", "puma560", "--format", "json").stdout)
    assert puma["axes"] == ["puma_joint2", "puma_joint3"] and len(puma["tau"][0][0]) == 3


def test_table_csv_and_npz_round_trip(tmp_path):
    out = tmp_path / "tables.csv"
    assert vsc("table", "--format", "csv", "--out", str(out)).returncode == 0
    rows = list(csv.reader(out.open()))
    assert rows[0][:4] == ["joint1_deg", "joint2_deg", "tau.joint1", "tau.joint2"] and len(rows) == 1 + 37 * 37
    npz = tmp_path / "tables.npz"
    assert vsc("table", "--out", str(npz)).returncode == 0
    shown = vsc("table", "--load", str(npz))
    assert shown.returncode == 0 and "-21.76" in shown.stdout
    sim = vsc("simulate", "tvsc_two_link", "--duration", "0.2", "--json", "--set", f"table.file={npz}")
    assert sim.returncode == 0, sim.stderr


def test_simulate_json_schema_and_csv(tmp_path):
    out = tmp_path / "run.csv"
    result = vsc("simulate", "tvsc_two_link", "--duration", "0.5", "--json", "--csv", str(out))
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["scenario"] == "tvsc_two_link"
    keys = {"name", "reaching_time_s", "settling_time_s", "final_abs_error_rad", "rms_error_rad",
            "peak_abs_effort", "effort_total_variation"}
    assert [set(j) for j in report["joints"]] == [keys, keys]
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["t", "q.joint1", "q.joint2", "q_ref.joint1", "q_ref.joint2", "effort.joint1",
                       "effort.joint2", "sigma.joint1", "sigma.joint2"]
    assert len(rows) == 1 + 500 and float(rows[1][0]) == 0.0


def test_simulate_readable_summary_and_overrides():
    result = vsc("simulate", "ivsc_puma560", "--duration", "0.3", "--set", "switching_function=sign",
                 "--set", "ivsc.position_gain=-400")
    assert result.returncode == 0, result.stderr
    assert "simulated s per wall s" in result.stdout and "puma_joint3" in result.stdout


@pytest.mark.parametrize("args,needle", [
    (["simulate", "no_such_scenario"], "unknown scenario"),
    (["simulate", "tvsc_two_link", "--set", "no_such_parameter=1"], "unknown parameter"),
    (["simulate", "tvsc_two_link", "--set", "beta=-1"], "beta"),
    (["simulate", "tvsc_two_link", "--set", "beta=[1, 2, 3]"], "beta"),
    (["simulate", "tvsc_two_link", "--set", "interpolation=cubic"], "interpolation"),
    (["simulate", "tvsc_two_link", "--set", "c=.nan"], "finite"),
    (["simulate", "tvsc_two_link", "--set", "beta"], "NAME=VALUE"),
    (["simulate", "tvsc_two_link", "--set", "table.file=/no/such/file.npz"], "does not exist"),
    (["table", "--load", "/no/such/file.npz"], "does not exist"),
    (["simulate", "tvsc_two_link", "--duration", "0.5", "--set", "disturbance_constant=[1e300, 0.0]"],
     "diverged"),
    # issue 8, 3: an override that does nothing is refused, not run as if it were the scenario itself
    (["simulate", "tvsc_two_link", "--set", "plant.load=paper"],
     "plant.load acts only with arm puma560 or puma560_armstrong"),
    (["simulate", "tvsc_two_link", "--set", "ivsc.position_gain=-400"], "acts only with controller ivsc"),
    (["simulate", "ivsc_puma560", "--set", "ivsc.c=[1, 1, 1]"], "acts only with ivsc.gains_from direct"),
    (["simulate", "tvsc_two_link", "--set", "reference.step_time=1"], "acts only with reference.type step"),
    (["sweep", "tvsc_two_link", "--vary", "position_gain=-400"], "no effect"),
    # issue 8, 5 and its tracebacks: durations that are no whole number of periods, or none at all
    (["simulate", "tvsc_two_link", "--duration", "1.0005"], "not a whole number of control periods"),
    (["simulate", "tvsc_two_link", "--duration", "1e-9"], "shorter than one control period"),
    (["sweep", "tvsc_two_link", "--vary", "beta=30", "--duration", "1e-9"], "shorter than one control period"),
    (["simulate", "tvsc_two_link", "--duration", "1e6", "--set", "control_period=1e-5"], "GB available"),
    # output files that cannot be written: refused before any work is done
    (["simulate", "tvsc_two_link", "--duration", "0.1", "--csv", "/sys/vsc_ros_test.csv"], "cannot write there"),
    (["simulate", "tvsc_two_link", "--duration", "0.1", "--csv", "/"], "is a directory"),
    (["simulate", "tvsc_two_link", "--duration", "0.1", "--csv", "/no/such/dir/x.csv"], "does not exist"),
    (["table", "--out", "/sys/vsc_ros_table.txt"], "cannot write there"),
    (["table", "--out", "/no/such/dir/tables.npz"], "does not exist"),
])
def test_errors_are_one_clear_line(args, needle):
    result = vsc(*args)
    assert result.returncode == 2, result.stdout
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.stderr


def test_output_file_is_checked_before_the_simulation_runs(tmp_path):
    """A simulation that would fail (diverge) is never started when its --csv cannot be written, and one
    that fails leaves no file behind."""
    diverging = ["simulate", "tvsc_two_link", "--duration", "0.5", "--set", "disturbance_constant=[1e300, 0.0]"]
    result = vsc(*diverging, "--csv", "/sys/vsc_ros_test.csv")
    assert result.returncode == 2 and "cannot write there" in result.stderr and "diverged" not in result.stderr
    target = tmp_path / "run.csv"
    result = vsc(*diverging, "--csv", str(target))
    assert result.returncode == 2 and "diverged" in result.stderr
    assert list(tmp_path.iterdir()) == []  # no CSV, no temporary file


def test_a_joint_that_never_settles_has_no_settling_time():
    """An effort limit of 1 N m cannot hold the arm against gravity: |e| never stays under 0.01 rad.
    Its settling time is null (text: "-"), not the run's duration."""
    result = vsc("simulate", "tvsc_two_link", "--duration", "0.5", "--set", "effort_limit=1", "--json")
    assert result.returncode == 0, result.stderr
    joints = json.loads(result.stdout)["joints"]
    assert [j["settling_time_s"] for j in joints] == [None, None]
    assert all(j["final_abs_error_rad"] > 0.01 for j in joints)
    text = vsc("simulate", "tvsc_two_link", "--duration", "0.5", "--set", "effort_limit=1").stdout
    assert [line.split()[2] for line in text.splitlines()[2:4]] == ["-", "-"]
    settled = json.loads(vsc("simulate", "tvsc_two_link", "--duration", "2", "--json").stdout)["joints"]
    assert all(0.5 < j["settling_time_s"] < 2.0 for j in settled)


def test_unreadable_table_file(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"this is not numpy")
    result = vsc("table", "--load", str(bad))
    assert result.returncode == 2 and "not a vsc_ros table" in result.stderr and "Traceback" not in result.stderr


def test_sweep_runs_the_grid():
    result = vsc("sweep", "ivsc_puma560_loaded", "--duration", "0.5", "--vary", "position_gain=-500",
                 "--vary", "position_gain=-5000", "--vary", "velocity_gain=-10", "--vary", "velocity_gain=-100",
                 "--json")
    assert result.returncode == 0, result.stderr
    runs = json.loads(result.stdout)["runs"]
    assert [r["set"] for r in runs] == [{"position_gain": a, "velocity_gain": b}
                                        for a in ("-500", "-5000") for b in ("-10", "-100")]
    deviation = [r["joints"][2]["max_ideal_deviation_rad"] for r in runs]
    assert deviation[-1] < deviation[0]   # larger switching gains keep joint 3 closer to the ideal
    tvsc = json.loads(vsc("sweep", "tvsc_two_link", "--duration", "0.2", "--vary", "beta=30",
                          "--json").stdout)["runs"]
    assert "max_ideal_deviation_rad" not in tvsc[0]["joints"][0]
    bad = vsc("sweep", "tvsc_two_link", "--vary", "beta=-1")
    assert bad.returncode == 2 and "beta" in bad.stderr and "Traceback" not in bad.stderr


def test_bench_controllers_reports_every_law_and_the_parts():
    result = vsc("bench", "controllers", "--samples", "200", "--rounds", "1", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert set(report["per_step_us"]) == {"tvsc", "model_smc", "ivsc", "computed_torque"}
    assert all(v > 0 for v in report["per_step_us"].values())
    assert set(report["parts_us"]) == {"table_lookup", "averaging", "model_tau_mu"}
    assert 0 < report["ratio_with_free_lookup"] < report["tvsc_over_model_smc"]


def test_params_lists_and_writes_a_parameter_file(tmp_path):
    listing = vsc("params", "ivsc_puma560")
    assert listing.returncode == 0 and "ivsc.position_gain" in listing.stdout and "(read-only)" in listing.stdout
    written = vsc("params", "tvsc_two_link", "--set", "beta=60", "--yaml")
    path = tmp_path / "mine.yaml"
    path.write_text(written.stdout)
    from_file = json.loads(vsc("simulate", str(path), "--duration", "0.3", "--json").stdout)
    with_set = json.loads(vsc("simulate", "tvsc_two_link", "--set", "beta=60", "--duration", "0.3", "--json").stdout)
    assert from_file["joints"] == with_set["joints"]
    bad = vsc("params", "tvsc_two_link", "--set", "beta=0")
    assert bad.returncode == 2 and "beta" in bad.stderr
