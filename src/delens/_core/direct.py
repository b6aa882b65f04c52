"""The failure point as one bordered Newton solve (numba kernels).

Unknowns ``z = (l0, P, l1(B), phi)``; residuals the three shooting conditions plus the failure
condition of one mode at its location: the bordered system of :mod:`delens._core.bordered`.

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
its value at ``p``, and (e) no electromechanical instability lies between rest and the failure
point: the determinant of the shooting Jacobian at fixed phi keeps its sign at rest (a fold of
the branch changes it) and ``ds1/dl1 > 0`` over the actuator there. This is a model check, not a proof: a margin that dips to zero and recovers
between two points where its values and slopes fit a positive cubic would pass it. Any failure
of these checks or of the solve sends the design to the voltage ramp
(:func:`delens._core.failure.ramp_search`), which brackets the first crossing on its
accepted steps; the record's ``search`` field says which path solved the design.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.arrays import copy_into
from delens._core.bordered import (
    bordered_newton,
    jacobian,
    make_solution,
    margin,
    margin_radius,
    margin_scale,
    shoot_actuator,
    shoot_lens,
    solve_small,
)
from delens._core.branch import least_stiffness, solve_fold
from delens._core.codes import Condition, Mode, Search, Status
from delens._core.continuation import locked_at_rest, make_scan, spherical_cap_guess, voltage_scale
from delens._core.failure import clear_failure, ramp_search
from delens._core.frame_end import at_frame_end, checked_frame_end, to_frame_end
from delens._core.interior_end import to_interior_end
from delens._core.lens import apex_radius_of_curvature
from delens._core.material import jit, jit_separate
from delens._core.newton import clear_counters, det3, make_workspace
from delens._core.records import WARM_START_DTYPE, BorderedSolution, RestReference

#: The Hermite model of a margin must stay above this fraction of its value at the path point.
CHECK_GAP = 0.02
#: Coarse path points the direct solve may add before it gives up (then the ramp runs), and
#: where each is put: this fraction of the way to the predicted failure.
MAX_PATH_POINTS = 3
PATH_FRACTION = 0.7


@jit
def branch_slopes(J, G, slopes):
    """``dm/dphi`` of both scaled margins along the equilibrium branch: ``dx/dphi = -J3^-1 F_phi``
    and ``dm/dphi = dm/dphi|x + dm/dl1(B) dl1(B)/dphi``. Returns False if J3 is singular."""
    rhs = np.empty(4)
    tangent = np.empty(4)
    for i in range(3):
        rhs[i] = -J[i, 3]
    if not solve_small(3, J, rhs, tangent):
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
def no_instability_passed(J, rest_determinant, scan):
    """Check (e) of the module docstring: the shooting Jacobian at fixed phi (``J[:3, :3]`` of
    the last Jacobian) has the sign of its determinant at rest (no fold of the branch, i.e. no
    electromechanical instability, between them, counted mod 2) and ``ds1/dl1 > 0`` over the
    actuator at the failure point."""
    return det3(J) * rest_determinant > 0.0 and scan[0].min_stiffness > 0.0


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
def warm_attempt(start, predictions, rest, tension_reading, design, settings, work, solution, z):
    """The bordered solve of the condition ``start.condition`` from a neighbour's failure point
    (``start``, a :data:`delens._core.records.WARM_START_DTYPE` record), checked as the first try of a cold solve is: checks (a),
    (b), (d), (e) of the module docstring on ``[0, phi_fail]`` from this design's own rest state
    (``rest``, a :class:`delens._core.records.RestReference`).
    The start is this design's rest-state prediction (``predictions``) corrected by the
    neighbour's error of its own: ``+ (z - prediction)`` in ``(l0, P, l1(B))``, ``x phi /
    prediction`` in phi (the neighbour's point itself where a prediction is missing).
    Returns ``(accepted, condition)``; when accepted, ``z`` and ``solution`` hold the solution
    as after a cold solve."""
    condition = start.condition
    if math.isfinite(predictions[condition, 3]) and math.isfinite(start.predicted_voltage):
        # This design's prediction corrected by the neighbour's error of its own prediction.
        z[0] = predictions[condition, 0] + (start.apex_stretch - start.predicted_apex_stretch)
        z[1] = predictions[condition, 1] + (start.pressure - start.predicted_pressure)
        z[2] = predictions[condition, 2] + (start.frame_stretch - start.predicted_frame_stretch)
        z[3] = predictions[condition, 3] * start.voltage / start.predicted_voltage
    else:
        z[0] = start.apex_stretch
        z[1] = start.pressure
        z[2] = start.frame_stretch
        z[3] = start.voltage
    code = bordered_newton(z, condition, tension_reading, design, settings, work, solution)
    if code != Status.CONVERGED or not (z[3] > 0.0):
        return False, condition
    margins = np.empty(2)
    slopes = np.empty(2)
    _scaled_margins(tension_reading, design, solution.scan, margin_scale(Condition.LOSS_OF_TENSION, design), margins)
    margins[condition] = 0.0  # solved to the tolerance
    if not branch_slopes(solution.jacobian, solution.partials, slopes):
        return False, condition
    if not math.isfinite(start.predicted_voltage):
        # A coarser mesh level's failure point of this design (delens.refine): its search, the
        # ramp's bracket or the checks from rest, found it first on that mesh. The same crossing
        # (within LEVEL_GAP in phi), downward, the other margin positive, no fold passed.
        accepted = abs(z[3] - start.voltage) <= LEVEL_GAP * start.voltage
        accepted = accepted and margins[1 - condition] > 0.0 and slopes[condition] < 0.0
    else:
        accepted = first_failure_checked(condition, z[3], rest.margins, rest.slopes, margins, slopes)
    return accepted and no_instability_passed(solution.jacobian, rest.determinant, solution.scan), condition


#: A failure point solved from a coarser mesh level's (:func:`warm_attempt`) is taken for the
#: same crossing within this relative distance in phi of it.
LEVEL_GAP = 1e-2


@jit
def fold_from_start(start, tension_reading, design, settings, work, solution, z):
    """The fold of the branch (the electromechanical instability) from a coarser mesh level's
    fold ``start`` (condition FOLD): :func:`delens._core.branch.solve_fold` along the null
    vector of the shooting Jacobian at fixed phi there. Accepted (True; ``z`` and ``solution``
    at the fold) only as the same fold: a maximum of phi within ``LEVEL_GAP`` of the
    start's, both margins positive and ``ds1/dl1 > 0`` over the actuator there (the coarser
    level's search found no LT, EB or singular end before its fold)."""
    z[0] = start.apex_stretch
    z[1] = start.pressure
    z[2] = start.frame_stretch
    z[3] = start.voltage
    scale = np.empty(4)
    for i in range(3):
        scale[i] = abs(z[i])
    scale[3] = voltage_scale(design)
    counters = work.counters
    counters[0].lens_shots += 1
    if shoot_lens(z[0], z[1], design, settings, work, solution.lens) != Status.CONVERGED:
        return False
    counters[0].actuator_shots += 1
    if shoot_actuator(z[2], z[3], design, settings, work, solution.actuator, solution.scan, False) != Status.CONVERGED:
        return False
    if jacobian(z, Condition.NONE, tension_reading, False, design, settings, work, solution) != Status.CONVERGED:
        return False
    J = solution.jacobian
    # The null vector of J[:3, :3] (nearly singular at a fold): the largest cross product of two rows.
    direction = np.zeros(4)
    best = 0.0
    for a, b in ((0, 1), (0, 2), (1, 2)):
        v0 = J[a, 1] * J[b, 2] - J[a, 2] * J[b, 1]
        v1 = J[a, 2] * J[b, 0] - J[a, 0] * J[b, 2]
        v2 = J[a, 0] * J[b, 1] - J[a, 1] * J[b, 0]
        u0 = v0 / scale[0]
        u1 = v1 / scale[1]
        u2 = v2 / scale[2]
        norm = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        if norm > best:
            best = norm
            direction[0] = u0 / norm
            direction[1] = u1 / norm
            direction[2] = u2 / norm
    if not (best > 0.0 and math.isfinite(best)):
        return False
    if solve_fold(z, direction, scale, tension_reading, design, settings, work, solution) != Status.CONVERGED:
        return False
    if not (abs(z[3] - start.voltage) <= LEVEL_GAP * start.voltage):
        return False
    scan = solution.scan
    margins = np.empty(2)
    _scaled_margins(tension_reading, design, scan, margin_scale(Condition.LOSS_OF_TENSION, design), margins)
    return margins[0] > 0.0 and margins[1] > 0.0 and scan[0].min_stiffness > 0.0


@jit_separate
def direct_failure(design, tension_reading, settings, work, out, start, warm_solution):
    """The first failure by the bordered solve; fills the FAILURE_DTYPE record ``out`` and
    returns True, or returns False (the caller falls back on the voltage ramp; ``out`` is then
    to be overwritten). ``work.counters`` accumulates the work either way.

    ``start`` (a :data:`delens._core.records.WARM_START_DTYPE` record; ``condition`` NONE: a
    cold solve) is a neighbour's solution. The rest state is solved cold (the spherical cap starts it: fewer shots than the
    neighbour's rest state, and the same rest outputs as a cold solve); the neighbour's failure
    point starts the bordered Newton of its condition (:func:`warm_attempt`). A warm solve that
    fails or fails a check goes on as a cold one, then to the ramp. ``warm_solution`` receives
    this design's solution in that layout when the bordered solve succeeds (untouched
    otherwise)."""
    warm = start.condition != Condition.NONE
    counters = work.counters
    z = np.empty(4)
    solution = make_solution()
    J = solution.jacobian
    G = solution.partials
    lens_out = solution.lens
    scan = solution.scan
    if locked_at_rest(design) != Status.CONVERGED:
        return False  # the ramp's rest solve names it, before any shot
    spherical_cap_guess(design, z)
    z[3] = 0.0
    iterations = counters[0].newton_iterations
    if bordered_newton(z, Condition.NONE, tension_reading, design, settings, work, solution) != Status.CONVERGED:
        return False
    if counters[0].newton_iterations == iterations:  # converged at the guess: no Jacobian yet
        if jacobian(z, Condition.NONE, tension_reading, False, design, settings, work, solution) != Status.CONVERGED:
            return False
    rest = z.copy()
    rest_edge = lens_out[0]
    rest_determinant = det3(J)
    prestretch = design.prestretch
    prestress = margin_scale(Condition.LOSS_OF_TENSION, design)
    breakdown = design.breakdown_field
    act0 = np.empty(3)
    act_t = np.empty(3)
    counters[0].actuator_shots += 1
    if shoot_actuator(z[2], 0.0, design, settings, work, act0, scan, True) != Status.CONVERGED:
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
    if shoot_actuator(z[2], phi_small, design, settings, work, act_t, scan, False) != Status.CONVERGED:
        return False
    rhs = np.zeros(4)
    tangent = np.zeros(4)
    rhs[0] = (act_t[0] - act0[0]) / (prestretch * dt)
    rhs[1] = (act_t[1] - act0[1]) / (prestress * dt)
    if not solve_small(3, J, rhs, tangent):
        return False
    counters[0].actuator_shots += 1
    if shoot_actuator(z[2] + tangent[2] * dt, phi_small, design, settings, work, act_t, scan, True) != Status.CONVERGED:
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
    # The path points' solves share the Jacobian and partials with the failure solve.
    path = BorderedSolution(J, G, np.empty(4), np.empty(3), make_scan())
    point_act = path.actuator
    point_scan = path.scan
    solved = False
    condition = 0
    predictions = np.empty((2, 4))
    rest_predictions(rest, tangent, rest_margins[0], lt_slope, field_factor, breakdown, predictions)
    if start.condition == Condition.FOLD and at_frame_end(start.frame_stretch, start.voltage, design):
        # A coarser level ended at the frame's singular end: solve that end from it.
        z[0] = start.apex_stretch
        z[1] = start.pressure
        z[2] = start.frame_stretch
        z[3] = start.voltage
        accepted, error, lens_radius = checked_frame_end(z, tension_reading, design, settings, work)
        if accepted:
            _fill_direct(out, Mode.EMI, z, design.size, rest, rest_edge, lens_radius, error, z[3], design)
            out.emi_voltage = z[3]
            out.emi_radius = design.size
            return True
        warm = False
    elif start.condition == Condition.FOLD:
        # A coarser level ended in a fold: solve the fold itself from it.
        if fold_from_start(start, tension_reading, design, settings, work, solution, z):
            counters[0].actuator_shots += 1
            shoot_actuator(z[2], z[3], design, settings, work, act_t, scan, True)
            _stiffness, where = least_stiffness(work, settings, z[3], design.material)
            _fill_direct(out, Mode.EMI, z, where, rest, rest_edge, lens_out[0], counters[0].embedded_error, z[3], design)
            out.emi_voltage = z[3]
            out.emi_radius = where
            return True
        warm = False
    if warm:
        rest_reference = RestReference(rest_margins, rest_slopes, rest_determinant)
        solved, condition = warm_attempt(start, predictions, rest_reference, tension_reading, design, settings, work, solution, z)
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
        code = bordered_newton(z, condition, tension_reading, design, settings, work, solution)
        if code == Status.CONVERGED and z[3] > point[3]:
            _scaled_margins(tension_reading, design, scan, prestress, margins)
            margins[condition] = 0.0  # solved to the tolerance
            if not (margins[1 - condition] > 0.0):
                # The other condition is met first: solve it from here.
                condition = 1 - condition
                code = bordered_newton(z, condition, tension_reading, design, settings, work, solution)
                if code == Status.CONVERGED:
                    _scaled_margins(tension_reading, design, scan, prestress, margins)
                    margins[condition] = 0.0
            if code == Status.CONVERGED and z[3] > point[3] and branch_slopes(J, G, slopes):
                if first_failure_checked(
                    condition, z[3] - point[3], point_margins, point_slopes, margins, slopes
                ) and no_instability_passed(J, rest_determinant, scan):
                    solved = True
                    break
        if code == Status.WORK_LIMIT or attempt == MAX_PATH_POINTS:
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
            code = bordered_newton(z_point, Condition.NONE, tension_reading, design, settings, work, path)
            if code == Status.CONVERGED:
                counters[0].actuator_shots += 1
                code = shoot_actuator(z_point[2], phi_next, design, settings, work, point_act, point_scan, True)
            if code == Status.CONVERGED:
                accepted = True
                break
            target = phi_next
        if not accepted:
            return False
        _scaled_margins(tension_reading, design, point_scan, prestress, margins)
        if not (margins[0] > 0.0 and margins[1] > 0.0):
            return False  # a crossing before this point: the ramp brackets it
        code = jacobian(z_point, Condition.NONE, tension_reading, True, design, settings, work, path)
        if code != Status.CONVERGED or not branch_slopes(J, G, slopes):
            return False
        t_next = phi_next * phi_next
        for i in range(3):
            tangent[i] = (z_point[i] - point[i]) / (t_next - t_point)
        lt_slope = (margins[0] - point_margins[0]) / (t_next - t_point)
        field_next = point_scan[0].max_field / phi_next
        field_slope = (field_next - field_factor) / (t_next - t_point)
        field_factor = field_next
        copy_into(point, z_point)
        copy_into(point_margins, margins)
        copy_into(point_slopes, slopes)
    if not solved:
        return False
    radius = margin_radius(condition, tension_reading, design, scan)
    mode = Mode.LT if condition == Condition.LOSS_OF_TENSION else Mode.EB
    _fill_direct(out, mode, z, radius, rest, rest_edge, lens_out[0], counters[0].embedded_error, point[3], design)
    if condition == Condition.LOSS_OF_TENSION:
        out.lt_voltage = z[3]
        out.lt_radius = radius
    else:
        out.eb_voltage = z[3]
        out.eb_radius = radius
    warm_solution.rest_apex_stretch = rest[0]
    warm_solution.rest_pressure = rest[1]
    warm_solution.rest_frame_stretch = rest[2]
    warm_solution.apex_stretch = z[0]
    warm_solution.pressure = z[1]
    warm_solution.frame_stretch = z[2]
    warm_solution.voltage = z[3]
    warm_solution.condition = condition
    warm_solution.predicted_apex_stretch = predictions[condition, 0]
    warm_solution.predicted_pressure = predictions[condition, 1]
    warm_solution.predicted_frame_stretch = predictions[condition, 2]
    warm_solution.predicted_voltage = predictions[condition, 3]
    return True


@jit
def _fill_direct(out, mode, z, radius, rest, rest_edge, lens_radius, embedded_error, end_voltage, design):
    """The record of a failure point the bordered solve found (mode, the state ``z`` there,
    the rest state); the caller fills the mode's own voltage and radius fields."""
    out.status = Status.CONVERGED
    out.mode = mode
    out.voltage = z[3]
    out.radius = radius
    out.rest_apex_stretch = rest[0]
    out.rest_pressure = rest[1]
    out.rest_frame_stretch = rest[2]
    out.rest_rho = apex_radius_of_curvature(rest[0], rest[1], design.material)
    out.rest_lens_radius = rest_edge
    out.apex_stretch = z[0]
    out.pressure = z[1]
    out.frame_stretch = z[2]
    out.rho = apex_radius_of_curvature(z[0], z[1], design.material)
    out.lens_radius = lens_radius
    out.continuation_steps = 0
    out.embedded_error = embedded_error
    out.rest_status = Status.CONVERGED
    out.end_status = Status.CONVERGED
    out.end_voltage = end_voltage
    out.search = Search.DIRECT


@jit
def clear_warm_start(start):
    """No solution (a cold start): condition NONE, NaN numbers."""
    start.rest_apex_stretch = math.nan
    start.rest_pressure = math.nan
    start.rest_frame_stretch = math.nan
    start.apex_stretch = math.nan
    start.pressure = math.nan
    start.frame_stretch = math.nan
    start.voltage = math.nan
    start.condition = Condition.NONE
    start.predicted_apex_stretch = math.nan
    start.predicted_pressure = math.nan
    start.predicted_frame_stretch = math.nan
    start.predicted_voltage = math.nan


@jit
def failure_search(design, tension_reading, both_modes, settings, out):
    """The failure-limited state into the FAILURE_DTYPE record ``out``: the bordered solve
    (:func:`direct_failure`), or the voltage ramp of :func:`delens._core.failure.ramp_search`
    where it fails (and always with ``both_modes``). ``out.search`` says which path solved the
    design; the work counters include a failed direct attempt. A cold solve in a workspace of
    its own: see :func:`failure_search_from` for the warm start from a neighbour."""
    starts = np.empty(2, WARM_START_DTYPE)
    clear_warm_start(starts[0])
    work = make_workspace(settings.actuator_steps)
    failure_search_from(design, tension_reading, both_modes, settings, work, out, starts[0], starts[1])


@jit_separate
def failure_search_from(design, tension_reading, both_modes, settings, work, out, start, solution):
    """:func:`failure_search` in the workspace ``work`` (its counters are reset), started from
    a neighbour's solution ``start`` (a :data:`delens._core.records.WARM_START_DTYPE` record,
    condition NONE: cold; see :func:`direct_failure`). ``solution`` (a record of the same dtype)
    receives this design's solution for the next design, or none (condition NONE, NaN) where
    the bordered solve did not solve it. A fold either path ends in that is the mesh's view of
    the frame's singular end is moved to that end (:func:`delens._core.frame_end.to_frame_end`),
    one whose least ds1/dl1 is inside the actuator to the interior end
    (:func:`delens._core.interior_end.to_interior_end`)."""
    counters = work.counters
    clear_counters(work)
    clear_warm_start(solution)
    if not both_modes:
        clear_failure(out)
        if direct_failure(design, tension_reading, settings, work, out, start, solution):
            out.newton_iterations = counters[0].newton_iterations
            out.lens_shots = counters[0].lens_shots
            out.actuator_shots = counters[0].actuator_shots
            to_frame_end(design, tension_reading, settings, work, out)
            to_interior_end(design, tension_reading, settings, work, out)
            return
    iterations = counters[0].newton_iterations
    lens_shots = counters[0].lens_shots
    actuator_shots = counters[0].actuator_shots
    ramp_search(design, tension_reading, both_modes, settings, work, out)
    out.newton_iterations += iterations
    out.lens_shots += lens_shots
    out.actuator_shots += actuator_shots
    to_frame_end(design, tension_reading, settings, work, out)
    to_interior_end(design, tension_reading, settings, work, out)
