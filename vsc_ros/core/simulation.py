"""ROS-free closed-loop simulation: a sampled controller driving a continuous plant.

The controller runs every ``control_period`` (default 1 ms) on the sampled state; its effort is held
(zero-order hold) while the plant M q_ddot + h + g = tau + d(t) is integrated with ``substeps``
classical Runge-Kutta (RK4) steps per period. Effort limits clip the command before it is applied.

Batch axis: with a plant of ``batch_shape`` (B,) (B parameter sets) or (B, n) initial states, the
state is (B, n) and one loop advances B plants and B controllers at once by numpy broadcasting; a
single run is the same code on an (n,) state. A batch row that diverges is frozen and reported in
``SimulationResult.diverged_at`` (a single run raises instead).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vsc_ros.core.models.base import ArmModel


@dataclass
class Disturbance:
    """Additive joint torque d(t) = constant + amplitude sin(angular_frequency t)."""

    constant: np.ndarray
    amplitude: np.ndarray
    angular_frequency: np.ndarray

    def __call__(self, t: float) -> np.ndarray:
        return self.constant + self.amplitude * np.sin(self.angular_frequency * t)

    @property
    def active(self) -> bool:
        return bool(np.any(self.constant) or np.any(self.amplitude))


@dataclass
class SimulationResult:
    """Time series, one row per control sample k (t_k = k Ts): the sampled state, the reference, the
    effort applied over [t_k, t_k+1), and every internal signal of the controller."""

    joint_names: tuple[str, ...]
    t: np.ndarray
    q: np.ndarray
    q_dot: np.ndarray
    q_ref: np.ndarray
    q_ref_dot: np.ndarray
    effort: np.ndarray
    commanded_effort: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    boundary_layer: np.ndarray | None = None
    #: batch runs: (B,) time (s) each row diverged at, NaN for rows that did not; None for one run
    diverged_at: np.ndarray | None = None

    @property
    def batch_size(self) -> int | None:
        """B for a batch run (arrays (N, B, n), references (N, n)); None for one run (arrays (N, n))."""
        return None if self.diverged_at is None else len(self.diverged_at)

    def sample(self, b: int) -> "SimulationResult":
        """Row b of a batch run as a run of its own."""
        return SimulationResult(self.joint_names, self.t, self.q[:, b], self.q_dot[:, b], self.q_ref,
                                self.q_ref_dot, self.effort[:, b], self.commanded_effort[:, b],
                                {name: value[:, b] for name, value in self.signals.items()},
                                self.boundary_layer)


def rk4_step(plant: ArmModel, q, q_dot, tau, dt):
    """One classical Runge-Kutta step of (q, q_dot)' = (q_dot, forward_dynamics(q, q_dot, tau)), tau held.

    Written on positions and velocities apart (no concatenation); the stages are those of RK4 on
    x = (q, q_dot): k_i = (v_i, a_i), x_new = x + dt/6 (k1 + 2 (k2 + k3) + k4).
    """
    half = 0.5 * dt
    a1 = plant.forward_dynamics(q, q_dot, tau)
    v2 = q_dot + half * a1
    a2 = plant.forward_dynamics(q + half * q_dot, v2, tau)
    v3 = q_dot + half * a2
    a3 = plant.forward_dynamics(q + half * v2, v3, tau)
    v4 = q_dot + dt * a3
    a4 = plant.forward_dynamics(q + dt * v3, v4, tau)
    sixth = dt / 6.0
    return q + sixth * (q_dot + 2.0 * (v2 + v3) + v4), q_dot + sixth * (a1 + 2.0 * (a2 + a3) + a4)


def rk4_step_floats(forward_dynamics, q: list, q_dot: list, tau: list, dt: float) -> tuple[list, list]:
    """:func:`rk4_step` of one state on Python floats (lists), ``forward_dynamics(q, q_dot, tau)`` a model's
    ``forward_dynamics_floats``: the same operations in the same order, so bit for bit the same result."""
    half = 0.5 * dt
    a1 = forward_dynamics(q, q_dot, tau)
    v2 = [v + half * a for v, a in zip(q_dot, a1)]
    a2 = forward_dynamics([x + half * v for x, v in zip(q, q_dot)], v2, tau)
    v3 = [v + half * a for v, a in zip(q_dot, a2)]
    a3 = forward_dynamics([x + half * v for x, v in zip(q, v2)], v3, tau)
    v4 = [v + dt * a for v, a in zip(q_dot, a3)]
    a4 = forward_dynamics([x + dt * v for x, v in zip(q, v3)], v4, tau)
    sixth = dt / 6.0
    return ([x + sixth * (v + 2.0 * (b + c) + d) for x, v, b, c, d in zip(q, q_dot, v2, v3, v4)],
            [v + sixth * (e + 2.0 * (f + g) + h) for v, e, f, g, h in zip(q_dot, a1, a2, a3, a4)])


class PlantIntegrator:
    """The plant's side of the loop: holds the state and advances it one control period.

    Shared by :func:`simulate` and the ROS ``plant_sim`` node so both integrate identically.
    """

    def __init__(self, plant: ArmModel, control_period: float = 1e-3, substeps: int = 1,
                 initial_position=None, initial_velocity=None, effort_limits=None,
                 disturbance: Disturbance | None = None):
        n = plant.n_joints
        if not control_period > 0:
            raise ValueError(f"control_period must be > 0, got {control_period}")
        if int(substeps) < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.plant = plant
        self.control_period = float(control_period)
        self.substeps = int(substeps)
        position = np.zeros(n) if initial_position is None else np.asarray(initial_position, dtype=float)
        velocity = np.zeros(n) if initial_velocity is None else np.asarray(initial_velocity, dtype=float)
        try:
            shape = np.broadcast_shapes(plant.batch_shape + (n,), position.shape, velocity.shape)
        except ValueError:
            shape = None
        if shape is None or position.shape[-1:] != (n,) or velocity.shape[-1:] != (n,) or len(shape) > 2:
            raise ValueError(f"initial state needs {n} positions and {n} velocities (per batch row)")
        self.q = np.array(np.broadcast_to(position, shape))
        self.q_dot = np.array(np.broadcast_to(velocity, shape))
        self.set_effort_limits(plant.effort_limits if effort_limits is None else effort_limits)
        self.disturbance = disturbance
        self.step_index = 0
        self.limited_count = 0
        #: batch rows: time (s) each row diverged at (NaN: not); a single run raises instead
        self.diverged_at = np.full(shape[:-1], np.nan) if len(shape) == 2 else None
        # one state and a model with a float form: RK4 on Python floats (the same numbers, a third of the time)
        self._floats = getattr(plant, "forward_dynamics_floats", None) if self.diverged_at is None else None

    @property
    def time(self) -> float:
        return self.step_index * self.control_period

    def set_effort_limits(self, limits) -> None:
        """Per-joint limits (N m), (n,) or per batch row (B, n); 0 (or less) means unlimited."""
        limits = np.asarray(limits, dtype=float) * np.ones(self.q.shape[-1])
        self.effort_limits = np.where(limits > 0, limits, np.inf)
        self._unlimited = bool(np.all(np.isinf(self.effort_limits)))   # nothing to clip (the papers' arms)

    def clip(self, effort: np.ndarray) -> np.ndarray:
        """Enforce the effort limits; counts the samples (batch rows) where a limit was hit."""
        if self._unlimited:
            return effort
        limits = self.effort_limits
        beyond = np.abs(effort) > limits
        if np.any(beyond):
            self.limited_count += int(np.count_nonzero(np.any(beyond, axis=-1)))
            return np.minimum(np.maximum(effort, -limits), limits)
        return effort

    def advance(self, applied_effort: np.ndarray) -> None:
        """Integrate one control period with ``applied_effort`` held (zero-order hold)."""
        dt = self.control_period / self.substeps
        q, q_dot = self.q, self.q_dot
        t0 = self.time
        if self._floats is not None:
            self._advance_floats(applied_effort, dt, t0)
            return
        # a diverging state is detected below and reported once, not as a stream of numpy warnings
        with np.errstate(all="ignore"):
            try:
                for i in range(self.substeps):
                    q, q_dot = rk4_step(self.plant, q, q_dot, self._torque(applied_effort, t0 + i * dt), dt)
            except (ValueError, OverflowError):  # math.cos(inf) and the like
                q = q_dot = np.full(self.q.shape, np.nan)
        if self.diverged_at is None:
            if not math.isfinite(float(q @ q + q_dot @ q_dot)):  # NaN or Inf anywhere (or |x| > 1e154)
                raise FloatingPointError(f"plant state diverged at t = {t0:.4f} s (q = {q}, q_dot = {q_dot})")
        else:
            with np.errstate(all="ignore"):
                bad = ~np.isfinite(np.einsum("bi,bi->b", q, q) + np.einsum("bi,bi->b", q_dot, q_dot))
            if np.any(bad):  # freeze the diverged rows at their last finite state; the others go on
                q, q_dot = np.where(bad[:, None], self.q, q), np.where(bad[:, None], self.q_dot, q_dot)
                self.diverged_at[bad & np.isnan(self.diverged_at)] = t0
        self.q, self.q_dot = q, q_dot
        self.step_index += 1

    def _torque(self, applied_effort, t: float):
        """The joint torque over a substep from ``t``: the applied effort plus the disturbance d(t), if any."""
        if self.disturbance is not None and self.disturbance.active:
            return applied_effort + self.disturbance(t)
        return applied_effort

    def _advance_floats(self, applied_effort: np.ndarray, dt: float, t0: float) -> None:
        q, q_dot = self.q.tolist(), self.q_dot.tolist()
        try:
            for i in range(self.substeps):
                tau = np.asarray(self._torque(applied_effort, t0 + i * dt), dtype=float).tolist()
                q, q_dot = rk4_step_floats(self._floats, q, q_dot, tau, dt)
        except (ValueError, OverflowError, ZeroDivisionError):  # math.cos(inf) and the like
            q = q_dot = [math.nan] * len(q)
        if not math.isfinite(sum(x * x for x in q + q_dot)):   # the array path's test: NaN, Inf or |x| > 1e154
            raise FloatingPointError(f"plant state diverged at t = {t0:.4f} s (q = {np.array(q)}, "
                                     f"q_dot = {np.array(q_dot)})")
        self.q, self.q_dot = np.array(q), np.array(q_dot)
        self.step_index += 1

    def advance_braked(self) -> np.ndarray:
        """One control period with the joints' brakes engaged: velocity zero, position held, no motor effort.

        Locked joints have q_ddot = q_dot = 0, so M q_ddot + h(q, q_dot) + g(q) = tau + d(t) + tau_brake
        leaves the brakes the torque tau_brake = g(q) - d(t) (tau = 0); returned, per joint (N m), taken at
        the period's start (the state does not move, only the disturbance does).
        """
        self.q_dot = np.zeros(self.q.shape)
        brake_torque = self.plant.gravity(self.q)
        if self.disturbance is not None and self.disturbance.active:
            brake_torque = brake_torque - self.disturbance(self.time)
        self.step_index += 1
        return brake_torque


ENGINES = ("rk4", "mujoco")


def make_integrator(plant: ArmModel, engine: str = "rk4", joint_limits: bool = False, **options):
    """The plant's integrator on ``engine``: :class:`PlantIntegrator` (rk4, this module) or
    :class:`vsc_ros.core.mujoco_plant.MujocoIntegrator` (MuJoCo; ``joint_limits`` acts there only).
    ``options``: PlantIntegrator's keyword arguments."""
    if engine == "rk4":
        return PlantIntegrator(plant, **options)
    if engine == "mujoco":
        from vsc_ros.core.mujoco_plant import MujocoIntegrator
        return MujocoIntegrator(PlantIntegrator(plant, **options), joint_limits)
    raise ValueError(f"unknown plant engine {engine!r}; valid: {', '.join(ENGINES)}")


def simulate(plant: ArmModel, controller, reference, duration: float, control_period: float = 1e-3,
             substeps: int = 1, initial_position=None, initial_velocity=None, effort_limits=None,
             disturbance: Disturbance | None = None, signals=None, engine: str = "rk4",
             joint_limits: bool = False) -> SimulationResult:
    """Run ``controller`` against ``plant`` for ``duration`` seconds and record every sample.

    One run, or a batch when the plant or the initial state has a batch axis (see the module
    docstring). ``signals``: names of the controller signals to keep (default: all). ``engine``:
    the plant's integrator (:func:`make_integrator`).
    """
    integrator = make_integrator(plant, engine, joint_limits, control_period=control_period, substeps=substeps,
                                 initial_position=initial_position, initial_velocity=initial_velocity,
                                 effort_limits=effort_limits, disturbance=disturbance)
    steps = int(round(duration / control_period))
    if steps < 1:
        raise ValueError(f"duration {duration} s is shorter than one control period")
    shape = integrator.q.shape
    n = shape[-1]
    controller.reset()
    t = np.arange(steps) * control_period
    rows = {name: np.empty((steps,) + shape) for name in ("q", "q_dot", "effort", "commanded")}
    references = {name: np.empty((steps, n)) for name in ("q_ref", "q_ref_dot")}
    kept: dict[str, np.ndarray] = {}
    for k in range(steps):
        q_ref, q_ref_dot, q_ref_ddot = reference(t[k])
        step = controller.update(integrator.q, integrator.q_dot, q_ref, q_ref_dot, q_ref_ddot)
        applied = integrator.clip(step.effort)
        rows["q"][k] = integrator.q
        rows["q_dot"][k] = integrator.q_dot
        references["q_ref"][k] = q_ref
        references["q_ref_dot"][k] = q_ref_dot
        rows["commanded"][k] = step.effort
        rows["effort"][k] = applied
        for name, value in step.signals.items():
            if signals is not None and name not in signals:
                continue
            if name not in kept:
                kept[name] = np.empty((steps,) + shape)
            kept[name][k] = value
        integrator.advance(applied)
    diverged_at = integrator.diverged_at
    if diverged_at is not None:  # what a frozen row recorded after it diverged is not a result: NaN
        after = t[:, None] > diverged_at[None, :]  # NaN compares False: rows that did not diverge
        for array in list(rows.values()) + list(kept.values()):
            array[after] = np.nan
    return SimulationResult(plant.joint_names, t, rows["q"], rows["q_dot"], references["q_ref"],
                            references["q_ref_dot"], rows["effort"], rows["commanded"], kept,
                            getattr(controller, "reaching_band", None), diverged_at)
