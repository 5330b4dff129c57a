"""Test-suite set-up: the ROS wheels' environment, test/helpers.py importable, and the ``ros`` marker.

The fast loop, every test that starts no ROS process (about 2 minutes; the README has the measured figure)::

    python -m pytest test -m "not ros" -q

``-m ros`` runs only the others; no ``-m`` runs everything (``make test``, CI).
"""
import os
import re
import sys
from pathlib import Path

# The ROS wheels' ament_index needs AMENT_PREFIX_PATH; the project sets it, never the user (exported empty: unset).
if not os.environ.get("AMENT_PREFIX_PATH"):
    os.environ["AMENT_PREFIX_PATH"] = sys.prefix

# helpers.py and the test modules that import each other: importable whatever pytest's import mode
_TEST_DIR = str(Path(__file__).resolve().parent)
if _TEST_DIR not in sys.path:
    sys.path.insert(0, _TEST_DIR)


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "ros: starts ROS processes (real rclpy nodes, `vsc-ros run`, ros2 / launch); "
        'deselect with -m "not ros" for the fast loop')


# Tests that start node processes themselves read their protocol lines (VSC_ROS_REPORT ...) from stdout, as
# `vsc-ros run` does (it sets this for its nodes); the test of what a person sees at `ros2 launch` unsets it.
os.environ.setdefault("VSC_ROS_PROTOCOL", "stdout")

# The TVSC table cache of the session's runs in a directory of its own, removed at the end: tests write nothing
# into the user's ~/.cache and do not start from what an earlier session left there.
if "VSC_ROS_TABLE_CACHE" not in os.environ:
    import atexit
    import shutil
    import tempfile

    _TABLE_CACHE = tempfile.mkdtemp(prefix="vsc_ros-test-tables-")
    os.environ["VSC_ROS_TABLE_CACHE"] = _TABLE_CACHE
    atexit.register(shutil.rmtree, _TABLE_CACHE, True)


# A node whose rclpy teardown hangs still ends (vsc_ros.runtime.teardown.bounded_teardown), so the test that started
# it can pass: the stacks it dumped would go unseen. Every node output a test kept as a file (launch logs, a run's
# log/*.err) is read at the end of the session; each dump is named in the summary (docs/known-limits.md).
#: faulthandler's first line (under launch each line begins with the process's "[name] ")
_TEARDOWN_DUMP = re.compile(r"^(?:\[[^\]\n]+\] )?Timeout \(\d+:\d\d:\d\d(?:\.\d+)?\)!$", re.MULTILINE)
_NODE_OUTPUT_SUFFIXES = (".log", ".err", ".out")


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    factory = getattr(config, "_tmp_path_factory", None)
    try:
        base = factory.getbasetemp() if factory is not None else None
    except (OSError, ValueError):
        base = None
    if base is None or not base.is_dir():
        return
    dumps = []
    for path in sorted(base.rglob("*")):
        if path.suffix not in _NODE_OUTPUT_SUFFIXES or path.is_symlink() or not path.is_file():
            continue
        if path.stat().st_size <= 20_000_000 and _TEARDOWN_DUMP.search(path.read_text(errors="replace")):
            dumps.append(path)
    terminalreporter.write_sep("-", f"teardown dumps in the nodes' outputs: {len(dumps)}")
    for path in dumps:
        terminalreporter.write_line(f"a node's teardown hung (its Python and native stacks): {path}")
