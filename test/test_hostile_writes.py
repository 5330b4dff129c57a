"""Hostile paths and sizes (issue 30): the real ``vsc-ros`` in its own process writes only into a regular file or a
new one, takes its standby locks only in this user's own directories, bounds sizes before work and answers in one
line (exit 2, or 130 when interrupted); the device, FIFO or symlink's target it was pointed at is left as it was,
and nothing is left behind."""
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from helpers import VSC, vsc
from test_hostile_input import assert_one_line_refusal, good_bag, tree  # noqa: F401  (good_bag: the fixture)

DEV_NULL = os.stat("/dev/null")


def hostile_targets(root: Path) -> dict[str, Path]:
    """A FIFO, a symlink to a file of ours, a directory and /dev/null: what ``--out`` must refuse, by kind."""
    root.mkdir()
    (root / "mine.txt").write_text("mine\n")
    os.symlink(root / "mine.txt", root / "link.out")
    os.mkfifo(root / "fifo.out")
    (root / "dir.out").mkdir()
    return {"a FIFO": root / "fifo.out", "a symlink": root / "link.out", "a directory": root / "dir.out",
            "a character device": Path("/dev/null")}


def assert_untouched(root: Path, before: dict) -> None:
    assert tree(root) == before   # no temporary file left, the symlink's target as it was
    now = os.stat("/dev/null")
    assert stat.S_ISCHR(now.st_mode) and now.st_rdev == DEV_NULL.st_rdev and now.st_ino == DEV_NULL.st_ino


# -- 1. every writer refuses a device, a FIFO, a symlink, a directory -----------------------------------------

def test_every_file_writer_refuses_what_is_not_a_regular_file(tmp_path, good_bag):  # noqa: F811
    targets = hostile_targets(tmp_path / "t")
    before = tree(tmp_path / "t")
    for kind, target in targets.items():
        for command in (["table", "--out", target],
                        ["simulate", "tvsc_two_link", "--duration", "0.05", "--csv", target],
                        ["design", "tvsc_two_link", "--samples", "0", "--out", target],
                        ["animate", good_bag, "--out", target]):
            assert_one_line_refusal(vsc(*command), str(target), f"is {kind}")
        assert_untouched(tmp_path / "t", before)


def test_animate_refuses_a_planted_gif_symlink_and_fifo(tmp_path, good_bag):  # noqa: F811
    root = tmp_path / "t"
    root.mkdir()
    (root / "mine.txt").write_text("mine\n")
    os.symlink(root / "mine.txt", root / "arm.gif")
    os.mkfifo(root / "arm.png")
    before = tree(root)
    assert_one_line_refusal(vsc("animate", good_bag, "--out", root / "arm.gif"), "is a symlink")
    assert_one_line_refusal(vsc("animate", good_bag, "--out", root / "arm.png"), "is a FIFO")
    assert_untouched(root, before)


def test_output_directories_that_are_symlinks_or_hold_planted_files_are_refused(tmp_path, good_bag):  # noqa: F811
    """analyze's figures, compare's folder, montecarlo's --out and a run's bag directory: a symlink to a directory
    is not followed; a symlink planted inside the figures folder is not written through."""
    (tmp_path / "real").mkdir()
    (tmp_path / "mine.txt").write_text("mine\n")
    os.symlink(tmp_path / "real", tmp_path / "linked")
    figures = tmp_path / "figures"
    figures.mkdir()
    os.symlink(tmp_path / "mine.txt", figures / "error.png")
    before = tree(tmp_path)
    for command in (["analyze", good_bag, "--out", tmp_path / "linked"],
                    ["compare", good_bag, good_bag, "--out", tmp_path / "linked"],
                    ["montecarlo", "tvsc_two_link", "--samples", "2", "--out", tmp_path / "linked"],
                    ["run", "tvsc_two_link", "--duration", "1", "--out", tmp_path / "linked"]):
        assert_one_line_refusal(vsc(*command), str(tmp_path / "linked"), "is a symlink")
    assert_one_line_refusal(vsc("analyze", good_bag, "--out", figures), str(figures / "error.png"), "is a symlink")
    after = tree(tmp_path)
    written = {name for name in set(after) - set(before)}
    assert all(name.startswith("figures/") and name.endswith(".png") and "/." not in name for name in written), written
    assert (tmp_path / "mine.txt").read_text() == "mine\n" and os.path.islink(figures / "error.png")
    assert list((tmp_path / "real").iterdir()) == []


def test_a_regular_file_is_replaced_keeping_its_mode_and_a_new_one_created(tmp_path):
    old = tmp_path / "tables.txt"
    old.write_text("old\n")
    os.chmod(old, 0o640)
    assert vsc("table", "--out", old).returncode == 0
    assert "tau" in old.read_text().lower() and stat.S_IMODE(old.stat().st_mode) == 0o640
    assert vsc("table", "--out", tmp_path / "new.txt").returncode == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.txt", "tables.txt"]


# -- 2. the standby's locks only in this user's own directories -------------------------------------------------

STANDBY = ["run", "tvsc_two_link", "--mode", "realtime", "--standby", "--domain-id", "153", "--duration", "2",
           "--no-record"]


def _locks(tmp: Path) -> Path:
    return tmp / f"vsc_ros-{os.getuid()}" / "liveness" / "domain153"


@pytest.mark.ros   # refused before any node starts; were it not, it would start a graph
@pytest.mark.parametrize("plant", ["symlinked lock", "symlinked domain directory", "0777 liveness directory",
                                   "another user's directory"])
def test_a_planted_lock_or_lock_directory_is_refused_before_any_node_starts(tmp_path, plant):
    tmp = tmp_path / "tmp"
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "tvsc_controller.lock").write_text("precious\n")
    if plant == "symlinked lock":
        _locks(tmp).mkdir(parents=True)
        os.symlink(victim / "tvsc_controller.lock", _locks(tmp) / "tvsc_controller.lock")
        words = ("tvsc_controller.lock", "is a symlink")
    elif plant == "symlinked domain directory":
        _locks(tmp).parent.mkdir(parents=True)
        os.symlink(victim, _locks(tmp))
        words = ("domain153", "is a symlink")
    elif plant == "0777 liveness directory":
        _locks(tmp).parent.mkdir(parents=True)
        os.chmod(_locks(tmp).parent, 0o777)
        words = ("liveness", "writable by group or others", "0777")
    else:
        if os.geteuid() != 0:
            pytest.skip("making a directory of another user's takes root")
        (tmp / f"vsc_ros-{os.getuid()}").mkdir(parents=True)
        os.chown(tmp / f"vsc_ros-{os.getuid()}", 65534, 65534)
        words = (f"vsc_ros-{os.getuid()}", "owned by uid 65534")
    before = tree(tmp_path)
    started = time.monotonic()
    result = vsc(*STANDBY, env=dict(os.environ, TMPDIR=str(tmp)), timeout=60)
    assert_one_line_refusal(result, "standby", *words)
    assert time.monotonic() - started < 20   # before any node (the run took 33 s to blame a node)
    assert tree(tmp_path) == before and (victim / "tvsc_controller.lock").read_text() == "precious\n"


@pytest.mark.ros
def test_a_lock_held_by_a_foreign_process_is_named_with_its_pid(tmp_path):
    tmp = tmp_path / "tmp"
    code = ("import sys, time; from vsc_ros.runtime.liveness import ProcessLiveness, liveness_directory; "
            "ProcessLiveness(liveness_directory(153, '/'), 'tvsc_controller_standby'); print('held', flush=True); "
            "time.sleep(120)")
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                              env=dict(os.environ, TMPDIR=str(tmp)))
    try:
        assert holder.stdout.readline().strip() == "held"
        started = time.monotonic()
        result = vsc(*STANDBY, env=dict(os.environ, TMPDIR=str(tmp)), timeout=60)
        assert_one_line_refusal(result, "tvsc_controller_standby.lock", f"locked by process {holder.pid}")
        assert time.monotonic() - started < 20
    finally:
        holder.kill()
        holder.wait(timeout=10)


# -- 3. sizes bounded before work ------------------------------------------------------------------------------

@pytest.mark.parametrize("options, words", [
    (["--fps", "0"], "--fps 0"), (["--fps", "-1"], "--fps -1"), (["--fps", "1e9"], "--fps 1e+09"),
    (["--fps", "nan"], "--fps nan"), (["--frames", "0"], "--frames 0"), (["--frames", "-3"], "--frames -3"),
    (["--frames", "10000000"], "--frames 10000000")])
def test_animate_sizes_are_refused_before_the_bag_is_read(tmp_path, good_bag, options, words):  # noqa: F811
    out = tmp_path / "arm.png"
    started = time.monotonic()
    assert_one_line_refusal(vsc("animate", good_bag, "--out", out, *options), words)
    assert time.monotonic() - started < 20 and list(tmp_path.iterdir()) == []


def test_design_samples_are_bounded_by_memory_up_front(tmp_path):
    for samples in ("1000000000", "20000000"):
        started = time.monotonic()
        result = vsc("design", "tvsc_two_link", "--samples", samples, "--out", tmp_path / "d.yaml")
        assert_one_line_refusal(result, f"--samples {samples}", "GB", "available")
        assert time.monotonic() - started < 20   # refused before any draw (the issue: OOM at 23.6 GB)
    assert list(tmp_path.iterdir()) == []


# -- 4. one line, not a traceback ------------------------------------------------------------------------------

URDF = Path(__file__).resolve().parents[1] / "urdf" / "two_link.urdf"


@pytest.mark.parametrize("command, words", [
    (["design", "tvsc_two_link", "--vary", "plant.mass_scale[9]=uniform(1,2)"], ("mass_scale", "2 elements")),
    (["design", "tvsc_two_link", "--seed", "-1"], ("--seed", ">= 0"))])
def test_design_input_errors_are_one_line(tmp_path, command, words):
    assert_one_line_refusal(vsc(*command), *words)


@pytest.mark.parametrize("declaration", ['<!DOCTYPE robot [ <!ENTITY m "1.0"> ]>', "<!DOCTYPE robot>"])
def test_a_urdf_with_a_doctype_or_entity_is_refused_before_any_parser(tmp_path, declaration):
    text = URDF.read_text()
    start = text.index("<robot")
    urdf = tmp_path / "arm.urdf"
    body = text[start:].replace('<mass value="', '<mass value="&m;', 1) if "ENTITY" in declaration else text[start:]
    urdf.write_text(text[:start] + declaration + "\n" + body)
    result = vsc("simulate", "tvsc_two_link_urdf", "--set", f"urdf_file={urdf}", "--duration", "0.05")
    assert_one_line_refusal(result, str(urdf), "DOCTYPE")


def test_an_interrupt_while_vsc_ros_imports_its_commands_is_exit_130_in_one_line():
    """SIGINT as soon as the command modules are being imported (numpy mapped into the process; earlier than
    that the interpreter runs its own start-up, not vsc-ros): exit 130 and one line."""
    process = subprocess.Popen(VSC + ["simulate", "tvsc_two_link", "--duration", "30"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    maps = Path(f"/proc/{process.pid}/maps")
    deadline = time.monotonic() + 60
    while "numpy" not in maps.read_text() and time.monotonic() < deadline:
        time.sleep(0.001)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert len(stderr.strip().splitlines()) == 1 and "interrupted" in stderr and "Traceback" not in stderr


# -- 5. messages that name the cause ---------------------------------------------------------------------------

def test_a_bag_whose_mcap_is_a_fifo_is_called_so_not_missing(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    os.mkfifo(bag / "bag_0.mcap")
    for path in (bag, bag / "bag_0.mcap"):
        result = vsc("analyze", path, "--no-figures", timeout=30)   # a FIFO opened for reading would block
        assert_one_line_refusal(result, "is a FIFO", "not a regular file")
        assert "missing" not in result.stderr
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0.mcap"]


def test_design_verify_leaves_no_dask_scratch_space(tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    result = vsc("design", "tvsc_two_link", "--samples", "4", "--verify", "1", "--workers", "1",
                 env=dict(os.environ, TMPDIR=str(tmp)), timeout=300)
    assert result.returncode == 0, result.stderr
    assert list(tmp.iterdir()) == []


def test_bag_recover_removes_planted_symlinks_at_its_temporary_names_and_writes_through_none(tmp_path):
    from test_bag_recover import killed_bag

    bag = killed_bag(tmp_path, 1.0)
    mcap = next(bag.glob("*.mcap"))
    (tmp_path / "mine.txt").write_text("mine\n")
    for name in (mcap.name + ".recovering", "metadata.yaml.tmp"):
        os.symlink(tmp_path / "mine.txt", bag / name)
    result = vsc("bag", "recover", bag)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "mine.txt").read_text() == "mine\n"
    assert not any(p.is_symlink() for p in bag.iterdir()) and not list(bag.glob("*.recovering"))
    assert vsc("bag", "info", bag).returncode == 0


@pytest.mark.parametrize("command, words", [
    (["table", "--load", "{fifo}.npz"], "table file"),
    (["simulate", "tvsc_two_link", "--set", "table.file={fifo}.npz", "--duration", "0.1"], "table file"),
    (["simulate", "{fifo}.yaml"], "scenario file"),
    (["simulate", "tvsc_two_link_urdf", "--set", "urdf_file={fifo}.urdf", "--duration", "0.1"], "URDF file")])
def test_an_input_file_that_is_a_fifo_is_called_so_and_never_blocks(tmp_path, command, words):
    for suffix in (".npz", ".yaml", ".urdf"):
        os.mkfifo(tmp_path / f"in{suffix}")
    result = vsc(*[part.format(fifo=tmp_path / "in") for part in command], timeout=60)
    assert_one_line_refusal(result, words, "is a FIFO, not a regular file")
