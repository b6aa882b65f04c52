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

from delens._core import status
from delens._core.material import actuator_stresses, gent_stresses, jit
from delens._core.rk45 import MAX_STATE, STAGES
from delens._core.shots import actuator_shot, lens_shot

# Layout of the design vector handed to the kernels.
D_PRESTRETCH, D_CAP_VOLUME, D_SIZE, D_INVERSE_JLIM, D_BREAKDOWN = 0, 1, 2, 3, 4
DESIGN_FIELDS = 5

# Layout of the scan vector (see delens._core.shots.scan_actuator).
SCAN_MIN_HOOP, SCAN_MIN_HOOP_RADIUS, SCAN_FRAME_HOOP = 0, 1, 2
SCAN_MAX_FIELD, SCAN_MAX_FIELD_RADIUS, SCAN_FRAME_FIELD = 3, 4, 5
SCAN_MIN_STIFFNESS, SCAN_MAX_GENT_RATIO = 6, 7
SCAN_FIELDS = 8

# Tension-loss readings.
TENSION_ANYWHERE = 0
TENSION_OUTER_EDGE = 1


@jit
def make_workspace(actuator_steps):
    """Scratch arrays: stages k, four state vectors, actuator nodes, Newton 3x3 buffers."""
    k = np.zeros((STAGES, MAX_STATE))
    vectors = np.zeros((4, MAX_STATE))  # y_stage, y, y_start, y_try ... and dy below
    dy = np.zeros(MAX_STATE)
    nodes = np.zeros((actuator_steps + 1, MAX_STATE + 1))
    no_nodes = np.zeros((0, MAX_STATE + 1))
    return k, vectors, dy, nodes, no_nodes


@jit
def lens_part(apex_stretch, pressure, design, steps, grading, k, vectors, no_nodes, out):
    """Shoot the lens; ``out = (r(1), s1 cos(theta) at R = 1, V, error estimate)``."""
    y = vectors[1]
    code, error = lens_shot(apex_stretch, pressure, design[D_INVERSE_JLIM], steps, grading, k, vectors[0], y, no_nodes)
    if code != status.CONVERGED:
        return code
    l1 = y[0]
    l2 = y[1]
    if not (l1 > 0.0 and l2 > 0.0):
        return status.NON_FINITE
    s1, _s2, _a, _b, _c, q = gent_stresses(l1, l2, design[D_INVERSE_JLIM])
    if not (q > 0.0):
        return status.GENT_LIMIT
    out[0] = l2
    out[1] = s1 * math.cos(y[2])
    out[2] = y[4]
    out[3] = error
    return status.CONVERGED


@jit
def actuator_part(frame_stretch, voltage, design, steps, k, vectors, nodes, out):
    """Shoot the actuator; ``out = (l2(1), s1(1), error estimate)``."""
    y = vectors[1]
    code, error = actuator_shot(
        frame_stretch, design[D_PRESTRETCH], design[D_SIZE], voltage, design[D_INVERSE_JLIM], steps, k, vectors[0], y, nodes
    )
    if code != status.CONVERGED:
        return code
    s1, _s2, _a, _b, _c, q = actuator_stresses(y[0], y[1], voltage, design[D_INVERSE_JLIM])
    if not (q > 0.0):
        return status.GENT_LIMIT
    out[0] = y[1]
    out[1] = s1
    out[2] = error
    return status.CONVERGED


@jit
def _residual(lens_out, act_out, design, prestress, residual):
    residual[0] = (lens_out[0] - act_out[0]) / design[D_PRESTRETCH]
    residual[1] = (lens_out[1] - act_out[1]) / prestress
    residual[2] = (lens_out[2] - design[D_CAP_VOLUME]) / design[D_CAP_VOLUME]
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
def _det3(J):
    return (
        J[0, 0] * (J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1])
        - J[0, 1] * (J[1, 0] * J[2, 2] - J[1, 2] * J[2, 0])
        + J[0, 2] * (J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0])
    )


@jit
def newton(x, voltage, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats):
    """Damped Newton on ``F(x) = 0`` at fixed voltage, starting from and updating ``x``.

    The Jacobian is by forward differences (two extra lens shots, one extra actuator shot);
    the step is halved until the residual norm decreases. ``stats`` accumulates
    ``[iterations, lens shots, actuator shots, determinant of the last Jacobian, error estimate]``.
    Returns a status code.
    """
    k, vectors, dy, nodes, no_nodes = work
    prestretch = design[D_PRESTRETCH]
    prestress = gent_stresses(prestretch, prestretch, design[D_INVERSE_JLIM])[0]
    lens_out = np.empty(4)
    act_out = np.empty(3)
    lens_trial = np.empty(4)
    act_trial = np.empty(3)
    residual = np.empty(3)
    trial = np.empty(3)
    jacobian = np.empty((3, 3))
    step = np.empty(3)
    x_trial = np.empty(3)
    no_nodes_act = nodes[:0]

    code = lens_part(x[0], x[1], design, steps, grading, k, vectors, no_nodes, lens_out)
    stats[1] += 1
    if code != status.CONVERGED:
        return code
    code = actuator_part(x[2], voltage, design, actuator_steps, k, vectors, no_nodes_act, act_out)
    stats[2] += 1
    if code != status.CONVERGED:
        return code
    norm = _residual(lens_out, act_out, design, prestress, residual)
    for iteration in range(max_iterations + 1):
        if norm <= tolerance:
            stats[4] = lens_out[3] + act_out[2]
            return status.CONVERGED
        if iteration == max_iterations:
            break
        stats[0] += 1
        # Forward-difference Jacobian; the lens depends on (l0, P), the actuator on l1(B) only.
        for column in range(3):
            delta = 1e-7 * abs(x[column]) + 1e-12
            if column < 2:
                l0 = x[0] + (delta if column == 0 else 0.0)
                pressure = x[1] + (delta if column == 1 else 0.0)
                code = lens_part(l0, pressure, design, steps, grading, k, vectors, no_nodes, lens_trial)
                stats[1] += 1
                if code != status.CONVERGED:
                    return code
                jacobian[0, column] = (lens_trial[0] - lens_out[0]) / (prestretch * delta)
                jacobian[1, column] = (lens_trial[1] - lens_out[1]) / (prestress * delta)
                jacobian[2, column] = (lens_trial[2] - lens_out[2]) / (design[D_CAP_VOLUME] * delta)
            else:
                code = actuator_part(x[2] + delta, voltage, design, actuator_steps, k, vectors, no_nodes_act, act_trial)
                stats[2] += 1
                if code != status.CONVERGED:
                    return code
                jacobian[0, 2] = -(act_trial[0] - act_out[0]) / (prestretch * delta)
                jacobian[1, 2] = -(act_trial[1] - act_out[1]) / (prestress * delta)
                jacobian[2, 2] = 0.0
        stats[3] = _det3(jacobian)
        for i in range(3):
            trial[i] = -residual[i]
        if not _solve3(jacobian, trial, step):
            return status.NO_CONVERGENCE
        # Backtracking line search on the max-norm of the residual.
        t = 1.0
        accepted = False
        last_code = status.NO_CONVERGENCE
        for _ in range(12):
            for i in range(3):
                x_trial[i] = x[i] + t * step[i]
            if x_trial[0] > 0.0 and x_trial[1] > 0.0 and x_trial[2] > 0.0:
                code = lens_part(x_trial[0], x_trial[1], design, steps, grading, k, vectors, no_nodes, lens_trial)
                stats[1] += 1
                if code == status.CONVERGED:
                    code = actuator_part(x_trial[2], voltage, design, actuator_steps, k, vectors, no_nodes_act, act_trial)
                    stats[2] += 1
                if code == status.CONVERGED:
                    new_norm = _residual(lens_trial, act_trial, design, prestress, trial)
                    if new_norm < norm or new_norm <= tolerance:
                        accepted = True
                        break
                else:
                    last_code = code  # only a failed shot names the reason; else NO_CONVERGENCE
            t *= 0.5
        if not accepted:
            return last_code
        small_step = True
        for i in range(3):
            if abs(t * step[i]) > 1e-14 * abs(x[i]):
                small_step = False
            x[i] = x_trial[i]
            residual[i] = trial[i]
        for i in range(4):
            lens_out[i] = lens_trial[i]
        for i in range(3):
            act_out[i] = act_trial[i]
        norm = new_norm
        if small_step and norm <= 1e3 * tolerance:
            # At the roundoff floor of the shots: the step no longer changes x.
            stats[4] = lens_out[3] + act_out[2]
            return status.CONVERGED
    return status.NO_CONVERGENCE
