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

from delens._core import line_search
from delens._core.actuator import actuator_balance
from delens._core.codes import Status, System, Tension
from delens._core.lens import apex_start, lens_balance
from delens._core.material import jit, jit_inline, locking_status, membrane_stresses
from delens._core.newton import _residual, _solve3
from delens._core.rk45 import MAX_STATE, NODES_C, STAGES, stage_state, state_size, step_result
from delens._core.shots import lens_mesh
from delens._core.viscous import branch_gradient, relaxation_weights, viscous_stresses_at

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

#: What a creep solve is of: the kernels' design (its ``material`` the equilibrium network),
#: the ``(n, 2)`` branch array and the solver settings.
CreepProblem = namedtuple("CreepProblem", ("design", "branches", "settings"))

#: The work arrays of a creep solve, made once per history: both membranes' internal variables
#: (:data:`Membrane`), the Dormand-Prince stages and state vectors, and the work counters
#: ``counts`` (``[Newton iterations, lens shots]``).
CreepWorkspace = namedtuple("CreepWorkspace", ("lens", "actuator", "k", "y_stage", "y", "y_start", "dy", "counts"))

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
def make_workspace(settings, n_branches):
    """A :data:`CreepWorkspace` for the mesh of ``settings`` and ``n_branches`` branches."""
    return CreepWorkspace(
        make_membrane(lens_rk_steps(settings.steps), n_branches),
        make_membrane(settings.actuator_steps, n_branches),
        np.zeros((STAGES, MAX_STATE)),
        np.zeros(MAX_STATE),
        np.zeros(MAX_STATE),
        np.zeros(MAX_STATE),
        np.zeros(MAX_STATE),
        np.zeros(2, dtype=np.int64),
    )


@jit_inline
def viscous_rhs(system, radius, y, parameter, material, branches, history, history_slope, p, dy):
    """Eqs (17), (18), (1), (2) (lens, ``parameter`` P) or (19), (20) (actuator, phi) with the
    viscous stresses at the material point's history state: the elastic balances
    (:func:`delens._core.lens.lens_balance`, :func:`delens._core.actuator.actuator_balance`)
    with ``- (ds1/dB . B_R) / s11`` added to ``dl1/dR``; the point's state is ``history[p]``,
    ``history_slope[p]``."""
    l1 = y[0]
    if system == System.LENS:
        l2 = y[1] / radius
        s1, s2, s11, s12, s22, q = viscous_stresses_at(l1, l2, 0.0, material, history, p, branches)
    else:
        l2 = y[1]
        s1, s2, s11, s12, s22, q = viscous_stresses_at(l1, l2, parameter, material, history, p, branches)
    if not (q > 0.0):
        return locking_status(material) if q > -math.inf else Status.NON_FINITE
    if not (l1 > 0.0 and l2 > 0.0):
        return Status.NON_FINITE
    g1 = branch_gradient(l1, l2, branches, history_slope, p)[0]
    if system == System.LENS:
        lens_balance(radius, y, parameter, l2, s1, s2, s11, s12, dy)
    else:
        if not (s11 > 0.0):
            return Status.ELECTROMECHANICAL_INSTABILITY
        actuator_balance(radius, l1, l2, s1, s2, s11, s12, dy)
    dy[0] -= g1 / s11
    return Status.CONVERGED


@jit_inline
def viscous_step(system, radius, h, y, parameter, problem, membrane, first_point, work, y_out):
    """One Dormand-Prince step (the stage loop of :func:`delens._core.rk45.rk_step`) whose stage
    ``i`` sees the internal variables of point ``first_point + i``; ``work.k[0]`` must hold f
    at the start."""
    n = state_size(system)
    k = work.k
    for stage in range(1, STAGES):
        stage_state(stage, h, y, k, n, work.y_stage)
        p = first_point + stage
        code = viscous_rhs(
            system,
            radius + NODES_C[stage] * h,
            work.y_stage,
            parameter,
            problem.design.material,
            problem.branches,
            membrane.history,
            membrane.history_slope,
            p,
            k[stage],
        )
        if code != Status.CONVERGED:
            return code, math.inf
    return step_result(h, n, k, work.y_stage, y_out)


@jit_inline
def record_step(system, radius, h, parameter, problem, membrane, first_point, work):
    """The stretches and their R-derivatives at the stage points of the step just taken from
    ``work.y_start`` (``work.k`` its stages), from its dense output; into ``membrane.stretch``."""
    n = state_size(system)
    k = work.k
    y_dense = work.y_stage
    for stage in range(STAGES):
        theta = NODES_C[stage]
        for i in range(n):
            acc = 0.0
            for j in range(STAGES):
                acc += DENSE_AT_STAGES[stage, j] * k[j, i]
            y_dense[i] = work.y_start[i] + h * acc
        p = first_point + stage
        here = radius + theta * h
        viscous_rhs(
            system,
            here,
            y_dense,
            parameter,
            problem.design.material,
            problem.branches,
            membrane.history,
            membrane.history_slope,
            p,
            work.dy,
        )
        row = membrane.stretch[p]
        row[0] = y_dense[0]
        if system == System.LENS:
            l2 = y_dense[1] / here
            row[1] = l2
            row[2] = work.dy[0]
            row[3] = (work.dy[1] - l2) / here
        else:
            row[1] = y_dense[1]
            row[2] = work.dy[0]
            row[3] = work.dy[1]


@jit
def viscous_lens_shot(apex_stretch, pressure, problem, work, recording):
    """The lens from the apex to R = 1 (as :func:`delens._core.shots.lens_shot`), recording the
    stage points' stretches if ``recording``; ``work.y`` ends as ``(l1, r, theta, z, V)``.
    Returns ``(status, summed local error estimate)``.

    The apex series (:func:`delens._core.lens.apex_start`) takes the first point's history state
    as uniform near the apex (its R-variation, O(R^2), enters the start at O(R^2) in l1: below
    1e-7 at the default mesh's first node, R = 2.4e-4)."""
    material = problem.design.material
    lens = work.lens
    y = work.y
    k = work.k
    graded, junction, h = lens_mesh(problem.settings.steps, problem.settings.grading)
    radius = junction * (1.0 / graded) ** problem.settings.grading
    s, _, alpha, beta, _, q = viscous_stresses_at(apex_stretch, apex_stretch, 0.0, material, lens.history, 0, problem.branches)
    if not (q > 0.0):
        return (locking_status(material) if q > -math.inf else Status.NON_FINITE), math.inf
    apex_start(radius, apex_stretch, pressure, s, alpha, beta, y)
    code = viscous_rhs(System.LENS, radius, y, pressure, material, problem.branches, lens.history, lens.history_slope, 0, k[0])
    if code != Status.CONVERGED:
        return code, math.inf
    total = 0.0
    for step in range(problem.settings.steps - 1):
        if step < graded - 1:
            next_radius = junction * ((step + 2.0) / graded) ** problem.settings.grading
            size = next_radius - radius
        else:
            size = h
            next_radius = junction + (step - graded + 2) * h
        first = step * STAGES
        if recording:
            for i in range(MAX_STATE):
                work.y_start[i] = y[i]
        code, error = viscous_step(System.LENS, radius, size, y, pressure, problem, lens, first, work, y)
        if code != Status.CONVERGED:
            return code, math.inf
        if recording:
            record_step(System.LENS, radius, size, pressure, problem, lens, first, work)
        total += error
        radius = next_radius
        # first same as last, at the next step's start (the same material point)
        for i in range(MAX_STATE):
            k[0, i] = k[STAGES - 1, i]
    return Status.CONVERGED, total


@jit
def viscous_actuator_shot(frame_stretch, voltage, problem, work, recording):
    """The actuator inward from the frame to R = 1 (as :func:`delens._core.shots.actuator_shot`);
    ``work.y`` ends as ``(l1, l2)`` there."""
    design = problem.design
    actuator = work.actuator
    y = work.y
    k = work.k
    steps = problem.settings.actuator_steps
    y[0] = frame_stretch
    y[1] = design.prestretch
    h = -(design.size - 1.0) / steps
    radius = design.size
    code = viscous_rhs(
        System.ACTUATOR,
        radius,
        y,
        voltage,
        design.material,
        problem.branches,
        actuator.history,
        actuator.history_slope,
        0,
        k[0],
    )
    if code != Status.CONVERGED:
        return code, math.inf
    total = 0.0
    for step in range(steps):
        first = step * STAGES
        if recording:
            work.y_start[0] = y[0]
            work.y_start[1] = y[1]
        code, error = viscous_step(System.ACTUATOR, radius, h, y, voltage, problem, actuator, first, work, y)
        if code != Status.CONVERGED:
            return code, math.inf
        if recording:
            record_step(System.ACTUATOR, radius, h, voltage, problem, actuator, first, work)
        total += error
        radius = design.size + (step + 1) * h
        for i in range(2):
            k[0, i] = k[STAGES - 1, i]
    return Status.CONVERGED, total


@jit
def lens_part(apex_stretch, pressure, problem, work, recording):
    """``(status, r(1), s1 cos(theta) at R = 1, V, error estimate)`` of the viscous lens."""
    code, error = viscous_lens_shot(apex_stretch, pressure, problem, work, recording)
    if code != Status.CONVERGED:
        return code, math.nan, math.nan, math.nan, math.nan
    last = work.lens.history.shape[0] - 1
    y = work.y
    s1 = viscous_stresses_at(y[0], y[1], 0.0, problem.design.material, work.lens.history, last, problem.branches)[0]
    return Status.CONVERGED, y[1], s1 * math.cos(y[2]), y[4], error


@jit
def actuator_part(frame_stretch, voltage, problem, work, recording):
    """``(status, l2(1), s1(1), error estimate)`` of the viscous actuator."""
    code, error = viscous_actuator_shot(frame_stretch, voltage, problem, work, recording)
    if code != Status.CONVERGED:
        return code, math.nan, math.nan, math.nan
    last = work.actuator.history.shape[0] - 1
    y = work.y
    s1 = viscous_stresses_at(y[0], y[1], voltage, problem.design.material, work.actuator.history, last, problem.branches)[0]
    return Status.CONVERGED, y[1], s1, error


@jit
def viscous_newton(x, voltage, problem, work):
    """Damped Newton on the shooting residuals of :mod:`delens._core.newton` (the same scaling
    and forward-difference Jacobian, the same line search: :mod:`delens._core.line_search`)
    with the membranes' history states fixed, and the same tolerance on the residual.
    ``work.counts[0]`` accumulates iterations, ``work.counts[1]`` lens shots (an actuator shot
    goes with each but those of the Jacobian's two lens columns). Returns ``(status, error
    estimate)``."""
    design = problem.design
    settings = problem.settings
    counts = work.counts
    jacobian = np.empty((3, 3))
    tolerance = settings.tolerance
    prestretch = design.prestretch
    prestress = membrane_stresses(prestretch, prestretch, design.material)[0]
    residual = np.empty(3)
    trial = np.empty(3)
    step = np.empty(3)
    x_trial = np.empty(3)
    code, lr, lf, lv, le = lens_part(x[0], x[1], problem, work, False)
    if code != Status.CONVERGED:
        return code, math.inf
    code, ar, af, ae = actuator_part(x[2], voltage, problem, work, False)
    if code != Status.CONVERGED:
        return code, math.inf
    counts[1] += 1
    norm = _residual(lr, lf, lv, ar, af, design, prestress, residual)
    for iteration in range(settings.max_iterations + 1):
        if norm <= tolerance:
            return Status.CONVERGED, le + ae
        if iteration == settings.max_iterations:
            break
        counts[0] += 1
        for column in range(3):
            delta = 1e-7 * abs(x[column]) + 1e-12
            if column < 2:
                l0 = x[0] + (delta if column == 0 else 0.0)
                pressure = x[1] + (delta if column == 1 else 0.0)
                code, r_t, f_t, v_t, _e = lens_part(l0, pressure, problem, work, False)
                if code != Status.CONVERGED:
                    return code, math.inf
                jacobian[0, column] = (r_t - lr) / (prestretch * delta)
                jacobian[1, column] = (f_t - lf) / (prestress * delta)
                jacobian[2, column] = (v_t - lv) / (design.cap_volume * delta)
            else:
                code, r_t, f_t, _e = actuator_part(x[2] + delta, voltage, problem, work, False)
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
        new_norm = norm
        lens_trial = (math.nan, math.nan, math.nan, math.nan)
        actuator_trial = (math.nan, math.nan, math.nan)
        search = line_search.start(line_search.MAX_TRIALS)
        while line_search.propose(search, x, step, 3, x_trial):
            code, r_l, f_l, v_l, e_l = lens_part(x_trial[0], x_trial[1], problem, work, False)
            counts[1] += 1
            if code == Status.CONVERGED:
                code, r_a, f_a, e_a = actuator_part(x_trial[2], voltage, problem, work, False)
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
            lr, lf, lv, le = lens_trial
            ar, af, ae = actuator_trial
            norm = new_norm
        if converged:
            return Status.CONVERGED, le + ae
        if not stepped:
            return code, math.inf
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
def scan(x, voltage, problem, actuator, out):
    """Apex radius, lens radius and the actuator's extremes over its stage points at the recorded
    stretches (hoop stress with the Maxwell term and the branches, true field, ds1/dl1)."""
    design = problem.design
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
        s1, s2, s11, s12, s22, q = viscous_stresses_at(l1, l2, voltage, design.material, actuator.history, p, problem.branches)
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
def apex_rho(x, problem, lens):
    """``rho/A = s1(l0, l0) / (P l0)`` with the first point's state (eq 17 at R -> 0)."""
    s = viscous_stresses_at(x[0], x[0], 0.0, problem.design.material, lens.history, 0, problem.branches)[0]
    return s / (x[1] * x[0])


@jit
def solve_at(x, voltage_from, voltage_to, problem, work):
    """Newton at ``voltage_to`` from ``x`` (solved at ``voltage_from``) with the histories fixed;
    on failure, continuation in voltage with halved increments (at most 12 halvings)."""
    x_start = np.empty(3)
    for i in range(3):
        x_start[i] = x[i]
    code, error = viscous_newton(x, voltage_to, problem, work)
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
        code, error = viscous_newton(x, target, problem, work)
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
def time_step(x, predicted, dt, voltage_from, voltage_to, problem, work, record):
    """One time step from the last solved time: histories, solve, record (not yet completed).

    ``predicted`` (if its first entry is > 0) is a guess for the new unknowns (extrapolated in
    time); if Newton fails from it, the step is solved from ``x``, the last solution."""
    branches = problem.branches
    begin_step(work.lens, branches, dt)
    begin_step(work.actuator, branches, dt)
    code = Status.NO_CONVERGENCE
    error = math.inf
    if predicted[0] > 0.0:
        x_guess = predicted.copy()
        code, error = viscous_newton(x_guess, voltage_to, problem, work)
        if code == Status.CONVERGED:
            for i in range(3):
                x[i] = x_guess[i]
    if code != Status.CONVERGED:
        code, error = solve_at(x, voltage_from, voltage_to, problem, work)
    if code != Status.CONVERGED:
        return code
    lens_part(x[0], x[1], problem, work, True)
    record.apex_height = -work.y[3]  # z(1) with z(0) = 0: the cap's height over its rim, over A
    actuator_part(x[2], voltage_to, problem, work, True)
    work.counts[1] += 1
    record.status = Status.CONVERGED
    record.voltage = voltage_to
    record.rho = apex_rho(x, problem, work.lens)
    scan(x, voltage_to, problem, work.actuator, record)
    record.embedded_error = error
    return Status.CONVERGED


#: The failure's place inside its time step: to this fraction of the step.
LOCATE_TOLERANCE = 1e-9
#: Trials of the failure's location inside its step (Illinois; bisection where a trial has no state).
LOCATE_TRIALS = 60


@jit
def _trial_margin(
    fraction, dt, previous_voltage, voltage, x_from, x_to, problem, work, saved, prestress, tension_reading, x_try, probe
):
    """The margin at ``fraction`` of the time step from the saved state (restored first), the
    unknowns predicted on the line from ``x_from`` to ``x_to``: ``(margin, status, mode, where)``."""
    copy_membrane(saved.lens, work.lens)
    copy_membrane(saved.actuator, work.actuator)
    predicted = np.empty(3)
    for i in range(3):
        x_try[i] = x_from[i]
        predicted[i] = x_from[i] + fraction * (x_to[i] - x_from[i]) if x_to[0] > 0.0 else 0.0
    v_mid = previous_voltage + fraction * (voltage - previous_voltage)
    code = time_step(x_try, predicted, fraction * dt, previous_voltage, v_mid, problem, work, probe)
    if code != Status.CONVERGED:
        return -math.inf, code, code, math.nan
    value, mode, where = margin(probe, problem.design, prestress, tension_reading)
    return value, code, mode, where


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
    the quasi-static branch) is located inside its time step (to LOCATE_TOLERANCE of it: the
    Illinois method on the margin against the step's fraction, bisection where a trial has no
    state) and written to ``failure[0]``; with ``stop_at_failure`` the history ends there.
    Returns the number of solved times. The equilibrium network of both membranes is
    ``design.material``.
    """
    n_branches = branches.shape[0]
    n_times = times.shape[0]
    problem = CreepProblem(design, branches, settings)
    work = make_workspace(settings, n_branches)
    saved = make_workspace(settings, n_branches)
    elastic = branches.copy()
    for b in range(n_branches):
        elastic[b, 0] = 0.0
    x_saved = np.empty(3)
    x_try = np.empty(3)
    x_end = np.empty(3)
    probe = np.zeros(1, CREEP_DTYPE)
    prestress = membrane_stresses(design.prestretch, design.prestretch, design.material)[0]
    failure[0].status = Status.NO_FAILURE
    failure[0].time = math.nan
    failure[0].voltage = math.nan
    failure[0].radius = math.nan
    failure[0].rho = math.nan
    failure[0].lens_radius = math.nan
    failure[0].index = n_times
    rest = CreepProblem(design, elastic, settings)
    code, error = viscous_newton(x, 0.0, rest, work)
    if code != Status.CONVERGED:
        for n in range(n_times):
            out[n].status = code
        failure[0].status = code
        failure[0].index = 0
        return 0
    lens_part(x[0], x[1], rest, work, True)
    actuator_part(x[2], 0.0, rest, work, True)
    relax(work.lens)
    relax(work.actuator)
    previous_time = times[0]
    previous_voltage = 0.0
    previous_margin = math.inf
    failed = False
    x_older = np.zeros(3)
    x_oldest = np.zeros(3)
    predicted = np.zeros(3)
    previous_dt = 0.0
    older_dt = 0.0
    counts = work.counts
    for n in range(n_times):
        dt = times[n] - previous_time
        # extrapolation in time from the last three solutions (two, after a jump; none across one)
        predicted[0] = 0.0
        if dt > 0.0 and previous_dt > 0.0 and n >= 2:
            if older_dt > 0.0 and n >= 3:
                # Lagrange through (-previous_dt - older_dt, x_oldest), (-previous_dt, x_older), (0, x)
                t0 = -previous_dt - older_dt
                t1 = -previous_dt
                w0 = dt * (dt - t1) / ((t0 - t1) * t0)
                w1 = dt * (dt - t0) / ((t1 - t0) * t1)
                w2 = (dt - t0) * (dt - t1) / (t0 * t1)
                for i in range(3):
                    predicted[i] = w0 * x_oldest[i] + w1 * x_older[i] + w2 * x[i]
            else:
                for i in range(3):
                    predicted[i] = x[i] + (x[i] - x_older[i]) * (dt / previous_dt)
        copy_membrane(work.lens, saved.lens)
        copy_membrane(work.actuator, saved.actuator)
        for i in range(3):
            x_saved[i] = x[i]
        before = counts[0]
        shots_before = counts[1]
        record = out[n]
        record.time = times[n]
        code = time_step(x, predicted, dt, previous_voltage, voltages[n], problem, work, record)
        record.newton_iterations = counts[0] - before
        if code == Status.CONVERGED:
            value, mode, where = margin(record, design, prestress, tension_reading)
        else:
            value, mode, where = -math.inf, code, math.nan
        if not failed and value <= 0.0:
            failed = True
            fail_mode = mode
            fail_where = where
            fail_rho = record.rho if code == Status.CONVERGED else math.nan
            fail_radius = record.lens_radius if code == Status.CONVERGED else math.nan
            # locate the failure in (previous time, this time]: margin > 0 at low, <= 0 at high
            low = 0.0
            high = 1.0
            f_low = previous_margin
            f_high = value
            if previous_margin > 0.0 and (dt > 0.0 or voltages[n] != previous_voltage):
                for i in range(3):
                    x_end[i] = x[i] if code == Status.CONVERGED else 0.0
                side = 0
                for _ in range(LOCATE_TRIALS):
                    if math.isfinite(f_low) and math.isfinite(f_high) and f_high < f_low:
                        middle = high - f_high * (high - low) / (f_high - f_low)
                        if not (low < middle < high):
                            middle = 0.5 * (low + high)
                    else:
                        middle = 0.5 * (low + high)
                    m_mid, c_mid, mode_mid, where_mid = _trial_margin(
                        middle,
                        dt,
                        previous_voltage,
                        voltages[n],
                        x_saved,
                        x_end,
                        problem,
                        work,
                        saved,
                        prestress,
                        tension_reading,
                        x_try,
                        probe[0],
                    )
                    if m_mid > 0.0:
                        low = middle
                        f_low = m_mid
                        if side == 1:
                            f_high *= 0.5
                        side = 1
                    else:
                        high = middle
                        f_high = m_mid
                        if side == -1:
                            f_low *= 0.5
                        side = -1
                        fail_mode = mode_mid
                        fail_where = where_mid
                        fail_rho = probe[0].rho if c_mid == Status.CONVERGED else math.nan
                        fail_radius = probe[0].lens_radius if c_mid == Status.CONVERGED else math.nan
                    if high - low <= LOCATE_TOLERANCE:
                        break
                # back to the end of the step (the history goes on from there)
                copy_membrane(saved.lens, work.lens)
                copy_membrane(saved.actuator, work.actuator)
                if code == Status.CONVERGED:
                    for i in range(3):
                        x[i] = x_saved[i]
                    time_step(x, x_end, dt, previous_voltage, voltages[n], problem, work, record)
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
        complete_step(work.lens, branches, dt)
        complete_step(work.actuator, branches, dt)
        previous_time = times[n]
        previous_voltage = voltages[n]
        previous_margin = value
        older_dt = previous_dt
        previous_dt = dt
        for i in range(3):
            x_oldest[i] = x_older[i]
            x_older[i] = x_saved[i]
    return n_times
