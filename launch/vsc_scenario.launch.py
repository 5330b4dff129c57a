"""Any scenario by name: plant, reference, controller and recorder of config/<scenario>.yaml.

    ros2 launch vsc_ros vsc_scenario.launch.py scenario:=<scenario> [mode:=lockstep|realtime] [record:=true|false]
        [bag_dir:=DIR]

The per-scenario launch files (<scenario>.launch.py) are this with the scenario fixed; all share
vsc_ros.orchestration.launch_description.
"""
from vsc_ros.orchestration.launch_description import any_scenario_launch_description


def generate_launch_description():
    return any_scenario_launch_description()
