"""TVSC tables that scale to six joints (issue 31, item 4) on example-robot-data's UR5, a URDF no one here wrote.

Expected values from outside the code under test: which joints M(q) and g(q) depend on is asked of Pinocchio
directly (its CRBA and RNEA over the URDF), the cache's tables are compared bit for bit with a fresh build, and
a changed URDF is a copy of the file with one link's mass changed by hand.
"""
from __future__ import annotations

import os
import sysconfig
import time
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from vsc_ros import scenarios
from vsc_ros.core.control.tvsc import _stderr_progress, tables_from_parameters

REPO = Path(__file__).resolve().parents[1]
UR5 = (Path(sysconfig.get_paths()["purelib"])
       / "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf")


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    directory = tmp_path / "cache"
    monkeypatch.setenv("VSC_ROS_TABLE_CACHE", str(directory))
    return directory


def ur5_params(urdf: Path = UR5) -> dict:
    params = scenarios.load(str(REPO / "docs" / "examples" / "tvsc_ur5.yaml"))
    params.update({"urdf_file": str(urdf), "table.joints": []})
    return params


def tables_of(params: dict, **kwargs):
    return tables_from_parameters(params, scenarios.build_arm(params, nominal=True), **kwargs)


def test_the_default_joints_are_those_pinocchio_says_m_and_g_depend_on(cache):
    """Pinocchio alone: moving shoulder_pan changes neither M nor g anywhere; wrist_2 and wrist_3 change M by
    under 1% of its largest entry; the three pitch joints by much more."""
    model = pin.buildModelFromUrdf(str(UR5))
    data = model.createData()
    rng = np.random.default_rng(3)
    change, largest = np.zeros(6), 0.0
    for _ in range(40):
        q = rng.uniform(-np.pi, np.pi, 6)
        M, g = pin.crba(model, data, q).copy(), pin.computeGeneralizedGravity(model, data, q).copy()
        largest = max(largest, np.abs(M).max())
        for j in range(6):
            moved = q.copy()
            moved[j] = rng.uniform(-np.pi, np.pi)
            change[j] = max(change[j], np.abs(pin.crba(model, data, moved) - M).max(),
                            np.abs(pin.computeGeneralizedGravity(model, data, moved) - g).max() / 100)
    assert change[0] < 1e-12
    assert np.all(change[4:] < 0.01 * largest) and np.all(change[1:4] > 0.05 * largest), change / largest
    info = tables_of(ur5_params()).build_info
    assert info["from_model"] and info["joints"] == ["shoulder_lift_joint", "elbow_joint", "wrist_1_joint"]
    assert sorted(info["left_out"]) == ["shoulder_pan_joint", "wrist_2_joint", "wrist_3_joint"]
    assert info["left_out"]["shoulder_pan_joint"] == 0.0


def test_the_second_build_comes_from_the_cache_at_once_and_equals_a_fresh_one(cache):
    first = tables_of(ur5_params())
    assert first.build_info["origin"] == "built"
    files = list(cache.iterdir())
    assert len(files) == 1 and files[0].is_file() and files[0].suffix == ".npz", files   # no temporary left
    start = time.perf_counter()
    second = tables_of(ur5_params())
    assert time.perf_counter() - start < 1.0 and second.build_info["origin"] == "cache"
    np.testing.assert_array_equal(second.tau, first.tau)
    np.testing.assert_array_equal(second.mu, first.mu)
    assert tables_of({**ur5_params(), "sliding_mode.c": [5.0] * 6}).build_info["origin"] == "built"   # c is keyed


def test_a_changed_urdf_rebuilds(cache, tmp_path):
    tables_of(ur5_params())
    text = UR5.read_text()
    marker = '<mass value="3.7"/>'   # the shoulder link's 3.7 kg, made 4.7 kg
    assert marker in text
    changed = tmp_path / "ur5_heavier.urdf"
    changed.write_text(text.replace(marker, '<mass value="4.7"/>', 1))
    rebuilt = tables_of(ur5_params(changed))
    assert rebuilt.build_info["origin"] == "built"
    assert not np.array_equal(rebuilt.tau, tables_of(ur5_params()).tau)
    assert len(list(cache.iterdir())) == 2


def test_a_corrupt_cache_file_is_rebuilt_with_a_warning(cache):
    first = tables_of(ur5_params())
    (path,) = cache.iterdir()
    path.write_bytes(b"not a table")
    with pytest.warns(UserWarning, match="unreadable .*rebuilt"):
        again = tables_of(ur5_params())
    assert again.build_info["origin"] == "built"
    np.testing.assert_array_equal(again.mu, first.mu)
    assert tables_of(ur5_params()).build_info["origin"] == "cache"   # the rebuilt file replaced the bad one


def test_a_cache_entry_that_is_no_regular_file_is_not_read(cache, tmp_path):
    tables_of(ur5_params())
    (path,) = cache.iterdir()
    target = tmp_path / "elsewhere.npz"
    os.replace(path, target)
    path.symlink_to(target)
    with pytest.warns(UserWarning, match="not a regular file"):
        assert tables_of(ur5_params()).build_info["origin"] == "built"


def test_the_cache_off_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("VSC_ROS_TABLE_CACHE", "off")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert tables_of(ur5_params()).build_info["origin"] == "built"
    assert not (tmp_path / "xdg").exists()


def test_a_long_build_shows_its_progress_on_stderr(capsys):
    progress = _stderr_progress(time.perf_counter() - 3.0)   # a build 3 s under way
    progress(20_000, 50_653)
    progress(24_096, 50_653)   # within 2 s of the last line: not shown
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["TVSC tables: 39% (20,000 of 50,653 cells, 3 s)"], lines
