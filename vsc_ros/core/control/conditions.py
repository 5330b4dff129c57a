"""The papers' sliding conditions, term by term, as functions of (plant, controller's estimates, state).

Every function takes one state (q of shape (n,)) or S states ((S, n)) and a plant whose parameters are
one point of the uncertainty space; it returns the terms per state and joint, so the caller takes the
suprema over states and plants (:mod:`vsc_ros.studies.design`). SI units throughout.

**Paper 000 (TVSC and the full-model SMC).** With mu* = M(q) and tau* = h(q, q_dot) + g(q) - M(q) C q_dot
of the *plant* (9), and tau^, mu^ what the controller uses (the tables' cell for TVSC, the nominal model
at the state for the full-model SMC), mu_e = mu^ - mu*:

    (11)  sum_j |[(mu*)^-1 mu_e]_ij| < 1,   eps_i = 1 - sum_j |[(mu*)^-1 mu_e]_ij|,  eps = inf eps_i
    (13)  beta > (1/eps) { sup |[(mu*)^-1 (tau* - tau^)]_i|                      "table term"
                          + sup |[(mu*)^-1 (mu^ - mu*) alpha x_d_dot]_i|           "inertia term"
                          + sup |[(mu*)^-1 (mu* alpha w - mu^ alpha w^)]_i| }     "disturbance term"

with alpha x_d_dot = C q_d_dot + q_d_ddot (law (23), see :mod:`vsc_ros.core.control.tvsc`) and, for a
joint torque disturbance d on the plant M q_ddot + h + g = tau + d, alpha w = M^-1 d; the controllers
estimate none (w^ = 0), so the disturbance term is |[M^-1 d]_i| <= sum_j |[M^-1]_ij| |d_j|max.

(11) asks more than the proof (15) needs. There the switching term is -K beta sgn(sigma) with
K = (mu*)^-1 mu^ = I + (mu*)^-1 mu_e; with one beta per joint, sigma_i sigma_dot_i < 0 holds for every sign
pattern when K_ii beta_i - sum_{j!=i} |K_ij| beta_j > T_i (T_i: the sum of the three sups). With the
worst entries (inf K_ii, sup |K_ij|) that is A beta > T, A = diag(inf K_ii) - [sup |K_ij|]_{j!=i}, solvable
with beta > 0 exactly when A is a nonsingular M-matrix (A^-1 >= 0): beta = A^-1 T
(:func:`tvsc_per_joint_gain_bound`). With one beta for all joints and K_ii <= 1 this is (11)-(13) again.
When some K_ii <= 0 (the nominal inertia turns a joint's own switching torque against it) no beta of
law (23) satisfies the sliding condition at that state.

Whether *any* table could satisfy (11) over a box (:func:`switching_sign_obstruction`): (15) needs, for
the sign pattern s = sgn sigma, s_i [K beta s]_i > 0 for every joint i (one beta: 1 + sum_j
[(mu*)^-1 mu_e]_ij s_j s_i > 0; (11) gives it with eps > 0 for every s). Take two plants A, B of the box at
the same state and R = M_B^-1 M_A. Whatever mu^ (any matrix) and beta = diag(beta_j) > 0, with
w = M_A^-1 mu^ beta s the switching acceleration in plant A, plant B's is M_B^-1 mu^ beta s = R w, and

    s_i (R w)_i = sum_j (s_i R_ij s_j) (s_j w_j).

Plant A needs s_j w_j > 0 for every j; if every entry of row i of diag(s) R diag(s) is <= 0, then
s_i (R w)_i <= 0 and plant B's joint i is pushed away from its plane: no table (no mu^, no grid step)
and no beta > 0 meets (15), hence (11), for that sign pattern at that state in both plants.

**Paper 003 (IVSC).** With the plant M theta_ddot + B theta_dot = W + U (20): B theta_dot = h (the
Christoffel Coriolis matrix, :func:`coriolis_matrix`, plus viscous friction), W = -g (- Coulomb friction
+ disturbance); D = 0. M is the plant's, M0, B0, W0 the controller's nominal model:

    (7)   M^-1 M0 = I + Delta I,          Delta B = M^-1 (B - B0) = [Delta b_ij]
    (23a) Psi_i < -sup |Delta i_ii c_i + Delta i_ii c_i k_i|          = -sup |Delta i_ii| c_i (1 + k_i)
    (23b) Phi_i < -sup |Delta b_ii|
    (23c) phi_i < -sup |g_i|, (9b) with Delta d = 0:
          g_i = -sum_{j!=i} Delta i_ij c_j (1 + k_j) theta_j - sum_{j!=i} Delta b_ij theta_dot_j
                + sum_j (Delta i_ij c_j k_j theta_d_j + [M^-1]_ij Delta w_j) + sum_j Delta i_ij Delta tau_j
                - Delta i_ii c_i (1 + k_i) k_i z_i

g_i depends on the switching torque Delta tau itself; it is bounded here with |P| <= 1,
|Delta tau_j| <= |Psi_j| |theta_j - k_j z_j| + |Phi_j| |theta_dot_j| + |phi_j| (17), and the unknown
sign of a disturbance by |d_j|max: |g_i| <= |g_i (Delta tau = 0, d = 0)| + sum_j |Delta i_ij| |Delta tau_j|max
+ sum_j |[M^-1]_ij| |d_j|max. The terms are computed as (9b) prints them; (9a)'s grouping of the
C theta_dot term with (theta_i - k_i z_i) is the paper's, not re-derived here.

Next to them, the sliding condition (8) itself with sign(sigma) (17), from the law as implemented
(:mod:`vsc_ros.core.control.ivsc`, U_eq with B0 theta_dot): substituting it in (5),

    sigma_dot = f + (I + Delta I) Delta tau,
    f = -M^-1 Delta B theta_dot + M^-1 Delta W - Delta I C theta_dot + Delta I C K_I (theta_d - theta)

and Delta tau_j = -a_j sgn(sigma_j), a_j = |Psi_j| |theta_j - k_j z_j| + |Phi_j| |theta_dot_j| + |phi_j| (gains <= 0).
For every sign of the other sigma_j it holds when (1 + Delta i_ii) a_i > |f_i| + sum_{j!=i} |Delta i_ij| a_j
(+ sum_j |[M^-1]_ij| |d_j|max); ``sliding_deficit`` is the right side minus the left (> 0: (8) fails there).

**phi from (8) itself** (:func:`ivsc_constant_gain_from_sliding`). (23c) counts Delta i_ii Delta tau_i, the
joint's own switching term seen through the inertia error, as part of the disturbance g_i; (8) with the law
puts it on the left, (1 + Delta i_ii) a_i. With a_j = A_j + |phi_j|, A_j = |Psi_j| |theta_j - k_j z_j| +
|Phi_j| |theta_dot_j|, and the margin m on the side to be overcome, (8) holds when

    (1 + Delta i_ii) |phi_i| - m sum_{j!=i} |Delta i_ij| |phi_j|
        >= r_i = m (|f_i| + sum_{j!=i} |Delta i_ij| A_j + sum_j |[M^-1]_ij| |d_j|max) - (1 + Delta i_ii) A_i

(``sliding_requirement``, m = 1, and ``sliding_requirement_with_margin``); over the box and the states
with the worst entries, (diag(inf (1 + Delta i_ii)) - m [sup |Delta i_ij|]_{j!=i}) |phi| = max(sup r, 0),
solvable with |phi| >= 0 exactly when that matrix is a nonsingular M-matrix.

**The sampled loop** (not in the paper: both papers' conditions are continuous-time). Near sigma_i = 0
the continuous switch is linear, P(sigma_i) = sigma_i / (|sigma_i| + delta_i) ~ sigma_i / delta_i (18)-(19),
delta_i = delta_1i + delta_2i |theta_i - theta_d_i|, so the joint's own switching term gives
sigma_dot_i ~ -lambda_i sigma_i with lambda_i = (1 + Delta i_ii) a_i / delta_i (paper 000: sat(sigma/Phi),
lambda_i = K_ii beta_i / Phi_i). With the torque held over a period Ts, sigma_(k+1) ~ (1 - lambda_i Ts)
sigma_k: the layer is crossed within one period (the sign of sigma flips every sample: chattering) when
lambda_i Ts > 1, and the sampled loop diverges inside the layer when lambda_i Ts > 2. ``sampled_gain`` is
lambda_i Ts; ``layer_needed`` = (1 + Delta i_ii) a_i Ts - delta_2i |theta_i - theta_d_i| is the smallest
delta_1i that keeps lambda_i Ts <= 1 at the state.
"""
from __future__ import annotations

import itertools

import numpy as np

from vsc_ros.core.models.base import ArmModel, matvec


def _friction(plant: ArmModel):
    """(rigid arm, viscous b, Coulomb f_c) of a plant, b = f_c = 0 without friction (JointFriction)."""
    viscous = getattr(plant, "viscous", None)
    coulomb = getattr(plant, "coulomb", None)
    if viscous is None:
        return plant, 0.0, 0.0
    return plant.arm, viscous, coulomb


def coriolis_matrix(model: ArmModel, q, q_dot) -> np.ndarray:
    """C(q, q_dot) with h = C q_dot, C_ij = 1/2 dh_i/dq_dot_j (Christoffel symbols, symmetric in j, k).

    h = bias - gravity is quadratic in q_dot, h_i = sum_jk Gamma_ijk q_dot_j q_dot_k, so
    dh_i/dq_dot_j = 2 sum_k Gamma_ijk q_dot_k = 2 C_ij; the central difference with a unit step is exact
    for a quadratic. (S, n, n) for (S, n) states. Friction is not part of it (:func:`ivsc_terms`).
    """
    q = np.asarray(q, dtype=float)
    q_dot = np.asarray(q_dot, dtype=float)
    n = q.shape[-1]
    columns = []
    for j in range(n):
        step = np.zeros(n)
        step[j] = 1.0
        plus = model.bias(q, q_dot + step) - model.gravity(q)
        minus = model.bias(q, q_dot - step) - model.gravity(q)
        columns.append(0.25 * (plus - minus))     # 1/2 of the derivative (plus - minus) / 2
    return np.stack(columns, axis=-1)


def tvsc_terms(plant: ArmModel, tau_hat, mu_hat, q, q_dot, c, reference_rate, disturbance_bound=None) -> dict:
    """Per state and joint: the row sum of (11) and the three terms of (13) (paper 000).

    ``tau_hat``, ``mu_hat``: the controller's estimates at the states, (S, n) and (S, n, n);
    ``reference_rate``: alpha x_d_dot = C q_d_dot + q_d_ddot, (S, n); ``disturbance_bound``: |d_j|max (n,).
    Returns ``row_sum`` (eps_i = 1 - row_sum), ``table_term``, ``inertia_term``, ``disturbance_term``, and
    of K = (mu*)^-1 mu^ the ``diagonal_loss`` 1 - K_ii and the ``coupling`` |K_ij|, j != i ((S, n, n), 0 on
    the diagonal), for :func:`tvsc_per_joint_gain_bound`, and K_ii itself (``gain_diagonal``, the sampled loop).
    """
    inertia = plant.mass_matrix(q)                                           # mu* = M(q), (9)
    inverse = np.linalg.inv(inertia)
    tau_star = plant.bias(q, q_dot) - matvec(inertia, c * np.asarray(q_dot))  # (9)
    relative_error = inverse @ (np.asarray(mu_hat) - inertia)               # (mu*)^-1 mu_e, (10)
    bound = np.zeros(np.shape(q)[-1]) if disturbance_bound is None else np.asarray(disturbance_bound, float)
    n = np.shape(q)[-1]
    gain_matrix = relative_error + np.eye(n)                                # K = (mu*)^-1 mu^, (15)
    return {
        "row_sum": np.abs(relative_error).sum(axis=-1),                      # (11)
        "diagonal_loss": 1.0 - np.diagonal(gain_matrix, axis1=-2, axis2=-1),
        "gain_diagonal": np.diagonal(gain_matrix, axis1=-2, axis2=-1),          # K_ii: sampled loop
        "coupling": np.abs(gain_matrix) * (1.0 - np.eye(n)),
        "table_term": np.abs(matvec(inverse, tau_star - np.asarray(tau_hat))),   # (13), first
        "inertia_term": np.abs(matvec(relative_error, np.asarray(reference_rate))),  # (13), second
        "disturbance_term": np.abs(inverse) @ bound,                         # (13), third, w^ = 0
    }


def tvsc_gain_bound(row_sum_sup, table_sup, inertia_sup, disturbance_sup) -> np.ndarray:
    """beta_i of (13) from the suprema: (sum of the three terms' sups) / eps, eps = 1 - max_i row sum (11).

    ``inf`` for every joint when (11) fails (a row sum >= 1: no beta satisfies the theorem).
    """
    epsilon = 1.0 - float(np.max(row_sum_sup))
    total = np.asarray(table_sup) + np.asarray(inertia_sup) + np.asarray(disturbance_sup)
    if epsilon <= 0:
        return np.full(total.shape, np.inf)
    return total / epsilon


def tvsc_per_joint_gain_bound(diagonal_loss_sup, coupling_sup, terms_sup) -> np.ndarray:
    """beta solving A beta = T, A = diag(1 - sup diagonal_loss) - sup coupling (module docstring, (15)).

    ``inf`` for every joint when A is no nonsingular M-matrix (some inf K_ii <= 0, or the coupling too
    strong): then no per-joint beta satisfies the sliding condition at every state and plant of the box.
    """
    coupling = np.asarray(coupling_sup, dtype=float)
    diagonal = 1.0 - np.asarray(diagonal_loss_sup, dtype=float)
    terms = np.asarray(terms_sup, dtype=float)
    a = np.diag(diagonal) - coupling * (1.0 - np.eye(len(diagonal)))
    if np.any(diagonal <= 0):
        return np.full(terms.shape, np.inf)
    try:
        inverse = np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return np.full(terms.shape, np.inf)
    if np.any(inverse < -1e-12):
        return np.full(terms.shape, np.inf)
    return inverse @ terms


def switching_sign_obstruction(inertias) -> dict | None:
    """A certificate that no mu^ and no beta > 0 satisfy (11) / (15) for every plant (module docstring).

    ``inertias``: (P, S, n, n), the inertia M(q) of P plants at the same S states. Searches every ordered
    pair (A, B), state, sign pattern s (s_1 = +1; -s is the same test) and row i for a row of
    diag(s) M_B^-1 M_A diag(s) with no positive entry; returns the one whose largest entry is smallest,
    ``{"plants": (a, b), "state": index, "signs": s, "joint": i, "row": that row}``, or None.
    """
    inertias = np.asarray(inertias, dtype=float)
    count, _, n = inertias.shape[:3]
    inverses = np.linalg.inv(inertias)
    patterns = [np.array((1.0,) + rest) for rest in itertools.product((1.0, -1.0), repeat=n - 1)]
    best = None
    for a in range(count):
        for b in range(count):
            if a == b:
                continue
            ratio = inverses[b] @ inertias[a]                                   # R = M_B^-1 M_A, (S, n, n)
            for signs in patterns:
                signed = signs[:, None] * ratio * signs[None, :]                # diag(s) R diag(s)
                largest = signed.max(axis=-1)                                  # (S, n): per state and row
                state, joint = np.unravel_index(int(np.argmin(largest)), largest.shape)
                if largest[state, joint] <= 0 and (best is None or largest[state, joint] < best["largest"]):
                    best = {"plants": (a, b), "state": int(state), "signs": signs.tolist(), "joint": int(joint),
                            "row": ratio[state, joint].tolist(), "largest": float(largest[state, joint])}
    return best


def switching_torque_bound(plane_position, q_dot, position_gain, velocity_gain, constant_gain) -> np.ndarray:
    """|Delta tau_j|max = |Psi_j| |theta_j - k_j z_j| + |Phi_j| |theta_dot_j| + |phi_j| of (17), |P| <= 1."""
    return (np.abs(position_gain) * np.abs(plane_position) + np.abs(velocity_gain) * np.abs(q_dot)
            + np.abs(constant_gain))


def ivsc_terms(plant: ArmModel, model: ArmModel, q, q_dot, integral, q_ref, c, k, gains,
               disturbance_bound=None, margin: float = 1.0, layer=None) -> dict:
    """Per state and joint: the quantities under the sups of (23a), (23b), (23c) (paper 003), of (8) itself
    and, with ``layer``, of the sampled loop (module docstring).

    ``integral``: z, (S, n); ``q_ref``: theta_d; ``gains``: (Psi, Phi, phi) per joint, used in g_i's
    Delta tau bound; ``layer``: (delta_1, delta_2, Ts) of (19) and the control period. Returns
    ``position_term`` = |Delta i_ii| c_i (1 + k_i), ``velocity_term`` = |Delta b_ii|, ``constant_term`` = the
    bound on |g_i|, ``sliding_deficit``, ``sliding_requirement`` (``_with_margin``), ``diagonal_loss`` =
    -Delta i_ii, and with ``layer`` ``sampled_gain`` and ``layer_needed``.
    """
    q, q_dot, integral = (np.asarray(v, dtype=float) for v in (q, q_dot, integral))
    n = q.shape[-1]
    rigid, viscous, coulomb = _friction(plant)
    inverse = np.linalg.inv(plant.mass_matrix(q))
    delta_i = inverse @ model.mass_matrix(q) - np.eye(n)                             # (7)
    damping = coriolis_matrix(rigid, q, q_dot) + viscous * np.eye(n) - coriolis_matrix(model, q, q_dot)
    delta_b = inverse @ damping                                                       # M^-1 Delta B
    delta_w = -(rigid.gravity(q) - model.gravity(q)) - coulomb * np.sign(q_dot)       # W = -g - f_c sgn
    diagonal_i = np.diagonal(delta_i, axis1=-2, axis2=-1)
    off_i = delta_i - diagonal_i[..., None] * np.eye(n)
    off_b = delta_b - np.diagonal(delta_b, axis1=-2, axis2=-1)[..., None] * np.eye(n)
    g_known = (-matvec(off_i, c * (1 + k) * q) - matvec(off_b, q_dot)
               + matvec(delta_i, c * k * np.asarray(q_ref)) + matvec(inverse, delta_w)
               - diagonal_i * c * (1 + k) * k * integral)                              # (9b), Delta tau = 0
    position_gain, velocity_gain, constant_gain = gains
    tau_bound = switching_torque_bound(q - k * integral, q_dot, position_gain, velocity_gain, constant_gain)
    bound = np.zeros(n) if disturbance_bound is None else np.asarray(disturbance_bound, float)
    drift = (-matvec(delta_b, q_dot) + matvec(inverse, delta_w) - matvec(delta_i, c * q_dot)
             + matvec(delta_i, c * k * (np.asarray(q_ref) - q)))                     # f of (5) with the law
    deficit = (np.abs(drift) + matvec(np.abs(off_i), tau_bound) + np.abs(inverse) @ bound
               - (1.0 + diagonal_i) * tau_bound)                                      # (8) with sgn: <= 0
    without_phi = switching_torque_bound(q - k * integral, q_dot, position_gain, velocity_gain, 0.0)  # A_j
    to_overcome = np.abs(drift) + matvec(np.abs(off_i), without_phi) + np.abs(inverse) @ bound
    own = (1.0 + diagonal_i) * without_phi
    sampled = {}
    if layer is not None:
        delta_constant, delta_error_gain, period = layer
        error = np.abs(q - np.asarray(q_ref))
        switching = (1.0 + diagonal_i) * tau_bound * period                           # lambda_i delta_i Ts
        sampled = {"sampled_gain": switching / (delta_constant + delta_error_gain * error),
                   "layer_needed": switching - delta_error_gain * error}
    return {
        **sampled,
        "sliding_requirement": to_overcome - own,
        "sliding_requirement_with_margin": margin * to_overcome - own,
        "diagonal_loss": -diagonal_i,
        "sliding_deficit": deficit,
        "position_term": np.abs(diagonal_i) * c * (1 + k),                            # (23a)
        "velocity_term": np.abs(np.diagonal(delta_b, axis1=-2, axis2=-1)),             # (23b)
        "constant_term": np.abs(g_known) + matvec(np.abs(delta_i), tau_bound) + np.abs(inverse) @ bound,  # (23c)
        "inertia_deviation": np.abs(delta_i),                                           # |Delta i_ij|
    }


def ivsc_constant_gain_bound(constant_sup_at_zero, inertia_deviation_sup, margin: float) -> np.ndarray:
    """|phi| with |phi| = margin (A + D |phi|): A = sup |g_i| at phi = 0, D = sup |Delta i_ij| (23c), (9b).

    g_i holds sum_j Delta i_ij Delta tau_j, and Delta tau_j holds phi_j: |g_i| <= A_i + sum_j D_ij |phi_j|.
    (I - margin D) |phi| = margin A has a non-negative solution exactly when I - margin D is a nonsingular
    M-matrix; ``inf`` otherwise (no phi satisfies (23c) with this bound).
    """
    d = np.asarray(inertia_deviation_sup, dtype=float)
    a = np.eye(len(d)) - margin * d
    try:
        inverse = np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return np.full(len(d), np.inf)
    if np.any(np.diagonal(a) <= 0) or np.any(inverse < -1e-12):
        return np.full(len(d), np.inf)
    return inverse @ (margin * np.asarray(constant_sup_at_zero, dtype=float))


def ivsc_constant_gain_from_sliding(requirement_sup, diagonal_loss_sup, inertia_deviation_sup,
                                    margin: float) -> np.ndarray:
    """|phi| solving (diag(1 - sup(-Delta i_ii)) - margin [sup |Delta i_ij|]_{j!=i}) |phi| = max(sup r, 0),
    (8) with the law (module docstring); ``inf`` when that matrix is no nonsingular M-matrix."""
    deviation = np.asarray(inertia_deviation_sup, dtype=float)
    n = len(deviation)
    diagonal = 1.0 - np.asarray(diagonal_loss_sup, dtype=float)
    a = np.diag(diagonal) - margin * deviation * (1.0 - np.eye(n))
    if np.any(diagonal <= 0):
        return np.full(n, np.inf)
    try:
        inverse = np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return np.full(n, np.inf)
    if np.any(inverse < -1e-12):
        return np.full(n, np.inf)
    return inverse @ np.maximum(np.asarray(requirement_sup, dtype=float), 0.0)
