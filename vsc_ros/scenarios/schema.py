"""Every scenario parameter in one table: type, default, unit, range, and whether it may change at run time.

The table is the scenario's own parameters (arm, plant, reference, ...) and every registered control law's
``PARAMETERS`` (:mod:`vsc_ros.core.control.registry`). The scenario files in ``config/`` (ROS 2
parameter-file YAML), ``vsc-ros simulate --set``, the ROS nodes' parameter declarations (descriptors with
ranges, read-only flags) and ``docs/parameters.md`` all use this table, so a name or range is defined once.
"""
from __future__ import annotations

import dataclasses

from vsc_ros.core.control import registry
from vsc_ros.core.models import ARM_NAMES
from vsc_ros.core.models.puma560 import DEFAULT_INERTIA_REFERENCE, INERTIA_REFERENCES, LOADS
from vsc_ros.core.models.two_link import CORIOLIS_SIGNS
from vsc_ros.core.parameters import KINDS, ParameterSpec, value_or_default
from vsc_ros.core.reference import REFERENCE_KINDS
from vsc_ros.core.simulation import ENGINES

__all__ = ["KINDS", "PARAMETERS", "ParameterSpec", "acting_parameters", "inert_reason", "resolve_name", "value"]

def _p(name, kind, description, **kw):
    return ParameterSpec(name, kind, description, **kw)


_ARMS_WITH_LOAD = ("puma560", "puma560_armstrong")
_SINUSOID = (("reference.type", ("sinusoid",)),)
_STEP = (("reference.type", ("step",)),)

#: the scenario's own parameters (the laws' come from the registry, below)
SCENARIO_PARAMETERS: tuple[ParameterSpec, ...] = (
    _p("scenario", "string", "scenario name", read_only=True, default=""),
    _p("arm", "string", "arm model (urdf: your own arm from urdf_file)", choices=ARM_NAMES, read_only=True),
    _p("urdf_file", "string", "arm: urdf: the URDF (a path, or the name of a file shipped in urdf/)",
       read_only=True, default="", acts_when=(("arm", ("urdf",)),)),
    _p("urdf.locked_joints", "string_array", "arm: urdf: joints held at urdf.locked_positions and removed from the "
       "model (Pinocchio's reduced model: a gripper's fingers); a prismatic joint must be locked",
       read_only=True, default=[], acts_when=(("arm", ("urdf",)),)),
    _p("urdf.locked_positions", "double_array", "arm: urdf: the locked joints' positions, one per locked joint or "
       "one for all, in each joint's own unit (rad revolute, m prismatic), within its URDF limits",
       read_only=True, default=[0.0], unit="rad or m", acts_when=(("arm", ("urdf",)),)),
    _p("controller", "string", "control law (one of the registered laws: vsc_ros.controllers entry points)",
       choices=registry.names(), read_only=True),
    _p("duration", "double", "run length", minimum=0.0, exclusive_minimum=True, unit="s"),
    _p("control_period", "double", "control and plant period Ts", minimum=1e-5, maximum=1.0, read_only=True,
       unit="s"),
    _p("puma560.inertia_reference", "string", "arm puma560: Table 1's k^2 about the link frame (Lagrange-Euler, "
       "default) or about the centre of mass; plant and controller model alike",
       choices=INERTIA_REFERENCES, read_only=True, default=DEFAULT_INERTIA_REFERENCE,
       acts_when=(("arm", ("puma560",)),)),
    # plant
    _p("plant.substeps", "integer", "RK4 steps per control period", minimum=1, maximum=1000, read_only=True,
       default=1),
    _p("plant.engine", "string", "plant integrator: rk4 (this project's RK4 over the arm model) or mujoco (MuJoCo's "
       "RK4 over the same rigid bodies; arms with a rigid-body model only: vsc_ros/core/mujoco_plant.py)",
       choices=ENGINES, read_only=True, default="rk4"),
    _p("plant.balance_inertia", "bool", "plant only, either engine: each link's central principal moments raised "
       "to obey A + B >= C (MuJoCo's balanceinertia; Corke's PUMA links 1 and 3 need it for MuJoCo)",
       read_only=True, default=False),
    _p("plant.joint_limits", "bool", "mujoco: the URDF's joint position limits as MuJoCo limited joints",
       read_only=True, default=False, acts_when=(("plant.engine", ("mujoco",)),)),
    _p("plant.load", "string", "load variation of the plant only (puma560: paper = m3 15.03 kg, "
       "k3^2 x 6; puma560_armstrong: the same relative change)",
       choices=LOADS, read_only=True, default="none", acts_when=(("arm", _ARMS_WITH_LOAD),)),
    # plant uncertainty (plant only; the controller keeps its nominal model): vsc_ros/core/models/uncertainty.py
    _p("plant.mass_scale", "double_array", "per-link mass scale (k^2 kept, so the inertia scales too)",
       minimum=0.0, exclusive_minimum=True, read_only=True, default=[1.0]),
    _p("plant.gyration_scale", "double_array", "per-link scale of k^2 (inertia about the centre of mass / mass)",
       minimum=0.0, exclusive_minimum=True, read_only=True, default=[1.0]),
    _p("plant.com_scale", "double_array", "per-link scale of the centre of mass (in the link's frame)",
       read_only=True, default=[1.0]),
    _p("plant.armature_scale", "double_array", "per-joint scale of the motor inertia (armature)", minimum=0.0,
       read_only=True, default=[1.0]),
    _p("plant.viscous_friction", "double_array", "per-joint viscous friction b", minimum=0.0,
       read_only=True, default=[0.0], unit="N m s/rad"),
    _p("plant.coulomb_friction", "double_array", "per-joint Coulomb friction f_c", minimum=0.0,
       read_only=True, default=[0.0], unit="N m"),
    _p("plant.payload_mass", "double", "point payload on the last link", minimum=0.0, read_only=True, default=0.0,
       unit="kg"),
    _p("plant.payload_position", "double_array", "payload position in the last link's frame (x y z)",
       read_only=True, default=[0.0, 0.0, 0.0], unit="m"),
    _p("plant.payload_inertia", "double_array", "payload as a body: principal moments about its centre, along the "
       "last link frame's axes (0 0 0 = a point mass)", minimum=0.0, read_only=True, default=[0.0, 0.0, 0.0],
       unit="kg m^2", acts_when=(("arm", tuple(a for a in ARM_NAMES if a != "two_link")),)),
    _p("plant.coriolis_sign", "string", "two-link closed form: A33 term as printed (physical) or flipped",
       choices=CORIOLIS_SIGNS, read_only=True, default="paper", acts_when=(("arm", ("two_link",)),)),
    _p("plant.initial_position_deg", "double_array", "initial joint angles", read_only=True, default=[0.0],
       unit="deg"),
    _p("plant.initial_velocity", "double_array", "initial joint velocities", read_only=True, default=[0.0],
       unit="rad/s"),
    _p("plant.effort_limit", "double_array", "per-joint effort limit the plant saturates to, 0 = the arm's own "
       "(arm urdf: the URDF's <limit effort>; the papers' arms: unlimited)", minimum=0.0, default=[0.0], unit="N m"),
    _p("plant.urdf_effort_limits", "bool", "arm: urdf: the plant saturates each joint's effort at the URDF's "
       "<limit effort> (as a JointGroupEffortController behind a real driver)", read_only=True, default=True,
       acts_when=(("arm", ("urdf",)),)),
    _p("saturate_command", "bool", "arm: urdf: the controller clips its own command to its model's effort limits "
       "(the URDF's <limit effort>); off: the plant alone saturates", read_only=True, default=False,
       acts_when=(("arm", ("urdf",)),)),
    _p("plant.disturbance_constant", "double_array", "constant disturbance torque", default=[0.0], unit="N m"),
    _p("plant.disturbance_amplitude", "double_array", "sinusoidal disturbance amplitude", default=[0.0],
       unit="N m"),
    _p("plant.disturbance_frequency", "double_array", "sinusoidal disturbance frequency", minimum=0.0,
       default=[0.0], unit="rad/s"),
    _p("montecarlo.vary", "string_array", "default uncertainty of vsc-ros montecarlo: NAME=uniform(a,b) | "
       "normal(m,s) | choice(v,...), NAME[i] for link i", read_only=True, default=[]),
    # reference
    _p("reference.type", "string", "reference kind", choices=REFERENCE_KINDS),
    _p("reference.offset_deg", "double_array", "sinusoid offset", unit="deg", acts_when=_SINUSOID),
    _p("reference.amplitude_deg", "double_array", "sinusoid amplitude", unit="deg", acts_when=_SINUSOID),
    _p("reference.angular_frequency", "double_array", "sinusoid angular frequency", unit="rad/s",
       acts_when=_SINUSOID),
    _p("reference.phase_deg", "double_array", "sinusoid phase: offset + amplitude cos(w t + phase)", unit="deg",
       acts_when=_SINUSOID),
    _p("reference.initial_deg", "double_array", "step: angles before step_time", unit="deg", acts_when=_STEP),
    _p("reference.final_deg", "double_array", "step: angles from step_time on; hold: the angles", unit="deg",
       acts_when=(("reference.type", ("step", "hold")),)),
    _p("reference.step_time", "double", "step time", minimum=0.0, unit="s", acts_when=_STEP),
)


def _law_parameters() -> list[ParameterSpec]:
    """Every registered law's specs, each acting only under the controllers that read it."""
    specs = []
    for name, spec in registry.parameters().items():
        if name in _SCENARIO_NAMES:
            raise registry.RegistryError(f"a controller declares the scenario parameter {name!r}")
        specs.append(dataclasses.replace(spec, acts_when=(("controller", registry.readers(name)),) + spec.acts_when))
    return specs


_SCENARIO_NAMES = {spec.name for spec in SCENARIO_PARAMETERS}
PARAMETERS: dict[str, ParameterSpec] = {p.name: p for p in [*SCENARIO_PARAMETERS, *_law_parameters()]}


def acting_parameters(params: dict) -> dict[str, tuple[object, bool]]:
    """name -> (value, from the default?) of every parameter that acts on a run of ``params``: the scenario's
    values, and the defaults of those it leaves out (what ``vsc-ros params`` lists, a run uses)."""
    acting = {}
    for name, spec in PARAMETERS.items():
        if name in params:
            acting[name] = (params[name], False)
        elif spec.default is not None and inert_reason(name, params) is None:
            acting[name] = (value_or_default(params, spec), True)
    return acting


def value(params: dict, name: str):
    """``params[name]``, else the parameter's default; ValueError when it has none."""
    return value_or_default(params, PARAMETERS[name])


def resolve_name(name: str) -> str:
    """The full parameter name for ``name`` or a unique last component of one (``beta``)."""
    if name in PARAMETERS:
        return name
    matches = [full for full in PARAMETERS if full.rsplit(".", 1)[-1] == name]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise ValueError(f"parameter {name!r} is ambiguous: use one of {matches}")
    raise ValueError(f"unknown parameter {name!r}")


def inert_reason(name: str, params: dict) -> str | None:
    """Why parameter ``name`` has no effect on a run of ``params``, or ``None`` when it acts."""
    spec = PARAMETERS.get(name)
    if spec is None:
        return None
    for decider, values in spec.acts_when:
        if params.get(decider) not in values:
            return (f"{name} acts only with {decider} {' or '.join(values)}, "
                    f"and this one has {decider} {params.get(decider)!r}")
    if params.get("controller") in registry.readers(name):
        reason = registry.law(params["controller"]).inert_reason(name, params)
        if reason:
            return reason
    if name == "plant.payload_position" and not params.get("plant.payload_mass"):
        return "plant.payload_position acts only with plant.payload_mass > 0, and this one has no payload"
    return None
