import os
from glob import glob

from setuptools import find_packages, setup

package_name = "vsc_ros"

# Every node executable: `ros2 run vsc_ros <name>` on a colcon install, a console script on pip.
NODE_EXECUTABLES = {
    "plant_sim": "vsc_ros.ros.nodes.plant_sim:main",
    "trajectory_publisher": "vsc_ros.ros.nodes.trajectory_publisher:main",
    "tvsc_controller": "vsc_ros.ros.nodes.tvsc_controller:main",
    "ivsc_controller": "vsc_ros.ros.nodes.ivsc_controller:main",
    "baseline_controller": "vsc_ros.ros.nodes.baseline_controller:main",
    "mcap_recorder": "vsc_ros.ros.nodes.mcap_recorder:main",
    "vsc_container": "vsc_ros.ros.nodes.container:main",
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
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="vsc_ros developers",
    maintainer_email="vsc_ros@example.org",
    description="Table look-up (TVSC) and integral (IVSC) variable structure control for robot arms, on ROS 2",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": ["vsc-ros = vsc_ros.cli.main:main"]
        + [f"{name} = {target}" for name, target in NODE_EXECUTABLES.items()],
    },
)
