"""Which joints of a URDF arm its M(q) and h + g depend on (docs/own-arm.md: what to put in table.joints), with
Pinocchio alone: at 200 random states, each joint moved by 0.3-2 rad, the largest change of M, g and
h = C q_dot + g (|q_dot| <= pi/2) it causes. A joint whose columns are 0 needs no table axis.

    python docs/measurements/urdf_dependence.py path/to/arm.urdf
"""
import sys

import numpy as np
import pinocchio as pin

model = pin.buildModelFromUrdf(sys.argv[1])
data = model.createData()
names = [model.names[i] for i in range(1, model.njoints)]
print("joints:", names, "| effortLimit", model.effortLimit, "| armature", model.armature)
rng = np.random.default_rng(1)


def mass_matrix(q):
    upper = pin.crba(model, data, q).copy()
    return np.triu(upper) + np.triu(upper, 1).T       # crba fills the upper triangle


changes = np.zeros((3, model.nv))                    # rows: M, g, h
for _ in range(200):
    q = rng.uniform(-np.pi, np.pi, model.nq)
    v = rng.uniform(-np.pi / 2, np.pi / 2, model.nv)
    before = (mass_matrix(q), pin.computeGeneralizedGravity(model, data, q).copy(),
              pin.nonLinearEffects(model, data, q, v).copy())
    for j in range(model.nv):
        moved = q.copy()
        moved[j] += rng.uniform(0.3, 2.0)
        after = (mass_matrix(moved), pin.computeGeneralizedGravity(model, data, moved),
                 pin.nonLinearEffects(model, data, moved, v))
        for row, (a, b) in enumerate(zip(before, after)):
            changes[row, j] = max(changes[row, j], np.abs(b - a).max())
print(f"{'joint':22s} {'max|dM| kg m^2':>15s} {'max|dg| N m':>12s} {'max|dh| N m':>12s}")
for j, name in enumerate(names):
    print(f"{name:22s} {changes[0, j]:15.3g} {changes[1, j]:12.3g} {changes[2, j]:12.3g}")
zero = np.zeros(model.nq)
print("M(0) diagonal", np.round(np.diag(mass_matrix(zero)), 4), "| g(0)",
      np.round(pin.computeGeneralizedGravity(model, data, zero), 3))
