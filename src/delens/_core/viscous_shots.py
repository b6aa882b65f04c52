"""The lens and the actuator with viscoelastic membranes: shots, Newton, time steps (numba).

Every Dormand-Prince stage of the fixed mesh is a fixed material point R, so the internal
variables of the Maxwell branches (:mod:`delens._core.viscous`) live at the stage points of
both membranes: ``(step, stage)`` rows of per-membrane arrays, stage 0 of a step being the
step's start (the same point as stage 6 of the step before). At a time step the history state
``B`` and its R-derivative ``B_R`` are fixed at every point; the ODEs are eqs (17)-(20) with the
stresses ``s(l1, l2; B)`` and, in the force balance, the extra ``ds1/dR`` of a material that
varies along R::

    ds1/dR = s11 dl1/dR + s12 dl2/dR + (ds1/dB) . B_R

Once Newton has solved the shooting problem, the shots are repeated recording the stretches
and their R-derivatives at every stage point from the integrator's own continuous extension
(Dormand-Prince's 4th-order dense output of the step), and the internal variables are
completed (:func:`delens._core.viscous.complete_state`, and the same for their R-derivatives).

The equilibrium network is the design's material record (``design.material``, any model of
:func:`delens._core.material.membrane_stresses`, the elastic solver's one dispatch point).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from delens._core.codes import Status, System, Tension
from delens._core.material import jit, membrane_stresses
from delens._core.newton import _residual, _solve3
from delens._core.rk45 import MAX_STATE, NODES_C, STAGES, TABLEAU_A, WEIGHTS_ERROR
from delens._core.shots import lens_mesh
from delens._core.viscous import branch_stresses, relaxation_weights

#: Dormand-Prince's continuous extension (Shampine; the coefficients scipy's RK45 uses):
#: ``y(R + theta h) = y + h sum_j k_j sum_m DENSE[j, m] theta^(m+1)``; at theta = 1 it is the
#: 5th-order solution, elsewhere 4th order.
DENSE = np.array(
    [
        [1.0, -2.8535800653862835, 3.0717434641059005, -1.1270175653862835],
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 4.023133379230305, -6.249321565289, 2.675424484351598],
        [0.0, -3.7324019615885042, 10.068970589843675, -5.685526961588504],
        [0.0, 2.5548038301849423, -6.399112377351017, 3.5219323679207912],
        [0.0, -1.3744241142186024, 3.272657752246729, -1.7672812570757455],
        [0.0, 1.3824689317781436, -3.764937863556287, 2.382468931778144],
    ]
)

#: The continuous extension's weights at the stages' nodes: ``y(R + c_i h) = y + h sum_j
#: DENSE_AT_STAGES[i, j] k_j``.
DENSE_AT_STAGES = np.array([[c * (row[0] + c * (row[1] + c * (row[2] + c * row[3]))) for row in DENSE] for c in NODES_C])

#: The internal variables of one membrane at its stage points (``points = RK steps x STAGES``
#: rows): the state ``a`` and its R-derivative after the last solved time, the history ``B``
#: and ``B_R`` of the time step being solved (``(points, branches, 3)`` each), and the stretches
#: ``(l1, l2, dl1/dR, dl2/dR)`` at the last solved time (``(points, 4)``).
Membrane = namedtuple("Membrane", ("state", "slope", "history", "history_slope", "stretch"))

#: The first failure of a history: ``status`` LOSS_OF_TENSION, ELECTRICAL_BREAKDOWN,
#: ELECTROMECHANICAL_INSTABILITY (the quasi-static branch ends: no state past ``time``),
#: NO_FAILURE, or the numerical reason the history stopped; where (R/A) and when, located
#: within the time step by bisection (``time`` to ``1e-9`` of the step); ``index`` is the
#: first time node at or past it.
FAILURE_DTYPE = np.dtype(
    [
        ("status", np.int64),
        ("time", np.float64),
        ("voltage", np.float64),
        ("radius", np.float64),
        ("rho", np.float64),
        ("lens_radius", np.float64),
        ("index", np.int64),
    ]
)

#: One time node of a creep history (the kernel's output record).
CREEP_DTYPE = np.dtype(
    [
        ("status", np.int64),
        ("time", np.float64),
        ("voltage", np.float64),
        ("apex_stretch", np.float64),
        ("pressure", np.float64),
        ("frame_stretch", np.float64),
        ("rho", np.float64),
        ("lens_radius", np.float64),
        ("apex_height", np.float64),
        ("min_hoop_stress", np.float64),
        ("min_hoop_stress_radius", np.float64),
        ("max_field", np.float64),
        ("max_field_radius", np.float64),
        ("frame_hoop_stress", np.float64),
        ("min_stiffness", np.float64),
        ("newton_iterations", np.int64),
        ("lens_shots", np.int64),
        ("embedded_error", np.float64),
    ]
)


@jit
def lens_rk_steps(steps):
    """Dormand-Prince steps of a lens shot on ``steps`` (:func:`delens._core.shots.lens_mesh`)."""
    return steps - 1


@jit
def make_membrane(rk_steps, n_branches):
    points = rk_steps * STAGES
    return Membrane(
        np.zeros((points, n_branches, 3)),
        np.zeros((points, n_branches, 3)),
        np.zeros((points, n_branches, 3)),
        np.zeros((points, n_branches, 3)),
        np.zeros((points, 4)),
    )


@jit
def viscous_stresses(l1, l2, material, branches, history):
    """Equilibrium network (``material``) plus branch stresses at the history state: ``(s1, s2, s11, s12, s22, q)``."""
    s1, s2, s11, s12, s22, q = membrane_stresses(l1, l2, material)
    b1, b2, b11, b12, b22 = branch_stresses(l1, l2, history, branches)
    return s1 + b1, s2 + b2, s11 + b11, s12 + b12, s22 + b22, q


@jit
def history_gradient(l1, l2, branches, history_slope):
    """``(ds1/dB . B_R, ds2/dB . B_R)``: the stresses' change along R from the material's."""
    c = 1.0 / (l1 * l1 * l2 * l2)
    g1 = 0.0
    g2 = 0.0
    for k in range(branches.shape[0]):
        g = branches[k, 0]
        g1 += g * (history_slope[k, 0] * l1 - history_slope[k, 2] * c / l1)
        g2 += g * (history_slope[k, 1] * l2 - history_slope[k, 2] * c / l2)
    return g1, g2


@jit
def viscous_rhs(system, radius, y, parameter, material, branches, history, history_slope, dy):
    """Eqs (17), (18), (1), (2) (lens, ``parameter`` P) or (19), (20) (actuator, phi) with the
    viscous stresses at the material point's history state."""
    l1 = y[0]
    if system == System.LENS:
        r = y[1]
        theta = y[2]
        l2 = r / radius
        s1, s2, s11, s12, s22, q = viscous_stresses(l1, l2, material, branches, history)
    else:
        l2 = y[1]
        s1, s2, s11, s12, s22, q = viscous_stresses(l1, l2, material, branches, history)
        phi2 = parameter * parameter
        s1 -= phi2 * l1 * l2 * l2
        s2 -= phi2 * l1 * l1 * l2
        s11 -= phi2 * l2 * l2
        s12 -= 2.0 * phi2 * l1 * l2
    if not (q > 0.0):
        return Status.GENT_LIMIT if q > -math.inf else Status.NON_FINITE
    if not (l1 > 0.0 and l2 > 0.0):
        return Status.NON_FINITE
    g1 = history_gradient(l1, l2, branches, history_slope)[0]
    if system == System.LENS:
        sin_t = math.sin(theta)
        cos_t = math.cos(theta)
        dy[0] = (s2 * cos_t - s1 + s12 * (l2 - l1 * cos_t)) / (radius * s11) - g1 / s11
        dy[1] = l1 * cos_t
        dy[2] = -s2 * sin_t / (s1 * radius) + 2.0 * parameter * l1 * l2 / s1
        dy[3] = -l1 * sin_t
        dy[4] = math.pi * r * r * l1 * sin_t
        return Status.CONVERGED
    if not (s11 > 0.0):
        return Status.ELECTROMECHANICAL_INSTABILITY
    dy[0] = (s2 - s1 + s12 * (l2 - l1)) / (radius * s11) - g1 / s11
    dy[1] = (l1 - l2) / radius
    return Status.CONVERGED


@jit
def state_size(system):
    return 5 if system == System.LENS else 2


@jit
def viscous_step(system, radius, h, y, parameter, material, branches, membrane, first_point, k, y_stage, y_out):
    """One Dormand-Prince step (as :func:`delens._core.rk45.rk_step`) whose stage ``i`` sees
    the internal variables of point ``first_point + i``; ``k[0]`` must hold f at the start."""
    n = state_size(system)
    for stage in range(1, STAGES):
        for i in range(n):
            acc = 0.0
            for j in range(stage):
                acc += TABLEAU_A[stage, j] * k[j, i]
            y_stage[i] = y[i] + h * acc
        p = first_point + stage
        code = viscous_rhs(
            system,
            radius + NODES_C[stage] * h,
            y_stage,
            parameter,
            material,
            branches,
            membrane.history[p],
            membrane.history_slope[p],
            k[stage],
        )
        if code != Status.CONVERGED:
            return code, math.inf
    error = 0.0
    for i in range(n):
        y_out[i] = y_stage[i]
        e = 0.0
        for j in range(STAGES):
            e += WEIGHTS_ERROR[j] * k[j, i]
        e = abs(h * e) / (1.0 + abs(y_out[i]))
        if e > error:
            error = e
        if not math.isfinite(y_out[i]):
            return Status.NON_FINITE, math.inf
    return Status.CONVERGED, error


@jit
def record_step(system, radius, h, y_start, parameter, material, branches, membrane, first_point, k, y_dense, dy):
    """The stretches and their R-derivatives at the step's stage points, from the dense output
    of the step just taken (``k`` its stages); written to ``membrane.stretch``."""
    n = state_size(system)
    for stage in range(STAGES):
        theta = NODES_C[stage]
        for i in range(n):
            acc = 0.0
            for j in range(STAGES):
                acc += DENSE_AT_STAGES[stage, j] * k[j, i]
            y_dense[i] = y_start[i] + h * acc
        p = first_point + stage
        here = radius + theta * h
        viscous_rhs(system, here, y_dense, parameter, material, branches, membrane.history[p], membrane.history_slope[p], dy)
        row = membrane.stretch[p]
        row[0] = y_dense[0]
        if system == System.LENS:
            l2 = y_dense[1] / here
            row[1] = l2
            row[2] = dy[0]
            row[3] = (dy[1] - l2) / here
        else:
            row[1] = y_dense[1]
            row[2] = dy[0]
            row[3] = dy[1]


@jit
def viscous_apex_series(radius, apex_stretch, pressure, material, branches, history, y):
    """The apex series of :func:`delens._core.lens.apex_series` for the material at the first
    point's history state, taken as uniform near the apex (its R-variation, O(R^2), enters the
    start at O(R^2) in l1: below 1e-7 at the default mesh's first node, R = 2.4e-4)."""
    l0 = apex_stretch
    s, _, alpha, beta, _, q = viscous_stresses(l0, l0, material, branches, history)
    k1 = pressure * l0 * l0 / s
    c2 = k1 * k1 * ((3.0 * beta - alpha) * l0 - 3.0 * s) / (16.0 * alpha)
    d2 = (c2 - 0.5 * l0 * k1 * k1) / 3.0
    k3 = 0.25 * k1 * (k1 * k1 / 6.0 - (beta - alpha) * (c2 - d2) / s + 2.0 * (c2 + d2) / l0 - 2.0 * (alpha * c2 + beta * d2) / s)
    r2 = radius * radius
    y[0] = l0 + c2 * r2
    y[1] = radius * (l0 + d2 * r2)
    y[2] = radius * (k1 + k3 * r2)
    y[3] = -0.5 * l0 * k1 * r2
    y[4] = 0.25 * math.pi * l0**3 * k1 * r2 * r2
    return q


@jit
def viscous_lens_shot(apex_stretch, pressure, material, branches, steps, grading, membrane, record, k, y_stage, y, y_start, dy):
    """The lens from the apex to R = 1 (as :func:`delens._core.shots.lens_shot`), recording the
    stage points' stretches if ``record``. Returns ``(status, summed local error estimate)``."""
    graded, junction, h = lens_mesh(steps, grading)
    radius = junction * (1.0 / graded) ** grading
    q = viscous_apex_series(radius, apex_stretch, pressure, material, branches, membrane.history[0], y)
    if not (q > 0.0):
        return (Status.GENT_LIMIT if q > -math.inf else Status.NON_FINITE), math.inf
    code = viscous_rhs(System.LENS, radius, y, pressure, material, branches, membrane.history[0], membrane.history_slope[0], k[0])
    if code != Status.CONVERGED:
        return code, math.inf
    total = 0.0
    for step in range(steps - 1):
        if step < graded - 1:
            next_radius = junction * ((step + 2.0) / graded) ** grading
            size = next_radius - radius
        else:
            size = h
            next_radius = junction + (step - graded + 2) * h
        first = step * STAGES
        if record:
            for i in range(MAX_STATE):
                y_start[i] = y[i]
        code, error = viscous_step(System.LENS, radius, size, y, pressure, material, branches, membrane, first, k, y_stage, y)
        if code != Status.CONVERGED:
            return code, math.inf
        if record:
            record_step(System.LENS, radius, size, y_start, pressure, material, branches, membrane, first, k, y_stage, dy)
        total += error
        radius = next_radius
        # first same as last, at the next step's start (the same material point)
        for i in range(MAX_STATE):
            k[0, i] = k[STAGES - 1, i]
    return Status.CONVERGED, total


@jit
def viscous_actuator_shot(
    frame_stretch, prestretch, size, voltage, material, branches, steps, membrane, record, k, y_stage, y, y_start, dy
):
    """The actuator inward from the frame to R = 1 (as :func:`delens._core.shots.actuator_shot`)."""
    y[0] = frame_stretch
    y[1] = prestretch
    h = -(size - 1.0) / steps
    radius = size
    code = viscous_rhs(
        System.ACTUATOR, radius, y, voltage, material, branches, membrane.history[0], membrane.history_slope[0], k[0]
    )
    if code != Status.CONVERGED:
        return code, math.inf
    total = 0.0
    for step in range(steps):
        first = step * STAGES
        if record:
            y_start[0] = y[0]
            y_start[1] = y[1]
        code, error = viscous_step(System.ACTUATOR, radius, h, y, voltage, material, branches, membrane, first, k, y_stage, y)
        if code != Status.CONVERGED:
            return code, math.inf
        if record:
            record_step(System.ACTUATOR, radius, h, y_start, voltage, material, branches, membrane, first, k, y_stage, dy)
        total += error
        radius = size + (step + 1) * h
        for i in range(2):
            k[0, i] = k[STAGES - 1, i]
    return Status.CONVERGED, total


@jit
def lens_part(x, design, material, branches, settings, lens, record, k, y_stage, y, y_start, dy):
    """``(status, r(1), s1 cos(theta) at R = 1, V, error estimate)`` of the viscous lens."""
    code, error = viscous_lens_shot(
        x[0], x[1], material, branches, settings.steps, settings.grading, lens, record, k, y_stage, y, y_start, dy
    )
    if code != Status.CONVERGED:
        return code, math.nan, math.nan, math.nan, math.nan
    last = lens.history.shape[0] - 1
    l1 = y[0]
    l2 = y[1]
    s1 = viscous_stresses(l1, l2, material, branches, lens.history[last])[0]
    return Status.CONVERGED, l2, s1 * math.cos(y[2]), y[4], error


@jit
def actuator_part(frame_stretch, voltage, design, material, branches, settings, actuator, record, k, y_stage, y, y_start, dy):
    """``(status, l2(1), s1(1), error estimate)`` of the viscous actuator."""
    code, error = viscous_actuator_shot(
        frame_stretch,
        design.prestretch,
        design.size,
        voltage,
        material,
        branches,
        settings.actuator_steps,
        actuator,
        record,
        k,
        y_stage,
        y,
        y_start,
        dy,
    )
    if code != Status.CONVERGED:
        return code, math.nan, math.nan, math.nan
    last = actuator.history.shape[0] - 1
    s1 = viscous_stresses(y[0], y[1], material, branches, actuator.history[last])[0]
    s1 -= voltage * voltage * y[0] * y[1] * y[1]
    return Status.CONVERGED, y[1], s1, error


@jit
def viscous_newton(x, voltage, design, material, branches, settings, lens, actuator, k, y_stage, y, y_start, dy, counts):
    """Damped Newton on the shooting residuals of :mod:`delens._core.newton` (the same scaling)
    with the membranes' history states fixed; ``counts[0]`` accumulates iterations, ``counts[1]``
    lens shots (an actuator shot goes with each but those of the Jacobian's two lens columns). Returns ``(status, error estimate)``."""
    prestretch = design.prestretch
    prestress = membrane_stresses(prestretch, prestretch, material)[0]
    residual = np.empty(3)
    trial = np.empty(3)
    jacobian = np.empty((3, 3))
    step = np.empty(3)
    x_trial = np.empty(3)
    x_shift = np.empty(3)
    code, lr, lf, lv, le = lens_part(x, design, material, branches, settings, lens, False, k, y_stage, y, y_start, dy)
    if code != Status.CONVERGED:
        return code, math.inf
    code, ar, af, ae = actuator_part(
        x[2], voltage, design, material, branches, settings, actuator, False, k, y_stage, y, y_start, dy
    )
    if code != Status.CONVERGED:
        return code, math.inf
    counts[1] += 1
    norm = _residual(lr, lf, lv, ar, af, design, prestress, residual)
    r_l = f_l = v_l = e_l = r_a = f_a = e_a = math.nan
    for iteration in range(settings.max_iterations + 1):
        if norm <= settings.tolerance:
            return Status.CONVERGED, le + ae
        if iteration == settings.max_iterations:
            break
        counts[0] += 1
        for column in range(3):
            delta = 1e-7 * abs(x[column]) + 1e-12
            if column < 2:
                for i in range(3):
                    x_shift[i] = x[i]
                x_shift[column] += delta
                code, r_t, f_t, v_t, _e = lens_part(
                    x_shift, design, material, branches, settings, lens, False, k, y_stage, y, y_start, dy
                )
                if code != Status.CONVERGED:
                    return code, math.inf
                jacobian[0, column] = (r_t - lr) / (prestretch * delta)
                jacobian[1, column] = (f_t - lf) / (prestress * delta)
                jacobian[2, column] = (v_t - lv) / (design.cap_volume * delta)
            else:
                code, r_t, f_t, _e = actuator_part(
                    x[2] + delta, voltage, design, material, branches, settings, actuator, False, k, y_stage, y, y_start, dy
                )
                if code != Status.CONVERGED:
                    return code, math.inf
                jacobian[0, 2] = -(r_t - ar) / (prestretch * delta)
                jacobian[1, 2] = -(f_t - af) / (prestress * delta)
                jacobian[2, 2] = 0.0
        counts[1] += 2
        for i in range(3):
            trial[i] = -residual[i]
        if not _solve3(jacobian, trial, step):
            return Status.NO_CONVERGENCE, math.inf
        t = 1.0
        accepted = False
        last_code = Status.NO_CONVERGENCE
        new_norm = norm
        for _ in range(12):
            for i in range(3):
                x_trial[i] = x[i] + t * step[i]
            if x_trial[0] > 0.0 and x_trial[1] > 0.0 and x_trial[2] > 0.0:
                code, r_l, f_l, v_l, e_l = lens_part(
                    x_trial, design, material, branches, settings, lens, False, k, y_stage, y, y_start, dy
                )
                if code == Status.CONVERGED:
                    code, r_a, f_a, e_a = actuator_part(
                        x_trial[2], voltage, design, material, branches, settings, actuator, False, k, y_stage, y, y_start, dy
                    )
                counts[1] += 1
                if code == Status.CONVERGED:
                    new_norm = _residual(r_l, f_l, v_l, r_a, f_a, design, prestress, trial)
                    if new_norm < norm or new_norm <= settings.tolerance:
                        accepted = True
                        break
                else:
                    last_code = code
            t *= 0.5
        if not accepted:
            small = True
            for i in range(3):
                if abs(step[i]) > 1e-14 * abs(x[i]):
                    small = False
            if small and norm <= 1e3 * settings.tolerance:
                return Status.CONVERGED, le + ae
            return last_code, math.inf
        for i in range(3):
            x[i] = x_trial[i]
            residual[i] = trial[i]
        lr, lf, lv, le = r_l, f_l, v_l, e_l
        ar, af, ae = r_a, f_a, e_a
        norm = new_norm
    return Status.NO_CONVERGENCE, math.inf


@jit
def forcing(l1, l2, dl1, dl2):
    """``f = (l1^-2, l2^-2, (l1 l2)^2)`` and its R-derivative at a point."""
    f1 = 1.0 / (l1 * l1)
    f2 = 1.0 / (l2 * l2)
    f3 = l1 * l1 * l2 * l2
    return f1, f2, f3, -2.0 * f1 * dl1 / l1, -2.0 * f2 * dl2 / l2, 2.0 * f3 * (dl1 / l1 + dl2 / l2)


@jit
def begin_step(membrane, branches, dt):
    """``B = E a + w_start f`` and ``B_R`` likewise at every point, from the last solved time."""
    n_branches = branches.shape[0]
    decay = np.empty(n_branches)
    w_start = np.empty(n_branches)
    for b in range(n_branches):
        decay[b], w_start[b], _w_end = relaxation_weights(dt, branches[b, 1])
    for p in range(membrane.state.shape[0]):
        row = membrane.stretch[p]
        f1, f2, f3, g1, g2, g3 = forcing(row[0], row[1], row[2], row[3])
        for b in range(n_branches):
            e = decay[b]
            w = w_start[b]
            membrane.history[p, b, 0] = e * membrane.state[p, b, 0] + w * f1
            membrane.history[p, b, 1] = e * membrane.state[p, b, 1] + w * f2
            membrane.history[p, b, 2] = e * membrane.state[p, b, 2] + w * f3
            membrane.history_slope[p, b, 0] = e * membrane.slope[p, b, 0] + w * g1
            membrane.history_slope[p, b, 1] = e * membrane.slope[p, b, 1] + w * g2
            membrane.history_slope[p, b, 2] = e * membrane.slope[p, b, 2] + w * g3


@jit
def complete_step(membrane, branches, dt):
    """``a = B + w_end f`` (and ``a_R``) at every point from the stretches just recorded."""
    n_branches = branches.shape[0]
    w_end = np.empty(n_branches)
    for b in range(n_branches):
        w_end[b] = relaxation_weights(dt, branches[b, 1])[2]
    for p in range(membrane.state.shape[0]):
        row = membrane.stretch[p]
        f1, f2, f3, g1, g2, g3 = forcing(row[0], row[1], row[2], row[3])
        for b in range(n_branches):
            w = w_end[b]
            membrane.state[p, b, 0] = membrane.history[p, b, 0] + w * f1
            membrane.state[p, b, 1] = membrane.history[p, b, 1] + w * f2
            membrane.state[p, b, 2] = membrane.history[p, b, 2] + w * f3
            membrane.slope[p, b, 0] = membrane.history_slope[p, b, 0] + w * g1
            membrane.slope[p, b, 1] = membrane.history_slope[p, b, 1] + w * g2
            membrane.slope[p, b, 2] = membrane.history_slope[p, b, 2] + w * g3


@jit
def relax(membrane):
    """The relaxed state at the recorded stretches: ``a = f``, ``a_R = f_R`` (and ``B`` likewise)."""
    for p in range(membrane.state.shape[0]):
        row = membrane.stretch[p]
        f1, f2, f3, g1, g2, g3 = forcing(row[0], row[1], row[2], row[3])
        for b in range(membrane.state.shape[1]):
            membrane.state[p, b, 0] = f1
            membrane.state[p, b, 1] = f2
            membrane.state[p, b, 2] = f3
            membrane.slope[p, b, 0] = g1
            membrane.slope[p, b, 1] = g2
            membrane.slope[p, b, 2] = g3
            membrane.history[p, b, 0] = f1
            membrane.history[p, b, 1] = f2
            membrane.history[p, b, 2] = f3
            membrane.history_slope[p, b, 0] = g1
            membrane.history_slope[p, b, 1] = g2
            membrane.history_slope[p, b, 2] = g3


@jit
def scan(x, voltage, design, material, branches, actuator, out):
    """Apex radius, lens radius and the actuator's extremes over its stage points at the recorded
    stretches (hoop stress with the Maxwell term and the branches, true field, ds1/dl1)."""
    min_s2 = math.inf
    min_s2_radius = math.nan
    max_e = -math.inf
    max_e_radius = math.nan
    min_s11 = math.inf
    steps = actuator.stretch.shape[0] // STAGES
    h = -(design.size - 1.0) / steps
    for p in range(actuator.stretch.shape[0]):
        step = p // STAGES
        stage = p - step * STAGES
        radius = design.size + (step + NODES_C[stage]) * h
        l1 = actuator.stretch[p, 0]
        l2 = actuator.stretch[p, 1]
        s1, s2, s11, s12, s22, q = viscous_stresses(l1, l2, material, branches, actuator.history[p])
        phi2 = voltage * voltage
        s2 -= phi2 * l1 * l1 * l2
        s11 -= phi2 * l2 * l2
        e = voltage * l1 * l2
        if p == 0:
            out.frame_hoop_stress = s2
        if s2 < min_s2:
            min_s2 = s2
            min_s2_radius = radius
        if e > max_e:
            max_e = e
            max_e_radius = radius
        if s11 < min_s11:
            min_s11 = s11
    out.min_hoop_stress = min_s2
    out.min_hoop_stress_radius = min_s2_radius
    out.max_field = max_e
    out.max_field_radius = max_e_radius
    out.min_stiffness = min_s11
    out.lens_radius = actuator.stretch[actuator.stretch.shape[0] - 1, 1]
    out.apex_stretch = x[0]
    out.pressure = x[1]
    out.frame_stretch = x[2]


@jit
def apex_rho(x, design, material, branches, lens):
    """``rho/A = s1(l0, l0) / (P l0)`` with the first point's state (eq 17 at R -> 0)."""
    s = viscous_stresses(x[0], x[0], material, branches, lens.history[0])[0]
    return s / (x[1] * x[0])


@jit
def solve_at(
    x, voltage_from, voltage_to, design, material, branches, settings, lens, actuator, k, y_stage, y, y_start, dy, counts
):
    """Newton at ``voltage_to`` from ``x`` (solved at ``voltage_from``) with the histories fixed;
    on failure, continuation in voltage with halved increments (at most 12 halvings)."""
    x_start = np.empty(3)
    for i in range(3):
        x_start[i] = x[i]
    code, error = viscous_newton(
        x, voltage_to, design, material, branches, settings, lens, actuator, k, y_stage, y, y_start, dy, counts
    )
    if code == Status.CONVERGED:
        return code, error
    for i in range(3):
        x[i] = x_start[i]
    here = voltage_from
    increment = 0.5 * (voltage_to - voltage_from)
    halvings = 0
    while True:
        target = here + increment
        if (increment > 0.0 and target > voltage_to) or (increment < 0.0 and target < voltage_to):
            target = voltage_to
        for i in range(3):
            x_start[i] = x[i]
        code, error = viscous_newton(
            x, target, design, material, branches, settings, lens, actuator, k, y_stage, y, y_start, dy, counts
        )
        if code == Status.CONVERGED:
            here = target
            if here == voltage_to:
                return code, error
        else:
            for i in range(3):
                x[i] = x_start[i]
            halvings += 1
            if halvings > 12 or increment == 0.0:
                return code, math.inf
            increment *= 0.5


@jit
def copy_membrane(source, target):
    """The solved time's state, slope and stretches of ``source`` into ``target`` (loops: see
    :mod:`delens._core.arrays`)."""
    for p in range(source.state.shape[0]):
        for b in range(source.state.shape[1]):
            for i in range(3):
                target.state[p, b, i] = source.state[p, b, i]
                target.slope[p, b, i] = source.slope[p, b, i]
        for i in range(4):
            target.stretch[p, i] = source.stretch[p, i]


@jit
def margin(record, design, prestress, tension_reading):
    """The failure margin of a solved time: ``min(s2 / s_p, 1 - e_max / E_EB)`` (LT per the
    reading, EB), its mode code and where."""
    if tension_reading == Tension.ANYWHERE:
        lt = record.min_hoop_stress / prestress
        lt_radius = record.min_hoop_stress_radius
    elif tension_reading == Tension.OUTER_EDGE:
        lt = record.frame_hoop_stress / prestress
        lt_radius = design.size
    else:
        lt = math.inf
        lt_radius = math.nan
    eb = 1.0 - record.max_field / design.breakdown_field
    if lt <= eb:
        return lt, Status.LOSS_OF_TENSION, lt_radius
    return eb, Status.ELECTRICAL_BREAKDOWN, record.max_field_radius


@jit
def time_step(
    x,
    predicted,
    dt,
    voltage_from,
    voltage_to,
    design,
    material,
    branches,
    settings,
    lens,
    actuator,
    k,
    y_stage,
    y,
    y_start,
    dy,
    counts,
    record,
):
    """One time step from the last solved time: histories, solve, record (not yet completed).

    ``predicted`` (if its first entry is > 0) is a guess for the new unknowns (extrapolated in
    time); if Newton fails from it, the step is solved from ``x``, the last solution."""
    begin_step(lens, branches, dt)
    begin_step(actuator, branches, dt)
    code = Status.NO_CONVERGENCE
    error = math.inf
    if predicted[0] > 0.0:
        x_guess = predicted.copy()
        code, error = viscous_newton(
            x_guess, voltage_to, design, material, branches, settings, lens, actuator, k, y_stage, y, y_start, dy, counts
        )
        if code == Status.CONVERGED:
            for i in range(3):
                x[i] = x_guess[i]
    if code != Status.CONVERGED:
        code, error = solve_at(
            x, voltage_from, voltage_to, design, material, branches, settings, lens, actuator, k, y_stage, y, y_start, dy, counts
        )
    if code != Status.CONVERGED:
        return code
    lens_part(x, design, material, branches, settings, lens, True, k, y_stage, y, y_start, dy)
    record.apex_height = -y[3]  # z(1) with z(0) = 0: the cap's height over its rim, over A
    actuator_part(x[2], voltage_to, design, material, branches, settings, actuator, True, k, y_stage, y, y_start, dy)
    counts[1] += 1
    record.status = Status.CONVERGED
    record.voltage = voltage_to
    record.rho = apex_rho(x, design, material, branches, lens)
    scan(x, voltage_to, design, material, branches, actuator, record)
    record.embedded_error = error
    return Status.CONVERGED


@jit
def creep_kernel(design, branches, settings, times, voltages, tension_reading, stop_at_failure, x, out, failure):
    """The history of a design over the program ``(times, voltages)`` (piecewise linear
    between the nodes; a repeated time is a jump over a vanishing step).

    ``x`` holds the rest state's unknowns ``(l0, P, l1(B))`` of the equilibrium network (a
    guess; solved here with the branches' moduli 0, then every point relaxed there). Each time
    node: histories from the last solved time (:func:`begin_step`), Newton (with voltage
    continuation at fixed histories if needed), record, update (:func:`complete_step`). Writes
    one :data:`CREEP_DTYPE` record per time to ``out``; after a failed solve the remaining
    records carry its status. The first failure (LT per ``tension_reading``, EB, or the end of
    the quasi-static branch) is located inside its time step by bisection on the step and
    written to ``failure[0]``; with ``stop_at_failure`` the history ends there. Returns the
    number of solved times. The equilibrium network of both membranes is ``design.material``.
    """
    material = design.material
    n_branches = branches.shape[0]
    n_times = times.shape[0]
    lens = make_membrane(lens_rk_steps(settings.steps), n_branches)
    actuator = make_membrane(settings.actuator_steps, n_branches)
    lens_saved = make_membrane(lens_rk_steps(settings.steps), n_branches)
    actuator_saved = make_membrane(settings.actuator_steps, n_branches)
    elastic = branches.copy()
    for b in range(n_branches):
        elastic[b, 0] = 0.0
    k = np.zeros((STAGES, MAX_STATE))
    y_stage = np.zeros(MAX_STATE)
    y = np.zeros(MAX_STATE)
    y_start = np.zeros(MAX_STATE)
    dy = np.zeros(MAX_STATE)
    x_saved = np.empty(3)
    x_try = np.empty(3)
    probe = np.zeros(1, CREEP_DTYPE)
    counts = np.zeros(2, dtype=np.int64)
    prestress = membrane_stresses(design.prestretch, design.prestretch, material)[0]
    failure[0].status = Status.NO_FAILURE
    failure[0].time = math.nan
    failure[0].voltage = math.nan
    failure[0].radius = math.nan
    failure[0].rho = math.nan
    failure[0].lens_radius = math.nan
    failure[0].index = n_times
    code, error = viscous_newton(x, 0.0, design, material, elastic, settings, lens, actuator, k, y_stage, y, y_start, dy, counts)
    if code != Status.CONVERGED:
        for n in range(n_times):
            out[n].status = code
        failure[0].status = code
        failure[0].index = 0
        return 0
    lens_part(x, design, material, elastic, settings, lens, True, k, y_stage, y, y_start, dy)
    actuator_part(x[2], 0.0, design, material, elastic, settings, actuator, True, k, y_stage, y, y_start, dy)
    relax(lens)
    relax(actuator)
    previous_time = times[0]
    previous_voltage = 0.0
    previous_margin = math.inf
    failed = False
    x_older = np.zeros(3)
    predicted = np.zeros(3)
    no_prediction = np.zeros(3)
    previous_dt = 0.0
    for n in range(n_times):
        dt = times[n] - previous_time
        # linear extrapolation in time from the last two solutions (none across a jump)
        predicted[0] = 0.0
        if dt > 0.0 and previous_dt > 0.0 and n >= 2:
            for i in range(3):
                predicted[i] = x[i] + (x[i] - x_older[i]) * (dt / previous_dt)
        copy_membrane(lens, lens_saved)
        copy_membrane(actuator, actuator_saved)
        for i in range(3):
            x_saved[i] = x[i]
        before = counts[0]
        shots_before = counts[1]
        record = out[n]
        record.time = times[n]
        code = time_step(
            x,
            predicted,
            dt,
            previous_voltage,
            voltages[n],
            design,
            material,
            branches,
            settings,
            lens,
            actuator,
            k,
            y_stage,
            y,
            y_start,
            dy,
            counts,
            record,
        )
        record.newton_iterations = counts[0] - before
        if code == Status.CONVERGED:
            value, mode, where = margin(record, design, prestress, tension_reading)
        else:
            value, mode, where = -math.inf, code, math.nan
        if not failed and value <= 0.0:
            failed = True
            # locate the failure in (previous time, this time]: bisection on the step fraction
            low = 0.0
            high = 1.0
            fail_mode = mode
            fail_where = where
            fail_rho = record.rho if code == Status.CONVERGED else math.nan
            fail_radius = record.lens_radius if code == Status.CONVERGED else math.nan
            if previous_margin > 0.0 and dt > 0.0:
                for _ in range(40):
                    middle = 0.5 * (low + high)
                    copy_membrane(lens_saved, lens)
                    copy_membrane(actuator_saved, actuator)
                    for i in range(3):
                        x_try[i] = x_saved[i]
                    v_mid = previous_voltage + middle * (voltages[n] - previous_voltage)
                    c_mid = time_step(
                        x_try,
                        no_prediction,
                        middle * dt,
                        previous_voltage,
                        v_mid,
                        design,
                        material,
                        branches,
                        settings,
                        lens,
                        actuator,
                        k,
                        y_stage,
                        y,
                        y_start,
                        dy,
                        counts,
                        probe[0],
                    )
                    if c_mid == Status.CONVERGED:
                        m_mid, mode_mid, where_mid = margin(probe[0], design, prestress, tension_reading)
                    else:
                        m_mid, mode_mid, where_mid = -math.inf, c_mid, math.nan
                    if m_mid > 0.0:
                        low = middle
                    else:
                        high = middle
                        fail_mode = mode_mid
                        fail_where = where_mid
                        fail_rho = probe[0].rho if c_mid == Status.CONVERGED else math.nan
                        fail_radius = probe[0].lens_radius if c_mid == Status.CONVERGED else math.nan
                    if (high - low) * dt <= 1e-9 * max(dt, 1e-300) or (high - low) < 1e-12:
                        break
                # back to the end of the step (the history goes on from there)
                copy_membrane(lens_saved, lens)
                copy_membrane(actuator_saved, actuator)
                for i in range(3):
                    x[i] = x_saved[i]
                if code == Status.CONVERGED:
                    time_step(
                        x,
                        no_prediction,
                        dt,
                        previous_voltage,
                        voltages[n],
                        design,
                        material,
                        branches,
                        settings,
                        lens,
                        actuator,
                        k,
                        y_stage,
                        y,
                        y_start,
                        dy,
                        counts,
                        record,
                    )
            failure[0].status = fail_mode
            failure[0].time = previous_time + high * dt
            failure[0].voltage = previous_voltage + high * (voltages[n] - previous_voltage)
            failure[0].radius = fail_where
            failure[0].rho = fail_rho
            failure[0].lens_radius = fail_radius
            failure[0].index = n
        if code != Status.CONVERGED or (failed and stop_at_failure):
            for m in range(n + (1 if code == Status.CONVERGED else 0), n_times):
                out[m].status = code if code != Status.CONVERGED else failure[0].status
                out[m].time = times[m]
                out[m].voltage = voltages[m]
                out[m].rho = math.nan
            return n + (1 if code == Status.CONVERGED else 0)
        record.lens_shots = counts[1] - shots_before
        complete_step(lens, branches, dt)
        complete_step(actuator, branches, dt)
        previous_time = times[n]
        previous_voltage = voltages[n]
        previous_margin = value
        previous_dt = dt
        for i in range(3):
            x_older[i] = x_saved[i]
    return n_times
