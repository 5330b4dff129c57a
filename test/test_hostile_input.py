"""Hostile input (issue 20): each input is refused in one line with a non-zero exit, writes nothing outside
its output and leaves nothing behind. The real ``vsc-ros`` executable is run in its own process."""
import hashlib
import io
import os
import shutil
import struct
import subprocess
import time
from pathlib import Path

import pytest

from helpers import VSC, assert_one_line_refusal, vsc
from test_node_boundary import ros  # noqa: F401  (the fixture: one ROS domain, real node processes)


def tree(path: Path) -> dict:
    """Every file under ``path`` with its content hash and mode: to show nothing was written or changed."""
    return {str(p.relative_to(path)): (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None,
                                       p.lstat().st_mode)
            for p in sorted(path.rglob("*"))}


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory):
    from vsc_ros import scenarios
    from vsc_ros.analysis.synthetic import write_simulation_bag

    params = scenarios.apply_overrides(scenarios.load("tvsc_two_link"), ["duration=1"])
    bag = tmp_path_factory.mktemp("good") / "bag"
    write_simulation_bag(scenarios.run_simulation(scenarios.build(params)), params, bag)
    return bag


def top_level_records(data: bytes):
    """(opcode, start of the record's content, end) of each record of the data section."""
    offset, out = 8, []
    while offset < len(data):
        opcode, length = struct.unpack_from("<BQ", data, offset)
        out.append((opcode, offset + 9, offset + 9 + length))
        if opcode == 0x02:  # footer
            break
        offset += 9 + length
    return out


def flipped_copy(good: Path, dest: Path, where) -> Path:
    shutil.copytree(good, dest)
    mcap = dest / "bag_0.mcap"
    data = bytearray(mcap.read_bytes())
    data[where(data)] ^= 0x10
    mcap.write_bytes(bytes(data))
    return dest


def _changes_the_chunk(record: bytes, at: int) -> bool:
    """Flipping the byte ``at`` of a chunk record's content changes what it decompresses to, or breaks it.

    Not every flip does: zstd ignores some bits (measured: 24 of 36,717 positions of one chunk decompress
    to the same bytes), and a reader is right to read such a chunk as good. CI once drew one (stop 35).
    The judge is ``zstandard`` itself, not the code under test."""
    import zstandard

    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk

    good = Chunk.read(ReadDataStream(io.BytesIO(record)))
    bad = bytearray(record)
    bad[at] ^= 0x10
    try:
        flipped = Chunk.read(ReadDataStream(io.BytesIO(bytes(bad))))
        assert good.compression == "zstd", good.compression
        plain = zstandard.ZstdDecompressor().decompress(good.data, max_output_size=good.uncompressed_size)
        return zstandard.ZstdDecompressor().decompress(
            flipped.data, max_output_size=good.uncompressed_size) != plain
    except (zstandard.ZstdError, ValueError, struct.error):
        return True


def chunk_bytes(data):
    """One byte inside the compressed data of every chunk whose flip changes the chunk, each one its own case:
    the first from the middle of the chunk on."""
    out = []
    for opcode, start, end in top_level_records(data):
        if opcode == 0x06:
            at = next(i for i in range((start + end) // 2, end) if _changes_the_chunk(data[start:end], i - start))
            out.append(at)
    return out


# -- 1. a corrupted bag is refused, naming the chunk, by every reader of bag bytes --------------------------

@pytest.mark.parametrize("chunk", range(5))
def test_a_bit_flipped_in_any_chunk_is_refused_by_analyze_info_and_recover(good_bag, tmp_path, chunk):
    chunks = chunk_bytes(good_bag.joinpath("bag_0.mcap").read_bytes())
    assert len(chunks) == 5
    bad = flipped_copy(good_bag, tmp_path / "bad", lambda data: chunk_bytes(data)[chunk])
    before = tree(tmp_path)
    for command in (["analyze", bad], ["analyze", bad / "bag_0.mcap"], ["bag", "info", bad],
                    ["bag", "recover", bad], ["compare", good_bag, bad, "--out", tmp_path / "cmp"]):
        result = vsc(*command)
        assert_one_line_refusal(result, "fail their CRC check", "chunk at byte")
        assert result.stdout == ""
    assert tree(tmp_path) == before   # no figures, no compare folder, the bag untouched


def test_a_bit_flipped_that_zstd_ignores_reads_as_the_good_bag(good_bag, tmp_path):
    """The other side of the case above: a flip that leaves every chunk's content as it was is no corruption."""
    data = good_bag.joinpath("bag_0.mcap").read_bytes()
    opcode, start, end = next(r for r in top_level_records(data) if r[0] == 0x06)
    harmless = next(i for i in range(start + 64, end) if not _changes_the_chunk(data[start:end], i - start))
    bad = flipped_copy(good_bag, tmp_path / "bad", lambda _data: harmless)
    assert bad.joinpath("bag_0.mcap").read_bytes() != data
    good_info, bad_info = vsc("bag", "info", good_bag), vsc("bag", "info", bad)
    assert bad_info.returncode == 0, bad_info.stderr
    assert bad_info.stdout.replace(str(bad), "") == good_info.stdout.replace(str(good_bag), "")


def test_a_bit_flipped_in_the_summary_is_refused(good_bag, tmp_path):
    def in_summary(data):
        summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
        return summary_start + 20
    bad = flipped_copy(good_bag, tmp_path / "bad", in_summary)
    before = tree(tmp_path)
    for command in (["analyze", bad], ["bag", "info", bad], ["bag", "recover", bad]):
        assert_one_line_refusal(vsc(*command), "summary section fails its CRC check")
    assert tree(tmp_path) == before


def test_the_good_bag_still_reads(good_bag):
    result = vsc("bag", "info", good_bag)
    assert result.returncode == 0 and "closed" in result.stdout, result.stderr


# -- 2. nothing a bag's metadata names may lie outside the bag --------------------------------------------

def provisional_bag_naming(good_bag: Path, root: Path, name_for) -> Path:
    """A not-closed bag whose metadata.yaml lists ``name_for(victim)`` instead of its own file."""
    victim = root / "victim" / "v.mcap"
    victim.parent.mkdir()
    shutil.copy(good_bag / "bag_0.mcap", victim)
    bag = root / "bag"
    bag.mkdir()
    meta = (good_bag / "metadata.yaml").read_text()
    assert "- bag_0.mcap" in meta and "closed: 'true'" in meta
    meta = meta.replace("- bag_0.mcap", f"- {name_for(victim, bag)}").replace("closed: 'true'", "closed: 'false'")
    (bag / "metadata.yaml").write_text(meta)
    return bag


@pytest.mark.parametrize("how", ["relative", "absolute", "symlink"])
def test_metadata_naming_a_file_outside_the_bag_is_refused(good_bag, tmp_path, how):
    def name_for(victim, bag):
        if how == "symlink":
            os.symlink(victim, bag / "bag_0.mcap")
            return "bag_0.mcap"
        return "../victim/v.mcap" if how == "relative" else str(victim)
    bag = provisional_bag_naming(good_bag, tmp_path, name_for)
    before = tree(tmp_path)
    for command in (["bag", "recover", bag], ["bag", "info", bag], ["analyze", bag], ["analyze", "--recover", bag]):
        assert_one_line_refusal(vsc(*command), "outside the bag directory")
    assert tree(tmp_path) == before   # the victim untouched, nothing written into the bag either


# -- 3. non-finite efforts: gains bounded in the schema; a controller that produced any fails the run ------

@pytest.mark.parametrize("setting", ["beta=1e308", "c=[1e6,1]", "boundary_layer=1e300"])
def test_absurd_gains_are_refused_by_simulate_and_run_alike(tmp_path, setting):
    for command in (["simulate", "tvsc_two_link", "--duration", "0.2"],
                    ["run", "tvsc_two_link", "--duration", "0.2", "--out", tmp_path / "run"]):
        assert_one_line_refusal(vsc(*command, "--set", setting, cwd=tmp_path), "must be <=")
    assert list(tmp_path.iterdir()) == []   # no run folder, nothing else


@pytest.mark.ros
def test_a_controller_that_sent_zero_for_non_finite_efforts_fails_the_run_with_the_count(ros, monkeypatch):  # noqa: F811  (ros: the fixture imported above)
    """A finite state IVSC's law overflows on (1e308 rad/s, as a broken driver could send): the real node
    answers zero, counts it, reports the count at shutdown, and the run's check fails on that report."""
    import numpy as np
    import test_node_boundary
    from test_node_boundary import REFERENCE, ControllerLink, reference_msg, state_msg
    from vsc_ros.orchestration.bringup import nonfinite_effort_failure
    from vsc_ros.ros import protocol

    monkeypatch.setattr(test_node_boundary, "CONFIG", test_node_boundary.ROOT / "config" / "ivsc_two_link.yaml")
    process = ros.start("ivsc_controller", "-p", "mode:=realtime", "-p", "stale_periods:=100000")
    link = ControllerLink(ros, "ivsc_controller")
    link.wait_connected()
    good = link.first_answer(reference_msg(0, *REFERENCE), state_msg(0, [0.1, 0.3], [0.4, -0.7]))
    assert np.all(np.isfinite(good)) and np.any(good != 0)
    for k in (1, 2, 3):
        np.testing.assert_array_equal(link.ask(state_msg(k, [0.1, 0.3], [1e308, -1e308])), [0.0, 0.0])
    assert process.stop() is None
    (report,) = protocol.reports(process.out_path.read_text())
    assert report["nonfinite_efforts"] == 3 and report["first_nonfinite_s"] == pytest.approx(0.002)
    reason = nonfinite_effort_failure({report["node"]: report})
    assert reason == ("the control law diverged: ivsc_controller produced 3 non-finite efforts "
                      "(first at t = 0.0020 s) and sent zero effort instead")
    assert nonfinite_effort_failure({report["node"]: dict(report, nonfinite_efforts=0)}) is None


# -- 4. sizes: tables --------------------------------------------------------------------------------------

@pytest.mark.parametrize("step, words", [("1e-6", "must be >= 0.01"), ("1e-7", "must be >= 0.01"),
                                         ("0.01", "36001^2 = 1.3e+09 table cells"),
                                         ("0.1", "3601^2 = 1.3e+07 table cells")])
def test_table_step_is_bounded_before_any_allocation(tmp_path, step, words):
    out = tmp_path / "tables.npz"
    # 1.5 GB of address space: the 5.7 GB this once allocated would end in MemoryError, not the refusal
    limited = ["bash", "-c", 'ulimit -v 1500000 && exec "$@"', "bash", *VSC, "table", "--step-deg", step,
               "--out", str(out)]
    result = subprocess.run(limited, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert_one_line_refusal(result, words)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.ros
def test_a_running_controller_refuses_a_live_table_it_cannot_build_in_time(ros):  # noqa: F811  (ros: the fixture imported above)
    from rclpy.parameter import Parameter
    from test_node_boundary import REFERENCE, _set, moving_q, reference_msg, start_controller, state_msg
    from rclpy.parameter_client import AsyncParameterClient

    process, link = start_controller(ros, "-p", "stale_periods:=100000")
    client = AsyncParameterClient(ros.node, "tvsc_controller")
    assert client.wait_for_services(timeout_sec=10.0)
    link.first_answer(reference_msg(0, *REFERENCE), state_msg(0, moving_q(0)))
    double = Parameter.Type.DOUBLE
    refused = _set(ros, client, "table.step_deg", double, 1e-6)
    assert not refused.successful and "out of range Min: 0.01" in refused.reason
    for step, cells in ((0.1, "3601^2 = 1.3e+07"), (1.0, "361^2 = 1.3e+05")):
        asked = time.monotonic()
        refused = _set(ros, client, "table.step_deg", double, step)
        assert not refused.successful and f"{cells} table cells" in refused.reason and "40,000" in refused.reason
        assert time.monotonic() - asked < 1.0, "refused only after building"
    link.ask(state_msg(1, moving_q(1)), timeout=1.0)          # the loop goes on
    assert _set(ros, client, "table.step_deg", double, 5.0).successful   # 73^2 cells: built live
    link.ask(state_msg(2, moving_q(2)), timeout=5.0)
    assert process.popen.poll() is None


# -- 4, 5, 6. study sizes, endpoints and options: refused before any work ---------------------------------

@pytest.mark.parametrize("options, words", [
    (["--samples", "4", "--workers", "1000"], "--workers 1000 is more than the study's 4 simulation(s)"),
    (["--samples", "2000", "--workers", "1000"], "more than 4 per core of this machine"),
    (["--samples", "0"], "--samples must be >= 1"),
    (["--samples", "100000000", "--duration", "0.001"], "100000000 samples x 1 scenario(s) need about 800 GB"),
    (["--samples", "4", "--metric", "bogus"], "--metric bogus: not a metric"),
    (["--samples", "4", "--controllers", "tvsc", "--metric", "max_ideal_deviation_rad"], "defines no ideal response"),
    (["--samples", "4", "--tolerance", "nan"], "--tolerance must be a finite number > 0"),
    (["--samples", "4", "--tolerance", "-1"], "--tolerance must be a finite number > 0"),
    (["--samples", "4", "--seed", "-3"], "--seed must be >= 0"),
    (["--samples", "4", "--controllers", ","], "names no controller"),
    (["--samples", "4", "--out", "/proc/vsc-ros-study"], "--out /proc/vsc-ros-study: cannot create it"),
    (["--samples", "4", "--out", "not-a-dir/study"], "not-a-dir is not a directory"),
])
def test_montecarlo_options_are_refused_before_any_work(tmp_path, options, words):
    (tmp_path / "not-a-dir").write_text("a file")
    before = tree(tmp_path)
    result = vsc("montecarlo", "tvsc_two_link", *options, cwd=tmp_path, timeout=60)
    assert_one_line_refusal(result, words)
    assert tree(tmp_path) == before   # no runs/, no staging folder


@pytest.mark.parametrize("speaks", [False, True])
def test_a_scheduler_address_that_is_no_dask_scheduler_fails_within_the_connect_timeout(tmp_path, speaks):
    import socket
    import threading

    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    accepted = []

    def serve():
        try:
            while True:
                connection, _ = listener.accept()
                accepted.append(connection)
                if speaks:
                    connection.sendall(b"HTTP/1.0 200 OK\r\n\r\nhello\r\n")
        except OSError:
            return

    threading.Thread(target=serve, daemon=True).start()
    try:
        for command in (["montecarlo", "tvsc_two_link", "--samples", "2"],
                        ["sweep", "tvsc_two_link", "--vary", "beta=30"]):
            result = vsc(*command, "--scheduler", f"tcp://127.0.0.1:{port}", cwd=tmp_path, timeout=90)
            assert_one_line_refusal(result, f"tcp://127.0.0.1:{port}")
            assert "Dask" in result.stderr
    finally:
        listener.close()
        for connection in accepted:
            connection.close()
    assert accepted, "the study never tried the address"
    assert list(tmp_path.iterdir()) == []


def test_sweep_workers_are_bounded_by_its_grid(tmp_path):
    result = vsc("sweep", "tvsc_two_link", "--vary", "beta=30", "--vary", "beta=60", "--workers", "3", cwd=tmp_path)
    assert_one_line_refusal(result, "--workers 3 is more than the study's 2 simulation(s)")


def test_a_study_writes_its_folder_as_a_run_folder_and_leaves_nothing_beside_it(tmp_path):
    out = tmp_path / "studies" / "mc"
    # what a study SIGKILLed while writing leaves: its staging folder, named with its (now dead) pid
    dead = subprocess.Popen(["true"])
    dead.wait()
    killed = out.parent / f".mc-staging-{dead.pid}-k1ll3d"
    (killed / "figures").mkdir(parents=True)
    (killed / "tvsc_two_link.json").write_text("{}")
    live = out.parent / f".other-staging-{os.getpid()}-l1ve"   # a live process's: kept
    live.mkdir()
    result = vsc("montecarlo", "tvsc_two_link", "--samples", "2", "--duration", "0.05", "--workers", "1",
                 "--no-figures", "--out", out, cwd=tmp_path, timeout=180)
    assert result.returncode == 0, result.stderr
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask    # 0755 under umask 022, as run folders
    assert sorted(p.name for p in out.parent.iterdir()) == [live.name, "mc"]   # the dead one's removed, no new one


@pytest.mark.parametrize("rates, words", [("0", "a rate must be a finite number > 0 Hz, got 0"),
                                          ("abc", "'abc' is not a number (Hz)"),
                                          ("500,nan", "a rate must be a finite number > 0 Hz, got nan"),
                                          ("1e-9", "control_period must be <= 1.0"),
                                          ("7", "not a whole number of control periods")])
def test_bench_ros_rates_are_refused_before_any_run(tmp_path, rates, words):
    result = vsc("bench", "ros", "--rates", rates, "--duration", "0.5", cwd=tmp_path, timeout=60)
    assert_one_line_refusal(result, f"--rates {rates!r}", words)
    assert "running:" not in result.stderr and list(tmp_path.iterdir()) == []


# -- 7. quiet mismatches ------------------------------------------------------------------------------------

def test_compare_refuses_runs_of_different_arms(good_bag, tmp_path):
    from vsc_ros import scenarios
    from vsc_ros.analysis.synthetic import write_simulation_bag

    params = scenarios.apply_overrides(scenarios.load("ivsc_puma560"), ["duration=0.2"])
    puma = tmp_path / "puma"
    write_simulation_bag(scenarios.run_simulation(scenarios.build(params)), params, puma)
    before = tree(tmp_path)
    result = vsc("compare", good_bag, puma, "--out", tmp_path / "cmp", "--labels", "two", "puma")
    assert_one_line_refusal(result, "puma has joints puma_joint1, puma_joint2, puma_joint3 and two has "
                                    "joint1, joint2", "only runs of one arm")
    assert tree(tmp_path) == before   # no compare folder


def test_a_vary_or_set_that_acts_on_nothing_is_refused(tmp_path):
    term = "plant.payload_position[1]=uniform(0,0.1)"
    assert_one_line_refusal(vsc("montecarlo", "ivsc_puma560", "--samples", "2", "--vary", term, cwd=tmp_path),
                            "varies nothing", "plant.payload_mass > 0")
    assert_one_line_refusal(vsc("simulate", "ivsc_puma560", "--duration", "0.1", "--set",
                                "plant.payload_position=[0.1,0,0]", cwd=tmp_path), "no effect", "payload_mass > 0")
    assert list(tmp_path.iterdir()) == []
    # with a payload, or with its mass varied too, the position acts and is taken
    with_mass = vsc("simulate", "ivsc_puma560", "--duration", "0.1", "--set", "plant.payload_mass=1",
                    "--set", "plant.payload_position=[0.1,0,0]", cwd=tmp_path)
    assert with_mass.returncode == 0, with_mass.stderr
    from vsc_ros.studies import montecarlo
    base = montecarlo.study_rows_base("ivsc_puma560", [], 0.1)
    montecarlo.check_variations_act(base, [montecarlo.parse_variation(term),
                                           montecarlo.parse_variation("plant.payload_mass=uniform(0.5,1)")])


def test_an_unfinished_bag_with_a_corrupt_chunk_skips_it_by_name_and_recovers_the_rest(tmp_path):
    from mcap.records import Message
    from mcap.stream_reader import StreamReader, breakup_chunk
    from rosbags.highlevel import AnyReader
    from vsc_ros import scenarios
    from vsc_ros.analysis.synthetic import write_simulation_bag
    from vsc_ros.bag.reader import open_bag

    params = scenarios.apply_overrides(scenarios.load("tvsc_two_link"), ["duration=1"])
    open_one = tmp_path / "open"
    writer = write_simulation_bag(scenarios.run_simulation(scenarios.build(params)), params, open_one,
                                  stop_after=900, close=False, autoflush_period_s=None)
    writer.flush()   # then abandoned, as a killed recorder's writer is: what is on disk is a killed recording
    cut = tmp_path / "cut"
    shutil.copytree(open_one, cut)
    (mcap,) = cut.glob("*.mcap")
    data = mcap.read_bytes()
    chunks = [start - 9 for opcode, start, _end in top_level_records(data) if opcode == 0x06]
    assert len(chunks) >= 3
    offset = chunks[1]
    chunk = next(StreamReader(io.BytesIO(data[offset:]), skip_magic=True, emit_chunks=True).records)
    in_chunk = sum(isinstance(r, Message) for r in breakup_chunk(chunk, validate_crc=True))
    readable = open_bag(cut).message_count
    flipped = bytearray(data)
    flipped[offset + 9 + 60] ^= 0x10
    mcap.write_bytes(bytes(flipped))

    info = vsc("bag", "info", cut)
    assert info.returncode == 0 and f"skipped chunk at byte {offset}" in info.stdout, info.stdout + info.stderr
    analyzed = vsc("analyze", cut, "--no-figures", "--allow-degraded")   # cut: it ends early (issue 30)
    assert analyzed.returncode == 0 and f"chunk at byte {offset}" in analyzed.stderr, analyzed.stderr
    recovered = vsc("bag", "recover", cut)
    assert recovered.returncode == 0, recovered.stderr
    assert f"failed their CRC check and were skipped: chunk at byte {offset}" in recovered.stdout
    bag = open_bag(cut)
    assert bag.closed and bag.message_count == readable - in_chunk
    with AnyReader([cut]) as reader:   # an independent reader reads the rewritten bag whole
        assert reader.message_count == readable - in_chunk


@pytest.mark.ros
def test_lockstep_and_simulate_agree_on_a_law_that_diverges_within_the_bounds(tmp_path):
    setting = "c=[1e5,1e5]"   # in the schema's bounds, but 100 / Ts: the sampled loop is unstable
    simulated = vsc("simulate", "tvsc_two_link", "--duration", "0.2", "--set", setting, cwd=tmp_path)
    assert_one_line_refusal(simulated, "plant state diverged at t = 0.0270 s")
    ran = vsc("run", "tvsc_two_link", "--duration", "0.2", "--set", setting, "--out", tmp_path / "run",
              cwd=tmp_path, timeout=180)
    assert_one_line_refusal(ran, "plant state diverged at t = 0.0270 s")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize("options, words", [(["--scale", "1e9"], "need about 6.55e+07 GB"),
                                            (["--scale", "nan"], "--scale must be a finite number > 0"),
                                            (["--workers", "1000"], "--workers 1000 is more than the study's 256"),
                                            (["--workers", "0"], "--workers must be >= 1")])
def test_bench_montecarlo_sizes_are_refused_before_any_cluster(tmp_path, options, words):
    assert_one_line_refusal(vsc("bench", "montecarlo", *options, cwd=tmp_path, timeout=60), words)
    assert list(tmp_path.iterdir()) == []


def test_a_table_file_with_non_finite_or_oversized_arrays_is_refused(tmp_path):
    import zipfile

    import numpy as np

    good = tmp_path / "good.npz"
    assert vsc("table", "--out", good, cwd=tmp_path).returncode == 0
    with np.load(good) as data:
        arrays = {name: data[name] for name in data.files}
    arrays["tau"][3, 4, 1] = np.inf
    bad = tmp_path / "inf.npz"
    np.savez(bad, **arrays)
    big = tmp_path / "big.npz"   # 1.1 GB of zeros, written and compressed piecewise (never in memory)
    with zipfile.ZipFile(big, "w", zipfile.ZIP_DEFLATED) as archive:
        with archive.open("tau.npy", "w", force_zip64=True) as member:
            for _ in range(1100):
                member.write(bytes(1_000_000))
    before = tree(tmp_path)
    for path, words in ((bad, "table tau holds NaN or Inf"), (big, "unpack to 1.1 GB, more than the 1 GB")):
        assert_one_line_refusal(vsc("table", "--load", path, cwd=tmp_path), words)
        assert_one_line_refusal(vsc("simulate", "tvsc_two_link", "--duration", "0.1", "--set", f"table.file={path}",
                                    cwd=tmp_path), words)
    assert tree(tmp_path) == before
