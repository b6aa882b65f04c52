"""The lens membrane, R in (0, 1): eqs (1), (2), (17), (18) and the cap volume.

State ``y = (l1, r, theta, z, V)``: radial stretch, radius, slope, height (``z(0) = 0`` here,
shifted so that ``z(1) = 0`` (eq 7) when a profile is reported) and the volume of one cap
``V = int pi r^2 l1 sin(theta) dR`` (the disc form of ``v = int 2 pi z r dr``). The pressure
enters as ``P = p A / (mu H)``, so the paper's ``2p/H`` becomes ``2P``.
"""

from __future__ import annotations

import math

from delens._core.codes import Status
from delens._core.material import jit, jit_inline, locking_status, membrane_stresses

LENS_STATE = 5


@jit_inline
def lens_rhs(radius, y, pressure, material, dy):
    """Right-hand side of the lens ODEs at material radius ``R = radius`` (> 0).

    ``dl1/dR`` is eq (18), ``dtheta/dR`` eq (17), ``dr/dR`` eq (1), ``dz/dR`` eq (2).
    Returns a status code (``GENT_LIMIT`` beyond the Gent limit, ``NON_FINITE`` for a NaN or
    -inf Gent factor: a non-finite state or an overflowed invariant).
    """
    l1 = y[0]
    r = y[1]
    theta = y[2]  # the state read before the stresses: ``y`` is then not live across their call
    l2 = r / radius
    s1, s2, s11, s12, s22, q = membrane_stresses(l1, l2, material)
    if not (q > 0.0):
        return locking_status(material) if q > -math.inf else Status.NON_FINITE
    if not (l1 > 0.0 and l2 > 0.0):
        return Status.NON_FINITE
    lens_derivatives(radius, l1, r, theta, pressure, l2, s1, s2, s11, s12, dy)
    return Status.CONVERGED


@jit_inline
def lens_balance(radius, y, pressure, l2, s1, s2, s11, s12, dy):
    """Eqs (18), (1), (17), (2) and the volume at ``R = radius`` given the state's stresses
    (any material: the elastic one of :func:`lens_rhs`, or the creep's with its internal
    variables, :mod:`delens._core.viscous_shots`)."""
    lens_derivatives(radius, y[0], y[1], y[2], pressure, l2, s1, s2, s11, s12, dy)


@jit_inline
def lens_derivatives(radius, l1, r, theta, pressure, l2, s1, s2, s11, s12, dy):
    """:func:`lens_balance` of the state's components ``l1, r, theta``."""
    sin_t = math.sin(theta)
    cos_t = math.cos(theta)
    dy[0] = (s2 * cos_t - s1 + s12 * (l2 - l1 * cos_t)) / (radius * s11)
    dy[1] = l1 * cos_t
    dy[2] = -s2 * sin_t / (s1 * radius) + 2.0 * pressure * l1 * l2 / s1
    dy[3] = -l1 * sin_t
    dy[4] = math.pi * r * r * l1 * sin_t


@jit
def apex_series(radius, apex_stretch, pressure, material, y):
    """The regular series solution at a small ``R`` near the apex (eq 6: theta = r = 0 at R = 0).

    With ``l1 = l2 = l0`` at the apex, ``s = s1(l0, l0)``, ``alpha = ds1/dl1`` and
    ``beta = ds1/dl2`` there, eqs (17), (18) and (1) give::

        theta = k1 R + k3 R^3,   k1 = P l0^2 / s
        l1    = l0 + c2 R^2,     c2 = k1^2 ((3 beta - alpha) l0 - 3 s) / (16 alpha)
        r     = l0 R + d2 R^3,   d2 = (c2 - l0 k1^2 / 2) / 3      (so l2 = l0 + d2 R^2)

    and ``k3`` from the R^2 terms of eq (17). Errors are O(R^4) in l1 and O(R^5) in r, theta.
    """
    s, _, alpha, beta, _, q = membrane_stresses(apex_stretch, apex_stretch, material)
    apex_start(radius, apex_stretch, pressure, s, alpha, beta, y)
    return q


@jit
def apex_start(radius, apex_stretch, pressure, s, alpha, beta, y):
    """The series of :func:`apex_series` from the apex stresses ``s = s1(l0, l0)``,
    ``alpha = ds1/dl1``, ``beta = ds1/dl2`` there (any material)."""
    l0 = apex_stretch
    k1 = pressure * l0 * l0 / s
    c2 = k1 * k1 * ((3.0 * beta - alpha) * l0 - 3.0 * s) / (16.0 * alpha)
    d2 = (c2 - 0.5 * l0 * k1 * k1) / 3.0
    k3 = 0.25 * k1 * (k1 * k1 / 6.0 - (beta - alpha) * (c2 - d2) / s + 2.0 * (c2 + d2) / l0 - 2.0 * (alpha * c2 + beta * d2) / s)
    r2 = radius * radius
    y[0] = l0 + c2 * r2
    y[1] = radius * (l0 + d2 * r2)
    y[2] = radius * (k1 + k3 * r2)
    y[3] = -0.5 * l0 * k1 * r2
    y[4] = 0.25 * math.pi * l0**3 * k1 * r2 * r2


@jit
def apex_radius_of_curvature(apex_stretch, pressure, material):
    """``rho / A = s1(l0, l0) / (P l0)`` (eq 17 at R -> 0, or Laplace's law ``p = 2T/rho``)."""
    s = membrane_stresses(apex_stretch, apex_stretch, material)[0]
    return s / (pressure * apex_stretch)
