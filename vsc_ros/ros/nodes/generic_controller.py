"""``controller_node``: any registered control law, chosen by the scenario's ``controller`` parameter.

The laws are the entry points of the group ``vsc_ros.controllers`` (:mod:`vsc_ros.core.control.registry`): the
shipped ones and any another package registers (``docs/adding-a-controller.md``), so a law of your own runs with
``ros2 run vsc_ros controller_node --ros-args --params-file my_scenario.yaml`` and nothing edited here.
"""
from vsc_ros.ros.interface import GENERIC_CONTROLLER_NODE
from vsc_ros.ros.nodes.controller_node import ControllerNode
from vsc_ros.ros.runtime import run_node


class GenericController(ControllerNode):
    def __init__(self):
        super().__init__(GENERIC_CONTROLLER_NODE)


def main(args=None) -> int:
    return run_node(GenericController, args)


if __name__ == "__main__":
    raise SystemExit(main())
