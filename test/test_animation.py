"""``vsc-ros animate BAG``: the arm drawn from a recorded run (forward kinematics through the arm model)."""
import math

import numpy as np
import pytest
from PIL import Image

from helpers import vsc
from vsc_ros import scenarios
from vsc_ros.analysis.animation import chain_points, kinematic_arm
from vsc_ros.analysis.synthetic import write_simulation_bag

def test_two_link_forward_kinematics_by_hand():
    """urdf/two_link.urdf: l1 = 0.6 m, link 2's centre of mass at 0.3 m (tip drawn at 0.6 m), both joints about
    -y, so q1 lifts link 1 in the x-z plane: joint 2 at 0.6 (cos q1, 0, sin q1), the tip 0.6 further along q1 + q2."""
    arm = kinematic_arm({"arm": "two_link"})  # the printed arm is drawn with the physical arm it rounds
    q = np.array([[0.0, 0.0], [math.pi / 2, 0.0], [0.3, -1.1]])
    points = chain_points(arm, q)
    for (q1, q2), p in zip(q, points):
        elbow = 0.6 * np.array([math.cos(q1), 0.0, math.sin(q1)])
        tip = elbow + 0.6 * np.array([math.cos(q1 + q2), 0.0, math.sin(q1 + q2)])
        assert np.allclose(p, [np.zeros(3), np.zeros(3), elbow, tip], atol=1e-12)


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    params = scenarios.apply_overrides(scenarios.load("tvsc_two_link"), ["duration=0.4"])
    result = scenarios.run_simulation(scenarios.build(params))
    path = tmp_path_factory.mktemp("animate") / "bag"
    write_simulation_bag(result, params, path)
    return path


def animate(*args):
    return vsc("animate", *args, timeout=300)


def test_gif_has_one_frame_per_frame_period(bag, tmp_path):
    out = tmp_path / "arm.gif"
    result = animate(bag, "--out", out, "--fps", "20")
    assert result.returncode == 0, result.stderr
    with Image.open(out) as image:
        assert image.n_frames == 8  # t = 0, 0.05, ..., 0.35 s of the 400 samples (0 .. 0.399 s)
        first = np.asarray(image.convert("RGB"))
        image.seek(7)
        last = np.asarray(image.convert("RGB"))
    assert not np.array_equal(first, last)  # the arm moved


def test_png_strip_and_refusals(bag, tmp_path):
    strip = tmp_path / "strip.png"
    assert animate(bag, "--out", strip, "--frames", "4").returncode == 0
    with Image.open(strip) as image:
        assert image.width > 3 * image.height  # four panels side by side
    for out, reason in ((tmp_path / "arm.mp4", "ffmpeg"), (tmp_path / "arm.avi", "extension")):
        result = animate(bag, "--out", out)
        if reason == "ffmpeg" and result.returncode == 0:
            continue  # a machine with ffmpeg writes the mp4
        assert result.returncode == 2 and reason in result.stderr and len(result.stderr.splitlines()) == 1
        assert not out.exists()


def test_mujoco_offscreen_renderer_draws_the_arm_and_its_ghost(bag, tmp_path):
    """MuJoCo's renderer (EGL, present on this machine): one image per frame period, the arm moving, not black."""
    out = tmp_path / "arm.gif"
    result = animate(bag, "--renderer", "mujoco", "--out", out, "--fps", "20")
    assert result.returncode == 0, result.stderr
    with Image.open(out) as image:
        assert image.n_frames == 8
        first = np.asarray(image.convert("RGB")).astype(int)
        image.seek(7)
        last = np.asarray(image.convert("RGB")).astype(int)
    assert np.abs(first - last).sum() > 0
    assert first.mean() > 5  # not a black (failed) render
