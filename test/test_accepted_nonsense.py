"""Options and inputs that were accepted and then dropped, ignored or refused late (issue 30, item 5): each is
refused by the real ``vsc-ros`` in one line, exit 2, before any node process starts, writing nothing."""
import json
import os
import re
from pathlib import Path

import pytest

from helpers import assert_one_line_refusal as refused
from helpers import vsc

ROOT = Path(__file__).resolve().parents[1]
CPUS = sorted(os.sched_getaffinity(0))
NOT_OURS = max(CPUS) + 1   # a CPU this process may not run on (on the 2-CPU machine here: 2)


def scenario_file(path: Path, **values) -> Path:
    body = {"arm": "two_link", "controller": "tvsc", "duration": 1.0, "control_period": 0.001, **values}
    lines = ["/**:", "  ros__parameters:"] + [f"    {key}: {json.dumps(value)}" for key, value in body.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


RUN_CASES = {
    "switch after the end": (["--manager", "--duration", "2", "--switch=5=model_smc"], ["switch '5=model_smc'",
                                                                                        "after the run's end"]),
    "two switches in one period": (["--manager", "--switch=1.0=model_smc", "--switch=1.0004=tvsc"],
                                   ["same control period"]),
    "switch at 0": (["--manager", "--switch=0=model_smc"], ["at the run's start", "--set controller=model_smc"]),
    "manager respawn": (["--manager", "--respawn"], ["--respawn", "not restarted"]),
    "cpu of the manager": (["--manager", "--mode", "realtime", f"--cpu-affinity=controller={NOT_OURS}"],
                           [f"cpu_affinity {NOT_OURS} is not a CPU"]),
    "cpu of the plant": (["--mode", "realtime", "--cpu-affinity=plant=999"], ["cpu_affinity 999 is not a CPU"]),
    "cpu composed": (["--compose", "--mode", "realtime", f"--cpu-affinity=controller={NOT_OURS}"],
                     [f"cpu_affinity {NOT_OURS}"]),
    "priority in lockstep": (["--realtime-priority=plant=50"], ["--realtime-priority", "realtime runs only"]),
    "priority over 99": (["--mode", "realtime", "--realtime-priority=plant=150"], ["1-99"]),
    "scenario name up and out": (["--set", "scenario=../../escape"], ["plain file-name component"]),
}


@pytest.mark.parametrize("case", list(RUN_CASES))
def test_run_refuses_before_any_node_starts(tmp_path, case):
    args, words = RUN_CASES[case]
    result = vsc("run", "tvsc_two_link", "--out", str(tmp_path / "bag"), *args, cwd=tmp_path, timeout=60)
    refused(result, *words)
    assert list(tmp_path.iterdir()) == []   # no bag, no runs/, no logs


def test_bench_ros_refuses_a_cpu_before_its_first_entry(tmp_path):
    refused(vsc("bench", "ros", "--duration", "1", "--cpu-affinity=plant=999", cwd=tmp_path, timeout=60),
            "cpu_affinity 999")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["../../escape", "/tmp/absolute", ".."])
def test_a_scenario_name_that_is_not_a_file_name_is_refused(tmp_path, name):
    """The bag went to runs/<scenario>-<time>: ``../../escape`` put it outside runs/, ``/tmp/x`` anywhere."""
    path = scenario_file(tmp_path / "hostile.yaml", scenario=name)
    before = sorted(tmp_path.iterdir())
    for command in (["run", str(path)], ["simulate", str(path)]):
        refused(vsc(*command, cwd=tmp_path, timeout=60), "plain file-name component", repr(name))
    assert sorted(tmp_path.iterdir()) == before


def test_a_urdf_inertial_that_is_not_a_number_is_refused_naming_the_link(tmp_path):
    """urdfdom drops an inertial it cannot read without a word: the arm ran without the link's dynamics."""
    text = (ROOT / "urdf" / "two_link.urdf").read_text()
    bad = tmp_path / "nan.urdf"
    bad.write_text(re.sub(r'iyy="[^"]*"', 'iyy="nan"', text, count=1))
    args = ["--set", "arm=urdf", "--set", f"urdf_file={bad}"]
    for command in (["simulate", "tvsc_two_link", *args], ["run", "tvsc_two_link", "--no-record", *args]):
        refused(vsc(*command, cwd=tmp_path, timeout=60), "link 'link1'", "iyy='nan'", "not a finite number")
    good = vsc("simulate", "tvsc_two_link", "--set", "arm=urdf", "--set",
               f"urdf_file={ROOT / 'urdf' / 'two_link.urdf'}", cwd=tmp_path, timeout=120)
    assert good.returncode == 0, good.stderr   # the check passes the shipped file


@pytest.mark.parametrize("value", ["nan", "inf", "-1"])
def test_design_refuses_a_tolerance_that_is_not_a_finite_positive_number(tmp_path, value):
    refused(vsc("design", "tvsc_two_link", "--verify", "2", f"--tolerance={value}", "--out",
                str(tmp_path / "d.yaml"), cwd=tmp_path, timeout=60), "--tolerance")
    assert list(tmp_path.iterdir()) == []


def test_a_one_value_step_reference_is_one_value_for_every_joint(tmp_path):
    """``reference.initial_deg: [0.0]`` on IVSC: the reference took it for every joint, the ideal response
    (13)-(14) indexed it per joint (IndexError after the run). Expected: exactly the run with [0, 0, 0]."""
    three = scenario_file(tmp_path / "three.yaml", arm="puma560", controller="ivsc", duration=0.3,
                          reference={"type": "step", "initial_deg": [0.0, 0.0, 0.0], "final_deg": [57.3] * 3,
                                     "step_time": 0.0})
    one = scenario_file(tmp_path / "one.yaml", arm="puma560", controller="ivsc", duration=0.3,
                        reference={"type": "step", "initial_deg": [0.0], "final_deg": [57.3], "step_time": 0.0})
    reports = []
    for path in (three, one):
        result = vsc("simulate", str(path), "--json", cwd=tmp_path, timeout=120)
        assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
        reports.append(json.loads(result.stdout))
    assert reports[0]["joints"] == reports[1]["joints"]
    from vsc_ros import scenarios
    from vsc_ros.scenarios.factories import ideal_response
    import numpy as np

    t = np.arange(300) * 1e-3
    np.testing.assert_array_equal(ideal_response(scenarios.load(str(one)), t, 3),
                                  ideal_response(scenarios.load(str(three)), t, 3))


@pytest.mark.ros
def test_a_run_of_a_one_value_step_reference_reports_and_analyses(tmp_path):
    one = scenario_file(tmp_path / "one.yaml", arm="puma560", controller="ivsc", duration=0.3,
                        reference={"type": "step", "initial_deg": [0.0], "final_deg": [57.3], "step_time": 0.0})
    bag = tmp_path / "bag"
    result = vsc("run", str(one), "--out", str(bag), "--no-figures", "--json", cwd=tmp_path, timeout=300)
    assert result.returncode == 0, result.stderr   # before: the bag recorded, then an IndexError
    assert len(json.loads(result.stdout)["max_abs_deviation_from_ideal_rad"]) == 3
    analysed = vsc("analyze", str(bag), "--no-figures", cwd=tmp_path, timeout=120)
    assert analysed.returncode == 0 and "Traceback" not in analysed.stderr, analysed.stderr
