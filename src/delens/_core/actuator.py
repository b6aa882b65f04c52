"""The flat actuator annulus, R in (1, B/A): eqs (19), (20) with the Maxwell stresses (eq 11).

State ``y = (l1, l2)``. It is integrated inward from the frame, where ``l2 = b/B`` (eq 12) and
``l1`` is the shooting unknown.
"""

from __future__ import annotations

import math

from delens._core.codes import Status
from delens._core.material import jit_inline, locking_status, material_actuator_stresses

ACTUATOR_STATE = 2


@jit_inline
def actuator_rhs(radius, y, voltage, material, dy):
    """Eqs (19) and (20) at ``R = radius`` and voltage ``phi``.

    Returns ``ELECTROMECHANICAL_INSTABILITY`` where ``ds1/dl1 <= 0`` (the denominator of eq 19
    vanishes: a limit point of the voltage-stretch response), ``GENT_LIMIT`` beyond the limit and
    ``NON_FINITE`` where the Gent factor is NaN or -inf (a non-finite or overflowed invariant).
    """
    l1 = y[0]
    l2 = y[1]
    if not (l1 > 0.0 and l2 > 0.0):
        return Status.NON_FINITE
    s1, s2, s11, s12, s22, q = material_actuator_stresses(l1, l2, voltage, material)
    if not (q > 0.0):
        return locking_status(material) if q > -math.inf else Status.NON_FINITE
    if not (s11 > 0.0):
        return Status.ELECTROMECHANICAL_INSTABILITY
    actuator_balance(radius, l1, l2, s1, s2, s11, s12, dy)
    return Status.CONVERGED


@jit_inline
def actuator_balance(radius, l1, l2, s1, s2, s11, s12, dy):
    """Eqs (19), (20) at ``R = radius`` given the state's stresses with the Maxwell terms (any
    material: :func:`actuator_rhs`'s, or the creep's, :mod:`delens._core.viscous_shots`)."""
    dy[0] = (s2 - s1 + s12 * (l2 - l1)) / (radius * s11)
    dy[1] = (l1 - l2) / radius


@jit_inline
def hoop_stress_slope(radius, y, voltage, material, dy):
    """``ds2/dR`` along a solution (``dy`` must hold the RHS at ``y``)."""
    s1, s2, s11, s12, s22, q = material_actuator_stresses(y[0], y[1], voltage, material)
    return s12 * dy[0] + s22 * dy[1]


@jit_inline
def field_slope(radius, y, voltage, dy):
    """``de/dR`` for the true field ``e = phi l1 l2`` (``dy`` holds the RHS at ``y``)."""
    return voltage * (dy[0] * y[1] + y[0] * dy[1])
