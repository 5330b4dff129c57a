"""Scenario tvsc_panda (config/tvsc_panda.yaml): plant, reference, controller and recorder.

    ros2 launch vsc_ros tvsc_panda.launch.py [mode:=lockstep|realtime] [record:=true|false] [bag_dir:=DIR]
"""
from vsc_ros.orchestration.launch_description import scenario_launch_description


def generate_launch_description():
    return scenario_launch_description("tvsc_panda")
