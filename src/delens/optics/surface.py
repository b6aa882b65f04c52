"""The lens surface ``z(r)`` from the lens ODE's own nodes (no spline fitting).

The surface is stored as its sag from the apex, ``sag(r) = w0 - z(r)`` (``w0`` the apex height,
``z(A) = 0``), which keeps its full relative precision near the apex. At each node of the
fixed-step integration the ODE gives the position ``(r, z)``, the slope angle ``theta`` of the
meridian (so ``d sag/dr = tan(theta)``, eqs (1), (2)) and, through its right-hand side,
``dtheta/dR`` (eq (17)), hence the curvature ``d2 sag/dr2 = (dtheta/dR) / (l1 cos(theta)^3)``.
A quintic Hermite interpolant in ``r`` through value, slope and curvature at both ends of each
interval has an O(h^6) local error, above the 5th order of the Dormand-Prince nodes, so the
surface keeps the integrator's order. The apex (``R = 0``) is a node too: sag 0, slope 0,
curvature ``1/rho`` (``rho = s1/(P l0)``).

A surface is four arrays over ``r`` increasing from 0: ``r, sag, slope, curvature``; the centre
half-thickness is ``w0 = sag[-1]``. ``z(r)`` must be single valued (``theta < 90`` degrees
everywhere: not past a hemisphere).
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.codes import Status, Surface
from delens._core.lens import lens_rhs
from delens._core.material import membrane_stresses
from delens._core.rk45 import MAX_STATE
from delens._core.shots import lens_shot
from delens.optics.compiled import jit


@jit
def apex_slope_rate(apex_stretch, pressure, material):
    """``k1 = dtheta/dR`` at the apex, ``P l0^2 / s1(l0, l0)`` (:func:`delens._core.lens.apex_series`)."""
    s = membrane_stresses(apex_stretch, apex_stretch, material)[0]
    return pressure * apex_stretch * apex_stretch / s


@jit
def profile_sag(radius, z, apex_stretch, pressure, material, out):
    """The sag at a profile's nodes from its ``z`` (``z(A) = 0``): ``z[0] - z[j]`` plus the
    series start's own sag ``l0 k1 R_1^2 / 2`` (the kernel's ``z(0) = 0``)."""
    k1 = apex_slope_rate(apex_stretch, pressure, material)
    start = 0.5 * apex_stretch * k1 * radius[0] * radius[0]
    for j in range(z.shape[0]):
        out[j] = (z[0] - z[j]) + start


@jit
def surface_from_nodes(
    radius, l1, r, theta, sag, apex_stretch, pressure, material, scale, out_r, out_sag, out_slope, out_curvature
):
    """Fill the surface arrays (``len(radius) + 1`` entries: the apex, then the nodes).

    ``radius, l1, r, theta`` are the lens nodes' ``R, l1, r, theta`` (row 0 the series start at
    ``R_1``, as in :func:`delens._core.profiles.profile_kernel`) and ``sag`` their sag from the
    apex, lengths over ``A``; ``scale`` converts a length over ``A`` to the output unit (mm).
    Returns a ``SURFACE_*`` code.
    """
    n = radius.shape[0]
    k1 = apex_slope_rate(apex_stretch, pressure, material)
    out_r[0] = 0.0
    out_sag[0] = 0.0
    out_slope[0] = 0.0
    out_curvature[0] = (k1 / apex_stretch) / scale
    y = np.zeros(MAX_STATE)
    dy = np.zeros(MAX_STATE)
    previous = 0.0
    for j in range(n):
        c = math.cos(theta[j])
        if not (c > 0.0) or not (r[j] > previous):
            return Surface.NOT_SINGLE_VALUED
        previous = r[j]
        y[0] = l1[j]
        y[1] = r[j]
        y[2] = theta[j]
        code = lens_rhs(radius[j], y, pressure, material, dy)
        if code != Status.CONVERGED:
            return Surface.LENS_SHOT_FAILED
        out_r[j + 1] = r[j] * scale
        out_sag[j + 1] = sag[j] * scale
        out_slope[j + 1] = math.tan(theta[j])
        out_curvature[j + 1] = dy[2] / (l1[j] * c * c * c) / scale
    return Surface.OK


@jit
def surface_from_unknowns(apex_stretch, pressure, material, steps, grading, scale, out_r, out_sag, out_slope, out_curvature):
    """The surface (``steps + 1`` entries) of the lens at the unknowns ``(l0, P)``: one lens
    shot, as the profile kernel does it (``steps`` nodes of ``l1, r, theta, z, V, R``,
    :func:`delens._core.shots.lens_shot`), then :func:`surface_from_nodes`."""
    nodes = np.zeros((steps, MAX_STATE + 1))
    k = np.zeros((7, MAX_STATE))
    y_stage = np.zeros(MAX_STATE)
    y = np.zeros(MAX_STATE)
    code, _error = lens_shot(apex_stretch, pressure, material, steps, grading, k, y_stage, y, nodes)
    if code != Status.CONVERGED:
        return Surface.LENS_SHOT_FAILED
    radius = np.empty(steps)
    l1 = np.empty(steps)
    r = np.empty(steps)
    theta = np.empty(steps)
    sag = np.empty(steps)
    for j in range(steps):
        radius[j] = nodes[j, MAX_STATE]
        l1[j] = nodes[j, 0]
        r[j] = nodes[j, 1]
        theta[j] = nodes[j, 2]
        sag[j] = -nodes[j, 3]  # the shot's z has z(0) = 0 at the apex
    return surface_from_nodes(
        radius, l1, r, theta, sag, apex_stretch, pressure, material, scale, out_r, out_sag, out_slope, out_curvature
    )


@jit
def find_interval(r, x):
    """The index ``k`` with ``r[k] <= x <= r[k + 1]`` (``x`` within ``[r[0], r[-1]]``)."""
    low = 0
    high = r.shape[0] - 1
    while high - low > 1:
        middle = (low + high) // 2
        if r[middle] <= x:
            low = middle
        else:
            high = middle
    return low


@jit
def evaluate(r, sag, slope, curvature, x):
    """``(sag, d sag/dr)`` of the quintic Hermite surface at ``0 <= x <= r[-1]``."""
    k = find_interval(r, x)
    h = r[k + 1] - r[k]
    t = (x - r[k]) / h
    t2 = t * t
    t3 = t2 * t
    t4 = t3 * t
    t5 = t4 * t
    h0 = 1.0 - 10.0 * t3 + 15.0 * t4 - 6.0 * t5
    h1 = t - 6.0 * t3 + 8.0 * t4 - 3.0 * t5
    h2 = 0.5 * (t2 - 3.0 * t3 + 3.0 * t4 - t5)
    h3 = 10.0 * t3 - 15.0 * t4 + 6.0 * t5
    h4 = -4.0 * t3 + 7.0 * t4 - 3.0 * t5
    h5 = 0.5 * (t3 - 2.0 * t4 + t5)
    d0 = -30.0 * t2 + 60.0 * t3 - 30.0 * t4
    d1 = 1.0 - 18.0 * t2 + 32.0 * t3 - 15.0 * t4
    d2 = 0.5 * (2.0 * t - 9.0 * t2 + 12.0 * t3 - 5.0 * t4)
    d3 = 30.0 * t2 - 60.0 * t3 + 30.0 * t4
    d4 = -12.0 * t2 + 28.0 * t3 - 15.0 * t4
    d5 = 0.5 * (3.0 * t2 - 8.0 * t3 + 5.0 * t4)
    a0, a1, a2 = sag[k], h * slope[k], h * h * curvature[k]
    b0, b1, b2 = sag[k + 1], h * slope[k + 1], h * h * curvature[k + 1]
    value = a0 * h0 + a1 * h1 + a2 * h2 + b0 * h3 + b1 * h4 + b2 * h5
    derivative = (a0 * d0 + a1 * d1 + a2 * d2 + b0 * d3 + b1 * d4 + b2 * d5) / h
    return value, derivative
