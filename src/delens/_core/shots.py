"""Single shots: the lens from the apex to its edge, the actuator from the frame to the lens.

The lens mesh is graded towards the apex (:func:`lens_mesh`), which keeps the 1/R terms of
eqs (17), (18) from spoiling the order of the integrator.
"""

from __future__ import annotations

import math

from delens._core.actuator import actuator_rhs, field_slope, hoop_stress_slope
from delens._core.codes import Status, System
from delens._core.illinois import illinois_update, secant_point
from delens._core.lens import apex_series
from delens._core.material import jit, jit_inline, jit_separate, locking_status, material_actuator_stresses
from delens._core.rk45 import MAX_STATE, STAGES, integrate, rhs, rk_step


@jit
def lens_mesh(steps, grading):
    """The lens mesh: ``(graded nodes M, junction radius R_g, uniform step h)``.

    Nodes ``R_k = R_g (k/M)^grading`` for ``k = 1..M`` (the series of
    :func:`delens._core.lens.apex_series` gives the state at ``R_1``), then ``steps - M`` uniform
    steps of ``h = (1 - R_g)/(steps - M)`` to ``R = 1``. ``R_g`` makes the step continuous at
    the junction. ``grading = 1`` is the uniform mesh ``R_k = k/steps`` with a series start at
    the first step, the start whose order collapses to 2.
    """
    graded = max(1, steps // 2)
    junction = graded / (grading * (steps - graded) + graded)
    return graded, junction, (1.0 - junction) / (steps - graded)


@jit_separate
def lens_shot(apex_stretch, pressure, material, steps, grading, k, y_stage, y, nodes):
    """Integrate the lens from the apex to ``R = 1``; ``y`` ends as ``(l1, r, theta, z, V)``.

    Near the apex the 1/R terms of eqs (17), (18) make every step with ``h ~ R`` lose order
    (a regular singular point: explicit RK drops to order 2 whatever the start). The mesh is
    therefore graded, ``R ~ s^grading`` with uniform ``s``; with ``grading > 5/2`` the sum of
    the apex errors is O(h^5). Returns ``(status, summed local error estimate)``.
    """
    graded, junction, h = lens_mesh(steps, grading)
    record = nodes.shape[0] > 0
    radius = junction * (1.0 / graded) ** grading
    q = apex_series(radius, apex_stretch, pressure, material, y)
    if not (q > 0.0):
        return (locking_status(material) if q > -math.inf else Status.NON_FINITE), math.inf
    code = rhs(System.LENS, radius, y, pressure, material, k[0])
    if code != Status.CONVERGED:
        return code, math.inf
    if record:
        for i in range(MAX_STATE):
            nodes[0, i] = y[i]
        nodes[0, MAX_STATE] = radius
    total = 0.0
    for node in range(2, graded + 1):
        next_radius = junction * (node / graded) ** grading
        code, error = rk_step(System.LENS, radius, next_radius - radius, y, pressure, material, k, y_stage, y)
        if code != Status.CONVERGED:
            return code, math.inf
        total += error
        radius = next_radius
        for i in range(MAX_STATE):
            k[0, i] = k[STAGES - 1, i]
        if record:
            for i in range(MAX_STATE):
                nodes[node - 1, i] = y[i]
            nodes[node - 1, MAX_STATE] = radius
    code, error = integrate(System.LENS, junction, h, steps - graded, y, pressure, material, k, y_stage, nodes, graded - 1)
    return code, total + error


@jit_separate
def actuator_shot(frame_stretch, prestretch, size, voltage, material, steps, k, y_stage, y, nodes):
    """Integrate the actuator inward from the frame ``R = B/A`` (``l1 = frame_stretch``,
    ``l2 = b/B``, eq 12) to the lens edge ``R = 1``; ``y`` ends as ``(l1, l2)`` there.
    """
    y[0] = frame_stretch
    y[1] = prestretch
    h = -(size - 1.0) / steps
    return integrate(System.ACTUATOR, size, h, steps, y, voltage, material, k, y_stage, nodes, 0)


@jit_inline
def _slope(quantity, radius, y, voltage, material, dy):
    if quantity == 0:
        return hoop_stress_slope(radius, y, voltage, material, dy)
    return -field_slope(radius, y, voltage, dy)  # minimise -e to find the maximum field


@jit_inline
def _value(quantity, y, voltage, material):
    if quantity == 0:
        return material_actuator_stresses(y[0], y[1], voltage, material)[1]
    return -voltage * y[0] * y[1]


@jit
def refine_minimum(quantity, radius, h, y_start, slope_start, slope_end, voltage, material, k, y_stage, y_try, dy):
    """Locate an interior minimum between two mesh nodes by re-stepping the integrator.

    ``quantity`` 0 is the hoop stress ``s2``, 1 is ``-e``. The slope changes sign over the step
    ``h`` from ``(radius, y_start)``; the Illinois method (:mod:`delens._core.illinois`) on the step length finds the root of the
    slope with one Dormand-Prince step per trial, so the value keeps the integrator's order.
    Returns ``(value, radius of the minimum)``.
    """
    actuator_rhs(radius, y_start, voltage, material, k[0])
    a, fa = 0.0, slope_start
    b, fb = h, slope_end
    side = 0
    value = math.inf
    where = radius
    for _ in range(60):
        c = secant_point(a, fa, b, fb)
        code, _err = rk_step(System.ACTUATOR, radius, c, y_start, voltage, material, k, y_stage, y_try)
        if code != Status.CONVERGED:
            break
        actuator_rhs(radius + c, y_try, voltage, material, dy)
        fc = _slope(quantity, radius + c, y_try, voltage, material, dy)
        value = _value(quantity, y_try, voltage, material)
        where = radius + c
        if abs(c - b) <= 1e-14 * abs(h) or fc == 0.0:
            break
        a, fa, b, fb, side, _moved = illinois_update(a, fa, b, fb, c, fc, side)
    return value, where


@jit_separate
def scan_actuator(nodes, steps, voltage, material, k, y_stage, y_start, y_try, dy, out):
    """Extremes over a recorded actuator shot (``nodes[j]`` is the state after j steps).

    Fills the record ``out`` (fields :data:`delens._core.records.SCAN_FIELDS`): the minimum hoop
    stress s2 and its R, s2 at the frame, the maximum true field e and its R, e at the frame,
    the minimum ds1/dl1 over the nodes (the EMI margin) and the maximum I/J_lim. Interior
    extrema are refined between nodes (:func:`refine_minimum`), so the extremes keep the
    integrator's order instead of the mesh's.
    """
    min_s11 = math.inf
    max_ratio = 0.0
    for quantity in range(2):
        best = math.inf
        where = nodes[0, MAX_STATE]
        previous_slope = 0.0
        for j in range(steps + 1):
            radius = nodes[j, MAX_STATE]
            y_try[0] = nodes[j, 0]
            y_try[1] = nodes[j, 1]
            if quantity == 0:
                s1, s2, s11, s12, s22, q = material_actuator_stresses(y_try[0], y_try[1], voltage, material)
                min_s11 = min(min_s11, s11)
                max_ratio = max(max_ratio, 1.0 - q)
            value = _value(quantity, y_try, voltage, material)
            if j == 0:
                if quantity == 0:
                    out.frame_hoop_stress = value
                else:
                    out.frame_field = -value
            if value < best:
                best = value
                where = radius
            actuator_rhs(radius, y_try, voltage, material, dy)
            slope = _slope(quantity, radius, y_try, voltage, material, dy)
            # Nodes run from the frame inward (R decreasing): a minimum in R lies between
            # nodes j-1 and j where the slope goes from positive (outer) to negative (inner).
            if j > 0 and previous_slope > 0.0 and slope < 0.0:
                radius_start = nodes[j - 1, MAX_STATE]
                y_start[0] = nodes[j - 1, 0]
                y_start[1] = nodes[j - 1, 1]
                value_min, radius_min = refine_minimum(
                    quantity,
                    radius_start,
                    radius - radius_start,
                    y_start,
                    previous_slope,
                    slope,
                    voltage,
                    material,
                    k,
                    y_stage,
                    y_try,
                    dy,
                )
                if value_min < best:
                    best = value_min
                    where = radius_min
            previous_slope = slope
        if quantity == 0:
            out.min_hoop_stress = best
            out.min_hoop_stress_radius = where
        else:
            out.max_field = -best
            out.max_field_radius = where
    out.min_stiffness = min_s11
    out.max_gent_ratio = max_ratio
