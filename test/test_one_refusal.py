"""Every error of a scenario file in one refusal (issue 31, item 5): the UR5 user's five tries in one.

The file below has, by construction, two range errors and four length errors (counted here by hand: the
UR5 of example-robot-data has six joints); the refusal must name every one by its full parameter name, on
one stderr line, with exit status 2 and no traceback.
"""
from __future__ import annotations

import sysconfig
from pathlib import Path

import yaml
from helpers import vsc

UR5 = (Path(sysconfig.get_paths()["purelib"])
       / "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf")


def write(tmp_path, **groups) -> Path:
    tree = {"scenario": "my_ur5", "arm": "urdf", "urdf_file": str(UR5), "controller": "tvsc", "duration": 1.0,
            "control_period": 0.001, "table": {"joints": ["shoulder_lift_joint", "elbow_joint"]},
            "reference": {"type": "sinusoid", "offset_deg": [0.0, -90.0, 90.0, -90.0, 0.0, 0.0],
                          "amplitude_deg": [30.0, 20.0], "angular_frequency": [3.14], "phase_deg": [0.0]},
            **groups}
    path = tmp_path / "ur5.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": tree}}))
    return path


def refusal(path) -> str:
    result = vsc("simulate", path)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    return lines[0]


def test_range_and_length_errors_come_in_one_line_each_by_its_full_name(tmp_path):
    line = refusal(write(tmp_path, plant={"initial_position_deg": [0.0, -90.0], "effort_limit": [0.0, -1.0]},
                         sliding_mode={"c": [4.0, 4.0], "beta": [45.0, -1.0], "boundary_layer": [0.05] * 4}))
    assert line.startswith("vsc-ros simulate: error: ur5.yaml: 6 errors: "), line
    for said in ("plant.effort_limit must be >= 0.0, got -1.0", "sliding_mode.beta must be > 0.0, got -1.0",
                 "plant.initial_position_deg needs 6 values (one per joint) or one, got 2",
                 "reference.amplitude_deg needs 6 values (one per joint) or one, got 2",
                 "sliding_mode.c needs 6 values (one per joint) or one, got 2",
                 "sliding_mode.boundary_layer needs 6 values (one per joint) or one, got 4"):
        assert said in line, (said, line)


def test_length_errors_alone_are_all_said_at_once_and_never_by_a_short_name(tmp_path):
    line = refusal(write(tmp_path, sliding_mode={"c": [4.0, 4.0], "beta": [45.0, 45.0]},
                         table={"joints": ["elbow_joint"], "mean_velocity": [1.0, 1.0, 1.0]}))
    assert line == ("vsc-ros simulate: error: scenario 'my_ur5': 4 errors: "
                    "reference.amplitude_deg needs 6 values (one per joint) or one, got 2; "
                    "sliding_mode.c needs 6 values (one per joint) or one, got 2; "
                    "sliding_mode.beta needs 6 values (one per joint) or one, got 2; "
                    "table.mean_velocity needs 6 values (one per joint) or one, got 3"), line
    assert "table: c" not in line and "tvsc: beta" not in line


def test_one_error_is_its_message_alone(tmp_path):
    line = refusal(write(tmp_path, reference={"type": "hold", "final_deg": [0.0] * 5},
                         sliding_mode={"c": [4.0] * 6}))
    assert line == "vsc-ros simulate: error: reference.final_deg needs 6 values (one per joint) or one, got 5", line
