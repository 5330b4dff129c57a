"""Scenario parameters (flattened, validated: :mod:`vsc_ros.scenarios.files`) turned into plant, controller
and reference, for one run (:func:`build`) or a batch of plants (:func:`build_batch`).

Angles are in degrees in the files (``*_deg``) and radians everywhere after :func:`build`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import psutil

from vsc_ros.core.control import registry
from vsc_ros.core.control.ivsc import gains_from_parameters, ideal_step_response, initial_integral_state
from vsc_ros.core.control.tables import TorqueTables
from vsc_ros.core.control.tvsc import tables_from_parameters
from vsc_ros.core.models import make_arm
from vsc_ros.core.reference import make_reference
from vsc_ros.core.simulation import Disturbance
from vsc_ros.scenarios.files import ScenarioError
from vsc_ros.scenarios.schema import value


# --- building the pieces ------------------------------------------------------------------------
def _get(params: dict, name: str):
    if name not in params:
        raise ScenarioError(f"scenario {params.get('scenario') or '?'!r} lacks the parameter {name!r}")
    return params[name]


def plant_uncertainty(params: dict):
    """The plant's point of the uncertainty space (scale factors, friction, payload), on top of ``plant.load``."""
    from vsc_ros.core.models.uncertainty import FIELD_NAMES, PlantUncertainty

    values = {name: params[f"plant.{name}"] for name in FIELD_NAMES if f"plant.{name}" in params}
    return PlantUncertainty(**{name: (tuple(v) if isinstance(v, list) else v) for name, v in values.items()})


def build_arm(params: dict, nominal: bool, uncertainties=None):
    """The controller's model (``nominal``) or the plant: the model with the plant's uncertainty applied.

    ``uncertainties``: a list of B points for a batch of B plants (default: the scenario's own point).
    """
    from vsc_ros.core.models.uncertainty import uncertain_plant

    options = {}
    name = _get(params, "arm")
    if name == "two_link":
        options["coriolis_sign"] = value(params, "plant.coriolis_sign")
    if name in ("puma560", "puma560_armstrong") and not nominal and value(params, "plant.load") != "none":
        options["load"] = params["plant.load"]
    if name == "puma560":
        options["inertia_reference"] = value(params, "puma560.inertia_reference")
    if name == "urdf":
        options["path"] = value(params, "urdf_file")
        options["locked_joints"] = value(params, "urdf.locked_joints")
        options["locked_positions"] = value(params, "urdf.locked_positions")
    try:
        arm = make_arm(name, **options)
        if nominal:
            return arm
        if value(params, "plant.balance_inertia"):
            from vsc_ros.core.models.pinocchio_arm import PinocchioArm
            from vsc_ros.core.models.uncertainty import balanced_plant
            if not isinstance(arm, PinocchioArm):
                raise ValueError(f"plant.balance_inertia: arm {name} is a closed form with no link inertias")
            arm = balanced_plant(arm)
        return uncertain_plant(arm, plant_uncertainty(params) if uncertainties is None else uncertainties)
    except (ValueError, FileNotFoundError) as error:
        raise ScenarioError(str(error)) from None


def build_reference(params: dict, n: int):
    kind = _get(params, "reference.type")
    def rad(name):
        return np.radians(_get(params, name))

    if kind == "sinusoid":
        options = dict(offset=rad("reference.offset_deg"), amplitude=rad("reference.amplitude_deg"),
                       angular_frequency=_get(params, "reference.angular_frequency"),
                       phase=rad("reference.phase_deg"))
    elif kind == "step":
        options = dict(initial=rad("reference.initial_deg"), final=rad("reference.final_deg"),
                       step_time=_get(params, "reference.step_time"))
    else:
        options = dict(position=rad("reference.final_deg"))
    try:
        return make_reference(kind, n, **options)
    except ValueError as error:
        raise ScenarioError(f"reference: {error}") from None


def build_tables(params: dict, model) -> TorqueTables:
    """The TVSC tables: loaded from ``table.file`` when set, else built from the nominal model."""
    try:
        return tables_from_parameters(params, model)
    except ValueError as error:
        raise ScenarioError(str(error)) from None


def ivsc_gains(params: dict, n: int):
    """IVSC's (c, k) per joint of the scenario (poles (29) or direct)."""
    try:
        return gains_from_parameters(params, n)
    except ValueError as error:
        raise ScenarioError(f"ivsc: {error}") from None


def ideal_response(params: dict, t, n: int):
    """The IVSC sliding-mode response (13)-(14) to the scenario's step, (N, n) rad, or ``None``.

    Defined for a step reference and IVSC gains (from poles or direct); the yardstick of paper 003
    Figs. 2-3 ("the response can almost be maintained"). It starts where the run starts: theta(0) =
    ``plant.initial_position_deg`` and the controller's z(0) (``ivsc.integral_start``), not at rest at
    the initial reference.
    """
    if params.get("reference.type") != "step" or params.get("controller") not in registry.readers("ivsc.gains_from"):
        return None
    try:
        c, k = ivsc_gains(params, n)
        position0 = _joint_vector(params, "plant.initial_position_deg", n, scale=math.pi / 180)
        # the controller's first velocity: measured, or 0 from a backward difference without history
        velocity0 = (_joint_vector(params, "plant.initial_velocity", n)
                     if value(params, "ivsc.velocity_source") == "measured" else np.zeros(n))
        integral0 = initial_integral_state(position0, velocity0, c, k, value(params, "ivsc.integral_start"))
        return ideal_step_response(t, c, k, np.radians(_get(params, "reference.initial_deg")),
                                   np.radians(_get(params, "reference.final_deg")),
                                   _get(params, "reference.step_time"),
                                   position0=position0, integral0=integral0)
    except (ScenarioError, ValueError):
        return None


def check_joint_arrays(params: dict, n: int) -> None:
    """ScenarioError listing every per-joint array of ``params`` whose length is neither 1 nor ``n``, by its full
    name (:func:`vsc_ros.scenarios.checks.joint_array_errors`), in one line."""
    from vsc_ros.scenarios.checks import joint_array_errors, refusal

    errors = joint_array_errors(params, n)
    if errors:
        raise ScenarioError(refusal(f"scenario {params.get('scenario') or '?'!r}", errors))


def build_controller(params: dict, model, previous=None):
    """The scenario's control law (its registered class's ``from_parameters``) around the nominal ``model``.

    ``previous``: the law it replaces at run time (its expensive parts may be reused, e.g. TVSC's tables)."""
    kind = _get(params, "controller")
    _get(params, "control_period")
    check_joint_arrays(params, model.n_joints)
    try:
        law_class = registry.law(kind)
    except KeyError as error:
        raise ScenarioError(str(error.args[0])) from None
    try:
        law = law_class.from_parameters(params, model, previous=previous)
    except ScenarioError:
        raise
    except ValueError as error:
        raise ScenarioError(f"{kind}: {error}") from None
    if getattr(law, "reaching_band", None) is None:
        law.reaching_band = law_class.reaching_band_from(params, model.n_joints)
    if value(params, "saturate_command"):
        _saturating(law, np.asarray(model.effort_limits, dtype=float))
    return law


def _saturating(law, limits: np.ndarray) -> None:
    """``law`` clips its own command to +/- ``limits`` (``saturate_command``): its ``update`` wrapped on the
    instance, so its memory (``state()``/``restore()``) and signals stay the law's own."""
    update = law.update

    def saturated_update(*args, **kwargs):
        step = update(*args, **kwargs)
        step.effort = np.minimum(np.maximum(step.effort, -limits), limits)
        return step

    law.update = saturated_update


def _joint_vector(params, name, n, scale=1.0):
    vector = np.asarray(value(params, name), dtype=float) * scale
    if vector.size == 1:
        vector = np.full(n, vector[0])
    if vector.shape != (n,):
        raise ScenarioError(f"{name} needs {n} values (one per joint), got {vector.size}")
    return vector


def _effort_limits(params: dict, n: int) -> np.ndarray:
    """What the plant saturates to (:func:`vsc_ros.scenarios.limits.effort_limits`), inf for none."""
    from vsc_ros.scenarios.limits import effort_limits

    _joint_vector(params, "plant.effort_limit", n)   # its length, said as for every per-joint array
    try:
        return effort_limits(params, n)
    except (ValueError, FileNotFoundError) as error:
        raise ScenarioError(str(error)) from None


def plant_options(params: dict, n: int) -> dict:
    """Keyword arguments for :func:`vsc_ros.core.simulation.make_integrator` (the engine, PlantIntegrator's)."""
    disturbance = Disturbance(_joint_vector(params, "plant.disturbance_constant", n),
                              _joint_vector(params, "plant.disturbance_amplitude", n),
                              _joint_vector(params, "plant.disturbance_frequency", n))
    return dict(control_period=_get(params, "control_period"),
                substeps=value(params, "plant.substeps"),
                engine=value(params, "plant.engine"), joint_limits=value(params, "plant.joint_limits"),
                initial_position=_joint_vector(params, "plant.initial_position_deg", n, scale=math.pi / 180),
                initial_velocity=_joint_vector(params, "plant.initial_velocity", n),
                effort_limits=_effort_limits(params, n),
                disturbance=disturbance if disturbance.active else None)


def sample_count(params: dict) -> int:
    """Control samples of a run, duration / control_period: a whole number >= 1, or ScenarioError."""
    duration, period = _get(params, "duration"), _get(params, "control_period")
    ratio = duration / period
    steps = round(ratio)
    if steps < 1:
        raise ScenarioError(f"duration {duration:g} s is shorter than one control period ({period:g} s)")
    if abs(ratio - steps) > 1e-9 * ratio:
        below = math.floor(ratio)
        raise ScenarioError(f"duration {duration:g} s is not a whole number of control periods "
                            f"({period:g} s): use {below * period:.10g} or {(below + 1) * period:.10g}")
    return steps


#: float64 arrays per joint and sample a simulation keeps (q, q_dot, references, efforts, signals)
_ARRAYS_PER_SAMPLE = 16


def check_memory(steps: int, n_joints: int) -> None:
    """ScenarioError when keeping ``steps`` samples would not fit in the memory available now."""
    check_fits(steps * n_joints * 8 * _ARRAYS_PER_SAMPLE, f"{steps:.3g} samples of {n_joints} joints",
               "shorten the duration or lengthen control_period")


def check_fits(needed_bytes: float, what: str, remedy: str) -> None:
    """ScenarioError, with both figures, when ``needed_bytes`` exceed the memory available now: the one
    memory check every size a user can type goes through before any work."""
    available = psutil.virtual_memory().available
    if needed_bytes > available:
        raise ScenarioError(f"{what} need about {needed_bytes / 1e9:.3g} GB, more than the {available / 1e9:.3g} GB "
                            f"available: {remedy}")


@dataclass
class Scenario:
    """Everything one run needs, built from validated parameters."""

    params: dict
    plant: object
    model: object
    controller: object
    reference: object
    plant_options: dict

    @property
    def name(self) -> str:
        return self.params.get("scenario") or "?"

    @property
    def duration(self) -> float:
        return self.params["duration"]

    @property
    def steps(self) -> int:
        return sample_count(self.params)


def check_engine(plant, options: dict) -> None:
    """ScenarioError (the engine's reason) when ``options['engine']`` cannot simulate ``plant``: MuJoCo
    refuses arms that are no rigid-body model or no physical rigid body (vsc_ros/core/mujoco_plant.py)."""
    if options.get("engine", "rk4") == "rk4":
        return
    from vsc_ros.core.simulation import make_integrator

    try:
        make_integrator(plant, **options)
    except ValueError as error:
        raise ScenarioError(str(error)) from None


def build(params: dict) -> Scenario:
    sample_count(params)
    model = build_arm(params, nominal=True)
    check_joint_arrays(params, model.n_joints)
    plant = build_arm(params, nominal=False)
    reference = build_reference(params, model.n_joints)
    controller = build_controller(params, model)
    options = plant_options(params, model.n_joints)
    check_engine(plant, options)
    return Scenario(params, plant, model, controller, reference, options)


#: parameters that may differ between the rows of one batch (the plant's: its uncertainty, its state,
#: its limits and disturbance); rows that agree on everything else share one batched simulation
ROW_PARAMETERS = ("plant.mass_scale", "plant.gyration_scale", "plant.com_scale", "plant.armature_scale",
                  "plant.viscous_friction", "plant.coulomb_friction", "plant.payload_mass",
                  "plant.payload_position", "plant.payload_inertia", "plant.initial_position_deg",
                  "plant.initial_velocity",
                  "plant.effort_limit", "plant.disturbance_constant", "plant.disturbance_amplitude",
                  "plant.disturbance_frequency")


def batch_key(params: dict) -> str:
    """Equal for rows that can share one batched simulation: every other parameter, and the plant's kind
    (the two-link plant is the printed arm when nominal, the physical arm otherwise)."""
    fixed = {name: value for name, value in params.items() if name not in ROW_PARAMETERS}
    if params.get("arm") == "two_link":
        fixed["plant kind"] = plant_uncertainty(params).is_nominal(2)
    return repr(sorted(fixed.items()))  # values are numbers, strings, booleans and lists of them


def build_batch(rows: list[dict]) -> Scenario:
    """One :class:`Scenario` advancing ``len(rows)`` plants at once: row b has the plant of ``rows[b]``.

    The rows must agree on :func:`batch_key` (controller, reference, arm); the controller and reference
    are built once, from ``rows[0]``.
    """
    if len({batch_key(row) for row in rows}) != 1:
        raise ScenarioError("build_batch: the rows differ in more than their plant parameters")
    params = rows[0]
    model = build_arm(params, nominal=True)
    n = model.n_joints
    plant = build_arm(params, nominal=False, uncertainties=[plant_uncertainty(row) for row in rows])
    options = [plant_options(row, n) for row in rows]
    stacked = dict(options[0])
    for name in ("initial_position", "initial_velocity", "effort_limits"):
        stacked[name] = np.array([option[name] for option in options])
    disturbances = [option["disturbance"] for option in options]
    if any(d is not None for d in disturbances):
        parts = [_joint_vector(row, f"plant.disturbance_{part}", n) for part in ("constant", "amplitude", "frequency")
                 for row in rows]
        stacked["disturbance"] = Disturbance(*(np.array(parts[i * len(rows):(i + 1) * len(rows)]) for i in range(3)))
    check_engine(plant, stacked)
    return Scenario(params, plant, model, build_controller(params, model), build_reference(params, n), stacked)


def run_simulation(scenario: Scenario, duration: float | None = None, signals=None):
    """Simulate ``scenario`` (one run, or a batch from :func:`build_batch`); ``signals``: those to keep."""
    from vsc_ros.core.simulation import simulate

    steps = scenario.steps if duration is None else sample_count({**scenario.params, "duration": duration})
    check_memory(steps, scenario.model.n_joints)
    return simulate(scenario.plant, scenario.controller, scenario.reference,
                    scenario.duration if duration is None else duration, signals=signals,
                    **scenario.plant_options)


# --- the one-thread control loop (vsc_manager) ----------------------------------------------------
def controller_params(params: dict, kind: str) -> dict:
    """``params`` as a scenario of controller ``kind``: its own sections where the scenario has them, the rest
    (a law the scenario does not run) from the shipped scenario of that controller on the same arm
    (``config/<kind>_<arm>.yaml``, e.g. computed_torque_puma560), else the law's defaults; ScenarioError when a
    parameter without a default is still missing."""
    try:
        law_class = registry.law(kind)
    except KeyError as error:
        raise ScenarioError(str(error.args[0])) from None
    merged = {**params, "controller": kind}
    groups = tuple(f"{group}." for group in law_class.groups())
    if kind == params.get("controller") or not groups or any(
            name.startswith(groups) for name in params if name != "controller"):
        return merged
    from vsc_ros.scenarios.files import load, scenario_names

    donor_name = f"{kind}_{params.get('arm')}"
    if donor_name in scenario_names():
        donor = load(donor_name)
        merged.update({name: v for name, v in donor.items() if name.startswith(groups)})
        return merged
    missing = [spec.name for spec in law_class.PARAMETERS if spec.default is None and spec.name not in merged]
    if missing:
        raise ScenarioError(f"controller {kind}: the scenario has no {'/'.join(groups)} parameters and there is "
                            f"no scenario {donor_name} to take them from (needed: {', '.join(missing)})")
    return merged


def build_control_loop(params: dict, controllers=None, blend_time: float = 0.05, model=None):
    """The scenario as a :class:`vsc_ros.core.control_loop.ControlLoop`: its plant as simulated hardware,
    ``controllers`` (kinds; default: the scenario's own) built around the nominal model, the scenario's
    controller active, the reference sampled in-process."""
    from vsc_ros.core.control_loop import ControlLoop, SimulatedArm
    from vsc_ros.core.simulation import make_integrator

    sample_count(params)
    kinds = list(controllers or [params["controller"]])
    if params["controller"] not in kinds:
        raise ScenarioError(f"the scenario's controller {params['controller']!r} is not among the loaded "
                            f"controllers {kinds}")
    model = model if model is not None else build_arm(params, nominal=True)
    check_joint_arrays(params, model.n_joints)
    plant = build_arm(params, nominal=False)
    try:
        options = plant_options(params, model.n_joints)
        check_engine(plant, options)
        hardware = SimulatedArm(make_integrator(plant, **options))   # rk4 or MuJoCo, as simulate
        built = {kind: build_controller(controller_params(params, kind), model) for kind in kinds}
        return ControlLoop(hardware, built, params["controller"], build_reference(params, model.n_joints),
                           blend_time=blend_time)
    except ValueError as error:
        raise ScenarioError(str(error)) from None
