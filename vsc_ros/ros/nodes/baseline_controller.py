"""``baseline_controller``: Baselines: full-model sliding-mode control or computed torque (parameter controller)."""
from vsc_ros.ros.nodes.controller_node import ControllerNode
from vsc_ros.ros.runtime import run_node


class BaselineController(ControllerNode):
    def __init__(self):
        super().__init__("baseline_controller", kinds=("model_smc", "computed_torque"))


def main(args=None) -> int:
    return run_node(BaselineController, args)


if __name__ == "__main__":
    raise SystemExit(main())
