"""Hostile input (issue 20): each input is refused in one line with a non-zero exit, writes nothing outside
its output and leaves nothing behind. The real ``vsc-ros`` executable is run in its own process."""
import hashlib
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest

VSC = [sys.executable, "-m", "vsc_ros"]


def vsc(*args, timeout=120, cwd=None):
    return subprocess.run(VSC + [str(a) for a in args], capture_output=True, text=True, timeout=timeout, cwd=cwd)


def assert_one_line_refusal(result, *words):
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for word in words:
        assert word in lines[0], lines[0]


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


def chunk_bytes(data):
    """One byte inside the compressed data of every chunk, each one its own case."""
    return [(start + end) // 2 for opcode, start, end in top_level_records(data) if opcode == 0x06]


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
