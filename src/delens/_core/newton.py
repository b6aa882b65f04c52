"""Newton shooting on the coupled lens-actuator problem, continuation in voltage, failure roots.

Unknowns ``x = (l0, P, l1(B))``: the apex stretch, the pressure ``p A / (mu H)`` and the radial
stretch at the frame. Scaled residuals (Sec. IV of the paper)::

    F0 = (r_lens(1) - l2_actuator(1)) / (b/B)               continuity of r (eqs 8, 13)
    F1 = (s1 cos(theta)|lens - s1|actuator) / s_p           force balance at R = A (eq 8)
    F2 = (V - v/A^3) / (v/A^3)                               fixed liquid volume

with ``s_p = s1(b/B, b/B)`` the prestress. Everything here is numba, allocation-free in the
Newton loop; the Python front ends live in :mod:`delens.solver`.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core import line_search
from delens._core.codes import Status
from delens._core.material import jit, jit_separate, locking_status, material_actuator_stresses, membrane_stresses
from delens._core.records import COUNTERS_DTYPE, Workspace
from delens._core.rk45 import MAX_STATE, STAGES
from delens._core.shots import actuator_shot, lens_shot

#: Newton iterations one kernel call may spend in all (every solve of a continuation counts):
#: past it every solve ends at once with ``Status.WORK_LIMIT``. The committed tables need <= 40.
NEWTON_BUDGET = 20_000
#: The same budget in integrator steps, for fine meshes: an iteration costs about three lens
#: and two actuator shots, and a call may spend this many steps (the iteration budget at 4x,
#: 80/512 steps), so :func:`iteration_budget` is NEWTON_BUDGET up to 4x, 5 500 iterations at
#: 8x and 1 400 at 16x. Without it a search that fails on a 16x mesh ran 30-40 s (census).
STEP_BUDGET = 25_000_000


@jit
def iteration_budget(settings):
    """The Newton iterations a kernel call may spend at these ``settings``' mesh and step budget
    (``settings.step_budget``: :data:`STEP_BUDGET` unless the refinement asks less)."""
    per_iteration = 3 * settings.steps + 2 * settings.actuator_steps
    return min(NEWTON_BUDGET, settings.step_budget // per_iteration)


@jit
def make_counters():
    """Zeroed work counters: a one-record array of :data:`delens._core.records.COUNTERS_DTYPE`.

    Scratch records are kept as one-record arrays and read as ``counters[0].field`` where used:
    a numba record taken from an array does not keep the array alive.
    """
    return np.zeros(1, COUNTERS_DTYPE)


@jit
def clear_counters(work):
    """Zero the work counters of ``work`` (the start of a search with its own budget)."""
    counters = work.counters
    counters[0].newton_iterations = 0
    counters[0].lens_shots = 0
    counters[0].actuator_shots = 0
    counters[0].determinant = 0.0
    counters[0].jacobians = 0
    counters[0].jacobian_lens_shots = 0
    counters[0].jacobian_actuator_shots = 0
    counters[0].embedded_error = 0.0


@jit
def make_workspace(actuator_steps):
    """The workspace of one solve (:class:`delens._core.records.Workspace`), counters zeroed."""
    return Workspace(
        np.zeros((STAGES, MAX_STATE)),
        np.zeros(MAX_STATE),
        np.zeros(MAX_STATE),
        np.zeros(MAX_STATE),
        np.zeros(MAX_STATE),
        np.zeros(MAX_STATE),
        np.zeros((actuator_steps + 1, MAX_STATE + 1)),
        np.zeros((0, MAX_STATE + 1)),
        make_counters(),
    )


@jit
def lens_part(apex_stretch, pressure, design, settings, work):
    """Shoot the lens: ``(status, r(1), s1 cos(theta) at R = 1, V, error estimate)``."""
    y = work.y
    code, error = lens_shot(
        apex_stretch, pressure, design.material, settings.steps, settings.grading, work.k, work.y_stage, y, work.no_nodes
    )
    if code != Status.CONVERGED:
        return code, math.nan, math.nan, math.nan, math.nan
    l1 = y[0]
    l2 = y[1]
    if not (l1 > 0.0 and l2 > 0.0):
        return Status.NON_FINITE, math.nan, math.nan, math.nan, math.nan
    s1, _s2, _a, _b, _c, q = membrane_stresses(l1, l2, design.material)
    if not (q > 0.0):
        return (locking_status(design.material) if q > -math.inf else Status.NON_FINITE), math.nan, math.nan, math.nan, math.nan
    return Status.CONVERGED, l2, s1 * math.cos(y[2]), y[4], error


@jit
def actuator_part(frame_stretch, voltage, design, settings, work, nodes):
    """Shoot the actuator (recording into ``nodes`` if it has rows):
    ``(status, l2(1), s1(1), error estimate)``."""
    y = work.y
    code, error = actuator_shot(
        frame_stretch,
        design.prestretch,
        design.size,
        voltage,
        design.material,
        settings.actuator_steps,
        work.k,
        work.y_stage,
        y,
        nodes,
    )
    if code != Status.CONVERGED:
        return code, math.nan, math.nan, math.nan
    s1, _s2, _a, _b, _c, q = material_actuator_stresses(y[0], y[1], voltage, design.material)
    if not (q > 0.0):
        return (locking_status(design.material) if q > -math.inf else Status.NON_FINITE), math.nan, math.nan, math.nan
    return Status.CONVERGED, y[1], s1, error


#: The forward-difference step of the shooting Jacobians, relative (plus 1e-12 absolute).
DIFFERENCE_STEP = 1e-7


@jit
def lens_columns(apex_stretch, pressure, lens_radius, lens_force, volume, prestress, design, settings, work, jacobian, counted):
    """Columns 0 and 1 (``l0``, ``P``) of the shooting Jacobian's rows 0-2 (radius, force,
    volume residuals, scaled as :func:`_residual` scales them) by forward differences about the
    lens shot ``(lens_radius, lens_force, volume)`` at ``(apex_stretch, pressure)``: two lens
    shots, and, ``counted``, two ``jacobian_lens_shots`` (the columns of the solves that count
    their ``jacobians``: the fixed-voltage and bordered Newton). Returns the status of a failed
    shot, else ``CONVERGED``."""
    counters = work.counters
    for column in range(2):
        delta = DIFFERENCE_STEP * abs(apex_stretch if column == 0 else pressure) + 1e-12
        l0 = apex_stretch + (delta if column == 0 else 0.0)
        p = pressure + (delta if column == 1 else 0.0)
        code, radius_trial, force_trial, volume_trial, _e = lens_part(l0, p, design, settings, work)
        counters[0].lens_shots += 1
        if counted:
            counters[0].jacobian_lens_shots += 1
        if code != Status.CONVERGED:
            return code
        jacobian[0, column] = (radius_trial - lens_radius) / (design.prestretch * delta)
        jacobian[1, column] = (force_trial - lens_force) / (prestress * delta)
        jacobian[2, column] = (volume_trial - volume) / (design.cap_volume * delta)
    return Status.CONVERGED


@jit
def _residual(lens_radius, lens_force, volume, actuator_radius, actuator_force, design, prestress, residual):
    residual[0] = (lens_radius - actuator_radius) / design.prestretch
    residual[1] = (lens_force - actuator_force) / prestress
    residual[2] = (volume - design.cap_volume) / design.cap_volume
    return max(abs(residual[0]), abs(residual[1]), abs(residual[2]))


@jit
def _solve3(J, b, x):
    """Solve the 3x3 system ``J x = b`` by Gaussian elimination with partial pivoting."""
    M = np.empty((3, 4))
    for i in range(3):
        for j in range(3):
            M[i, j] = J[i, j]
        M[i, 3] = b[i]
    for col in range(3):
        pivot = col
        for row in range(col + 1, 3):
            if abs(M[row, col]) > abs(M[pivot, col]):
                pivot = row
        if M[pivot, col] == 0.0:
            return False
        if pivot != col:
            for j in range(4):
                M[col, j], M[pivot, j] = M[pivot, j], M[col, j]
        for row in range(col + 1, 3):
            f = M[row, col] / M[col, col]
            for j in range(col, 4):
                M[row, j] -= f * M[col, j]
    for i in range(2, -1, -1):
        acc = M[i, 3]
        for j in range(i + 1, 3):
            acc -= M[i, j] * x[j]
        x[i] = acc / M[i, i]
    return True


@jit
def det3(J):
    return (
        J[0, 0] * (J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1])
        - J[0, 1] * (J[1, 0] * J[2, 2] - J[1, 2] * J[2, 0])
        + J[0, 2] * (J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0])
    )


@jit_separate
def newton(x, voltage, design, settings, work):
    """Damped Newton on ``F(x) = 0`` at fixed voltage, starting from and updating ``x``.

    The Jacobian is by forward differences (two extra lens shots, one extra actuator shot);
    the step is halved until the residual norm decreases (:mod:`delens._core.line_search`).
    ``work.counters`` accumulates the iterations and shots and receives the determinant of the
    last Jacobian and the error estimate at convergence.
    Returns a status code; ``WORK_LIMIT`` once the call's :func:`iteration_budget` is spent.
    """
    counters = work.counters
    budget = iteration_budget(settings)
    if counters[0].newton_iterations >= budget:
        return Status.WORK_LIMIT
    tolerance = settings.tolerance
    max_iterations = settings.max_iterations
    prestretch = design.prestretch
    prestress = membrane_stresses(prestretch, prestretch, design.material)[0]
    residual = np.empty(3)
    trial = np.empty(3)
    jacobian = np.empty((3, 3))
    step = np.empty(3)
    x_trial = np.empty(3)
    no_nodes = work.no_nodes

    code, lens_radius, lens_force, volume, lens_error = lens_part(x[0], x[1], design, settings, work)
    counters[0].lens_shots += 1
    if code != Status.CONVERGED:
        return code
    code, actuator_radius, actuator_force, actuator_error = actuator_part(x[2], voltage, design, settings, work, no_nodes)
    counters[0].actuator_shots += 1
    if code != Status.CONVERGED:
        return code
    norm = _residual(lens_radius, lens_force, volume, actuator_radius, actuator_force, design, prestress, residual)
    for iteration in range(max_iterations + 1):
        if norm <= tolerance:
            counters[0].embedded_error = lens_error + actuator_error
            return Status.CONVERGED
        if iteration == max_iterations:
            break
        if counters[0].newton_iterations >= budget:
            return Status.WORK_LIMIT
        counters[0].newton_iterations += 1
        counters[0].jacobians += 1
        # Forward-difference Jacobian; the lens depends on (l0, P), the actuator on l1(B) only.
        code = lens_columns(x[0], x[1], lens_radius, lens_force, volume, prestress, design, settings, work, jacobian, True)
        if code != Status.CONVERGED:
            return code
        delta = DIFFERENCE_STEP * abs(x[2]) + 1e-12
        code, radius_trial, force_trial, _e = actuator_part(x[2] + delta, voltage, design, settings, work, no_nodes)
        counters[0].actuator_shots += 1
        counters[0].jacobian_actuator_shots += 1
        if code != Status.CONVERGED:
            return code
        jacobian[0, 2] = -(radius_trial - actuator_radius) / (prestretch * delta)
        jacobian[1, 2] = -(force_trial - actuator_force) / (prestress * delta)
        jacobian[2, 2] = 0.0
        counters[0].determinant = det3(jacobian)
        for i in range(3):
            trial[i] = -residual[i]
        if not _solve3(jacobian, trial, step):
            return Status.NO_CONVERGENCE
        # Backtracking line search on the max-norm of the residual (delens._core.line_search).
        new_norm = norm
        lens_trial = (math.nan, math.nan, math.nan, math.nan)
        actuator_trial = (math.nan, math.nan, math.nan)
        search = line_search.start(line_search.MAX_TRIALS)
        while line_search.propose(search, x, step, 3, x_trial):
            code, r_l, f_l, v_l, e_l = lens_part(x_trial[0], x_trial[1], design, settings, work)
            counters[0].lens_shots += 1
            if code == Status.CONVERGED:
                code, r_a, f_a, e_a = actuator_part(x_trial[2], voltage, design, settings, work, no_nodes)
                counters[0].actuator_shots += 1
                if code == Status.CONVERGED:
                    lens_trial = (r_l, f_l, v_l, e_l)
                    actuator_trial = (r_a, f_a, e_a)
                    new_norm = _residual(r_l, f_l, v_l, r_a, f_a, design, prestress, trial)
            if line_search.judge(search, code, new_norm, norm, tolerance, 1.0):
                break
        stepped, converged, code = line_search.conclude(search, x, x_trial, step, 3, new_norm, norm, tolerance)
        if stepped:
            for i in range(3):
                residual[i] = trial[i]
            lens_radius, lens_force, volume, lens_error = lens_trial
            actuator_radius, actuator_force, actuator_error = actuator_trial
            norm = new_norm
        if converged:
            # At the roundoff floor of the shots: the step no longer changes x (near a singular
            # Jacobian the residual's floor can lie above ``tolerance``; census design 476:
            # 8.6e-12 at ds1/dl1 ~ 1e-4).
            counters[0].embedded_error = lens_error + actuator_error
            return Status.CONVERGED
        if not stepped:
            return code
    return Status.NO_CONVERGENCE
