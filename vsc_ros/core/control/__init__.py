"""Control laws, each a small class with ``update(q, q_dot, q_ref, q_ref_dot, q_ref_ddot) -> ControlStep``.

* ``tvsc``: table look-up variable structure control (paper 000, eqs. 21-23), ``tables`` its torque tables
  (Tables 1-2, eqs. 7-11);
* ``ivsc``: integral variable structure control (paper 003, eqs. 2-22);
* ``baselines``: the full-model sliding-mode controller and computed torque, for comparison;
* ``switching``: sign, saturation and the continuous switching function; ``base``: the step result, the
  velocity estimate, ``state()`` / ``restore()`` of a controller's memory.

Imports numpy and :mod:`vsc_ros.core.models` only.
"""
