"""A control law from outside vsc_ros, registered only by its entry point, through every command.

The law is the example of ``docs/adding-a-controller.md`` (its first ``python`` block, taken from the page, so the
page's code is what runs), installed as a distribution of its own: a temporary directory on ``PYTHONPATH`` with the
package and a ``.dist-info`` whose ``entry_points.txt`` registers ``pd_gravity`` in ``vsc_ros.controllers``. Nothing
in vsc_ros names it. Expected values come from outside the code under test: the effort at the step is the hand
value g0(0) + Kp e of paper 000's Appendix arm (g1 = 17.658 cos q1 + 5.886 cos(q1 + q2), g2 = 5.886 cos(q1 + q2),
NOTES.md), and every ROS path (separate graph, manager, ros2 launch) must give the metrics of the ROS-free
simulation in lockstep.
"""
from __future__ import annotations

import csv
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_jazzy_install import install  # noqa: F401  (the module's colcon build of vsc_ros)
from test_jazzy_install import pytestmark as needs_ros2

REPO = Path(__file__).resolve().parents[1]
LAW = "pd_gravity"
SCENARIO = """/**:
  ros__parameters:
    scenario: pd_two_link
    arm: two_link_urdf
    controller: pd_gravity
    duration: 0.5
    control_period: 0.001
    reference:
      type: step
      initial_deg: [0.0, 0.0]
      final_deg: [30.0, -20.0]
      step_time: 0.1
    pd_gravity:
      kp: [400.0, 300.0]
"""
KP = (400.0, 300.0)
FINAL_RAD = (math.radians(30.0), math.radians(-20.0))


def example_law_source() -> str:
    page = (REPO / "docs" / "adding-a-controller.md").read_text()
    section = page[page.index("## The example law"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.fixture(scope="module")
def outside(tmp_path_factory):
    """(environment with the outside distribution on PYTHONPATH, scenario file path)."""
    root = tmp_path_factory.mktemp("outside_law")
    dist = root / "site"
    (dist / "pd_gravity_law").mkdir(parents=True)
    (dist / "pd_gravity_law" / "__init__.py").write_text(example_law_source())
    info = dist / "pd_gravity_law-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: pd-gravity-law\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[vsc_ros.controllers]\n{LAW} = pd_gravity_law:PDGravity\n")
    scenario = root / "pd_two_link.yaml"
    scenario.write_text(SCENARIO)
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(dist), env.get("PYTHONPATH", "")]))
    return env, scenario, dist


def vsc(env, *args, timeout=300, cwd=None):
    return subprocess.run([sys.executable, "-m", "vsc_ros", *args], capture_output=True, text=True, timeout=timeout,
                          env=env, cwd=cwd)


def vsc_json(env, *args, **kw) -> dict:
    result = vsc(env, *args, "--json", **kw)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout)


def test_the_outside_law_is_registered_and_vsc_ros_names_it_nowhere(outside):
    env, scenario, _ = outside
    listed = subprocess.run([sys.executable, "-c", "from vsc_ros.core.control import registry; "
                             "print(' '.join(registry.names()))"], capture_output=True, text=True, env=env, timeout=60)
    assert LAW in listed.stdout.split(), listed.stderr
    tracked = subprocess.run(["git", "grep", "-l", "pd_gravity", "--", "vsc_ros", "setup.py", "setup.cfg"], cwd=REPO,
                             capture_output=True, text=True)
    assert tracked.stdout == "", f"vsc_ros names the outside law: {tracked.stdout}"
    params = vsc(env, "params", str(scenario))
    assert params.returncode == 0, params.stderr
    lines = {line.split()[0]: line for line in params.stdout.splitlines()}
    assert "[400.0, 300.0]" in lines["pd_gravity.kp"]
    assert "[40.0]" in lines["pd_gravity.kd"] and "(default)" in lines["pd_gravity.kd"]


def test_simulate_runs_the_law_with_the_hand_computed_effort(outside, tmp_path):
    env, scenario, _ = outside
    out = tmp_path / "samples.csv"
    result = vsc(env, "simulate", str(scenario), "--csv", str(out))
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader(out.open()))
    gravity = (17.658 + 5.886, 5.886)   # g0(0): Appendix of paper 000, the arm at rest at q = 0
    first = rows[0]
    assert [float(first["effort.joint1"]), float(first["effort.joint2"])] == pytest.approx(gravity, abs=1e-3)
    at_step = next(row for row in rows if float(row["t"]) >= 0.1 - 1e-9)   # q still 0 (gravity held it), e = -q_d
    expected = [g + kp * q_d for g, kp, q_d in zip(gravity, KP, FINAL_RAD)]
    assert [float(at_step["effort.joint1"]), float(at_step["effort.joint2"])] == pytest.approx(expected, abs=1e-2)


@pytest.mark.ros
def test_run_manager_switch_analyze_compare_and_montecarlo(outside, tmp_path):
    env, scenario, _ = outside
    simulated = vsc_json(env, "simulate", str(scenario))
    separate = vsc_json(env, "run", str(scenario), "--out", str(tmp_path / "separate"), "--no-figures")
    manager = vsc_json(env, "run", str(scenario), "--manager", "--out", str(tmp_path / "manager"), "--no-figures")
    from test_ros_run import assert_metrics_equal

    for ros in (separate, manager):
        assert_metrics_equal(ros, simulated, rel=1e-9)
    logs = sorted(p.name for p in (tmp_path / "separate" / "log").iterdir())
    assert any(name.startswith("controller_node") for name in logs), logs
    analysis = vsc_json(env, "analyze", str(tmp_path / "separate"), "--no-figures")
    assert_metrics_equal(analysis, simulated, rel=1e-9)
    assert analysis["controller"] == LAW
    compared = vsc(env, "compare", str(tmp_path / "separate"), str(tmp_path / "manager"), "--out",
                   str(tmp_path / "compare"))
    assert compared.returncode == 0, compared.stderr
    assert (tmp_path / "compare" / "metrics.csv").is_file()

    switched = vsc_json(env, "run", "tvsc_two_link", "--manager", "--duration", "1.0", "--switch", f"0.5={LAW}",
                        "--out", str(tmp_path / "switch"), "--no-figures")
    assert [(s["from"], s["to"]) for s in switched["switches"]] == [("tvsc", LAW)], switched["switches"]

    study = vsc(env, "montecarlo", str(scenario), "--samples", "4", "--vary", "plant.mass_scale[2]=uniform(1,2)",
                "--out", str(tmp_path / "mc"), cwd=tmp_path)
    assert study.returncode == 0, study.stderr
    assert (tmp_path / "mc" / "pd_two_link.json").is_file()
    assert not (tmp_path / "runs").exists()


@pytest.mark.ros
@needs_ros2
def test_ros2_launch_and_ros2_run_of_the_outside_law(install, outside, tmp_path):  # noqa: F811  (install: the fixture imported above)
    """The real Jazzy launch with ``scenario:=<file>`` ends by itself with the simulation's metrics; ``ros2 run
    vsc_ros controller_node`` declares the law's parameters."""
    from test_jazzy_install import ros, start, stop
    from test_ros_run import assert_metrics_equal

    env, scenario, dist = outside
    bag, log = tmp_path / "bag", tmp_path / "launch.log"
    process = start(install, f"ros2 launch vsc_ros vsc_scenario.launch.py scenario:={scenario} bag_dir:={bag}", log,
                    PYTHONPATH=str(dist))
    try:
        code = process.wait(timeout=180)
    except subprocess.TimeoutExpired:
        code = f"still running (stopped: {stop(process)})"
    text = log.read_text()
    assert code == 0, text[-4000:]
    assert re.search(r"\[controller_node-\d+\]", text), text[-3000:]
    assert "process has died" not in text, text[-4000:]
    assert_metrics_equal(vsc_json(env, "analyze", str(bag), "--no-figures"), vsc_json(env, "simulate", str(scenario)),
                         rel=1e-9)

    node_log = tmp_path / "node.log"
    node = start(install, f"ros2 run vsc_ros controller_node --ros-args --params-file {scenario}", node_log,
                 PYTHONPATH=str(dist))
    try:
        deadline = time.monotonic() + 60
        got = None
        while time.monotonic() < deadline and node.poll() is None:
            got = ros(install, "ros2 param get /controller_node pd_gravity.kp")
            if got.returncode == 0:
                break
            time.sleep(1.0)
        assert got is not None and got.returncode == 0, node_log.read_text()[-3000:]
        assert "400.0" in got.stdout and "300.0" in got.stdout, got.stdout
    finally:
        assert stop(node) == 0, node_log.read_text()[-3000:]
