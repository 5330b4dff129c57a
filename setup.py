import importlib.util
import os
import sys
from glob import glob

from setuptools import find_packages, setup

package_name = "vsc_ros"



def _node_executables() -> dict:
    """Every node executable, from THE node table (vsc_ros/ros/interface.py), read by path: setup.py must not
    import the package (its dependencies need not be installed when it is built)."""
    spec = importlib.util.spec_from_file_location("_vsc_ros_interface", os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "vsc_ros", "ros", "interface.py"))
    interface = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = interface   # dataclasses look the module up while the class is made
    spec.loader.exec_module(interface)
    return {node.executable: f"{node.module}:main" for node in interface.EXECUTABLES}


# `ros2 run vsc_ros <name>` on a colcon install, a console script on pip
NODE_EXECUTABLES = _node_executables()

# The control laws this package ships, registered as any other package registers its own
# (docs/adding-a-controller.md): a scenario's `controller: NAME` picks one (vsc_ros/core/control/registry.py).
CONTROLLER_PLUGINS = {
    "tvsc": "vsc_ros.core.control.tvsc:TVSC",
    "ivsc": "vsc_ros.core.control.ivsc:IVSC",
    "model_smc": "vsc_ros.core.control.baselines:ModelSMC",
    "computed_torque": "vsc_ros.core.control.baselines:ComputedTorque",
}

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        (os.path.join("share", package_name, "config"), glob("config/*.yaml")),
        (os.path.join("share", package_name, "urdf"), glob("urdf/*.urdf")),
        (os.path.join("share", package_name, "launch"), glob("launch/*.launch.py")),
    ],
    # PyPI names of what the code imports (pinned versions: requirements.txt); the ROS 2 packages
    # (rclpy, the message packages, launch) come through package.xml, as on any ROS install
    install_requires=["setuptools", "numpy", "pin", "pyyaml", "matplotlib", "mcap", "mcap-ros2-support", "rosbags",
                      "psutil", "mujoco", "pillow", "scipy"],
    # the Monte Carlo and sweep studies on Dask (vsc-ros montecarlo / sweep)
    extras_require={"studies": ["dask", "distributed", "pyarrow"]},
    # the Fast DDS profile ros2 launch and vsc-ros run point the nodes at (vsc_ros/orchestration/plan.py): a file
    package_data={"vsc_ros.orchestration": ["fastdds_udpv4_loopback.xml"]},
    zip_safe=False,
    maintainer="vsc_ros developers",
    maintainer_email="vsc_ros@example.org",
    description="Table look-up (TVSC) and integral (IVSC) variable structure control for robot arms, on ROS 2",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": ["vsc-ros = vsc_ros.cli.main:main"]
        + [f"{name} = {target}" for name, target in NODE_EXECUTABLES.items()],
        "vsc_ros.controllers": [f"{name} = {target}" for name, target in CONTROLLER_PLUGINS.items()],
    },
)
