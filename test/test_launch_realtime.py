"""``ros2 launch ... mode:=realtime`` schedules the loop by default, and its launch arguments set or turn it off
(issue 33). Real Jazzy launch of a colcon install (test_jazzy_install.py); the priorities the nodes applied are
their shutdown reports' ``scheduling`` (what the kernel accepted: ``apply_scheduling`` reports only what it
set), expected as documented (docs/realtime-and-faults.md: plant 60, controller 50)."""
from __future__ import annotations

import os

import pytest
from test_jazzy_install import install  # noqa: F401  (the module's colcon build)
from test_jazzy_install import pytestmark as needs_ros2
from test_ros2_launch import launch

pytestmark = [pytest.mark.ros, needs_ros2,
              pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE here")]


#: the CPUs given to the launch; by default the plant on the next-to-last, the controller on the last
#: (docs/realtime-and-faults.md)
ALLOWED = sorted(os.sched_getaffinity(0))
PLANT_CPU, CONTROLLER_CPU = (ALLOWED[-2], ALLOWED[-1]) if len(ALLOWED) >= 2 else (-1, -1)


@pytest.mark.parametrize("extra, plant, controller, locked, cpus, latency", [
    ("", 60, 50, True, (PLANT_CPU, CONTROLLER_CPU), 0),
    ("plant_priority:=70 controller_priority:=0 lock_memory:=false "
     f"plant_cpu:=-1 controller_cpu:={ALLOWED[0]} cpu_dma_latency:=-1", 70, 0, False, (-1, ALLOWED[0]), -1),
])
def test_a_realtime_launch_schedules_the_loop_as_its_arguments_say(install, tmp_path, extra, plant, controller,  # noqa: F811
                                                                   locked, cpus, latency):
    _, reports = launch(install, tmp_path, "tvsc_two_link", "realtime", "false", duration="1.0", extra=extra)
    assert reports["plant_sim"]["scheduling"] == {"thread_priority": plant, "cpu_affinity": cpus[0],
                                                  "lock_memory": locked, "cpu_dma_latency": latency}
    assert reports["tvsc_controller"]["scheduling"] == {"thread_priority": controller, "cpu_affinity": cpus[1],
                                                        "lock_memory": locked, "cpu_dma_latency": latency}
