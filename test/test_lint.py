"""The tree passes the project's linter: ``ruff check`` (the venv's pinned ruff) with the rules of ruff.toml."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: ruff is a pinned test dependency (requirements.txt): its absence is a setup error, not a skip
RUFF = [sys.executable, "-m", "ruff"]


def _ruff(*args, **kwargs) -> subprocess.CompletedProcess:
    # --no-cache: a test writes nothing into the checkout
    return subprocess.run([*RUFF, "check", "--no-cache", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, **kwargs)


def test_the_tree_passes_ruff_check():
    result = _ruff(str(ROOT))
    assert result.returncode == 0, f"ruff check (ruff.toml's rules):\n{result.stdout}{result.stderr}"


def test_the_configured_rules_catch_what_they_are_for():
    """The rules the tree passes are the ones ruff.toml states: a file breaking each of them, linted as if it were
    in the tree, is refused, naming the rule."""
    bad = "import os\nx = 1; y = 2\nline = '" + "a" * 120 + "'\nprint(undefined)\n"
    result = _ruff("--stdin-filename", str(ROOT / "vsc_ros" / "lint_probe.py"), "--output-format", "concise", "-",
                   input=bad)
    assert result.returncode == 1, result.stdout + result.stderr
    for code in ("F401", "E702", "E501", "F821"):
        assert f" {code} " in result.stdout, (code, result.stdout)
