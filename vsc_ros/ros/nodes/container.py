"""``vsc_container``: several vsc_ros nodes composed in one process on one executor.

As rclcpp's component containers do it: every node stays its own ROS node (same names, topics,
parameters and services as in separate processes: ``ros2 node list`` cannot tell), but all share one
process, one DDS participant and one executor, so a message between them skips the loopback stack.
``plant_sim``, if present, drives the loop (the process ends when its run does, after every node's
shutdown report; the recorder closes its bag last).

Usage (names in any order; parameters as for the separate executables, one file for all, with
per-node sections where a value is for one node only)::

    ros2 run vsc_ros vsc_container plant_sim trajectory_publisher tvsc_controller mcap_recorder \\
        --ros-args --params-file config/tvsc_two_link.yaml -p mode:=realtime
"""
from __future__ import annotations

import importlib
import sys

from vsc_ros.ros.interface import CONTAINER, NODE, NODES
from vsc_ros.ros.runtime import run_nodes


def node_factories(names) -> list:
    """The classes of ``names`` in the node table's start order; SystemExit naming an unknown or repeated node."""
    names = list(names)
    unknown = [n for n in names if n not in NODE]
    if unknown or not names:
        raise SystemExit(f"{CONTAINER.executable}: unknown node(s) {unknown}; composable: {', '.join(NODE)}"
                         if unknown else f"{CONTAINER.executable}: name the nodes to compose, e.g. plant_sim "
                         "trajectory_publisher tvsc_controller mcap_recorder")
    if len(set(names)) != len(names):
        raise SystemExit(f"{CONTAINER.executable}: a node named twice in {names}")
    return [getattr(importlib.import_module(spec.module), spec.class_name)
            for spec in NODES if spec.executable in names]


def main(args=None) -> int:
    argv = list(sys.argv if args is None else args)
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    names = [a for a in argv[1:split] if not a.startswith("-")]
    try:
        factories = node_factories(names)
    except SystemExit as error:
        print(error.code, file=sys.stderr)
        return 2
    return run_nodes(factories, argv)


if __name__ == "__main__":
    raise SystemExit(main())
