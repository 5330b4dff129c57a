"""``tvsc_controller``: TVSC (paper 000): table look-up sliding-mode control."""
from vsc_ros.ros.nodes.controller_node import ControllerNode
from vsc_ros.ros.runtime import run_node


class TvscController(ControllerNode):
    def __init__(self):
        super().__init__("tvsc_controller", kinds=("tvsc",))


def main(args=None) -> int:
    return run_node(TvscController, args)


if __name__ == "__main__":
    raise SystemExit(main())
