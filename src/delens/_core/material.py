"""Gent hyperelasticity (eq 16) and the ideal dielectric (eqs 11, 14, 15), as numba kernels.

All stresses are nominal stresses over the shear modulus ``mu``. The Gent limit enters as
``inverse_jlim = 1/J_lim`` so that ``inverse_jlim = 0`` is exactly neo-Hookean.

For ``W = -(J_lim/2) log(1 - I/J_lim)`` with ``I = l1^2 + l2^2 + (l1 l2)^-2 - 3``::

    g  = 1 / (1 - I/J_lim)
    s1 = g (l1 - l1^-3 l2^-2),    s2 = g (l2 - l1^-2 l2^-3)                    (eq 5)

In the actuator the voltage subtracts the Maxwell terms (eq 11 with eqs 14, 15; true field
``e = phi l1 l2``)::

    s1 -= phi^2 l1 l2^2,          s2 -= phi^2 l1^2 l2
"""

from __future__ import annotations

import math

import numba

#: The decorator of every kernel: cached, GIL released, and ``error_model="numpy"`` so that a
#: division by zero gives inf/NaN (then a ``non_finite`` status) instead of raising
#: ZeroDivisionError out of compiled code (extreme designs, e.g. B/A = 1e20).
jit = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")


@jit
def gent_invariant(l1, l2):
    """``I = l1^2 + l2^2 + (l1 l2)^-2 - 3`` (eq 16)."""
    return l1 * l1 + l2 * l2 + 1.0 / (l1 * l1 * l2 * l2) - 3.0


@jit
def gent_energy(l1, l2, inverse_jlim):
    """Gent free energy over ``mu`` (eq 16); ``inf`` beyond the limit ``I >= J_lim``."""
    invariant = gent_invariant(l1, l2)
    if inverse_jlim == 0.0:
        return 0.5 * invariant
    if invariant * inverse_jlim >= 1.0:
        return math.inf
    return -0.5 * math.log1p(-invariant * inverse_jlim) / inverse_jlim


@jit
def gent_stresses(l1, l2, inverse_jlim):
    """Gent nominal stresses and their stretch derivatives.

    Returns ``(s1, s2, ds1/dl1, ds1/dl2, ds2/dl2, q)`` where ``q = 1 - I/J_lim``; a finite
    ``q <= 0`` means the stretch is beyond the Gent limit (status ``gent_limit``) and the stresses
    are meaningless there. ``q`` NaN (a NaN stretch, or ``I = inf`` times ``1/J_lim = 0``) or
    ``-inf`` (an overflowed ``I``) is not a Gent limit: the callers report ``non_finite``.
    ``ds2/dl1 = ds1/dl2`` (the stresses derive from one energy).
    """
    inv_l1 = 1.0 / l1
    inv_l2 = 1.0 / l2
    c = inv_l1 * inv_l1 * inv_l2 * inv_l2  # (l1 l2)^-2
    q = 1.0 - (l1 * l1 + l2 * l2 + c - 3.0) * inverse_jlim
    g = 1.0 / q
    a1 = l1 - c * inv_l1
    a2 = l2 - c * inv_l2
    s1 = g * a1
    s2 = g * a2
    two_g2_over_j = 2.0 * g * g * inverse_jlim
    ds1_dl1 = g * (1.0 + 3.0 * c * inv_l1 * inv_l1) + two_g2_over_j * a1 * a1
    ds1_dl2 = g * (2.0 * c * inv_l1 * inv_l2) + two_g2_over_j * a1 * a2
    ds2_dl2 = g * (1.0 + 3.0 * c * inv_l2 * inv_l2) + two_g2_over_j * a2 * a2
    return s1, s2, ds1_dl1, ds1_dl2, ds2_dl2, q


@jit
def actuator_stresses(l1, l2, phi, inverse_jlim):
    """Actuator stresses: Gent minus the Maxwell terms of the ideal dielectric (eq 11).

    Returns ``(s1, s2, ds1/dl1, ds1/dl2, ds2/dl2, q)`` at voltage ``phi`` (over
    ``H sqrt(mu/eps)``). Derivatives are at fixed voltage; ``ds2/dl1 = ds1/dl2``.
    """
    s1, s2, s11, s12, s22, q = gent_stresses(l1, l2, inverse_jlim)
    phi2 = phi * phi
    s1 -= phi2 * l1 * l2 * l2
    s2 -= phi2 * l1 * l1 * l2
    s11 -= phi2 * l2 * l2
    s12 -= 2.0 * phi2 * l1 * l2
    s22 -= phi2 * l1 * l1
    return s1, s2, s11, s12, s22, q


@jit
def actuator_energy(l1, l2, phi, inverse_jlim):
    """Free energy of the actuator at fixed voltage over ``mu``: ``W - phi^2 (l1 l2)^2 / 2``.

    Its stretch derivatives are the stresses of :func:`actuator_stresses` (eqs 11, 15).
    """
    return gent_energy(l1, l2, inverse_jlim) - 0.5 * phi * phi * (l1 * l2) ** 2
