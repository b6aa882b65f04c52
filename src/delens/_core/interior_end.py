"""The branch's singular end inside the actuator: the electromechanical instability where the
profile first touches ``ds1/dl1 = 0`` at some ``A < R* < B`` (numba kernels).

Along eq 19, ``dl1/dR = N / (R ds1/dl1)`` with ``N = s2 - s1 + ds1/dl2 (l2 - l1)``, a branch
whose least ds1/dl1 falls to 0 inside the actuator does so where N does not vanish: there
the profile crosses the region ``ds1/dl1 < 0`` of the ``(l1, l2)`` plane at its tip, the point
``(l1*, l2*)(phi)`` where ``ds1/dl1 = 0`` and ``d^2 s1/dl1^2 = 0`` (at fixed l2 and phi).
Integrated in l1 (``dR/dl1 = R ds1/dl1 / N``, ``dl2/dl1 = (l1 - l2) ds1/dl1 / N``, regular
there, the same system as :mod:`delens._core.frame_end`'s piece) the profile is smooth, and
``R - R* ~ (l1 - l1*)^3``: in R the slope is infinite at R* (a cube root), which fixed-step
shots in R straddle, so their folds converge erratically, if at all.

Here that end is solved as such: unknowns ``(l0, P, phi, R*)``, the tip state from phi, the
actuator integrated from ``(R*, l1*, l2*)`` both ways, in l1 over a fixed length, then in R to
the frame (residual ``l2(B) - b/B``, eq 12) and to the lens edge (the three shooting
residuals of :mod:`delens._core.newton`).
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.bordered import solve_small
from delens._core.codes import Mode, Status, System, Tension
from delens._core.frame_end import FRAME_END_GAP, FRAME_END_GATE, FRAME_PIECE, FRAME_PIECE_MIN_STEPS, _piece
from delens._core.lens import apex_radius_of_curvature
from delens._core.material import jit, locking_status, material_actuator_stresses, membrane_stresses
from delens._core.newton import DIFFERENCE_STEP, _residual, iteration_budget, lens_columns, lens_part
from delens._core.rk45 import MAX_STATE, STAGES, rhs, rk_step
from delens._core.shots import actuator_shot


@jit
def _curvature(l1, l2, voltage, material):
    """``(ds1/dl1, d^2 s1/dl1^2, d^3 s1/dl1^3)`` at fixed l2, phi (central differences of ds1/dl1)."""
    h = 1e-4 * l1
    s_minus = material_actuator_stresses(l1 - h, l2, voltage, material)[2]
    s_here = material_actuator_stresses(l1, l2, voltage, material)[2]
    s_plus = material_actuator_stresses(l1 + h, l2, voltage, material)[2]
    return s_here, (s_plus - s_minus) / (2.0 * h), (s_plus - 2.0 * s_here + s_minus) / (h * h)


@jit
def tip_state(l1, l2, voltage, design):
    """``(l1*, l2*, d^3 s1/dl1^3 there)``: the root of ``ds1/dl1 = 0``, ``d^2 s1/dl1^2 = 0``
    by Newton from ``(l1, l2)`` (l2-derivatives by forward differences); NaNs if it fails."""
    material = design.material
    for _ in range(60):
        f1, f2, c = _curvature(l1, l2, voltage, material)
        delta = 1e-7 * l2
        g1, g2, _c = _curvature(l1, l2 + delta, voltage, material)
        a = (g1 - f1) / delta
        b = (g2 - f2) / delta
        det = f2 * b - a * c  # [[f2, a], [c, b]]: d(f1, f2)/d(l1, l2)
        if not (math.isfinite(det) and det != 0.0):
            return math.nan, math.nan, math.nan
        d1 = -(b * f1 - a * f2) / det
        d2 = -(f2 * f2 - c * f1) / det
        l1 += d1
        l2 += d2
        if not (l1 > 0.0 and l2 > 0.0):
            return math.nan, math.nan, math.nan
        if abs(d1) <= 1e-11 * l1 and abs(d2) <= 1e-11 * l2:
            return l1, l2, c
    return math.nan, math.nan, math.nan


@jit
def _balance(l1, l2, voltage, material):
    s1, s2, _s11, s12, _s22, _q = material_actuator_stresses(l1, l2, voltage, material)
    return s2 - s1 + s12 * (l2 - l1)


@jit
def interior_piece_length(voltage, radius, l1, l2, design, settings, work, lengths):
    """The l1 pieces' lengths into ``lengths`` (towards the frame, towards the lens):
    ``(6 |N| e / (R* |s1'''|))^(1/3)`` with ``e`` the least of ``FRAME_PIECE (B - A)`` and
    half the distance of R* to the frame (the lens edge) (the leading order of ``R - R* = R*
    s1''' (l1 - l1*)^3 / (6 N)``), each halved until its piece from the start stays within its
    ``e`` of R* (the cubic model is rough far from the tip). Fixed for a whole solve (a smooth
    residual). False if that fails."""
    material = design.material
    l1_star, l2_star, third = tip_state(l1, l2, voltage, design)
    if not math.isfinite(l1_star):
        return False
    balance = _balance(l1_star, l2_star, voltage, material)
    if not (third != 0.0 and balance != 0.0 and 1.0 < radius < design.size):
        return False
    side = 1.0 if balance > 0.0 else -1.0
    first = max(FRAME_PIECE_MIN_STEPS, settings.actuator_steps // 4)
    y = work.y
    for direction in range(2):
        far = design.size - radius if direction == 0 else radius - 1.0
        extent = min(FRAME_PIECE * (design.size - 1.0), 0.5 * far)
        length = (6.0 * abs(balance) * extent / (radius * abs(third))) ** (1.0 / 3.0)
        sign = side if direction == 0 else -side
        found = False
        for _halving in range(30):
            y[0] = radius
            y[1] = l2_star
            code, _e = _piece(l1_star, sign * length / first, first, y, voltage, material, work.k, work.y_stage)
            if code == Status.CONVERGED and abs(y[0] - radius) <= extent:
                found = True
                break
            length *= 0.5
        if not found:
            return False
        lengths[direction] = length
    return True


@jit
def _node_margins(l1, l2, voltage, material, margins):
    """``margins = (least s2, largest phi l1 l2)`` updated with the node ``(l1, l2)``."""
    margins[0] = min(margins[0], material_actuator_stresses(l1, l2, voltage, material)[1])
    margins[1] = max(margins[1], voltage * l1 * l2)


@jit
def _radial(start, end, steps, y, voltage, material, k, y_stage, margins):
    """``steps`` Dormand-Prince steps in R from ``start`` to ``end``, graded towards the start
    (``R_k = start + (end - start)(k/n)^2``: l1 is still steep there); ``(status, error)``.
    The least hoop stress and the largest field ``phi l1 l2`` over the nodes go into
    ``margins`` (:func:`_node_margins`)."""
    code = rhs(System.ACTUATOR, start, y, voltage, material, k[0])
    if code != Status.CONVERGED:
        return code, math.inf
    radius = start
    total = 0.0
    for node in range(1, steps + 1):
        next_radius = start + (end - start) * (node / steps) ** 2
        code, error = rk_step(System.ACTUATOR, radius, next_radius - radius, y, voltage, material, k, y_stage, y)
        if code != Status.CONVERGED:
            return code, math.inf
        total += error
        radius = next_radius
        _node_margins(y[0], y[1], voltage, material, margins)
        for i in range(2):
            k[0, i] = k[STAGES - 1, i]
    return Status.CONVERGED, total


@jit
def interior_end_shot(voltage, radius, guess, length, design, settings, work, out):
    """The actuator from the tip state at ``R* = radius`` (``guess = (l1, l2)`` near the tip,
    updated to it): ``out = (l1(B), l2(B), l2(1), s1(1), error, least s2, largest phi l1 l2)``
    (the last two over the tip and the shot's nodes); a status. The l1 pieces go
    ``length`` (:func:`interior_piece_length`) from l1*; R must rise towards the frame along
    the outer one and fall along the inner one (else ``ELECTROMECHANICAL_INSTABILITY``: not an end of this kind)."""
    material = design.material
    size = design.size
    l1_star, l2_star, _third = tip_state(guess[0], guess[1], voltage, design)
    if not math.isfinite(l1_star):
        return Status.NO_CONVERGENCE
    guess[0] = l1_star
    guess[1] = l2_star
    q = material_actuator_stresses(l1_star, l2_star, voltage, material)[5]
    balance = _balance(l1_star, l2_star, voltage, material)
    if not (q > 0.0 and balance != 0.0 and 1.0 < radius < size):
        return Status.ELECTROMECHANICAL_INSTABILITY
    side = 1.0 if balance > 0.0 else -1.0  # R rises with side (l1 - l1*)
    margins = work.y_try[:2]
    margins[0] = math.inf
    margins[1] = 0.0
    _node_margins(l1_star, l2_star, voltage, material, margins)
    steps = settings.actuator_steps
    first = max(FRAME_PIECE_MIN_STEPS, steps // 4)
    y = work.y
    k = work.k
    y_stage = work.y_stage
    total = 0.0
    for direction in range(2):
        sign = side if direction == 0 else -side
        y[0] = radius
        y[1] = l2_star
        h = sign * length[direction] / first
        for step in range(first):
            code, error = _piece(l1_star + step * h, h, 1, y, voltage, material, k, y_stage)
            if code != Status.CONVERGED:
                return code
            total += error
            _node_margins(l1_star + (step + 1) * h, y[1], voltage, material, margins)
        start = y[0]
        end = size if direction == 0 else 1.0
        if not ((radius < start < size) if direction == 0 else (1.0 < start < radius)):
            return Status.ELECTROMECHANICAL_INSTABILITY
        y[0] = l1_star + sign * length[direction]
        n = max(FRAME_PIECE_MIN_STEPS, int(steps * abs(end - start) / (size - 1.0)) + 1)
        code, error = _radial(start, end, n, y, voltage, material, k, y_stage, margins)
        if code != Status.CONVERGED:
            return code
        total += error
        if direction == 0:
            out[0] = y[0]
            out[1] = y[1]
    s1, _s2, _a, _b, _c, q = material_actuator_stresses(y[0], y[1], voltage, material)
    if not (q > 0.0):
        return locking_status(material) if q > -math.inf else Status.NON_FINITE
    out[2] = y[1]
    out[3] = s1
    out[4] = total
    out[5] = margins[0]
    out[6] = margins[1]
    return Status.CONVERGED


@jit
def _residual4(lens, act, design, prestress, residual):
    norm = _residual(lens[0], lens[1], lens[2], act[2], act[3], design, prestress, residual)
    residual[3] = (act[1] - design.prestretch) / design.prestretch
    return max(norm, abs(residual[3]))


@jit
def interior_end_newton(x, guess, design, settings, work):
    """Damped Newton on the four residuals in ``x = (l0, P, phi, R*)`` (into ``x``; ``guess``
    the tip state's, updated), forward-difference Jacobian. Returns ``(status, l1(B), error,
    least s2, largest phi l1 l2)`` (the last two over the end's shot)."""
    counters = work.counters
    budget = iteration_budget(settings)
    prestretch = design.prestretch
    prestress = membrane_stresses(prestretch, prestretch, design.material)[0]
    residual = np.empty(4)
    trial = np.empty(4)
    jacobian = np.empty((4, 4))
    step = np.empty(4)
    lens = np.empty(4)
    lens_t = np.empty(4)
    act = np.empty(7)
    act_t = np.empty(7)
    guess_t = np.empty(2)
    length = np.empty(2)
    if not interior_piece_length(x[2], x[3], guess[0], guess[1], design, settings, work, length):
        return Status.NO_CONVERGENCE, math.nan, math.inf, math.nan, math.nan
    counters[0].lens_shots += 1
    code, lens[0], lens[1], lens[2], lens[3] = lens_part(x[0], x[1], design, settings, work)
    if code != Status.CONVERGED:
        return code, math.nan, math.inf, math.nan, math.nan
    counters[0].actuator_shots += 1
    code = interior_end_shot(x[2], x[3], guess, length, design, settings, work, act)
    if code != Status.CONVERGED:
        return code, math.nan, math.inf, math.nan, math.nan
    norm = _residual4(lens, act, design, prestress, residual)
    for iteration in range(settings.max_iterations + 1):
        if norm <= settings.tolerance:
            return Status.CONVERGED, act[0], lens[3] + act[4], act[5], act[6]
        if iteration == settings.max_iterations:
            break
        if counters[0].newton_iterations >= budget:
            return Status.WORK_LIMIT, math.nan, math.inf, math.nan, math.nan
        counters[0].newton_iterations += 1
        code = lens_columns(x[0], x[1], lens[0], lens[1], lens[2], prestress, design, settings, work, jacobian, False)
        if code != Status.CONVERGED:
            return code, math.nan, math.inf, math.nan, math.nan
        jacobian[3, 0] = 0.0
        jacobian[3, 1] = 0.0
        for column in range(2, 4):
            delta = DIFFERENCE_STEP * abs(x[column]) + 1e-12
            counters[0].actuator_shots += 1
            guess_t[0] = guess[0]
            guess_t[1] = guess[1]
            voltage = x[2] + (delta if column == 2 else 0.0)
            radius = x[3] + (delta if column == 3 else 0.0)
            code = interior_end_shot(voltage, radius, guess_t, length, design, settings, work, act_t)
            if code != Status.CONVERGED:
                return code, math.nan, math.inf, math.nan, math.nan
            jacobian[0, column] = -(act_t[2] - act[2]) / (prestretch * delta)
            jacobian[1, column] = -(act_t[3] - act[3]) / (prestress * delta)
            jacobian[2, column] = 0.0
            jacobian[3, column] = (act_t[1] - act[1]) / (prestretch * delta)
        for i in range(4):
            trial[i] = -residual[i]
        if not solve_small(4, jacobian, trial, step):
            return Status.NO_CONVERGENCE, math.nan, math.inf, math.nan, math.nan
        fraction = 1.0
        accepted = False
        for _halving in range(12):
            l0 = x[0] + fraction * step[0]
            pressure = x[1] + fraction * step[1]
            voltage = x[2] + fraction * step[2]
            radius = x[3] + fraction * step[3]
            counters[0].lens_shots += 1
            code, lens_t[0], lens_t[1], lens_t[2], lens_t[3] = lens_part(l0, pressure, design, settings, work)
            if code == Status.CONVERGED:
                counters[0].actuator_shots += 1
                guess_t[0] = guess[0]
                guess_t[1] = guess[1]
                code = interior_end_shot(voltage, radius, guess_t, length, design, settings, work, act_t)
            if code == Status.CONVERGED:
                new_norm = _residual4(lens_t, act_t, design, prestress, trial)
                if new_norm < norm:
                    x[0] = l0
                    x[1] = pressure
                    x[2] = voltage
                    x[3] = radius
                    guess[0] = guess_t[0]
                    guess[1] = guess_t[1]
                    for i in range(4):
                        lens[i] = lens_t[i]
                        residual[i] = trial[i]
                    for i in range(7):
                        act[i] = act_t[i]
                    norm = new_norm
                    accepted = True
                    break
            fraction *= 0.5
        if not accepted:
            return Status.NO_CONVERGENCE, math.nan, math.inf, math.nan, math.nan
    return Status.NO_CONVERGENCE, math.nan, math.inf, math.nan, math.nan


@jit
def interior_end_from(state, voltage, design, tension_reading, settings, work, out):
    """Solve the interior end from the state ``(l0, P, l1(B))`` at ``voltage`` near it (a mesh
    fold, or the last state a failed ramp reached): from its actuator shot's node of least
    ds1/dl1, which must lie inside the actuator (``1 < R < B``) below ``FRAME_END_GATE`` of its
    prestretched value. Accepted within ``FRAME_END_GAP`` of ``voltage``, with the hoop stress
    (as ``tension_reading`` reads it: ignored, at the frame, or anywhere) and the breakdown
    margin positive at the tip and the nodes of the end's shot (a node check: the start's scan refines its extremes); then the record ``out`` (``FAILURE_DTYPE``) is set converged
    in mode EMI there (voltage, state, R/A = R*, the error estimate of its shots) and True is
    returned. The work is added to the record's counters either way."""
    material = design.material
    counters = work.counters
    iterations = counters[0].newton_iterations
    lens_shots = counters[0].lens_shots
    actuator_shots = counters[0].actuator_shots
    nodes = work.nodes
    steps = settings.actuator_steps
    counters[0].actuator_shots += 1
    code, _e = actuator_shot(
        state[2], design.prestretch, design.size, voltage, material, steps, work.k, work.y_stage, work.y, nodes
    )
    accepted = code == Status.CONVERGED
    guess = np.empty(2)
    x = np.empty(4)
    frame_stretch = math.nan
    error = math.inf
    least_hoop = math.nan
    largest_field = math.nan
    if accepted:
        best = math.inf
        for j in range(steps + 1):
            s11 = material_actuator_stresses(nodes[j, 0], nodes[j, 1], voltage, material)[2]
            if s11 < best:
                best = s11
                x[3] = nodes[j, MAX_STATE]
                guess[0] = nodes[j, 0]
                guess[1] = nodes[j, 1]
        prestretched = material_actuator_stresses(design.prestretch, design.prestretch, 0.0, material)[2]
        accepted = best < FRAME_END_GATE * prestretched and 1.0 < x[3] < design.size
    if accepted:
        x[0] = state[0]
        x[1] = state[1]
        x[2] = voltage
        code, frame_stretch, error, least_hoop, largest_field = interior_end_newton(x, guess, design, settings, work)
        accepted = code == Status.CONVERGED and abs(x[2] - voltage) <= FRAME_END_GAP * voltage
    lens_radius = math.nan
    if accepted:
        hoop = least_hoop
        if tension_reading == Tension.IGNORED:
            hoop = 1.0
        elif tension_reading == Tension.OUTER_EDGE:
            hoop = material_actuator_stresses(frame_stretch, design.prestretch, x[2], material)[1]
        accepted = hoop > 0.0 and design.breakdown_field - largest_field > 0.0
    if accepted:
        counters[0].lens_shots += 1
        code, lens_radius, _f, _v, _le = lens_part(x[0], x[1], design, settings, work)
        accepted = code == Status.CONVERGED
    out.newton_iterations += counters[0].newton_iterations - iterations
    out.lens_shots += counters[0].lens_shots - lens_shots
    out.actuator_shots += counters[0].actuator_shots - actuator_shots
    if not accepted:
        return False
    out.status = Status.CONVERGED
    out.mode = Mode.EMI
    out.voltage = x[2]
    out.emi_voltage = x[2]
    out.radius = x[3]
    out.emi_radius = x[3]
    out.apex_stretch = x[0]
    out.pressure = x[1]
    out.frame_stretch = frame_stretch
    out.rho = apex_radius_of_curvature(x[0], x[1], material)
    out.lens_radius = lens_radius
    out.embedded_error = error
    return True


@jit
def to_interior_end(design, tension_reading, settings, work, out):
    """A record ``out`` (``FAILURE_DTYPE``) that ends converged in mode EMI at a mesh fold whose
    least ds1/dl1 lies inside the actuator is moved to the interior end solved from it
    (:func:`interior_end_from`); kept as it was where that fails."""
    if not (out.status == Status.CONVERGED and out.mode == Mode.EMI and 1.0 < out.radius < design.size):
        return
    state = np.array([out.apex_stretch, out.pressure, out.frame_stretch])
    interior_end_from(state, out.voltage, design, tension_reading, settings, work, out)
