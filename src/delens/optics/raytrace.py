"""Exact meridional ray trace through the biconvex lens (numba).

Coordinates: ``y`` the height in the meridional plane, ``t`` along the optical axis in the
direction of the light, ``t = 0`` the middle plane. The front surface is ``t = -z(|y|)``, the
back one ``t = +z(|y|)``, ``z = w0 - sag`` (:mod:`delens.optics.surface`, ``z(r_edge) = 0``),
the apexes at ``t = -w0`` and ``t = +w0``. A ray enters parallel to the axis at height ``h``; its optical
path is counted from the plane ``t = -w0`` of the front apex. Snell's law in vector form at each
surface (``d' = mu d + (cos_t - mu cos_i) N``, ``mu = n_before / n_after``, ``N`` the unit normal
along the light).
"""

from __future__ import annotations

import math

from delens._core.codes import Ray
from delens._core.material import jit_separate
from delens.optics.compiled import jit
from delens.optics.surface import evaluate

#: Newton iterations for the back-surface intersection, and its tolerance (relative to w0 + r_edge).
MAX_NEWTON = 60
INTERSECTION_TOLERANCE = 1e-15


@jit
def refract(dy, dt, ny, nt, ratio):
    """Direction after refraction (``ratio = n_before / n_after``; ``(ny, nt)`` unit normal along
    the light). Returns ``(ok, dy', dt')``; ``ok`` False on total internal reflection."""
    cos_i = dy * ny + dt * nt
    sin2_t = ratio * ratio * (1.0 - cos_i * cos_i)
    if sin2_t >= 1.0:
        return False, dy, dt
    cos_t = math.sqrt(1.0 - sin2_t)
    factor = cos_t - ratio * cos_i
    return True, ratio * dy + factor * ny, ratio * dt + factor * nt


@jit_separate
def trace_ray(r, sag, slope, curvature, height, index, medium_index):
    """Trace the ray entering parallel to the axis at ``height`` (``0 <= height <= r[-1]``).

    Returns ``(code, y, t, dy, dt, path)``: the exit point on the back surface, the unit exit
    direction, and the optical path from the plane ``t = -w0`` to the exit point.
    """
    last = r.shape[0] - 1
    edge = r[last]
    w0 = sag[last]
    if not (0.0 <= height <= edge):
        return Ray.OUTSIDE_LENS, math.nan, math.nan, math.nan, math.nan, math.nan
    front, front_slope = evaluate(r, sag, slope, curvature, height)
    path = medium_index * front
    # Front surface t - sag(y) + w0 = 0: the normal along the light is (-sag'(y), 1) / norm.
    norm = math.sqrt(1.0 + front_slope * front_slope)
    ok, dy, dt = refract(0.0, 1.0, -front_slope / norm, 1.0 / norm, medium_index / index)
    if not ok:
        return Ray.TOTAL_INTERNAL_REFLECTION, math.nan, math.nan, math.nan, math.nan, math.nan
    # Back surface t + sag(|y|) - w0 = 0: Newton on the distance s along the ray.
    s = 2.0 * (w0 - front) / dt if dt > 0.0 else 0.0
    tolerance = INTERSECTION_TOLERANCE * (w0 + edge)
    found = False
    y = height
    back_slope = 0.0
    for _ in range(MAX_NEWTON):
        y = height + s * dy
        if abs(y) > edge:
            return Ray.MISSED_SURFACE, math.nan, math.nan, math.nan, math.nan, math.nan
        back, back_slope = evaluate(r, sag, slope, curvature, abs(y))
        sign = 1.0 if y >= 0.0 else -1.0
        g = (front + back - 2.0 * w0) + s * dt
        dg = dt + back_slope * sign * dy
        if dg == 0.0:
            break
        step = g / dg
        s -= step
        if abs(step) <= tolerance:
            found = True
            break
    if not found or not (s >= 0.0):
        return Ray.MISSED_SURFACE, math.nan, math.nan, math.nan, math.nan, math.nan
    y = height + s * dy
    if abs(y) > edge:
        return Ray.MISSED_SURFACE, math.nan, math.nan, math.nan, math.nan, math.nan
    back, back_slope = evaluate(r, sag, slope, curvature, abs(y))
    t2 = w0 - back
    path += index * s
    sign = 1.0 if y >= 0.0 else -1.0
    ny = back_slope * sign
    norm = math.sqrt(1.0 + ny * ny)
    ok, dy, dt = refract(dy, dt, ny / norm, 1.0 / norm, index / medium_index)
    if not ok:
        return Ray.TOTAL_INTERNAL_REFLECTION, math.nan, math.nan, math.nan, math.nan, math.nan
    return Ray.OK, y, t2, dy, dt, path


@jit
def axis_crossing(y, t, dy, dt):
    """``t`` where the exit ray crosses the axis (``inf`` for a ray parallel to it)."""
    if dy == 0.0:
        return math.inf
    return t - y * dt / dy
