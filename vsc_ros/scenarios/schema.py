"""Every scenario parameter in one table: type, unit, range, and whether it may change at run time.

The scenario files in ``config/`` (ROS 2 parameter-file YAML), ``vsc-ros simulate --set``, and the
ROS nodes' parameter declarations (descriptors with ranges, read-only flags) all use this table, so a
name or range is defined once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

KINDS = ("double", "double_array", "integer", "string", "string_array", "bool")


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    kind: str
    description: str
    minimum: float | None = None       # inclusive bounds for numbers and every array element
    maximum: float | None = None
    exclusive_minimum: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False            # changing it at run time would be unsafe or meaningless

    def check(self, value):
        """Return ``value`` converted to this parameter's kind, or raise ValueError saying why."""
        kind = self.kind
        if kind == "bool":
            if not isinstance(value, bool):
                raise ValueError(f"{self.name} must be true or false, got {value!r}")
            return value
        if kind == "string":
            if not isinstance(value, str):
                raise ValueError(f"{self.name} must be a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ValueError(f"{self.name} must be one of {list(self.choices)}, got {value!r}")
            return value
        if kind == "string_array":
            items = value if isinstance(value, (list, tuple)) else [value]
            if not all(isinstance(v, str) for v in items):
                raise ValueError(f"{self.name} must be a list of strings, got {value!r}")
            return [v for v in items if v]  # [''] is how an empty list is written in a ROS parameter file
        if kind == "integer":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{self.name} must be an integer, got {value!r}")
            self._check_range(value)
            return value
        if kind == "double":
            number = self._number(value)
            self._check_range(number)
            return number
        # double_array
        items = value if isinstance(value, (list, tuple)) else [value]
        numbers = [self._number(v) for v in items]
        if not numbers:
            raise ValueError(f"{self.name} must not be empty")
        for number in numbers:
            self._check_range(number)
        return numbers

    def _number(self, value) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{self.name} must be a number, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise ValueError(f"{self.name} must be finite, got {value!r}")
        return number

    def _check_range(self, number) -> None:
        if self.minimum is not None:
            if number < self.minimum or (self.exclusive_minimum and number == self.minimum):
                bound = ">" if self.exclusive_minimum else ">="
                raise ValueError(f"{self.name} must be {bound} {self.minimum}, got {number}")
        if self.maximum is not None and number > self.maximum:
            raise ValueError(f"{self.name} must be <= {self.maximum}, got {number}")


def _p(name, kind, description, **kw):
    return ParameterSpec(name, kind, description, **kw)


VELOCITY_CHOICES = ("difference", "measured")

#: Upper bounds of the gains, by unit. A rate (1/s) above 1/Ts at the shortest control period (1e-5 s) has
#: no meaning for a sampled law; accelerations and velocities are bounded where a law's output stays far
#: from float overflow (1e308) on any arm here, so a typed 1e308 is refused rather than turned into inf.
MAX_RATE = 1e5            # 1/s
MAX_ACCELERATION = 1e6    # rad/s^2
MAX_VELOCITY = 1e4        # rad/s

PARAMETERS: dict[str, ParameterSpec] = {p.name: p for p in [
    _p("scenario", "string", "scenario name", read_only=True),
    _p("arm", "string", "arm model (urdf: your own arm from urdf_file)",
       choices=("two_link", "two_link_urdf", "puma560", "puma560_armstrong", "urdf"), read_only=True),
    _p("urdf_file", "string", "arm: urdf: the URDF (a path, or the name of a file shipped in urdf/)",
       read_only=True),
    _p("controller", "string", "control law",
       choices=("tvsc", "ivsc", "model_smc", "computed_torque"), read_only=True),
    _p("duration", "double", "run length (s)", minimum=0.0, exclusive_minimum=True),
    _p("control_period", "double", "control and plant period Ts (s)", minimum=1e-5, maximum=1.0,
       read_only=True),
    _p("puma560.inertia_reference", "string", "arm puma560: Table 1's k^2 about the link frame (Lagrange-Euler, "
       "default) or about the centre of mass; plant and controller model alike",
       choices=("link_frame", "com"), read_only=True),
    # plant
    _p("plant.substeps", "integer", "RK4 steps per control period", minimum=1, maximum=1000, read_only=True),
    _p("plant.engine", "string", "plant integrator: rk4 (this project's RK4 over the arm model) or mujoco (MuJoCo's "
       "RK4 over the same rigid bodies; arms with a rigid-body model only: vsc_ros/core/mujoco_plant.py)",
       choices=("rk4", "mujoco"), read_only=True),
    _p("plant.balance_inertia", "bool", "plant only, either engine: each link's central principal moments raised "
       "to obey A + B >= C (MuJoCo's balanceinertia; Corke's PUMA links 1 and 3 need it for MuJoCo)",
       read_only=True),
    _p("plant.joint_limits", "bool", "mujoco: the URDF's joint position limits as MuJoCo limited joints",
       read_only=True),
    _p("plant.load", "string", "load variation of the plant only (puma560: paper = m3 15.03 kg, "
       "k3^2 x 6; puma560_armstrong: the same relative change)",
       choices=("none", "paper"), read_only=True),
    # plant uncertainty (plant only; the controller keeps its nominal model): vsc_ros/models/uncertainty.py
    _p("plant.mass_scale", "double_array", "per-link mass scale (k^2 kept, so the inertia scales too)",
       minimum=0.0, exclusive_minimum=True, read_only=True),
    _p("plant.gyration_scale", "double_array", "per-link scale of k^2 (inertia about the centre of mass / mass)",
       minimum=0.0, exclusive_minimum=True, read_only=True),
    _p("plant.com_scale", "double_array", "per-link scale of the centre of mass (in the link's frame)",
       read_only=True),
    _p("plant.armature_scale", "double_array", "per-joint scale of the motor inertia (armature)", minimum=0.0,
       read_only=True),
    _p("plant.viscous_friction", "double_array", "per-joint viscous friction b (N m s/rad)", minimum=0.0,
       read_only=True),
    _p("plant.coulomb_friction", "double_array", "per-joint Coulomb friction f_c (N m)", minimum=0.0,
       read_only=True),
    _p("plant.payload_mass", "double", "point payload on the last link (kg)", minimum=0.0, read_only=True),
    _p("plant.payload_position", "double_array", "payload position in the last link's frame (x y z, m)",
       read_only=True),
    _p("plant.payload_inertia", "double_array", "payload as a body: principal moments about its centre, along the "
       "last link frame's axes (kg m^2; 0 0 0 = a point mass)", minimum=0.0, read_only=True),
    _p("plant.coriolis_sign", "string", "two-link closed form: A33 term as printed (physical) or flipped",
       choices=("paper", "flipped"), read_only=True),
    _p("plant.initial_position_deg", "double_array", "initial joint angles (deg)", read_only=True),
    _p("plant.initial_velocity", "double_array", "initial joint velocities (rad/s)", read_only=True),
    _p("plant.effort_limit", "double_array", "per-joint effort limit (N m), 0 = unlimited", minimum=0.0),
    _p("plant.disturbance_constant", "double_array", "constant disturbance torque (N m)"),
    _p("plant.disturbance_amplitude", "double_array", "sinusoidal disturbance amplitude (N m)"),
    _p("plant.disturbance_frequency", "double_array", "sinusoidal disturbance frequency (rad/s)", minimum=0.0),
    _p("montecarlo.vary", "string_array", "default uncertainty of vsc-ros montecarlo: NAME=uniform(a,b) | "
       "normal(m,s) | choice(v,...), NAME[i] for link i", read_only=True),
    # reference
    _p("reference.type", "string", "reference kind", choices=("sinusoid", "step", "hold")),
    _p("reference.offset_deg", "double_array", "sinusoid offset (deg)"),
    _p("reference.amplitude_deg", "double_array", "sinusoid amplitude (deg)"),
    _p("reference.angular_frequency", "double_array", "sinusoid angular frequency (rad/s)"),
    _p("reference.phase_deg", "double_array", "sinusoid phase (deg): offset + amplitude cos(w t + phase)"),
    _p("reference.initial_deg", "double_array", "step: angles before step_time (deg)"),
    _p("reference.final_deg", "double_array", "step: angles from step_time on; hold: the angles (deg)"),
    _p("reference.step_time", "double", "step time (s)", minimum=0.0),
    # sliding mode (TVSC and the full-model SMC baseline)
    _p("sliding_mode.c", "double_array", "sliding-surface slopes c_i (1/s), sigma = c e + e_dot",
       minimum=0.0, maximum=MAX_RATE, exclusive_minimum=True),
    _p("sliding_mode.beta", "double_array", "switching gain beta (rad/s^2)", minimum=0.0,
       maximum=MAX_ACCELERATION, exclusive_minimum=True),
    _p("sliding_mode.boundary_layer", "double_array", "boundary-layer width Phi (rad/s)",
       minimum=0.0, maximum=MAX_VELOCITY, exclusive_minimum=True),
    _p("sliding_mode.velocity_source", "string", "joint velocity: backward difference or measured",
       choices=VELOCITY_CHOICES),
    # TVSC tables
    _p("table.step_deg", "double", "table grid step (deg)", minimum=0.01, maximum=180.0),
    _p("table.min_deg", "double", "table grid start (deg)", minimum=-360.0, maximum=360.0),
    _p("table.max_deg", "double", "table grid end (deg)", minimum=-360.0, maximum=360.0),
    _p("table.mean_velocity", "double_array", "joint velocity the tables assume (rad/s)"),
    _p("table.interpolation", "string", "table pick-up", choices=("nearest", "linear")),
    _p("table.averaging", "bool", "buffer averaging (22) of consecutive table torques"),
    _p("table.joints", "string_array", "joints the tables span (default: those M and h + g depend on)",
       read_only=True),
    _p("table.file", "string", "load tables from this .npz (vsc-ros table --out) instead of building them",
       read_only=True),
    # IVSC
    _p("ivsc.gains_from", "string", "poles: c, k from pole_real +/- j pole_imag (29); direct: ivsc.c, ivsc.k",
       choices=("poles", "direct")),
    _p("ivsc.pole_real", "double_array", "real part of the desired poles (1/s)", minimum=-MAX_RATE, maximum=0.0),
    _p("ivsc.pole_imag", "double_array", "imaginary part of the desired poles (1/s)", minimum=0.0,
       maximum=MAX_RATE),
    _p("ivsc.c", "double_array", "switching-plane slope c_i (1/s) when gains_from = direct",
       minimum=0.0, maximum=MAX_RATE, exclusive_minimum=True),
    _p("ivsc.k", "double_array", "integral gain k_i (1/s) when gains_from = direct", minimum=0.0,
       maximum=MAX_RATE, exclusive_minimum=True),
    _p("ivsc.position_gain", "double_array", "Psi of (17) (1/s^2), <= 0", minimum=-MAX_RATE ** 2, maximum=0.0),
    _p("ivsc.velocity_gain", "double_array", "Phi of (17) (1/s), <= 0", minimum=-MAX_RATE, maximum=0.0),
    _p("ivsc.constant_gain", "double_array", "phi of (17) (rad/s^2), <= 0", minimum=-MAX_ACCELERATION,
       maximum=0.0),
    _p("ivsc.delta_constant", "double_array", "delta_1 of (19) (rad/s)", minimum=0.0, maximum=MAX_VELOCITY,
       exclusive_minimum=True),
    _p("ivsc.delta_error_gain", "double_array", "delta_2 of (19) (1/s)", minimum=0.0, maximum=MAX_RATE),
    _p("ivsc.switching_function", "string", "P of (18) or sign of (17)", choices=("continuous", "sign")),
    _p("ivsc.coriolis_term", "bool", "U_eq includes B^0 theta_dot (nominal Coriolis/centrifugal torque) "
       "as (22) does; false: the law printed in paper 003 section 4, without it"),
    _p("ivsc.integral_start", "string", "z(0): plane = on sigma = 0 (no reaching phase; 0 from rest at 0), "
       "zero = 0", choices=("plane", "zero"), read_only=True),
    _p("ivsc.velocity_source", "string", "joint velocity: measured or backward difference",
       choices=VELOCITY_CHOICES),
    # computed torque
    _p("computed_torque.kp", "double_array", "proportional gain (1/s^2)", minimum=0.0, maximum=MAX_RATE ** 2,
       exclusive_minimum=True),
    _p("computed_torque.kd", "double_array", "derivative gain (1/s)", minimum=0.0, maximum=MAX_RATE,
       exclusive_minimum=True),
    _p("computed_torque.velocity_source", "string", "joint velocity source", choices=VELOCITY_CHOICES),
]}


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


#: parameters (or groups, ending in ".") that act only under a condition: the parameter that decides
#: and the values under which they act. An override of one that does not act is refused: it would
#: give a run identical to the one without it.
_ACTS_ONLY_WHEN = (
    ("sliding_mode.", "controller", ("tvsc", "model_smc")),
    ("table.", "controller", ("tvsc",)),
    ("ivsc.", "controller", ("ivsc",)),
    ("computed_torque.", "controller", ("computed_torque",)),
    ("ivsc.c", "ivsc.gains_from", ("direct",)),
    ("ivsc.k", "ivsc.gains_from", ("direct",)),
    ("ivsc.pole_real", "ivsc.gains_from", ("poles",)),
    ("ivsc.pole_imag", "ivsc.gains_from", ("poles",)),
    ("plant.load", "arm", ("puma560", "puma560_armstrong")),
    ("puma560.", "arm", ("puma560",)),
    ("plant.coriolis_sign", "arm", ("two_link",)),
    ("plant.joint_limits", "plant.engine", ("mujoco",)),
    ("plant.payload_inertia", "arm", ("two_link_urdf", "puma560", "puma560_armstrong", "urdf")),
    ("urdf_file", "arm", ("urdf",)),
    ("reference.offset_deg", "reference.type", ("sinusoid",)),
    ("reference.amplitude_deg", "reference.type", ("sinusoid",)),
    ("reference.angular_frequency", "reference.type", ("sinusoid",)),
    ("reference.phase_deg", "reference.type", ("sinusoid",)),
    ("reference.initial_deg", "reference.type", ("step",)),
    ("reference.step_time", "reference.type", ("step",)),
    ("reference.final_deg", "reference.type", ("step", "hold")),
)


#: TVSC with ``table.file``: the tables' grid and velocity come from the file (its c must equal sliding_mode.c)
_FROM_TABLE_FILE = ("table.step_deg", "table.min_deg", "table.max_deg", "table.mean_velocity", "table.joints")


def inert_reason(name: str, params: dict) -> str | None:
    """Why parameter ``name`` has no effect on a run of ``params``, or ``None`` when it acts."""
    for target, decider, values in _ACTS_ONLY_WHEN:
        if name == target or (target.endswith(".") and name.startswith(target)):
            if params.get(decider) not in values:
                return (f"{name} acts only with {decider} {' or '.join(values)}, "
                        f"and this one has {decider} {params.get(decider)!r}")
    if name in _FROM_TABLE_FILE and params.get("controller") == "tvsc" and params.get("table.file"):
        return f"the tables come from table.file {params['table.file']}"
    if name == "plant.payload_position" and not params.get("plant.payload_mass"):
        return "plant.payload_position acts only with plant.payload_mass > 0, and this one has no payload"
    return None
