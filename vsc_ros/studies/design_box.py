"""The box and the states of a gain design (:mod:`vsc_ros.studies.design`): which law's conditions apply, the
uncertainty box from the ``--vary`` terms, the points drawn from it, and the states the conditions are
evaluated at (the reference's path, or IVSC's ideal response, and a tube around it)."""
from __future__ import annotations

import itertools

import numpy as np

from vsc_ros import scenarios
from vsc_ros.studies import montecarlo

TIME_POINTS = 60
TUBE_SAMPLES = 4
#: the papers whose conditions this module evaluates (a law's ``PAPER``): 000 (11), (13); 003 (23a-c)
PAPERS = ("000", "003")


def law_of(params: dict):
    """The registered law class of the scenario's controller."""
    from vsc_ros.core.control import registry

    return registry.law(params["controller"])


def paper_of(params: dict) -> str | None:
    """The paper whose conditions apply to the scenario's law (``None``: none here do)."""
    return law_of(params).PAPER


def layer_of(params: dict) -> tuple[str, str]:
    """(switching gain, the layer it acts over) of the scenario's law: sat(sigma / Phi)'s beta and Phi, P(sigma)'s
    phi and delta_1."""
    law = law_of(params)
    return law.SWITCHING_GAINS[-1], law.REACHING_BAND


class DesignError(montecarlo.StudyError):
    """Bad design input (a controller without a switching gain, an empty box); one line."""


# --- the box --------------------------------------------------------------------------------------
def variation_interval(variation: montecarlo.Variation) -> tuple[float, float]:
    """[low, high] a ``--vary`` distribution spans: uniform's ends, choice's extremes, normal's mean +/- 3 sd."""
    a = variation.arguments
    if variation.kind == "uniform":
        return a[0], a[1]
    if variation.kind == "choice":
        return min(a), max(a)
    return a[0] - 3 * a[1], a[0] + 3 * a[1]


def box_columns(base: dict, variations) -> dict[str, tuple[float, float, montecarlo.Variation]]:
    """{column: (low, high, variation)} for every element the terms vary (``plant.mass_scale[2]``)."""
    n = scenarios.build_arm(base, nominal=True).n_joints
    box = {}
    for variation in variations:
        size = montecarlo._size(variation.name, n)   # noqa: SLF001  (the one rule of the two studies)
        if variation.element is not None and variation.element >= size:
            raise DesignError(f"--vary {variation.text!r}: the arm has {size} elements for {variation.name}")
        for column in variation.columns(size):
            if column in box:
                raise DesignError(f"--vary {variation.text!r}: {column} is varied twice")
            box[column] = (*variation_interval(variation), variation)
    return box


def box_points(box: dict, samples: int, seed: int) -> dict[str, np.ndarray]:
    """The box's 2^d corners, then ``samples`` draws of the distributions clipped to the box: {column: (P,)}."""
    names = list(box)
    corners = np.array(list(itertools.product(*[(box[c][0], box[c][1]) for c in names]))).reshape(-1, len(names))
    rng = np.random.default_rng(seed)
    draws = np.column_stack([np.clip(box[c][2].draw(rng, samples), box[c][0], box[c][1]) for c in names]) \
        if samples else np.empty((0, len(names)))
    points = np.vstack([corners, draws])
    return {c: points[:, i] for i, c in enumerate(names)}


def rows_for(base: dict, points: dict[str, np.ndarray]) -> list[dict]:
    """Validated full parameters per point (the Monte Carlo's rows: non-physical values refused)."""
    count = len(next(iter(points.values())))
    return montecarlo.sample_rows(base, points, count)


# --- the states -----------------------------------------------------------------------------------
def _tube(centre_q, centre_v, tube_rad: float, tube_velocity: float, draws: int, rng):
    """Centre plus ``draws`` uniform offsets per instant: (T (1 + draws), n) positions and velocities."""
    t, n = centre_q.shape
    offsets_q = np.concatenate([np.zeros((t, 1, n)), rng.uniform(-tube_rad, tube_rad, (t, draws, n))], axis=1)
    offsets_v = np.concatenate([np.zeros((t, 1, n)), rng.uniform(-tube_velocity, tube_velocity, (t, draws, n))],
                               axis=1)
    return ((centre_q[:, None] + offsets_q).reshape(-1, n), (centre_v[:, None] + offsets_v).reshape(-1, n))


def visited_states(base: dict, tube_rad: float, tube_velocity: float, time_points: int = TIME_POINTS,
                   tube_samples: int = TUBE_SAMPLES, seed: int = 0) -> dict:
    """The states the conditions are evaluated at (module docstring), with what each law needs of them."""
    n = scenarios.build_arm(base, nominal=True).n_joints
    t = np.linspace(0.0, base["duration"], time_points, endpoint=False)
    rng = np.random.default_rng(seed)
    reference = scenarios.build_reference(base, n)
    samples = [reference(tk) for tk in t]
    q_ref, q_ref_dot, q_ref_ddot = (np.array([s[i] for s in samples]) for i in range(3))
    repeat = 1 + tube_samples
    if paper_of(base) == "003":
        fine = np.linspace(0.0, base["duration"], 20 * time_points + 1)
        ideal = scenarios.ideal_response(base, fine, n)
        if ideal is None:   # no step: the reference path itself is the centre of the tube
            centre_q, centre_v = q_ref, q_ref_dot
        else:
            rate = np.gradient(ideal, fine, axis=0)
            centre_q, centre_v = ideal[::20][:time_points], rate[::20][:time_points]
        q, q_dot = _tube(centre_q, centre_v, tube_rad, tube_velocity, tube_samples, rng)
        c, k = scenarios.ivsc_gains(base, n)
        return {"q": q, "q_dot": q_dot, "q_ref": np.repeat(q_ref, repeat, axis=0),
                "integral": (q + q_dot / c) / k, "c": c, "k": k}
    q, q_dot = _tube(q_ref, q_ref_dot, tube_rad, tube_velocity, tube_samples, rng)
    c = np.resize(np.asarray(base["sliding_mode.c"], dtype=float), n)
    return {"q": q, "q_dot": q_dot, "c": c,
            "reference_rate": np.repeat(c * q_ref_dot + q_ref_ddot, repeat, axis=0)}


