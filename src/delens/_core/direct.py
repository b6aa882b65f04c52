"""The failure point as one bordered Newton solve (numba kernels).

Unknowns ``z = (l0, P, l1(B), phi)``; residuals the three shooting conditions of
:mod:`delens._core.newton` plus the failure condition of one mode at its location::

    F3 = margin / scale     LT: min hoop stress s2 (or s2 at the frame), scale = prestress
                            EB: breakdown - max true field phi l1 l2, scale = breakdown

The margin depends on the actuator only, i.e. on ``(l1(B), phi)``; the lens residuals do not
depend on ``phi``. The 4x4 Jacobian is by forward differences: two lens shots (l0, P) and two
actuator shots (l1(B), phi), each actuator shot scanned for both margins. The minimum over R
enters its derivative at its fixed location (envelope theorem), so a refined minimum
(:func:`delens._core.shots.scan_actuator`) differentiates like a smooth function.

The start is predicted from the rest state: the tangent ``dx/dt = -J^-1 dF/dt`` in
``t = phi^2`` (the equations contain phi only squared, so dF/dphi = 0 at rest), the LT margin
linear in ``t`` along that tangent, the EB margin ``breakdown - phi max(l1 l2)``.

The FIRST failure. The solve gives a point where one margin vanishes; it is accepted as the
first failure only if (a) every other margin is positive there, (b) the solved margin crosses
downward (its branch derivative ``dm/dphi`` there is negative), and (c) on ``[0, phi_fail]``
each margin's cubic Hermite model, from its values and branch derivatives at the rest state
(``dm/dphi = 0`` for LT, ``-max(l1 l2)`` for EB) and at the solution, stays positive (the solved
one up to its end), with a safety gap of ``CHECK_GAP`` of the rest margin. Any failure of
these checks or of the solve sends the design to the voltage ramp
(:func:`delens._core.continuation.failure_kernel`), which brackets the first crossing on its
accepted steps; the output says which path solved the design.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core import status
from delens._core.continuation import (
    F_ACTUATOR_SHOTS,
    F_APEX,
    F_EB_RADIUS,
    F_EB_VOLTAGE,
    F_EDGE,
    F_END_STATUS,
    F_END_VOLTAGE,
    F_ERROR_ESTIMATE,
    F_FRAME,
    F_ITERATIONS,
    F_LENS_SHOTS,
    F_LT_RADIUS,
    F_LT_VOLTAGE,
    F_MODE,
    F_PRESSURE,
    F_RADIUS,
    F_REST_APEX,
    F_REST_EDGE,
    F_REST_FRAME,
    F_REST_PRESSURE,
    F_REST_RHO,
    F_REST_STATUS,
    F_RHO,
    F_SEARCH,
    F_STATUS,
    F_STEPS,
    F_VOLTAGE,
    MODE_EB,
    MODE_LT,
    failure_kernel,
    margin,
    margin_radius,
    spherical_cap_guess,
    voltage_scale,
)
from delens._core.lens import apex_radius_of_curvature
from delens._core.material import gent_stresses, jit
from delens._core.newton import (
    D_BREAKDOWN,
    D_INVERSE_JLIM,
    D_PRESTRETCH,
    SCAN_FIELDS,
    SCAN_MAX_FIELD,
    actuator_part,
    lens_part,
    make_workspace,
)
from delens._core.shots import scan_actuator

#: The Hermite model of a margin must stay above this fraction of its rest value.
CHECK_GAP = 0.02
#: Coarse path points the direct solve may add before it gives up (then the ramp runs), and
#: where each is put: this fraction of the way to the predicted failure.
MAX_PATH_POINTS = 3
PATH_FRACTION = 0.7
#: Below this residual norm Newton reuses its last Jacobian while each step gains CHORD_GAIN.
CHORD_NORM = 1e-5
CHORD_GAIN = 1e-2
#: Relative forward-difference steps of the Jacobian.
DELTA = 1e-7

# Search paths reported per design.
PATH_NONE, PATH_DIRECT, PATH_RAMP = 0, 1, 2


@jit
def margin_scale(condition, design):
    if condition == 0:
        prestretch = design[D_PRESTRETCH]
        return gent_stresses(prestretch, prestretch, design[D_INVERSE_JLIM])[0]
    return design[D_BREAKDOWN]


@jit
def actuator_scan(frame_stretch, voltage, design, actuator_steps, work, act_out, scan):
    """Shoot the actuator recording its nodes and scan them (both margins)."""
    k, vectors, dy, nodes = work[0], work[1], work[2], work[3]
    code = actuator_part(frame_stretch, voltage, design, actuator_steps, k, vectors, nodes, act_out)
    if code != status.CONVERGED:
        return code
    scan_actuator(nodes, actuator_steps, voltage, design[D_INVERSE_JLIM], k, vectors[0], vectors[2], vectors[3], dy, scan)
    return status.CONVERGED


@jit
def _residual(condition, tension_reading, design, lens_out, act_out, scan, prestress, scale, r):
    r[0] = (lens_out[0] - act_out[0]) / design[D_PRESTRETCH]
    r[1] = (lens_out[1] - act_out[1]) / prestress
    r[2] = (lens_out[2] - design[1]) / design[1]
    norm = max(abs(r[0]), abs(r[1]), abs(r[2]))
    if condition >= 0:
        r[3] = margin(condition, tension_reading, design, scan) / scale
        norm = max(norm, abs(r[3]))
    return norm


@jit
def _solve(n, J, b, x):
    """Solve ``J[:n, :n] x = b`` by Gaussian elimination with partial pivoting."""
    M = np.empty((4, 5))
    for i in range(n):
        for j in range(n):
            M[i, j] = J[i, j]
        M[i, n] = b[i]
    for col in range(n):
        pivot = col
        for row in range(col + 1, n):
            if abs(M[row, col]) > abs(M[pivot, col]):
                pivot = row
        if M[pivot, col] == 0.0 or not math.isfinite(M[pivot, col]):
            return False
        if pivot != col:
            for j in range(n + 1):
                M[col, j], M[pivot, j] = M[pivot, j], M[col, j]
        for row in range(col + 1, n):
            f = M[row, col] / M[col, col]
            for j in range(col, n + 1):
                M[row, j] -= f * M[col, j]
    for i in range(n - 1, -1, -1):
        acc = M[i, n]
        for j in range(i + 1, n):
            acc -= M[i, j] * x[j]
        x[i] = acc / M[i, i]
    return True


@jit
def jacobian(z, condition, tension_reading, design, steps, actuator_steps, grading, work, stats, lens_out, act_out, scan, J, G):
    """Forward-difference Jacobian at ``z`` (base outputs given) into ``J`` (4x4, the phi column
    and the margin row filled for ``condition >= 0`` or when ``G`` is asked) and the partials of
    both scaled margins over ``(l1(B), phi)`` into ``G`` (2x2). Returns a status code."""
    k, vectors, no_nodes = work[0], work[1], work[4]
    prestretch = design[D_PRESTRETCH]
    prestress = margin_scale(0, design)
    lens_trial = np.empty(4)
    act_trial = np.empty(3)
    scan_trial = np.empty(SCAN_FIELDS)
    for column in range(2):
        delta = DELTA * abs(z[column]) + 1e-12
        l0 = z[0] + (delta if column == 0 else 0.0)
        pressure = z[1] + (delta if column == 1 else 0.0)
        code = lens_part(l0, pressure, design, steps, grading, k, vectors, no_nodes, lens_trial)
        stats[1] += 1
        if code != status.CONVERGED:
            return code
        J[0, column] = (lens_trial[0] - lens_out[0]) / (prestretch * delta)
        J[1, column] = (lens_trial[1] - lens_out[1]) / (prestress * delta)
        J[2, column] = (lens_trial[2] - lens_out[2]) / (design[1] * delta)
        J[3, column] = 0.0
    base0 = margin(0, tension_reading, design, scan) / prestress
    base1 = margin(1, tension_reading, design, scan) / design[D_BREAKDOWN]
    for column in range(2, 4):
        delta = DELTA * abs(z[column]) + 1e-12
        frame = z[2] + (delta if column == 2 else 0.0)
        voltage = z[3] + (delta if column == 3 else 0.0)
        code = actuator_scan(frame, voltage, design, actuator_steps, work, act_trial, scan_trial)
        stats[2] += 1
        if code != status.CONVERGED:
            return code
        J[0, column] = -(act_trial[0] - act_out[0]) / (prestretch * delta)
        J[1, column] = -(act_trial[1] - act_out[1]) / (prestress * delta)
        J[2, column] = 0.0
        G[0, column - 2] = (margin(0, tension_reading, design, scan_trial) / prestress - base0) / delta
        G[1, column - 2] = (margin(1, tension_reading, design, scan_trial) / design[D_BREAKDOWN] - base1) / delta
        if condition >= 0:
            J[3, column] = G[condition, column - 2]
    return status.CONVERGED


@jit
def bordered_newton(
    z, condition, tension_reading, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats, J, G, out3
):
    """Damped Newton on the shooting residuals (``condition = -1``: at the fixed voltage
    ``z[3]``) or on them bordered by the failure condition of ``condition`` (0 LT, 1 EB; then
    ``z[3]`` is an unknown). ``J``, ``G`` end as the Jacobian and margin partials of the last
    iteration (the phi column and ``G`` only when ``condition >= 0``); ``out3`` receives the
    lens outputs, actuator outputs and scan at the solution (``[lens 4 | act 3 | scan]``).
    ``stats`` accumulates ``[iterations, lens shots, actuator shots, -, error estimate]``.
    """
    k, vectors, no_nodes = work[0], work[1], work[4]
    n = 3 if condition < 0 else 4
    prestress = margin_scale(0, design)
    scale = margin_scale(condition, design) if condition >= 0 else 1.0
    lens_out = np.empty(4)
    act_out = np.empty(3)
    scan = np.empty(SCAN_FIELDS)
    lens_trial = np.empty(4)
    act_trial = np.empty(3)
    scan_trial = np.empty(SCAN_FIELDS)
    r = np.empty(4)
    r_trial = np.empty(4)
    rhs = np.empty(4)
    step = np.empty(4)
    z_trial = np.empty(4)
    no_nodes_act = work[3][:0]
    code = lens_part(z[0], z[1], design, steps, grading, k, vectors, no_nodes, lens_out)
    stats[1] += 1
    if code != status.CONVERGED:
        return code
    if condition >= 0:
        code = actuator_scan(z[2], z[3], design, actuator_steps, work, act_out, scan)
    else:
        code = actuator_part(z[2], z[3], design, actuator_steps, k, vectors, no_nodes_act, act_out)
    stats[2] += 1
    if code != status.CONVERGED:
        return code
    norm = _residual(condition, tension_reading, design, lens_out, act_out, scan, prestress, scale, r)
    converged = False
    have_jacobian = False
    chord = False
    for iteration in range(max_iterations + 1):
        if norm <= tolerance:
            converged = True
            break
        if iteration == max_iterations:
            break
        stats[0] += 1
        # Near the solution the last Jacobian is reused (a chord step) as long as each such
        # step gains a factor CHORD_GAIN; otherwise the Jacobian is recomputed.
        chord = have_jacobian and norm <= CHORD_NORM
        if not chord:
            if condition >= 0:
                code = jacobian(
                    z, condition, tension_reading, design, steps, actuator_steps, grading, work, stats, lens_out, act_out, scan, J, G
                )
            else:
                code = _jacobian3(z, design, steps, actuator_steps, grading, work, stats, lens_out, act_out, J)
            if code != status.CONVERGED:
                return code
            have_jacobian = True
        for i in range(n):
            rhs[i] = -r[i]
        if not _solve(n, J, rhs, step):
            return status.NO_CONVERGENCE
        t = 1.0
        accepted = False
        last_code = status.NO_CONVERGENCE
        new_norm = math.inf
        for _ in range(1 if chord else 12):
            for i in range(n):
                z_trial[i] = z[i] + t * step[i]
            if n == 3:
                z_trial[3] = z[3]
            if z_trial[0] > 0.0 and z_trial[1] > 0.0 and z_trial[2] > 0.0 and z_trial[3] >= 0.0:
                code = lens_part(z_trial[0], z_trial[1], design, steps, grading, k, vectors, no_nodes, lens_trial)
                stats[1] += 1
                if code == status.CONVERGED:
                    if condition >= 0:
                        code = actuator_scan(z_trial[2], z_trial[3], design, actuator_steps, work, act_trial, scan_trial)
                    else:
                        code = actuator_part(z_trial[2], z_trial[3], design, actuator_steps, k, vectors, no_nodes_act, act_trial)
                    stats[2] += 1
                if code == status.CONVERGED:
                    new_norm = _residual(
                        condition, tension_reading, design, lens_trial, act_trial, scan_trial, prestress, scale, r_trial
                    )
                    if new_norm <= tolerance or (new_norm < (CHORD_GAIN if chord else 1.0) * norm):
                        accepted = True
                        break
                else:
                    last_code = code
            t *= 0.5
        if chord and not accepted:
            have_jacobian = False  # recompute at the same point on the next iteration
            continue
        if not accepted:
            return last_code
        small_step = True
        for i in range(n):
            if abs(t * step[i]) > 1e-14 * abs(z[i]):
                small_step = False
            z[i] = z_trial[i]
            r[i] = r_trial[i]
        lens_out[:] = lens_trial
        act_out[:] = act_trial
        scan[:] = scan_trial
        norm = new_norm
        if small_step and norm <= 1e3 * tolerance:
            converged = True
            break
    if not converged:
        return status.NO_CONVERGENCE
    stats[4] = lens_out[3] + act_out[2]
    out3[0:4] = lens_out
    out3[4:7] = act_out
    out3[7 : 7 + SCAN_FIELDS] = scan
    return status.CONVERGED


@jit
def _jacobian3(z, design, steps, actuator_steps, grading, work, stats, lens_out, act_out, J):
    """The 3x3 shooting Jacobian at fixed voltage (two lens shots, one actuator shot)."""
    k, vectors, no_nodes = work[0], work[1], work[4]
    prestretch = design[D_PRESTRETCH]
    prestress = margin_scale(0, design)
    lens_trial = np.empty(4)
    act_trial = np.empty(3)
    for column in range(2):
        delta = DELTA * abs(z[column]) + 1e-12
        l0 = z[0] + (delta if column == 0 else 0.0)
        pressure = z[1] + (delta if column == 1 else 0.0)
        code = lens_part(l0, pressure, design, steps, grading, k, vectors, no_nodes, lens_trial)
        stats[1] += 1
        if code != status.CONVERGED:
            return code
        J[0, column] = (lens_trial[0] - lens_out[0]) / (prestretch * delta)
        J[1, column] = (lens_trial[1] - lens_out[1]) / (prestress * delta)
        J[2, column] = (lens_trial[2] - lens_out[2]) / (design[1] * delta)
    delta = DELTA * abs(z[2]) + 1e-12
    code = actuator_part(z[2] + delta, z[3], design, actuator_steps, k, vectors, work[3][:0], act_trial)
    stats[2] += 1
    if code != status.CONVERGED:
        return code
    J[0, 2] = -(act_trial[0] - act_out[0]) / (prestretch * delta)
    J[1, 2] = -(act_trial[1] - act_out[1]) / (prestress * delta)
    J[2, 2] = 0.0
    return status.CONVERGED


@jit
def hermite_minimum(x1, m0, d0, m1, d1):
    """Minimum over ``[0, x1]`` of the cubic Hermite interpolant of ``(0, m0, d0)``, ``(x1, m1, d1)``
    and where it is (``(value, position)``)."""
    # p(s) = h00 m0 + h10 x1 d0 + h01 m1 + h11 x1 d1, s in [0, 1]; p(s) = a s^3 + b s^2 + c s + m0.
    a = 2.0 * m0 + x1 * d0 - 2.0 * m1 + x1 * d1
    b = -3.0 * m0 - 2.0 * x1 * d0 + 3.0 * m1 - x1 * d1
    c = x1 * d0
    best = m0
    where = 0.0
    if m1 < best:
        best = m1
        where = x1
    # Stationary points: 3 a s^2 + 2 b s + c = 0.
    if a != 0.0:
        disc = 4.0 * b * b - 12.0 * a * c
        if disc >= 0.0:
            root = math.sqrt(disc)
            for s in ((-2.0 * b - root) / (6.0 * a), (-2.0 * b + root) / (6.0 * a)):
                if 0.0 < s < 1.0:
                    value = ((a * s + b) * s + c) * s + m0
                    if value < best:
                        best = value
                        where = s * x1
    elif b != 0.0:
        s = -c / (2.0 * b)
        if 0.0 < s < 1.0:
            value = (b * s + c) * s + m0
            if value < best:
                best = value
                where = s * x1
    return best, where


@jit
def branch_slopes(J, G, slopes):
    """``dm/dphi`` of both scaled margins along the equilibrium branch: ``dx/dphi = -J3^-1 F_phi``
    and ``dm/dphi = dm/dphi|x + dm/dl1(B) dl1(B)/dphi``. Returns False if J3 is singular."""
    rhs = np.empty(4)
    tangent = np.empty(4)
    for i in range(3):
        rhs[i] = -J[i, 3]
    if not _solve(3, J, rhs, tangent):
        return False
    for c in range(2):
        slopes[c] = G[c, 1] + G[c, 0] * tangent[2]
    return True


@jit
def _interior_minimum(x1, m0, d0, m1, d1):
    """Least value of the cubic Hermite model at its interior stationary points (``inf`` if none)."""
    a = 2.0 * m0 + x1 * d0 - 2.0 * m1 + x1 * d1
    b = -3.0 * m0 - 2.0 * x1 * d0 + 3.0 * m1 - x1 * d1
    c = x1 * d0
    best = math.inf
    if a != 0.0:
        disc = 4.0 * b * b - 12.0 * a * c
        if disc >= 0.0:
            root = math.sqrt(disc)
            for s in ((-2.0 * b - root) / (6.0 * a), (-2.0 * b + root) / (6.0 * a)):
                if 0.0 < s < 1.0:
                    best = min(best, ((a * s + b) * s + c) * s + m0)
    elif b != 0.0:
        s = -c / (2.0 * b)
        if 0.0 < s < 1.0:
            best = min(best, (b * s + c) * s + m0)
    return best


@jit
def first_failure_checked(condition, voltage, rest_margins, rest_slopes, margins, slopes):
    """The checks (a)-(c) of the module docstring on a solved failure point of ``condition``,
    ``voltage`` past the last path point (whose margins and slopes are ``rest_*``)."""
    other = 1 - condition
    if not (margins[other] > 0.0):
        return False
    if not (slopes[condition] < 0.0):
        return False
    for c in range(2):
        low = _interior_minimum(voltage, rest_margins[c], rest_slopes[c], margins[c], slopes[c])
        if low < CHECK_GAP * rest_margins[c]:
            return False
    return True


@jit
def _scaled_margins(tension_reading, design, outputs, prestress, breakdown, margins):
    margins[0] = margin(0, tension_reading, design, outputs[7:]) / prestress
    margins[1] = margin(1, tension_reading, design, outputs[7:]) / breakdown


@jit
def direct_failure(design, tension_reading, steps, actuator_steps, grading, tolerance, max_iterations, out, stats):
    """The first failure by the bordered solve from the rest state's prediction; fills ``out``
    (layout ``F_*`` of :mod:`delens._core.continuation`) and returns True, or returns False
    (the caller falls back on the voltage ramp). ``stats`` accumulates the work either way."""
    work = make_workspace(actuator_steps)
    z = np.empty(4)
    J = np.zeros((4, 4))
    G = np.zeros((2, 2))
    rest_out = np.empty(7 + SCAN_FIELDS)
    fail_out = np.empty(7 + SCAN_FIELDS)
    spherical_cap_guess(design, z)
    z[3] = 0.0
    iterations = stats[0]
    code = bordered_newton(
        z, -1, tension_reading, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats, J, G, rest_out
    )
    if code != status.CONVERGED:
        return False
    k, vectors = work[0], work[1]
    if stats[0] == iterations:
        code = _jacobian3(z, design, steps, actuator_steps, grading, work, stats, rest_out[0:4], rest_out[4:7], J)
        if code != status.CONVERGED:
            return False
    rest = z.copy()
    rest_edge = rest_out[0]
    prestretch = design[D_PRESTRETCH]
    prestress = margin_scale(0, design)
    breakdown = design[D_BREAKDOWN]
    act0 = np.empty(3)
    scan = np.empty(SCAN_FIELDS)
    stats[2] += 1
    if actuator_scan(z[2], 0.0, design, actuator_steps, work, act0, scan) != status.CONVERGED:
        return False
    rest_margins = np.empty(2)
    rest_margins[0] = margin(0, tension_reading, design, scan) / prestress
    rest_margins[1] = 1.0
    if not (rest_margins[0] > 0.0):
        return False  # loss of tension at rest: the ramp reports it
    # Tangent in t = phi^2 at rest.
    phi_small = 1e-3 * voltage_scale(design)
    dt = phi_small * phi_small
    act_t = np.empty(3)
    stats[2] += 1
    if actuator_part(z[2], phi_small, design, actuator_steps, k, vectors, work[3][:0], act_t) != status.CONVERGED:
        return False
    rhs = np.zeros(4)
    tangent = np.zeros(4)
    rhs[0] = (act_t[0] - act0[0]) / (prestretch * dt)
    rhs[1] = (act_t[1] - act0[1]) / (prestress * dt)
    if not _solve(3, J, rhs, tangent):
        return False
    stats[2] += 1
    if actuator_scan(z[2] + tangent[2] * dt, phi_small, design, actuator_steps, work, act_t, scan) != status.CONVERGED:
        return False
    slope_t = (margin(0, tension_reading, design, scan) / prestress - rest_margins[0]) / dt
    field_factor = scan[SCAN_MAX_FIELD] / phi_small  # max(l1 l2) at rest
    rest_slopes = np.empty(2)
    rest_slopes[0] = 0.0  # the margins are even in phi at rest, but the field's
    rest_slopes[1] = -field_factor / breakdown
    predicted = np.empty(2)
    # The path: its last accepted point p (rest first) with margins, branch slopes dm/dphi and
    # the linear predictor in t = phi^2 (tangent dx/dt, dm_LT/dt, max(l1 l2) and its t-slope).
    point = rest.copy()
    point_margins = rest_margins.copy()
    point_slopes = rest_slopes.copy()
    lt_slope = slope_t
    field_slope = 0.0
    margins = np.empty(2)
    slopes = np.empty(2)
    z_base = np.empty(4)
    point_out = np.empty(7 + SCAN_FIELDS)
    solved = False
    condition = 0
    for _attempt in range(MAX_PATH_POINTS + 1):
        t_point = point[3] * point[3]
        predicted[0] = math.sqrt(t_point - point_margins[0] / lt_slope) if lt_slope < 0.0 else math.inf
        phi = breakdown / field_factor
        for _ in range(8):
            f = field_factor + field_slope * (phi * phi - t_point)
            phi = breakdown / f if f > 0.0 else math.inf
            if not math.isfinite(phi):
                break
        predicted[1] = phi
        condition = 0 if predicted[0] <= predicted[1] else 1
        phi = predicted[condition]
        if not (math.isfinite(phi) and phi > point[3]):
            return False
        for i in range(3):
            z[i] = point[i] + tangent[i] * (phi * phi - t_point)
        z[3] = phi
        code = bordered_newton(
            z,
            condition,
            tension_reading,
            design,
            steps,
            actuator_steps,
            grading,
            tolerance,
            max_iterations,
            work,
            stats,
            J,
            G,
            fail_out,
        )
        if code == status.CONVERGED and z[3] > point[3]:
            _scaled_margins(tension_reading, design, fail_out, prestress, breakdown, margins)
            margins[condition] = 0.0  # solved to the tolerance
            if not (margins[1 - condition] > 0.0):
                # The other condition is met first: solve it from here.
                condition = 1 - condition
                code = bordered_newton(
                    z,
                    condition,
                    tension_reading,
                    design,
                    steps,
                    actuator_steps,
                    grading,
                    tolerance,
                    max_iterations,
                    work,
                    stats,
                    J,
                    G,
                    fail_out,
                )
                if code == status.CONVERGED:
                    _scaled_margins(tension_reading, design, fail_out, prestress, breakdown, margins)
                    margins[condition] = 0.0
            if code == status.CONVERGED and z[3] > point[3] and branch_slopes(J, G, slopes):
                if first_failure_checked(condition, z[3] - point[3], point_margins, point_slopes, margins, slopes):
                    solved = True
                    break
        if _attempt == MAX_PATH_POINTS:
            break
        # A coarse path point short of the predicted failure; the next prediction starts there.
        target = predicted[condition]
        accepted = False
        for _halving in range(4):
            phi_next = point[3] + PATH_FRACTION * (target - point[3])
            for i in range(3):
                z_base[i] = point[i] + tangent[i] * (phi_next * phi_next - t_point)
            z_base[3] = phi_next
            code = bordered_newton(
                z_base,
                -1,
                tension_reading,
                design,
                steps,
                actuator_steps,
                grading,
                tolerance,
                max_iterations,
                work,
                stats,
                J,
                G,
                point_out,
            )
            stats[2] += 1
            if code == status.CONVERGED:
                code = actuator_scan(z_base[2], phi_next, design, actuator_steps, work, point_out[4:7], point_out[7:])
            if code == status.CONVERGED:
                accepted = True
                break
            target = phi_next
        if not accepted:
            return False
        _scaled_margins(tension_reading, design, point_out, prestress, breakdown, margins)
        if not (margins[0] > 0.0 and margins[1] > 0.0):
            return False  # a crossing before this point: the ramp brackets it
        code = jacobian(
            z_base,
            -1,
            tension_reading,
            design,
            steps,
            actuator_steps,
            grading,
            work,
            stats,
            point_out[0:4],
            point_out[4:7],
            point_out[7:],
            J,
            G,
        )
        if code != status.CONVERGED or not branch_slopes(J, G, slopes):
            return False
        t_next = phi_next * phi_next
        for i in range(3):
            tangent[i] = (z_base[i] - point[i]) / (t_next - t_point)
        lt_slope = (margins[0] - point_margins[0]) / (t_next - t_point)
        field_next = point_out[7 + SCAN_MAX_FIELD] / phi_next
        field_slope = (field_next - field_factor) / (t_next - t_point)
        field_factor = field_next
        point[:] = z_base
        point_margins[:] = margins
        point_slopes[:] = slopes
    if not solved:
        return False
    out[:] = math.nan
    out[F_STATUS] = status.CONVERGED
    out[F_REST_STATUS] = status.CONVERGED
    out[F_END_STATUS] = status.CONVERGED
    out[F_END_VOLTAGE] = 0.0
    out[F_MODE] = MODE_LT if condition == 0 else MODE_EB
    out[F_VOLTAGE] = z[3]
    radius = margin_radius(condition, tension_reading, design, fail_out[7:])
    out[F_RADIUS] = radius
    inverse_jlim = design[D_INVERSE_JLIM]
    out[F_REST_APEX] = rest[0]
    out[F_REST_PRESSURE] = rest[1]
    out[F_REST_FRAME] = rest[2]
    out[F_REST_RHO] = apex_radius_of_curvature(rest[0], rest[1], inverse_jlim)
    out[F_REST_EDGE] = rest_edge
    out[F_APEX] = z[0]
    out[F_PRESSURE] = z[1]
    out[F_FRAME] = z[2]
    out[F_RHO] = apex_radius_of_curvature(z[0], z[1], inverse_jlim)
    out[F_EDGE] = fail_out[0]
    if condition == 0:
        out[F_LT_VOLTAGE] = z[3]
        out[F_LT_RADIUS] = radius
    else:
        out[F_EB_VOLTAGE] = z[3]
        out[F_EB_RADIUS] = radius
    out[F_STEPS] = 0
    out[F_ERROR_ESTIMATE] = stats[4]
    return True


@jit
def failure_search(design, tension_reading, both_modes, steps, actuator_steps, grading, tolerance, max_iterations, out):
    """The failure-limited state: the bordered solve (:func:`direct_failure`), or the voltage
    ramp of :func:`delens._core.continuation.failure_kernel` where it fails (and always with
    ``both_modes``). ``out[F_SEARCH]`` says which path solved the design; the work counts
    include the failed direct attempt."""
    stats = np.zeros(5)
    if not both_modes:
        if direct_failure(design, tension_reading, steps, actuator_steps, grading, tolerance, max_iterations, out, stats):
            out[F_ITERATIONS] = stats[0]
            out[F_LENS_SHOTS] = stats[1]
            out[F_ACTUATOR_SHOTS] = stats[2]
            out[F_SEARCH] = PATH_DIRECT
            return
    failure_kernel(design, tension_reading, both_modes, steps, actuator_steps, grading, tolerance, max_iterations, out)
    for field, index in ((F_ITERATIONS, 0), (F_LENS_SHOTS, 1), (F_ACTUATOR_SHOTS, 2)):
        if math.isfinite(out[field]):
            out[field] += stats[index]
    out[F_SEARCH] = PATH_RAMP
