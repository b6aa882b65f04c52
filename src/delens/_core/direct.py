"""The failure point as one bordered Newton solve (numba kernels).

Unknowns ``z = (l0, P, l1(B), phi)``; residuals the three shooting conditions of
:mod:`delens._core.newton` plus the failure condition of one mode at its location::

    F3 = margin / scale     LT: min hoop stress s2 (or s2 at the frame), scale = prestress
                            EB: breakdown - max true field phi l1 l2, scale = breakdown

The margin depends on the actuator only, i.e. on ``(l1(B), phi)``; the lens residuals do not
depend on ``phi``. The 4x4 Jacobian is by forward differences: two lens shots (l0, P) and two
actuator shots (l1(B), phi), each actuator shot scanned for both margins. The minimum over R
enters its derivative at its fixed location (envelope theorem), so a refined minimum
(:func:`delens._core.shots.scan_actuator`) differentiates like a smooth function. Near the
solution Newton reuses its last Jacobian (chord steps) while each step gains ``CHORD_GAIN``.

The start is predicted from the rest state: the tangent ``dx/dt = -J^-1 dF/dt`` in
``t = phi^2`` (the equations contain phi only squared, so dF/dphi = 0 at rest), the LT margin
linear in ``t`` along that tangent, the EB margin ``breakdown - phi max(l1 l2)``. Where the
solve from that prediction fails (e.g. the prediction lies past a runaway of the branch), a
coarse path of at most ``MAX_PATH_POINTS`` equilibria, each ``PATH_FRACTION`` of the way to the
predicted failure, brings a secant prediction closer.

The FIRST failure. The solve gives a point where one margin vanishes; it is accepted as the
first failure only if (a) the other margin is positive there, (b) the solved margin crosses
downward (its branch derivative ``dm/dphi`` there is negative), (c) both margins are positive
at every coarse path point, and (d) on ``[phi_p, phi_fail]`` from the last path point ``p``
(the rest state first) each margin's cubic Hermite model, from its values and branch
derivatives at both ends (at rest ``dm/dphi = 0`` for LT, ``-max(l1 l2)`` for EB: the
equations are even in phi, the field is not), has no interior minimum below ``CHECK_GAP`` of
its value at ``p``. This is a model check, not a proof: a margin that dips to zero and recovers
between two points where its values and slopes fit a positive cubic would pass it. Any failure
of these checks or of the solve sends the design to the voltage ramp
(:func:`delens._core.failure.failure_kernel`), which brackets the first crossing on its
accepted steps; the record's ``search`` field says which path solved the design.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core import status
from delens._core.continuation import make_scan, scan_recorded, spherical_cap_guess, voltage_scale
from delens._core.failure import (
    MODE_EB,
    MODE_LT,
    SEARCH_DIRECT,
    clear_failure,
    failure_kernel,
    margin,
    margin_radius,
)
from delens._core.lens import apex_radius_of_curvature
from delens._core.material import gent_stresses, jit
from delens._core.newton import NEWTON_BUDGET, actuator_part, lens_part, make_counters, make_workspace

#: The Hermite model of a margin must stay above this fraction of its value at the path point.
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
#: A solved design as the start of a neighbour's solve (:func:`direct_failure`'s ``start`` and
#: ``solution``): the rest state ``(l0, P, l1(B))`` in 0-2, the failure point
#: ``z = (l0, P, l1(B), phi)`` in 3-6, the failure condition (0 LT, 1 EB) in 7, the failure
#: point predicted from the rest state for that condition in 8-11 (the first prediction of a
#: cold solve); NaN = none.
WARM_SIZE = 12


@jit
def margin_scale(condition, design):
    """The scale of a margin: the prestress (LT) or the breakdown field (EB)."""
    if condition == 0:
        prestretch = design.prestretch
        return gent_stresses(prestretch, prestretch, design.inverse_jlim)[0]
    return design.breakdown_field


@jit
def copy_scan(source, target):
    target[0].min_hoop_stress = source[0].min_hoop_stress
    target[0].min_hoop_stress_radius = source[0].min_hoop_stress_radius
    target[0].frame_hoop_stress = source[0].frame_hoop_stress
    target[0].max_field = source[0].max_field
    target[0].max_field_radius = source[0].max_field_radius
    target[0].frame_field = source[0].frame_field
    target[0].min_stiffness = source[0].min_stiffness
    target[0].max_gent_ratio = source[0].max_gent_ratio


@jit
def shoot_actuator(frame_stretch, voltage, design, settings, work, act_out, scan, scanned):
    """Shoot the actuator into ``act_out = (l2(1), s1(1), error)``; with ``scanned`` record its
    nodes and scan them for both margins into ``scan``. Returns a status code."""
    nodes = work.nodes if scanned else work.no_nodes
    code, radius, force, error = actuator_part(frame_stretch, voltage, design, settings, work, nodes)
    if code != status.CONVERGED:
        return code
    act_out[0] = radius
    act_out[1] = force
    act_out[2] = error
    if scanned:
        scan_recorded(voltage, design, settings, work, scan)
    return status.CONVERGED


@jit
def shoot_lens(apex_stretch, pressure, design, settings, work, lens_out):
    """Shoot the lens into ``lens_out = (r(1), s1 cos(theta)(1), V, error)``."""
    code, radius, force, volume, error = lens_part(apex_stretch, pressure, design, settings, work)
    if code != status.CONVERGED:
        return code
    lens_out[0] = radius
    lens_out[1] = force
    lens_out[2] = volume
    lens_out[3] = error
    return status.CONVERGED


@jit
def _residual(condition, tension_reading, design, lens_out, act_out, scan, prestress, scale, r):
    r[0] = (lens_out[0] - act_out[0]) / design.prestretch
    r[1] = (lens_out[1] - act_out[1]) / prestress
    r[2] = (lens_out[2] - design.cap_volume) / design.cap_volume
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
def jacobian(z, condition, tension_reading, design, settings, work, counters, lens_out, act_out, scan, J, G, bordered):
    """Forward-difference Jacobian at ``z`` (base outputs given) into ``J``.

    The lens columns (l0, P) always; with ``bordered`` also the actuator columns (l1(B), phi)
    from scanned shots, the margin row of ``condition`` (if >= 0) and the partials of both
    scaled margins over ``(l1(B), phi)`` into ``G`` (2x2); else only the l1(B) column
    (unscanned), as the 3x3 shooting Jacobian at fixed voltage. Returns a status code.
    """
    prestretch = design.prestretch
    prestress = margin_scale(0, design)
    breakdown = design.breakdown_field
    lens_trial = np.empty(4)
    act_trial = np.empty(3)
    scan_trial = make_scan()
    for column in range(2):
        delta = DELTA * abs(z[column]) + 1e-12
        l0 = z[0] + (delta if column == 0 else 0.0)
        pressure = z[1] + (delta if column == 1 else 0.0)
        code = shoot_lens(l0, pressure, design, settings, work, lens_trial)
        counters[0].lens_shots += 1
        if code != status.CONVERGED:
            return code
        J[0, column] = (lens_trial[0] - lens_out[0]) / (prestretch * delta)
        J[1, column] = (lens_trial[1] - lens_out[1]) / (prestress * delta)
        J[2, column] = (lens_trial[2] - lens_out[2]) / (design.cap_volume * delta)
        J[3, column] = 0.0
    base0 = margin(0, tension_reading, design, scan) / prestress
    base1 = margin(1, tension_reading, design, scan) / breakdown
    for column in range(2, 4 if bordered else 3):
        delta = DELTA * abs(z[column]) + 1e-12
        frame = z[2] + (delta if column == 2 else 0.0)
        voltage = z[3] + (delta if column == 3 else 0.0)
        code = shoot_actuator(frame, voltage, design, settings, work, act_trial, scan_trial, bordered)
        counters[0].actuator_shots += 1
        if code != status.CONVERGED:
            return code
        J[0, column] = -(act_trial[0] - act_out[0]) / (prestretch * delta)
        J[1, column] = -(act_trial[1] - act_out[1]) / (prestress * delta)
        J[2, column] = 0.0
        if bordered:
            G[0, column - 2] = (margin(0, tension_reading, design, scan_trial) / prestress - base0) / delta
            G[1, column - 2] = (margin(1, tension_reading, design, scan_trial) / breakdown - base1) / delta
            if condition >= 0:
                J[3, column] = G[condition, column - 2]
    return status.CONVERGED


@jit
def bordered_newton(z, condition, tension_reading, design, settings, work, counters, J, G, lens_out, act_out, scan):
    """Damped Newton on the shooting residuals (``condition = -1``: at the fixed voltage
    ``z[3]``) or on them bordered by the failure condition of ``condition`` (0 LT, 1 EB; then
    ``z[3]`` is an unknown too).

    ``J``, ``G`` end as the Jacobian and margin partials of the last computed Jacobian (the phi
    column and ``G`` only when ``condition >= 0``); ``lens_out``, ``act_out`` and (bordered)
    ``scan`` receive the shots at the solution. ``counters`` accumulates the work and gets the
    error estimate at convergence. Returns a status code.
    """
    bordered = condition >= 0
    n = 4 if bordered else 3
    tolerance = settings.tolerance
    prestress = margin_scale(0, design)
    scale = margin_scale(condition, design) if bordered else 1.0
    lens_trial = np.empty(4)
    act_trial = np.empty(3)
    scan_trial = make_scan()
    r = np.empty(4)
    r_trial = np.empty(4)
    rhs = np.empty(4)
    step = np.empty(4)
    z_trial = np.empty(4)
    if counters[0].newton_iterations >= NEWTON_BUDGET:
        return status.WORK_LIMIT
    code = shoot_lens(z[0], z[1], design, settings, work, lens_out)
    counters[0].lens_shots += 1
    if code != status.CONVERGED:
        return code
    code = shoot_actuator(z[2], z[3], design, settings, work, act_out, scan, bordered)
    counters[0].actuator_shots += 1
    if code != status.CONVERGED:
        return code
    norm = _residual(condition, tension_reading, design, lens_out, act_out, scan, prestress, scale, r)
    converged = False
    have_jacobian = False
    for iteration in range(settings.max_iterations + 1):
        if norm <= tolerance:
            converged = True
            break
        if iteration == settings.max_iterations:
            break
        if counters[0].newton_iterations >= NEWTON_BUDGET:
            return status.WORK_LIMIT
        counters[0].newton_iterations += 1
        chord = have_jacobian and norm <= CHORD_NORM
        if not chord:
            code = jacobian(
                z, condition, tension_reading, design, settings, work, counters, lens_out, act_out, scan, J, G, bordered
            )
            if code != status.CONVERGED:
                return code
            have_jacobian = True
        for i in range(n):
            rhs[i] = -r[i]
        if not _solve(n, J, rhs, step):
            return status.NO_CONVERGENCE
        # Backtracking line search on the max-norm of the residual (one trial for a chord step).
        t = 1.0
        accepted = False
        last_code = status.NO_CONVERGENCE
        new_norm = math.inf
        for _ in range(1 if chord else 12):
            for i in range(n):
                z_trial[i] = z[i] + t * step[i]
            if not bordered:
                z_trial[3] = z[3]
            if z_trial[0] > 0.0 and z_trial[1] > 0.0 and z_trial[2] > 0.0 and z_trial[3] >= 0.0:
                code = shoot_lens(z_trial[0], z_trial[1], design, settings, work, lens_trial)
                counters[0].lens_shots += 1
                if code == status.CONVERGED:
                    code = shoot_actuator(z_trial[2], z_trial[3], design, settings, work, act_trial, scan_trial, bordered)
                    counters[0].actuator_shots += 1
                if code == status.CONVERGED:
                    new_norm = _residual(
                        condition, tension_reading, design, lens_trial, act_trial, scan_trial, prestress, scale, r_trial
                    )
                    if new_norm <= tolerance or new_norm < (CHORD_GAIN if chord else 1.0) * norm:
                        accepted = True
                        break
                else:
                    last_code = code
            t *= 0.5
        if chord and not accepted:
            have_jacobian = False  # recompute the Jacobian at the same point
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
        if bordered:
            copy_scan(scan_trial, scan)
        norm = new_norm
        if small_step and norm <= 1e3 * tolerance:
            converged = True
            break
    if not converged:
        return status.NO_CONVERGENCE
    counters[0].error_estimate = lens_out[3] + act_out[2]
    return status.CONVERGED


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
def interior_minimum(length, m0, d0, m1, d1):
    """Least value of the cubic Hermite interpolant of ``(0, m0, d0)``, ``(length, m1, d1)`` at
    its stationary points inside the interval (``inf`` if none)."""
    a = 2.0 * m0 + length * d0 - 2.0 * m1 + length * d1
    b = -3.0 * m0 - 2.0 * length * d0 + 3.0 * m1 - length * d1
    c = length * d0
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
def first_failure_checked(condition, length, point_margins, point_slopes, margins, slopes):
    """Checks (a), (b), (d) of the module docstring on a failure point of ``condition`` found
    ``length`` past the last path point (whose margins and slopes are ``point_*``)."""
    if not (margins[1 - condition] > 0.0):
        return False
    if not (slopes[condition] < 0.0):
        return False
    for c in range(2):
        low = interior_minimum(length, point_margins[c], point_slopes[c], margins[c], slopes[c])
        if low < CHECK_GAP * point_margins[c]:
            return False
    return True


@jit
def _scaled_margins(tension_reading, design, scan, prestress, margins):
    margins[0] = margin(0, tension_reading, design, scan) / prestress
    margins[1] = margin(1, tension_reading, design, scan) / design.breakdown_field


@jit
def rest_predictions(rest, tangent, rest_margin, lt_slope, field_factor, breakdown, predictions):
    """The failure point of each condition predicted from the rest state (the first prediction
    of a cold solve) into ``predictions[condition]`` (NaN where there is none)."""
    phis = (
        math.sqrt(-rest_margin / lt_slope) if lt_slope < 0.0 else math.nan,
        breakdown / field_factor if field_factor > 0.0 else math.nan,
    )
    for c in range(2):
        for i in range(3):
            predictions[c, i] = rest[i] + tangent[i] * phis[c] * phis[c]
        predictions[c, 3] = phis[c]


@jit
def warm_attempt(
    start,
    predictions,
    rest_margins,
    rest_slopes,
    tension_reading,
    design,
    settings,
    work,
    counters,
    z,
    J,
    G,
    lens_out,
    act_out,
    scan,
):
    """The bordered solve of the condition ``start[7]`` from a neighbour's failure point
    (``start``, layout ``WARM_SIZE``), checked as the first try of a cold solve is: checks (a),
    (b), (d) of the module docstring on ``[0, phi_fail]`` from this design's own rest state.
    The start is this design's rest-state prediction (``predictions``) corrected by the
    neighbour's error of its own: ``+ (z - prediction)`` in ``(l0, P, l1(B))``, ``x phi /
    prediction`` in phi (the neighbour's point itself where a prediction is missing).
    Returns ``(accepted, condition)``; when accepted, ``z``, ``J``, ``G``, ``lens_out``,
    ``act_out`` and ``scan`` hold the solution as after a cold solve."""
    condition = int(start[7])
    if math.isfinite(predictions[condition, 3]) and math.isfinite(start[11]):
        # This design's prediction corrected by the neighbour's error of its own prediction.
        for i in range(3):
            z[i] = predictions[condition, i] + (start[3 + i] - start[8 + i])
        z[3] = predictions[condition, 3] * start[6] / start[11]
    else:
        for i in range(4):
            z[i] = start[3 + i]
    code = bordered_newton(z, condition, tension_reading, design, settings, work, counters, J, G, lens_out, act_out, scan)
    if code != status.CONVERGED or not (z[3] > 0.0):
        return False, condition
    margins = np.empty(2)
    slopes = np.empty(2)
    _scaled_margins(tension_reading, design, scan, margin_scale(0, design), margins)
    margins[condition] = 0.0  # solved to the tolerance
    if not branch_slopes(J, G, slopes):
        return False, condition
    return first_failure_checked(condition, z[3], rest_margins, rest_slopes, margins, slopes), condition


@jit
def direct_failure(design, tension_reading, settings, out, counters, start, solution):
    """The first failure by the bordered solve; fills the FAILURE_DTYPE record ``out`` and
    returns True, or returns False (the caller falls back on the voltage ramp; ``out`` is then
    to be overwritten). ``counters`` accumulates the work either way.

    ``start`` (``WARM_SIZE`` floats; NaN in ``start[7]``: a cold solve) is a neighbour's
    solution. The rest state is solved cold (the spherical cap starts it: fewer shots than the
    neighbour's rest state, and the same rest outputs as a cold solve); the neighbour's failure
    point starts the bordered Newton of its condition (:func:`warm_attempt`). A warm solve that
    fails or fails a check goes on as a cold one, then to the ramp. ``solution`` receives this
    design's solution in that layout when the bordered solve succeeds (untouched otherwise)."""
    warm = math.isfinite(start[7])
    work = make_workspace(settings.actuator_steps)
    z = np.empty(4)
    J = np.zeros((4, 4))
    G = np.zeros((2, 2))
    lens_out = np.empty(4)
    act_out = np.empty(3)
    scan = make_scan()
    spherical_cap_guess(design, z)
    z[3] = 0.0
    iterations = counters[0].newton_iterations
    if (
        bordered_newton(z, -1, tension_reading, design, settings, work, counters, J, G, lens_out, act_out, scan)
        != status.CONVERGED
    ):
        return False
    if counters[0].newton_iterations == iterations:  # converged at the guess: no Jacobian yet
        if (
            jacobian(z, -1, tension_reading, design, settings, work, counters, lens_out, act_out, scan, J, G, False)
            != status.CONVERGED
        ):
            return False
    rest = z.copy()
    rest_edge = lens_out[0]
    prestretch = design.prestretch
    prestress = margin_scale(0, design)
    breakdown = design.breakdown_field
    act0 = np.empty(3)
    act_t = np.empty(3)
    counters[0].actuator_shots += 1
    if shoot_actuator(z[2], 0.0, design, settings, work, act0, scan, True) != status.CONVERGED:
        return False
    rest_margins = np.empty(2)
    rest_margins[0] = margin(0, tension_reading, design, scan) / prestress
    rest_margins[1] = 1.0
    if not (rest_margins[0] > 0.0):
        return False  # loss of tension at rest: the ramp reports it
    # Tangent in t = phi^2 at rest, and the margins along it.
    phi_small = 1e-3 * voltage_scale(design)
    dt = phi_small * phi_small
    counters[0].actuator_shots += 1
    if shoot_actuator(z[2], phi_small, design, settings, work, act_t, scan, False) != status.CONVERGED:
        return False
    rhs = np.zeros(4)
    tangent = np.zeros(4)
    rhs[0] = (act_t[0] - act0[0]) / (prestretch * dt)
    rhs[1] = (act_t[1] - act0[1]) / (prestress * dt)
    if not _solve(3, J, rhs, tangent):
        return False
    counters[0].actuator_shots += 1
    if shoot_actuator(z[2] + tangent[2] * dt, phi_small, design, settings, work, act_t, scan, True) != status.CONVERGED:
        return False
    lt_slope = (margin(0, tension_reading, design, scan) / prestress - rest_margins[0]) / dt
    field_factor = scan[0].max_field / phi_small  # max(l1 l2) at rest
    field_slope = 0.0
    rest_slopes = np.empty(2)
    rest_slopes[0] = 0.0  # the equations are even in phi, the field is not
    rest_slopes[1] = -field_factor / breakdown
    # The path: its last point p (rest first) with margins, branch slopes and the linear
    # predictor in t (tangent dx/dt, dm_LT/dt, max(l1 l2) and its t-slope).
    point = rest.copy()
    point_margins = rest_margins.copy()
    point_slopes = rest_slopes.copy()
    margins = np.empty(2)
    slopes = np.empty(2)
    predicted = np.empty(2)
    z_point = np.empty(4)
    point_lens = np.empty(4)
    point_act = np.empty(3)
    point_scan = make_scan()
    solved = False
    condition = 0
    predictions = np.empty((2, 4))
    rest_predictions(rest, tangent, rest_margins[0], lt_slope, field_factor, breakdown, predictions)
    if warm:
        solved, condition = warm_attempt(
            start,
            predictions,
            rest_margins,
            rest_slopes,
            tension_reading,
            design,
            settings,
            work,
            counters,
            z,
            J,
            G,
            lens_out,
            act_out,
            scan,
        )
    for attempt in range(MAX_PATH_POINTS + 1):
        if solved:
            break
        t_point = point[3] * point[3]
        predicted[0] = math.sqrt(t_point - point_margins[0] / lt_slope) if lt_slope < 0.0 else math.inf
        phi = breakdown / field_factor if field_factor > 0.0 else math.inf
        for _ in range(8):
            if not math.isfinite(phi):
                break
            f = field_factor + field_slope * (phi * phi - t_point)
            phi = breakdown / f if f > 0.0 else math.inf
        predicted[1] = phi
        condition = 0 if predicted[0] <= predicted[1] else 1
        phi = predicted[condition]
        if not (math.isfinite(phi) and phi > point[3]):
            return False
        for i in range(3):
            z[i] = point[i] + tangent[i] * (phi * phi - t_point)
        z[3] = phi
        code = bordered_newton(z, condition, tension_reading, design, settings, work, counters, J, G, lens_out, act_out, scan)
        if code == status.CONVERGED and z[3] > point[3]:
            _scaled_margins(tension_reading, design, scan, prestress, margins)
            margins[condition] = 0.0  # solved to the tolerance
            if not (margins[1 - condition] > 0.0):
                # The other condition is met first: solve it from here.
                condition = 1 - condition
                code = bordered_newton(
                    z, condition, tension_reading, design, settings, work, counters, J, G, lens_out, act_out, scan
                )
                if code == status.CONVERGED:
                    _scaled_margins(tension_reading, design, scan, prestress, margins)
                    margins[condition] = 0.0
            if code == status.CONVERGED and z[3] > point[3] and branch_slopes(J, G, slopes):
                if first_failure_checked(condition, z[3] - point[3], point_margins, point_slopes, margins, slopes):
                    solved = True
                    break
        if code == status.WORK_LIMIT or attempt == MAX_PATH_POINTS:
            break
        # A coarse path point short of the predicted failure; the next prediction starts there.
        target = predicted[condition]
        accepted = False
        phi_next = point[3]
        for _halving in range(4):
            phi_next = point[3] + PATH_FRACTION * (target - point[3])
            for i in range(3):
                z_point[i] = point[i] + tangent[i] * (phi_next * phi_next - t_point)
            z_point[3] = phi_next
            code = bordered_newton(
                z_point, -1, tension_reading, design, settings, work, counters, J, G, point_lens, point_act, point_scan
            )
            if code == status.CONVERGED:
                counters[0].actuator_shots += 1
                code = shoot_actuator(z_point[2], phi_next, design, settings, work, point_act, point_scan, True)
            if code == status.CONVERGED:
                accepted = True
                break
            target = phi_next
        if not accepted:
            return False
        _scaled_margins(tension_reading, design, point_scan, prestress, margins)
        if not (margins[0] > 0.0 and margins[1] > 0.0):
            return False  # a crossing before this point: the ramp brackets it
        code = jacobian(
            z_point, -1, tension_reading, design, settings, work, counters, point_lens, point_act, point_scan, J, G, True
        )
        if code != status.CONVERGED or not branch_slopes(J, G, slopes):
            return False
        t_next = phi_next * phi_next
        for i in range(3):
            tangent[i] = (z_point[i] - point[i]) / (t_next - t_point)
        lt_slope = (margins[0] - point_margins[0]) / (t_next - t_point)
        field_next = point_scan[0].max_field / phi_next
        field_slope = (field_next - field_factor) / (t_next - t_point)
        field_factor = field_next
        point[:] = z_point
        point_margins[:] = margins
        point_slopes[:] = slopes
    if not solved:
        return False
    radius = margin_radius(condition, tension_reading, design, scan)
    out.status = status.CONVERGED
    out.mode = MODE_LT if condition == 0 else MODE_EB
    out.voltage = z[3]
    out.radius = radius
    out.rest_apex_stretch = rest[0]
    out.rest_pressure = rest[1]
    out.rest_frame_stretch = rest[2]
    out.rest_rho = apex_radius_of_curvature(rest[0], rest[1], design.inverse_jlim)
    out.rest_lens_radius = rest_edge
    out.apex_stretch = z[0]
    out.pressure = z[1]
    out.frame_stretch = z[2]
    out.rho = apex_radius_of_curvature(z[0], z[1], design.inverse_jlim)
    out.lens_radius = lens_out[0]
    if condition == 0:
        out.lt_voltage = z[3]
        out.lt_radius = radius
    else:
        out.eb_voltage = z[3]
        out.eb_radius = radius
    out.continuation_steps = 0
    out.error_estimate = counters[0].error_estimate
    out.rest_status = status.CONVERGED
    out.end_status = status.CONVERGED
    out.end_voltage = point[3]
    out.search = SEARCH_DIRECT
    solution[:3] = rest[:3]
    solution[3:7] = z
    solution[7] = condition
    solution[8:12] = predictions[condition]
    return True


@jit
def failure_search(design, tension_reading, both_modes, settings, out):
    """The failure-limited state into the FAILURE_DTYPE record ``out``: the bordered solve
    (:func:`direct_failure`), or the voltage ramp of :func:`delens._core.failure.failure_kernel`
    where it fails (and always with ``both_modes``). ``out.search`` says which path solved the
    design; the work counters include a failed direct attempt. A cold solve: see
    :func:`failure_search_from` for the warm start from a neighbour."""
    start = np.full(WARM_SIZE, math.nan)
    failure_search_from(design, tension_reading, both_modes, settings, out, start, np.empty(WARM_SIZE))


@jit
def failure_search_from(design, tension_reading, both_modes, settings, out, start, solution):
    """:func:`failure_search` started from a neighbour's solution ``start`` (``WARM_SIZE``
    floats, NaN: cold; see :func:`direct_failure`). ``solution`` receives this design's
    solution for the next design, or NaN where the bordered solve did not solve it."""
    counters = make_counters()
    solution[:] = math.nan
    if not both_modes:
        clear_failure(out)
        if direct_failure(design, tension_reading, settings, out, counters, start, solution):
            out.newton_iterations = counters[0].newton_iterations
            out.lens_shots = counters[0].lens_shots
            out.actuator_shots = counters[0].actuator_shots
            return
    failure_kernel(design, tension_reading, both_modes, settings, out)
    out.newton_iterations += counters[0].newton_iterations
    out.lens_shots += counters[0].lens_shots
    out.actuator_shots += counters[0].actuator_shots
