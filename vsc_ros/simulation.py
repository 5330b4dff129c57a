"""ROS-free closed-loop simulation: a sampled controller driving a continuous plant.

The controller runs every ``control_period`` (default 1 ms) on the sampled state; its effort is held
(zero-order hold) while the plant M q_ddot + h + g = tau + d(t) is integrated with ``substeps``
classical Runge-Kutta (RK4) steps per period. Effort limits clip the command before it is applied.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vsc_ros.models.base import ArmModel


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


def rk4_step(plant: ArmModel, q, q_dot, tau, dt):
    """One classical Runge-Kutta step of x_dot = (q_dot, forward_dynamics(q, q_dot, tau)), tau held."""
    n = len(q)

    def f(x):
        return np.concatenate((x[n:], plant.forward_dynamics(x[:n], x[n:], tau)))

    x = np.concatenate((q, q_dot))
    k1 = f(x)
    k2 = f(x + (0.5 * dt) * k1)
    k3 = f(x + (0.5 * dt) * k2)
    k4 = f(x + dt * k3)
    x = x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    return x[:n], x[n:]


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
        self.q = np.zeros(n) if initial_position is None else np.array(initial_position, dtype=float)
        self.q_dot = np.zeros(n) if initial_velocity is None else np.array(initial_velocity, dtype=float)
        if self.q.shape != (n,) or self.q_dot.shape != (n,):
            raise ValueError(f"initial state needs {n} positions and {n} velocities")
        self.set_effort_limits(plant.effort_limits if effort_limits is None else effort_limits)
        self.disturbance = disturbance
        self.step_index = 0
        self.limited_count = 0

    @property
    def time(self) -> float:
        return self.step_index * self.control_period

    def set_effort_limits(self, limits) -> None:
        """Per-joint limits (N m); 0 (or less) means unlimited."""
        limits = np.asarray(limits, dtype=float) * np.ones(len(self.q))
        self.effort_limits = np.where(limits > 0, limits, np.inf)

    def clip(self, effort: np.ndarray) -> np.ndarray:
        """Enforce the effort limits; counts the samples where a limit was hit."""
        limits = self.effort_limits
        if np.any(np.abs(effort) > limits):
            self.limited_count += 1
            return np.minimum(np.maximum(effort, -limits), limits)
        return effort

    def advance(self, applied_effort: np.ndarray) -> None:
        """Integrate one control period with ``applied_effort`` held (zero-order hold)."""
        dt = self.control_period / self.substeps
        q, q_dot = self.q, self.q_dot
        t0 = self.time
        # a diverging state is detected below and reported once, not as a stream of numpy warnings
        with np.errstate(all="ignore"):
            try:
                for i in range(self.substeps):
                    tau = applied_effort
                    if self.disturbance is not None and self.disturbance.active:
                        tau = applied_effort + self.disturbance(t0 + i * dt)
                    q, q_dot = rk4_step(self.plant, q, q_dot, tau, dt)
            except (ValueError, OverflowError):  # math.cos(inf) and the like
                q = q_dot = np.full(len(self.q), np.nan)
        if not math.isfinite(float(q @ q + q_dot @ q_dot)):  # NaN or Inf anywhere (or |x| > 1e154)
            raise FloatingPointError(f"plant state diverged at t = {t0:.4f} s (q = {q}, q_dot = {q_dot})")
        self.q, self.q_dot = q, q_dot
        self.step_index += 1


def simulate(plant: ArmModel, controller, reference, duration: float, control_period: float = 1e-3,
             substeps: int = 1, initial_position=None, initial_velocity=None, effort_limits=None,
             disturbance: Disturbance | None = None) -> SimulationResult:
    """Run ``controller`` against ``plant`` for ``duration`` seconds and record every sample."""
    integrator = PlantIntegrator(plant, control_period, substeps, initial_position, initial_velocity,
                                 effort_limits, disturbance)
    steps = int(round(duration / control_period))
    if steps < 1:
        raise ValueError(f"duration {duration} s is shorter than one control period")
    n = plant.n_joints
    controller.reset()
    t = np.arange(steps) * control_period
    rows = {name: np.empty((steps, n)) for name in ("q", "q_dot", "q_ref", "q_ref_dot", "effort", "commanded")}
    signals: dict[str, np.ndarray] = {}
    for k in range(steps):
        q_ref, q_ref_dot, q_ref_ddot = reference(t[k])
        step = controller.update(integrator.q, integrator.q_dot, q_ref, q_ref_dot, q_ref_ddot)
        applied = integrator.clip(step.effort)
        rows["q"][k] = integrator.q
        rows["q_dot"][k] = integrator.q_dot
        rows["q_ref"][k] = q_ref
        rows["q_ref_dot"][k] = q_ref_dot
        rows["commanded"][k] = step.effort
        rows["effort"][k] = applied
        for name, value in step.signals.items():
            if name not in signals:
                signals[name] = np.empty((steps, n))
            signals[name][k] = value
        integrator.advance(applied)
    return SimulationResult(plant.joint_names, t, rows["q"], rows["q_dot"], rows["q_ref"],
                            rows["q_ref_dot"], rows["effort"], rows["commanded"], signals,
                            getattr(controller, "boundary_layer", None))
