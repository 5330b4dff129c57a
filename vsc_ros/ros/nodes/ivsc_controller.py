"""``ivsc_controller``: IVSC (paper 003): integral sliding-mode control."""
from vsc_ros.ros.nodes.controller_node import ControllerNode
from vsc_ros.ros.runtime import run_node


class IvscController(ControllerNode):
    def __init__(self):
        super().__init__("ivsc_controller", kinds=("ivsc",))


def main(args=None) -> int:
    return run_node(IvscController, args)


if __name__ == "__main__":
    raise SystemExit(main())
