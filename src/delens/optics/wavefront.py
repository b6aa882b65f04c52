"""Wavefront of the traced rays: optical path difference, best focus, RMS, Zernike terms, Strehl.

The wave aberration of a ray is its optical path to the reference sphere minus the chief ray's
(``W > 0``: a longer path; an under-corrected lens has ``W040 < 0``, the opposite sign of
Welford's ``S_I``). The reference sphere is centred on the axis at the focus ``t_F`` and passes
through the centre of the paraxial exit pupil (the stop, at the front apex, imaged by the back
surface; optical paths in image space continue virtually behind the exit surface). The pupil
coordinate is ``rho = h / h_max``, the ray's entrance height over the clear aperture radius. Averages over the pupil are area averages, ``int W 2 rho d rho``, by
Gauss-Legendre quadrature in ``u = rho^2`` (``W`` is smooth in ``u``). The best focus is the
``t_F`` of least RMS wavefront error (the root of its slope). The Zernike terms are the
rotationally symmetric ones, unit-RMS normalised (Noll):

    Z_defocus = sqrt(3) (2 rho^2 - 1),   Z_spherical = sqrt(5) (6 rho^4 - 6 rho^2 + 1),
    Z_secondary_spherical = sqrt(7) (20 rho^6 - 30 rho^4 + 12 rho^2 - 1),

fitted by least squares over the pupil (the projection on this orthonormal basis, exact under
the quadrature). The Marechal approximation ``exp(-(2 pi sigma)^2)`` of the Strehl ratio,
``sigma`` the RMS in waves, is fair above a Strehl of ~0.1 only; the exact Strehl ratio is in
:mod:`delens.optics.pupil`. Diffraction limited (Marechal's criterion): ``sigma <= 1/14``.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.illinois import illinois_update, secant_point
from delens._core.material import jit_separate
from delens.optics.compiled import jit

#: Iterations of the best-focus root search, and the points of its first scan of the bracket.
FOCUS_ITERATIONS = 100
FOCUS_SCAN = 17


def gauss_pupil(count: int):
    """``(rho, weights)``: Gauss-Legendre nodes in ``u = rho^2`` on (0, 1), weights summing to 1."""
    nodes, weights = np.polynomial.legendre.leggauss(int(count))
    u = 0.5 * (nodes + 1.0)
    return np.sqrt(u), 0.5 * weights


@jit
def sphere_path(y, t, dy, dt, path, focus, vertex, medium_index):
    """Optical path of the exit ray ``(y, t) + s (dy, dt)`` to the reference sphere centred at
    ``(0, focus)`` through ``(0, vertex)``; a plane ``t = vertex`` for ``focus = inf``."""
    if math.isinf(focus):
        return path + medium_index * (vertex - t) / dt
    radius = focus - vertex
    ey = y
    et = t - focus
    b = ey * dy + et * dt
    c = ey * ey + et * et - radius * radius
    disc = b * b - c
    if disc < 0.0:
        return math.nan
    # The intersection on the near side of the focus (s = 0 when the exit point is on the sphere).
    if b < 0.0:
        s = -b - math.sqrt(disc)
    else:
        s = -b + math.sqrt(disc)
    return path + medium_index * s


@jit
def aberrations(exit_rays, chief_path, focus, vertex, medium_index, out):
    """Fill ``out[i]`` with the wave aberration of each exit ray (rows ``y, t, dy, dt, path``)."""
    for i in range(exit_rays.shape[0]):
        e = exit_rays[i]
        out[i] = sphere_path(e[0], e[1], e[2], e[3], e[4], focus, vertex, medium_index) - chief_path


@jit
def pupil_rms(values, weights):
    """Area-weighted ``(mean, RMS about the mean)`` of ``values`` at the Gauss pupil nodes."""
    mean = 0.0
    for i in range(values.shape[0]):
        mean += weights[i] * values[i]
    variance = 0.0
    for i in range(values.shape[0]):
        variance += weights[i] * (values[i] - mean) ** 2
    return mean, math.sqrt(max(variance, 0.0))


@jit
def sphere_distance(y, t, dy, dt, focus, vertex):
    """``(s, ds/dfocus)``: distance along the exit ray to the reference sphere and its rate."""
    radius = focus - vertex
    et = t - focus
    b = y * dy + et * dt
    c = y * y + et * et - radius * radius
    if not (b * b - c > 0.0):
        return math.nan, math.nan  # the ray misses (or grazes) the reference sphere
    root = math.sqrt(b * b - c)
    db = -dt
    dc = -2.0 * et - 2.0 * radius
    if b < 0.0:
        return -b - root, -db - (2.0 * b * db - dc) / (2.0 * root)
    return -b + root, -db + (2.0 * b * db - dc) / (2.0 * root)


@jit
def variance_slope(exit_rays, weights, focus, vertex, medium_index):
    """``d Var(W) / d focus`` over the Gauss pupil (``Var`` the area-weighted variance)."""
    mean = 0.0
    mean_rate = 0.0
    count = exit_rays.shape[0]
    values = np.empty(count)
    rates = np.empty(count)
    for i in range(count):
        e = exit_rays[i]
        s, rate = sphere_distance(e[0], e[1], e[2], e[3], focus, vertex)
        values[i] = e[4] + medium_index * s
        rates[i] = medium_index * rate
        mean += weights[i] * values[i]
        mean_rate += weights[i] * rates[i]
    slope = 0.0
    for i in range(count):
        slope += 2.0 * weights[i] * (values[i] - mean) * (rates[i] - mean_rate)
    return slope


@jit_separate
def best_focus(exit_rays, weights, low, high, vertex, medium_index):
    """The focus ``t_F`` in ``[low, high]`` of least RMS wavefront error: the root of
    ``d Var(W)/d t_F`` (Illinois method, :mod:`delens._core.illinois`; the variance is smooth there, so the root is found to
    rounding, unlike a search on the flat minimum itself). The bracket is first scanned at
    ``FOCUS_SCAN`` points for the sign change from negative to positive (foci where a ray
    misses the reference sphere are skipped). ``nan`` if there is none."""
    step = (high - low) / (FOCUS_SCAN - 1)
    a = math.nan
    fa = math.nan
    b = math.nan
    fb = math.nan
    found = False
    for j in range(FOCUS_SCAN):
        c = low + j * step
        fc = variance_slope(exit_rays, weights, c, vertex, medium_index)
        if not math.isfinite(fc):
            a = math.nan
            continue
        if fc == 0.0:
            return c
        if math.isfinite(a) and fa < 0.0 and fc > 0.0:
            b, fb = c, fc
            found = True
            break
        a, fa = c, fc
    if not found:
        return math.nan
    side = 0
    for _ in range(FOCUS_ITERATIONS):
        c = secant_point(a, fa, b, fb)
        fc = variance_slope(exit_rays, weights, c, vertex, medium_index)
        if not math.isfinite(fc):
            return math.nan
        if fc == 0.0 or abs(c - b) <= 1e-15 * (abs(c) + abs(b)):
            return c
        a, fa, b, fb, side, _moved = illinois_update(a, fa, b, fb, c, fc, side)
    return b


@jit
def zernike_terms(values, rho, weights):
    """``(defocus, primary spherical, secondary spherical)`` coefficients of ``values``."""
    defocus = 0.0
    primary = 0.0
    secondary = 0.0
    for i in range(values.shape[0]):
        u = rho[i] * rho[i]
        w = weights[i] * values[i]
        defocus += w * math.sqrt(3.0) * (2.0 * u - 1.0)
        primary += w * math.sqrt(5.0) * (6.0 * u * u - 6.0 * u + 1.0)
        secondary += w * math.sqrt(7.0) * (20.0 * u * u * u - 30.0 * u * u + 12.0 * u - 1.0)
    return defocus, primary, secondary


@jit
def marechal_strehl(rms_waves):
    """Strehl ratio by the Marechal approximation."""
    return math.exp(-((2.0 * math.pi * rms_waves) ** 2))
