"""Scenarios: the parameter schema, scenario files, and the factories that turn parameters into a run.

Layer: imports :mod:`vsc_ros.core` only (numpy, pinocchio, yaml; no rclpy). Everything above it (ROS
nodes, the bring-up, studies, the CLI) reads scenarios through this package's names:

* :mod:`~vsc_ros.scenarios.schema`: every parameter (type, range, choices, description) and when it acts;
* :mod:`~vsc_ros.scenarios.files`: ``config/*.yaml`` loaded and validated, ``--set`` overrides;
* :mod:`~vsc_ros.scenarios.factories`: arm, reference, tables, controller and simulation built from the
  parameters, one scenario or a batch of them.
"""
from vsc_ros.scenarios.factories import (
                                         ROW_PARAMETERS,
                                         Scenario,
                                         batch_key,
                                         build,
                                         build_arm,
                                         build_batch,
                                         build_control_loop,
                                         build_controller,
                                         build_reference,
                                         build_tables,
                                         check_fits,
                                         check_memory,
                                         controller_params,
                                         ideal_response,
                                         ivsc_gains,
                                         plant_options,
                                         plant_uncertainty,
                                         run_simulation,
                                         sample_count,
)
from vsc_ros.scenarios.files import (
                                         REQUIRED_PARAMETERS,
                                         ScenarioError,
                                         apply_overrides,
                                         config_dir,
                                         flatten,
                                         load,
                                         scenario_names,
                                         scenario_path,
                                         validate,
)
from vsc_ros.scenarios.schema import PARAMETERS, ParameterSpec, inert_reason, resolve_name

__all__ = ["PARAMETERS", "REQUIRED_PARAMETERS", "ROW_PARAMETERS", "ParameterSpec", "Scenario", "ScenarioError",
           "apply_overrides", "batch_key", "build", "build_arm", "build_batch", "build_control_loop",
           "build_controller", "build_reference", "build_tables", "check_fits", "check_memory", "config_dir",
           "controller_params", "flatten", "ideal_response",
           "inert_reason", "ivsc_gains", "load", "plant_options", "plant_uncertainty", "resolve_name",
           "run_simulation", "sample_count", "scenario_names", "scenario_path", "validate"]
