"""The bordered Newton system shared by the failure solve and the branch following.

Unknowns ``z = (l0, P, l1(B), phi)``: the three shooting residuals of
:mod:`delens._core.newton` (continuity of r, force balance at R = A, the volume) bordered by a
fourth equation, one of

* the failure condition of one mode at its location (:mod:`delens._core.direct`)::

      F3 = margin / scale     LT: min hoop stress s2 (or s2 at the frame), scale = prestress
                              EB: breakdown - max true field phi l1 l2, scale = breakdown

* a linear equation ``w . z = c`` (:attr:`Condition.LINEAR`): a fixed coordinate along a chord or the
  pseudo-arclength condition of :mod:`delens._core.branch`;
* none (``condition = Condition.NONE``): the shooting residuals at the fixed voltage ``z[3]``.

The margin depends on the actuator only, i.e. on ``(l1(B), phi)``; the lens residuals do not
depend on ``phi``. The 4x4 Jacobian is by forward differences: two lens shots (l0, P) and two
actuator shots (l1(B), phi), each actuator shot scanned for both margins. The minimum over R
enters its derivative at its fixed location (envelope theorem), so a refined minimum
(:func:`delens._core.shots.scan_actuator`) differentiates like a smooth function. Near the
solution Newton reuses its last Jacobian (chord steps) while each step gains ``CHORD_GAIN``.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core import line_search
from delens._core.arrays import copy_into
from delens._core.codes import Condition, Status, Tension
from delens._core.continuation import make_scan, scan_recorded
from delens._core.material import jit, jit_separate, membrane_stresses
from delens._core.newton import DIFFERENCE_STEP, actuator_part, iteration_budget, lens_columns, lens_part
from delens._core.records import BorderedSolution

#: Below this residual norm Newton reuses its last Jacobian while each step gains CHORD_GAIN.
CHORD_NORM = 1e-5
CHORD_GAIN = 1e-2
#: The LT margin where loss of tension is ignored (``Tension.IGNORED``): positive, constant, finite
#: (its slopes are 0, so no crossing is predicted or found).
IGNORED_MARGIN = 1e100


@jit
def margin(condition, tension_reading, design, scan):
    """Safety margin of a condition, positive while safe: LT (0) hoop stress, EB (1) field gap."""
    if condition == Condition.LOSS_OF_TENSION:
        if tension_reading == Tension.OUTER_EDGE:
            return scan[0].frame_hoop_stress
        if tension_reading == Tension.IGNORED:
            return IGNORED_MARGIN
        return scan[0].min_hoop_stress
    return design.breakdown_field - scan[0].max_field


@jit
def margin_radius(condition, tension_reading, design, scan):
    """Where the margin of the condition is smallest (R/A)."""
    if condition == Condition.LOSS_OF_TENSION:
        if tension_reading == Tension.OUTER_EDGE:
            return design.size
        if tension_reading == Tension.IGNORED:
            return math.nan
        return scan[0].min_hoop_stress_radius
    return scan[0].max_field_radius


@jit
def margin_scale(condition, design):
    """The scale of a margin: the prestress (LT) or the breakdown field (EB)."""
    if condition == Condition.LOSS_OF_TENSION:
        prestretch = design.prestretch
        return membrane_stresses(prestretch, prestretch, design.material)[0]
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
    if code != Status.CONVERGED:
        return code
    act_out[0] = radius
    act_out[1] = force
    act_out[2] = error
    if scanned:
        scan_recorded(voltage, design, settings, work, scan)
    return Status.CONVERGED


@jit
def shoot_lens(apex_stretch, pressure, design, settings, work, lens_out):
    """Shoot the lens into ``lens_out = (r(1), s1 cos(theta)(1), V, error)``."""
    code, radius, force, volume, error = lens_part(apex_stretch, pressure, design, settings, work)
    if code != Status.CONVERGED:
        return code
    lens_out[0] = radius
    lens_out[1] = force
    lens_out[2] = volume
    lens_out[3] = error
    return Status.CONVERGED


@jit
def residual(condition, tension_reading, design, lens_out, act_out, scan, prestress, scale, r):
    r[0] = (lens_out[0] - act_out[0]) / design.prestretch
    r[1] = (lens_out[1] - act_out[1]) / prestress
    r[2] = (lens_out[2] - design.cap_volume) / design.cap_volume
    norm = max(abs(r[0]), abs(r[1]), abs(r[2]))
    if condition == Condition.LOSS_OF_TENSION or condition == Condition.ELECTRICAL_BREAKDOWN:
        r[3] = margin(condition, tension_reading, design, scan) / scale
        norm = max(norm, abs(r[3]))
    return norm


@jit
def solve_small(n, J, b, x):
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
def make_solution():
    """A :class:`delens._core.records.BorderedSolution`: zero Jacobian and partials, shots and
    scan to be filled."""
    return BorderedSolution(np.zeros((4, 4)), np.zeros((2, 2)), np.empty(4), np.empty(3), make_scan())


@jit_separate
def jacobian(z, condition, tension_reading, bordered, design, settings, work, solution):
    """Forward-difference Jacobian at ``z`` into ``solution.jacobian``, from the shots at ``z``
    in ``solution`` (lens, actuator, scan).

    The lens columns (l0, P) always; with ``bordered`` also the actuator columns (l1(B), phi)
    from scanned shots, the margin row of ``condition`` (if >= 0) and the partials of both
    scaled margins over ``(l1(B), phi)`` into ``solution.partials`` (2x2); else only the l1(B)
    column (unscanned), as the 3x3 shooting Jacobian at fixed voltage. Returns a status code.
    """
    counters = work.counters
    J = solution.jacobian
    G = solution.partials
    lens_out = solution.lens
    act_out = solution.actuator
    scan = solution.scan
    prestretch = design.prestretch
    prestress = margin_scale(Condition.LOSS_OF_TENSION, design)
    breakdown = design.breakdown_field
    act_trial = np.empty(3)
    scan_trial = make_scan()
    counters[0].jacobians += 1
    code = lens_columns(z[0], z[1], lens_out[0], lens_out[1], lens_out[2], prestress, design, settings, work, J, True)
    if code != Status.CONVERGED:
        return code
    J[3, 0] = 0.0
    J[3, 1] = 0.0
    base0 = margin(0, tension_reading, design, scan) / prestress
    base1 = margin(1, tension_reading, design, scan) / breakdown
    for column in range(2, 4 if bordered else 3):
        delta = DIFFERENCE_STEP * abs(z[column]) + 1e-12
        frame = z[2] + (delta if column == 2 else 0.0)
        voltage = z[3] + (delta if column == 3 else 0.0)
        code = shoot_actuator(frame, voltage, design, settings, work, act_trial, scan_trial, bordered)
        counters[0].actuator_shots += 1
        counters[0].jacobian_actuator_shots += 1
        if code != Status.CONVERGED:
            return code
        J[0, column] = -(act_trial[0] - act_out[0]) / (prestretch * delta)
        J[1, column] = -(act_trial[1] - act_out[1]) / (prestress * delta)
        J[2, column] = 0.0
        if bordered:
            G[0, column - 2] = (margin(0, tension_reading, design, scan_trial) / prestress - base0) / delta
            G[1, column - 2] = (margin(1, tension_reading, design, scan_trial) / breakdown - base1) / delta
            if condition == Condition.LOSS_OF_TENSION or condition == Condition.ELECTRICAL_BREAKDOWN:
                J[3, column] = G[condition, column - 2]
    return Status.CONVERGED


@jit
def bordered_newton(z, condition, tension_reading, design, settings, work, solution):
    """Damped Newton on the shooting residuals (``condition = Condition.NONE``: at the fixed voltage
    ``z[3]``) or on them bordered by the failure condition of ``condition`` (0 LT, 1 EB; then
    ``z[3]`` is an unknown too): :func:`newton_bordered` without a linear row."""
    return newton_bordered(z, condition, np.zeros(4), 0.0, tension_reading, design, settings, work, solution)


@jit
def linear_newton(z, w, c, tension_reading, design, settings, work, solution):
    """Damped Newton on the shooting residuals bordered by the linear equation ``w . z = c``
    (:func:`newton_bordered` with ``condition = Condition.LINEAR``)."""
    return newton_bordered(z, Condition.LINEAR, w, c, tension_reading, design, settings, work, solution)


@jit
def _linear_row(condition, w, c, z, r, norm):
    if condition != Condition.LINEAR:
        return norm
    r[3] = w[0] * z[0] + w[1] * z[1] + w[2] * z[2] + w[3] * z[3] - c
    return max(norm, abs(r[3]))


@jit_separate
def newton_bordered(z, condition, w, c, tension_reading, design, settings, work, solution):
    """Damped Newton on the bordered system of the module docstring: ``condition`` NONE (-1,
    the fixed voltage ``z[3]``), 0 LT, 1 EB (the margin row) or :attr:`Condition.LINEAR` (``w . z = c``).

    ``solution`` (:class:`delens._core.records.BorderedSolution`) ends with the Jacobian and
    margin partials of the last computed Jacobian (the phi column and the partials only when
    ``condition >= 0``) and the shots at the solution (the scan only when bordered).
    ``work.counters`` accumulates the work and gets the error estimate at convergence. Returns
    a status code.
    """
    counters = work.counters
    J = solution.jacobian
    lens_out = solution.lens
    act_out = solution.actuator
    scan = solution.scan
    bordered = condition >= 0
    n = 4 if bordered else 3
    tolerance = settings.tolerance
    prestress = margin_scale(Condition.LOSS_OF_TENSION, design)
    scale = (
        margin_scale(condition, design)
        if condition == Condition.LOSS_OF_TENSION or condition == Condition.ELECTRICAL_BREAKDOWN
        else 1.0
    )
    lens_trial = np.empty(4)
    act_trial = np.empty(3)
    scan_trial = make_scan()
    r = np.empty(4)
    r_trial = np.empty(4)
    rhs = np.empty(4)
    step = np.empty(4)
    z_trial = np.empty(4)
    budget = iteration_budget(settings)
    if counters[0].newton_iterations >= budget:
        return Status.WORK_LIMIT
    code = shoot_lens(z[0], z[1], design, settings, work, lens_out)
    counters[0].lens_shots += 1
    if code != Status.CONVERGED:
        return code
    code = shoot_actuator(z[2], z[3], design, settings, work, act_out, scan, bordered)
    counters[0].actuator_shots += 1
    if code != Status.CONVERGED:
        return code
    norm = residual(condition, tension_reading, design, lens_out, act_out, scan, prestress, scale, r)
    norm = _linear_row(condition, w, c, z, r, norm)
    converged = False
    have_jacobian = False
    for iteration in range(settings.max_iterations + 1):
        if norm <= tolerance:
            converged = True
            break
        if iteration == settings.max_iterations:
            break
        if counters[0].newton_iterations >= budget:
            return Status.WORK_LIMIT
        counters[0].newton_iterations += 1
        chord = have_jacobian and norm <= CHORD_NORM
        if not chord:
            code = jacobian(z, condition, tension_reading, bordered, design, settings, work, solution)
            if code != Status.CONVERGED:
                return code
            if condition == Condition.LINEAR:
                for j in range(4):
                    J[3, j] = w[j]
            have_jacobian = True
        for i in range(n):
            rhs[i] = -r[i]
        if not solve_small(n, J, rhs, step):
            return Status.NO_CONVERGENCE
        # Backtracking line search on the max-norm of the residual (one trial for a chord step).
        new_norm = math.inf
        search = line_search.start(1 if chord else line_search.MAX_TRIALS)
        while line_search.propose(search, z, step, n, z_trial):
            code = shoot_lens(z_trial[0], z_trial[1], design, settings, work, lens_trial)
            counters[0].lens_shots += 1
            if code == Status.CONVERGED:
                code = shoot_actuator(z_trial[2], z_trial[3], design, settings, work, act_trial, scan_trial, bordered)
                counters[0].actuator_shots += 1
            if code == Status.CONVERGED:
                new_norm = residual(
                    condition, tension_reading, design, lens_trial, act_trial, scan_trial, prestress, scale, r_trial
                )
                new_norm = _linear_row(condition, w, c, z_trial, r_trial, new_norm)
            if line_search.judge(search, code, new_norm, norm, tolerance, CHORD_GAIN if chord else 1.0):
                break
        if chord and not search[0].accepted:
            have_jacobian = False  # recompute the Jacobian at the same point
            continue
        stepped, converged, code = line_search.conclude(search, z, z_trial, step, n, new_norm, norm, tolerance)
        if stepped:
            for i in range(n):
                r[i] = r_trial[i]
            copy_into(lens_out, lens_trial)
            copy_into(act_out, act_trial)
            if bordered:
                copy_scan(scan_trial, scan)
            norm = new_norm
        if converged:
            break  # at the roundoff floor (see delens._core.line_search)
        if not stepped:
            return code
    if not converged:
        return Status.NO_CONVERGENCE
    counters[0].embedded_error = lens_out[3] + act_out[2]
    return Status.CONVERGED
