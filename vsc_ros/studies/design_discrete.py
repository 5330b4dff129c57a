"""The discrete-time check of a gain design: can the loop sampled at Ts hold the switching gain inside its
boundary layer? (Both papers' conditions are continuous-time; at 1 ms a large beta chatters.)

**The limit.** Take joint i's sliding variable with the torque held over each period Ts (zero-order
hold) and the switching term beta sat(sigma / Phi), seen through the plant as K_ii beta sat(sigma / Phi)
(paper 000: K = (mu*)^-1 mu^, the input gain M^-1 times the table's mu^; paper 003: K_ii = 1 + Delta i_ii and
beta = a_i, :mod:`vsc_ros.core.control.conditions`). Inside the layer (|sigma| < Phi) sat is linear, so
with lambda = K_ii beta / Phi and the rest of sigma_dot (drift, coupling, disturbance) as f_k,

    sigma_(k+1) = sigma_k + Ts (f_k - lambda sigma_k) = (1 - lambda Ts) sigma_k + Ts f_k

to first order in Ts (sigma_dot is linear in the held torque; the drift's change within a period is
O(Ts^2)). The homogeneous part is stable exactly when |1 - lambda Ts| < 1, i.e.

    0 < lambda Ts = K_ii beta Ts / Phi < 2                                             (the limit)

and sigma approaches its fixed point Ts f / (lambda Ts) = f Phi / (K_ii beta) without changing sign when
lambda Ts <= 1 (1 < lambda Ts < 2: it overshoots every period, a decaying alternation). Above 2 the
layer cannot hold sigma: the alternation grows until sat saturates, and sigma settles on the
quasi-sliding band of the sign law, a period-2 cycle of amplitude about K_ii beta Ts / 2, the torque
swinging by +/- beta every sample (the chattering the effort total variation measures).

With the velocity from backward differences of the sampled angles (``velocity_source: difference``,
what the paper's loop does) the measured sigma lags by half a period of acceleration:
sigma^_k = sigma_k + (lambda Ts / 2) sigma^_(k-1), so sigma_(k+1) = sigma_k - lambda Ts sigma^_k has the
characteristic polynomial z^2 + (x/2 - 1) z + x/2, x = lambda Ts. Jury's test gives stability exactly for
0 < x < 2 again (|x/2| < 1; 1 + a1 + a0 = x > 0; 1 - a1 + a0 = 2 > 0), with complex roots (a decaying
oscillation) already from x = 6 - 4 sqrt 2 = 0.34 on. So the limit is the same; the design target keeps
a factor 2 from it: lambda Ts <= :data:`TARGET` = 1, i.e. Phi >= K_ii beta Ts.

References: C. Milosavljevic, "General conditions for the existence of a quasisliding mode on the
switching hyperplane in discrete variable structure systems", Automation and Remote Control 46 (3),
1985, 307-314 (the quasi-sliding band of a sampled sign law); K. D. Young, V. I. Utkin, U. Ozguner, "A
control engineer's guide to sliding mode control", IEEE Trans. Control Systems Technology 7 (3), 1999,
328-342 (section on discrete-time implementation: the boundary layer and the sampling period; chattering
from a layer too thin for Ts).
"""
from __future__ import annotations

import numpy as np

from vsc_ros.studies.design_box import layer_of, paper_of

#: lambda Ts at which the sampled loop stops holding sigma inside the layer (module docstring)
STABILITY_LIMIT = 2.0
#: the lambda Ts the proposed layer is sized for: sigma keeps its sign, a factor 2 from the limit
TARGET = 1.0


def sampled_gain(gain_diagonal, beta, period: float, layer) -> np.ndarray:
    """lambda Ts = K_ii |beta_i| Ts / Phi_i per joint (module docstring)."""
    return np.asarray(gain_diagonal, float) * np.abs(np.asarray(beta, float)) * period / np.asarray(layer, float)


def layer_for(gain_diagonal, beta, period: float, target: float = TARGET) -> np.ndarray:
    """The layer Phi_i with lambda Ts = ``target``: K_ii |beta_i| Ts / target."""
    return np.asarray(gain_diagonal, float) * np.abs(np.asarray(beta, float)) * period / target


def verdict(values) -> list[str]:
    """Per joint: "holds" (lambda Ts <= 1), "overshoots" (1 < lambda Ts < 2), "cannot hold" (>= 2)."""
    return ["holds" if v <= TARGET else "overshoots" if v < STABILITY_LIMIT else "cannot hold"
            for v in np.asarray(values, float)]


def _vector(params: dict, name: str, n: int) -> np.ndarray:
    return np.resize(np.asarray(params.get(name) or [0.0], dtype=float), n)


def sampled_loop(report: dict, base: dict, target: float = TARGET) -> dict:
    """lambda Ts per joint with the current and the proposed gains, their verdicts (:func:`verdict`), the
    layer at the limit (``layer_limit``, lambda Ts = 2) and the one sized for the target (``layer_needed``,
    lambda Ts = ``target``, TVSC; IVSC: 1) with the proposed gains.

    TVSC / SMC: sup K_ii beta Ts / Phi over the box and the states; IVSC: the sups of
    :func:`vsc_ros.core.control.conditions.ivsc_terms` (``layer_needed`` is there delta_1, net of delta_2's
    part; its limit layer is left out, as delta_2 |e| does not halve with the target)."""
    n = len(report["joints"])
    found = report["conditions"]
    if paper_of(base) == "003":
        sampled = dict(found["sampled"])
        sampled["layer_needed"] = (None if sampled["layer_needed"] is None else
                                   np.maximum(np.asarray(sampled["layer_needed"]), 0.0).tolist())
        sampled["layer_limit"] = None
    else:
        gain_diagonal = np.asarray(report["sup"]["gain_diagonal"])
        period, layer = base["control_period"], _vector(base, "sliding_mode.boundary_layer", n)
        row = found["gains"]["sliding_mode.beta"]
        proposed = None if row["proposed"] is None else np.asarray(row["proposed"])
        sampled = {"current": sampled_gain(gain_diagonal, row["current"], period, layer).tolist(),
                   "proposed": None if proposed is None else sampled_gain(gain_diagonal, proposed, period,
                                                                          layer).tolist(),
                   "layer_needed": None if proposed is None else layer_for(gain_diagonal, proposed, period,
                                                                           target).tolist(),
                   "layer_limit": None if proposed is None else
                   layer_for(gain_diagonal, proposed, period, STABILITY_LIMIT).tolist()}
    sampled.update({f"{which}_verdict": None if sampled.get(which) is None else verdict(sampled[which])
                    for which in ("current", "proposed")})
    sampled["limit"], sampled["target"] = STABILITY_LIMIT, target
    return sampled


def scaled_layer(base: dict, report: dict, always: bool = False) -> dict | None:
    """The layer of the proposal: widened to the target's (:func:`sampled_loop` ``layer_needed``, never
    narrowed) when the sampled loop cannot hold the proposed gain with the scenario's layer (lambda Ts >= 2),
    or for any lambda Ts > 1 when ``always`` (``--scale-layer``); None when the layer stays."""
    loop = report["sampled_loop"]
    needed = loop["layer_needed"]
    if needed is None or loop.get("proposed") is None:
        return None
    cannot = max(loop["proposed"]) >= STABILITY_LIMIT
    if not (cannot or always):
        return None
    _, layer_name = layer_of(base)
    layer = _vector(base, layer_name, len(report["joints"]))
    return {"name": layer_name, "current": layer.tolist(), "proposed": np.maximum(layer, needed).tolist(),
            "reason": "the sampled loop cannot hold the proposed gain (lambda Ts >= 2)" if cannot else
            "--scale-layer"}
