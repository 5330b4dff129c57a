"""Scenario computed_torque_ur5 (config/computed_torque_ur5.yaml): plant, reference, controller and recorder.

    ros2 launch vsc_ros computed_torque_ur5.launch.py [mode:=lockstep|realtime] [record:=true|false] [bag_dir:=DIR]
"""
from vsc_ros.orchestration.launch_description import scenario_launch_description


def generate_launch_description():
    return scenario_launch_description("computed_torque_ur5")
