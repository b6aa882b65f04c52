"""The branch's singular end at the frame: the electromechanical instability where ``ds1/dl1``
vanishes at ``R = B`` (numba kernels).

Eq 19 is ``dl1/dR = N / (R ds1/dl1)`` with ``N = s2 - s1 + ds1/dl2 (l2 - l1)``. Where the
branch runs into ``ds1/dl1 = 0`` at the frame (``l2 = b/B`` there, eq 12) the profile's slope
is infinite there, ``l1 - l1* ~ sqrt(B - R)``, and the branch ends. A fixed-step shot in R sees
that end as a fold of phi whose location converges only at first order in the actuator step
(the step at the frame straddles the square root), so refining the mesh buys little.

Here the end is solved as such: unknowns ``(l0, P, phi)``, the frame stretch ``l1*(phi)`` the
root of ``ds1/dl1(l1, b/B, phi) = 0``, the three shooting residuals of
:mod:`delens._core.newton`. The actuator shot is regular: from the frame it is integrated in
``l1`` as the independent variable (``dR/dl1 = R ds1/dl1 / N``, ``dl2/dl1 = (l1 - l2)
ds1/dl1 / N``, smooth through ``ds1/dl1 = 0``) over about ``FRAME_PIECE`` of the actuator's
width, then in R to the lens edge as the ordinary shot: both pieces fixed-step Dormand-Prince,
so the end converges at the integrator's order.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.codes import Mode, Status, System, Tension
from delens._core.lens import apex_radius_of_curvature
from delens._core.material import jit, jit_inline, locking_status, material_actuator_stresses, membrane_stresses
from delens._core.newton import DIFFERENCE_STEP, _residual, _solve3, iteration_budget, lens_columns, lens_part
from delens._core.rk45 import NODES_C, STAGES, rhs, rk_step, stage_state, step_result

#: The piece integrated in l1 reaches about this fraction of the actuator's width (B - A) from
#: the frame (its leading-order length, :func:`frame_end_shot`), in this fraction of the
#: actuator steps (at least FRAME_PIECE_MIN_STEPS).
FRAME_PIECE = 0.25
FRAME_PIECE_STEPS = 0.25
FRAME_PIECE_MIN_STEPS = 8
#: A mesh fold is taken for the frame's singular end where ds1/dl1 at the frame there is below
#: this fraction of its value in the prestretched state (and least at the frame).
FRAME_END_GATE = 0.05
#: The frame end must lie within this relative distance in phi of the mesh fold it starts from.
FRAME_END_GAP = 1e-2


@jit
def critical_frame_stretch(guess, voltage, design):
    """``(l1*, d(ds1/dl1)/dl1 there)``: the frame stretch where ``ds1/dl1(l1, b/B, phi)``
    vanishes, by Newton on forward differences from ``guess``; NaNs if it fails."""
    material = design.material
    l2 = design.prestretch
    l1 = guess
    for _ in range(60):
        s11 = material_actuator_stresses(l1, l2, voltage, material)[2]
        delta = 1e-7 * l1
        slope = (material_actuator_stresses(l1 + delta, l2, voltage, material)[2] - s11) / delta
        if not (math.isfinite(slope) and slope != 0.0 and math.isfinite(s11)):
            return math.nan, math.nan
        change = -s11 / slope
        l1 += change
        if not (l1 > 0.0):
            return math.nan, math.nan
        if abs(change) <= 1e-14 * l1 or s11 == 0.0:
            return l1, slope
    return math.nan, math.nan


@jit_inline
def _piece_rhs(l1, y, voltage, material, dy):
    """``(dR/dl1, dl2/dl1)`` of eqs 19, 20 with ``l1`` the independent variable, ``y = (R, l2)``."""
    s1, s2, s11, s12, _s22, q = material_actuator_stresses(l1, y[1], voltage, material)
    if not (q > 0.0):
        return locking_status(material) if q > -math.inf else Status.NON_FINITE
    balance = s2 - s1 + s12 * (y[1] - l1)
    if not (balance != 0.0 and math.isfinite(balance)):
        return Status.NON_FINITE
    dy[0] = y[0] * s11 / balance
    dy[1] = (l1 - y[1]) * s11 / balance
    return Status.CONVERGED


@jit
def _piece(l1, h, steps, y, voltage, material, k, y_stage):
    """``steps`` Dormand-Prince steps of ``h`` in l1 from ``(l1, y)``; ``(status, error)``."""
    code = _piece_rhs(l1, y, voltage, material, k[0])
    if code != Status.CONVERGED:
        return code, math.inf
    total = 0.0
    for step in range(steps):
        here = l1 + step * h
        for stage in range(1, STAGES):
            stage_state(stage, h, y, k, 2, y_stage)
            code = _piece_rhs(here + NODES_C[stage] * h, y_stage, voltage, material, k[stage])
            if code != Status.CONVERGED:
                return code, math.inf
        code, error = step_result(h, 2, k, y_stage, y)
        if code != Status.CONVERGED:
            return code, math.inf
        total += error
        for i in range(2):
            k[0, i] = k[STAGES - 1, i]
    return Status.CONVERGED, total


@jit
def piece_length(voltage, guess, design):
    """The l1 piece's length: ``Delta = sqrt(2 |N| e / (B |s11'|))`` (``s11'`` the slope of
    ds1/dl1 in l1 at l1*, ``e = FRAME_PIECE (B - A)``: the leading order of ``B - R = B |s11'|
    (l1 - l1*)^2 / (2 |N|)``), at most half the distance in l1 where N's linear model vanishes
    (eq 19's numerator must not: l1 turns there). Fixed for a whole solve (a smooth residual)."""
    material = design.material
    l2 = design.prestretch
    l1_star, slope = critical_frame_stretch(guess, voltage, design)
    if not math.isfinite(l1_star):
        return math.nan
    s1, s2, _s11, s12, _s22, _q = material_actuator_stresses(l1_star, l2, voltage, material)
    balance = s2 - s1 + s12 * (l2 - l1_star)
    delta = 1e-7 * l1_star
    s1, s2, _s11, s12, _s22, _q = material_actuator_stresses(l1_star + delta, l2, voltage, material)
    balance_slope = (s2 - s1 + s12 * (l2 - l1_star - delta) - balance) / delta
    length = math.sqrt(2.0 * abs(balance) * FRAME_PIECE * (design.size - 1.0) / (design.size * abs(slope)))
    if balance_slope != 0.0:
        length = min(length, 0.5 * abs(balance / balance_slope))
    return length


@jit
def frame_end_shot(voltage, guess, length, design, settings, work):
    """The actuator shot from a frame at ``ds1/dl1 = 0`` (module docstring) at ``voltage``:
    ``(status, l2(1), s1(1), error estimate, l1*)``. The l1 piece (``length``, from
    :func:`piece_length`) goes towards the side where ``ds1/dl1 > 0``; R must fall along it
    (else ``ELECTROMECHANICAL_INSTABILITY``: not an end of this kind). The R piece's nodes are
    graded towards its start, ``R_k = R_1 - (R_1 - A)(k/n)^2`` (l1 is still steep there)."""
    material = design.material
    size = design.size
    l2 = design.prestretch
    l1_star, slope = critical_frame_stretch(guess, voltage, design)
    if not math.isfinite(l1_star):
        return Status.NO_CONVERGENCE, math.nan, math.nan, math.nan, math.nan
    s1, s2, _s11, s12, _s22, q = material_actuator_stresses(l1_star, l2, voltage, material)
    balance = s2 - s1 + s12 * (l2 - l1_star)
    side = 1.0 if slope > 0.0 else -1.0  # ds1/dl1 > 0 for side (l1 - l1*) > 0
    if not (q > 0.0 and balance * side < 0.0):
        return Status.ELECTROMECHANICAL_INSTABILITY, math.nan, math.nan, math.nan, l1_star
    steps = settings.actuator_steps
    first = max(FRAME_PIECE_MIN_STEPS, int(FRAME_PIECE_STEPS * steps))
    y = work.y
    k = work.k
    y_stage = work.y_stage
    y[0] = size
    y[1] = l2
    code, error = _piece(l1_star, side * length / first, first, y, voltage, material, k, y_stage)
    if code != Status.CONVERGED:
        return code, math.nan, math.nan, math.nan, l1_star
    start = y[0]
    if not (1.0 < start < size):
        return Status.ELECTROMECHANICAL_INSTABILITY, math.nan, math.nan, math.nan, l1_star
    y[0] = l1_star + side * length
    radius = start
    code = rhs(System.ACTUATOR, radius, y, voltage, material, k[0])
    if code != Status.CONVERGED:
        return code, math.nan, math.nan, math.nan, l1_star
    for node in range(1, steps + 1):
        next_radius = start - (start - 1.0) * (node / steps) ** 2
        code, step_error = rk_step(System.ACTUATOR, radius, next_radius - radius, y, voltage, material, k, y_stage, y)
        if code != Status.CONVERGED:
            return code, math.nan, math.nan, math.nan, l1_star
        error += step_error
        radius = next_radius
        for i in range(2):
            k[0, i] = k[STAGES - 1, i]
    s1, _s2, _a, _b, _c, q = material_actuator_stresses(y[0], y[1], voltage, material)
    if not (q > 0.0):
        return (locking_status(material) if q > -math.inf else Status.NON_FINITE), math.nan, math.nan, math.nan, l1_star
    return Status.CONVERGED, y[1], s1, error, l1_star


@jit
def frame_end_newton(z, design, settings, work):
    """Damped Newton on the shooting residuals in ``(l0, P, phi)`` with the frame at
    ``l1*(phi)`` (:func:`frame_end_shot`), from and into ``z = (l0, P, l1(B), phi)``
    (``l1(B)`` the guess of l1*, then l1*). Forward-difference Jacobian (the lens depends on
    ``(l0, P)``, the actuator on phi only). Returns ``(status, error estimate)``."""
    counters = work.counters
    budget = iteration_budget(settings)
    prestretch = design.prestretch
    prestress = membrane_stresses(prestretch, prestretch, design.material)[0]
    residual = np.empty(3)
    trial = np.empty(3)
    jacobian = np.empty((3, 3))
    step = np.empty(3)
    x = np.array([z[0], z[1], z[3]])
    guess = z[2]
    length = piece_length(x[2], guess, design)
    if not (length > 0.0):
        return Status.NO_CONVERGENCE, math.inf
    counters[0].lens_shots += 1
    code, lens_radius, lens_force, volume, lens_error = lens_part(x[0], x[1], design, settings, work)
    if code != Status.CONVERGED:
        return code, math.inf
    counters[0].actuator_shots += 1
    code, act_radius, act_force, act_error, l1_star = frame_end_shot(x[2], guess, length, design, settings, work)
    if code != Status.CONVERGED:
        return code, math.inf
    norm = _residual(lens_radius, lens_force, volume, act_radius, act_force, design, prestress, residual)
    for iteration in range(settings.max_iterations + 1):
        if norm <= settings.tolerance:
            z[0] = x[0]
            z[1] = x[1]
            z[2] = l1_star
            z[3] = x[2]
            return Status.CONVERGED, lens_error + act_error
        if iteration == settings.max_iterations:
            break
        if counters[0].newton_iterations >= budget:
            return Status.WORK_LIMIT, math.inf
        counters[0].newton_iterations += 1
        code = lens_columns(x[0], x[1], lens_radius, lens_force, volume, prestress, design, settings, work, jacobian, False)
        if code != Status.CONVERGED:
            return code, math.inf
        delta = DIFFERENCE_STEP * abs(x[2]) + 1e-12
        counters[0].actuator_shots += 1
        code, r_t, f_t, _e, _l = frame_end_shot(x[2] + delta, l1_star, length, design, settings, work)
        if code != Status.CONVERGED:
            return code, math.inf
        jacobian[0, 2] = -(r_t - act_radius) / (prestretch * delta)
        jacobian[1, 2] = -(f_t - act_force) / (prestress * delta)
        jacobian[2, 2] = 0.0
        for i in range(3):
            trial[i] = -residual[i]
        if not _solve3(jacobian, trial, step):
            return Status.NO_CONVERGENCE, math.inf
        fraction = 1.0
        accepted = False
        for _halving in range(12):
            l0 = x[0] + fraction * step[0]
            pressure = x[1] + fraction * step[1]
            voltage = x[2] + fraction * step[2]
            counters[0].lens_shots += 1
            code, r_l, f_l, v_l, e_l = lens_part(l0, pressure, design, settings, work)
            if code == Status.CONVERGED:
                counters[0].actuator_shots += 1
                code, r_a, f_a, e_a, l_new = frame_end_shot(voltage, l1_star, length, design, settings, work)
            if code == Status.CONVERGED:
                new_norm = _residual(r_l, f_l, v_l, r_a, f_a, design, prestress, trial)
                if new_norm < norm:
                    x[0] = l0
                    x[1] = pressure
                    x[2] = voltage
                    lens_radius, lens_force, volume, lens_error = r_l, f_l, v_l, e_l
                    act_radius, act_force, act_error, l1_star = r_a, f_a, e_a, l_new
                    for i in range(3):
                        residual[i] = trial[i]
                    norm = new_norm
                    accepted = True
                    break
            fraction *= 0.5
        if not accepted:
            return Status.NO_CONVERGENCE, math.inf
    return Status.NO_CONVERGENCE, math.inf


@jit
def at_frame_end(frame_stretch, voltage, design):
    """True where ``(l1(B), phi)`` is a frame end (``ds1/dl1`` at the frame zero to 1e-9 of its
    prestretched value): a state :func:`frame_end_newton` solved."""
    prestretched = material_actuator_stresses(design.prestretch, design.prestretch, 0.0, design.material)[2]
    stiffness = material_actuator_stresses(frame_stretch, design.prestretch, voltage, design.material)[2]
    return abs(stiffness) <= 1e-9 * abs(prestretched)


@jit
def near_frame_end(frame_stretch, voltage, radius, design):
    """True where a mesh fold at ``(l1(B), phi)``, its least ds1/dl1 at ``radius``, is taken for
    the frame end: least at the frame and below ``FRAME_END_GATE`` of its prestretched value."""
    if radius != design.size:
        return False
    prestretched = material_actuator_stresses(design.prestretch, design.prestretch, 0.0, design.material)[2]
    stiffness = material_actuator_stresses(frame_stretch, design.prestretch, voltage, design.material)[2]
    return stiffness < FRAME_END_GATE * prestretched


@jit
def frame_end(z, design, settings, work):
    """The frame end from ``z = (l0, P, l1(B), phi)`` near it (a mesh fold, or a coarser
    level's frame end), into ``z``; accepted (``(True, error estimate)``) within
    ``FRAME_END_GAP`` of the start's phi."""
    start = z[3]
    code, error = frame_end_newton(z, design, settings, work)
    if code != Status.CONVERGED:
        return False, math.inf
    return abs(z[3] - start) <= FRAME_END_GAP * start, error


@jit
def frame_margins(tension_reading, design, frame_stretch, voltage):
    """The LT and EB margins at the frame of a frame end: the hoop stress there (unless tension
    loss is ignored) and the breakdown field less ``phi l1 l2``. The interior of the actuator is
    the mesh fold's, whose scan the search checked (within the fold's mesh error of the end)."""
    s2 = material_actuator_stresses(frame_stretch, design.prestretch, voltage, design.material)[1]
    hoop = 1.0 if tension_reading == Tension.IGNORED else s2
    return hoop, design.breakdown_field - voltage * frame_stretch * design.prestretch


@jit
def checked_frame_end(z, tension_reading, design, settings, work):
    """``(accepted, error, lens_radius)``: the frame end solved from ``z`` (:func:`frame_end`,
    ``z`` updated), accepted only with both margins at the frame positive
    (:func:`frame_margins`) and its lens shot converged (``lens_radius`` its ``r(1)``)."""
    accepted, error = frame_end(z, design, settings, work)
    lens_radius = math.nan
    if accepted:
        hoop, field = frame_margins(tension_reading, design, z[2], z[3])
        accepted = hoop > 0.0 and field > 0.0
    if accepted:
        work.counters[0].lens_shots += 1
        code, lens_radius, _f, _v, _e = lens_part(z[0], z[1], design, settings, work)
        accepted = code == Status.CONVERGED
    return accepted, error, lens_radius


@jit
def to_frame_end(design, tension_reading, settings, work, out):
    """A record ``out`` (``FAILURE_DTYPE``) that ends converged in mode EMI at a mesh fold taken
    for the frame end (:func:`near_frame_end`; not the neo-Hookean runaway's limit B/b) is moved
    to the frame end solved from it (:func:`frame_end`): voltage, state, R/A = B/A, the error
    estimate of its shots. Kept as it was where that solve fails or is not accepted. The work
    is added to the record's counters."""
    if not (out.status == Status.CONVERGED and out.mode == Mode.EMI):
        return
    if out.voltage == 1.0 / design.prestretch or at_frame_end(out.frame_stretch, out.voltage, design):
        return
    if not near_frame_end(out.frame_stretch, out.voltage, out.radius, design):
        return
    counters = work.counters
    iterations = counters[0].newton_iterations
    lens_shots = counters[0].lens_shots
    actuator_shots = counters[0].actuator_shots
    z = np.array([out.apex_stretch, out.pressure, out.frame_stretch, out.voltage])
    accepted, error, lens_radius = checked_frame_end(z, tension_reading, design, settings, work)
    out.newton_iterations += counters[0].newton_iterations - iterations
    out.lens_shots += counters[0].lens_shots - lens_shots
    out.actuator_shots += counters[0].actuator_shots - actuator_shots
    if not accepted:
        return
    out.voltage = z[3]
    out.emi_voltage = z[3]
    out.radius = design.size
    out.emi_radius = design.size
    out.apex_stretch = z[0]
    out.pressure = z[1]
    out.frame_stretch = z[2]
    out.rho = apex_radius_of_curvature(z[0], z[1], design.material)
    out.lens_radius = lens_radius
    out.embedded_error = error
