"""Rest state, continuation in voltage and the failure voltage as a root (numba kernels).

Failure (Sec. V of the paper): loss of tension (LT), the hoop stress ``s2`` of the actuator
(with its Maxwell term) reaching 0, anywhere in the actuator or only at the frame; electrical
breakdown (EB), the true field ``e = phi l1 l2`` reaching the breakdown strength anywhere.
Each condition is a continuous function of the voltage; the failure voltage is its root, found
by the Illinois method inside the bracket the continuation brings, not read off a grid.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core import status
from delens._core.lens import apex_radius_of_curvature
from delens._core.material import gent_stresses, jit
from delens._core.newton import (
    D_BREAKDOWN,
    D_CAP_VOLUME,
    D_INVERSE_JLIM,
    D_PRESTRETCH,
    D_SIZE,
    SCAN_FIELDS,
    SCAN_FRAME_HOOP,
    SCAN_MAX_FIELD,
    SCAN_MAX_FIELD_RADIUS,
    SCAN_MIN_HOOP,
    SCAN_MIN_HOOP_RADIUS,
    SCAN_MIN_STIFFNESS,
    TENSION_OUTER_EDGE,
    actuator_part,
    make_workspace,
    newton,
)
from delens._core.shots import lens_shot, scan_actuator

MODE_NONE, MODE_LT, MODE_EB, MODE_EMI = -1, 0, 1, 2
#: A continuation that needs more accepted steps than this is reported as not converging.
MAX_CONTINUATION_STEPS = 2000

# Layout of the failure kernel's output vector.
(
    F_STATUS,
    F_MODE,
    F_VOLTAGE,
    F_RADIUS,
    F_REST_APEX,
    F_REST_PRESSURE,
    F_REST_FRAME,
    F_REST_RHO,
    F_REST_EDGE,
    F_APEX,
    F_PRESSURE,
    F_FRAME,
    F_RHO,
    F_EDGE,
    F_LT_VOLTAGE,
    F_LT_RADIUS,
    F_EB_VOLTAGE,
    F_EB_RADIUS,
    F_ITERATIONS,
    F_LENS_SHOTS,
    F_ACTUATOR_SHOTS,
    F_STEPS,
    F_ERROR_ESTIMATE,
    F_REST_STATUS,
    F_END_STATUS,
    F_END_VOLTAGE,
    F_SEARCH,
) = range(27)
FAILURE_FIELDS = 27

# Layout of the equilibrium kernel's output vector.
(
    E_STATUS,
    E_APEX,
    E_PRESSURE,
    E_FRAME,
    E_RHO,
    E_EDGE,
    E_ITERATIONS,
    E_LENS_SHOTS,
    E_ACTUATOR_SHOTS,
    E_STEPS,
    E_ERROR_ESTIMATE,
    E_DETERMINANT,
) = range(12)
E_SCAN = 12
EQUILIBRIUM_FIELDS = E_SCAN + SCAN_FIELDS


@jit
def spherical_cap_guess(design, x):
    """Rest-state initial guess: homogeneous prestretch and the spherical cap of the volume.

    The cap over the prestretched radius ``a`` with volume ``v`` has height ``w`` from
    ``v = pi w (3 a^2 + w^2) / 6`` and radius ``rho = (a^2 + w^2) / (2 w)``; Laplace's law gives
    ``P = s1 / (l0 rho)``.
    """
    a = design[D_PRESTRETCH]
    volume = design[D_CAP_VOLUME]
    w = 2.0 * volume / (math.pi * a * a)
    for _ in range(50):
        f = math.pi * w * (3.0 * a * a + w * w) / 6.0 - volume
        w -= f / (0.5 * math.pi * (a * a + w * w))
    rho = (a * a + w * w) / (2.0 * w)
    l0 = a * math.sqrt(1.0 + (w / a) ** 2)
    s = gent_stresses(l0, l0, design[D_INVERSE_JLIM])[0]
    x[0] = l0
    x[1] = s / (l0 * rho)
    x[2] = a


@jit
def solve_rest(x, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats):
    """The rest state (phi = 0) at the prescribed volume, into ``x``.

    Newton from the spherical-cap guess; if that fails, continuation in the volume from a
    small fraction of it (secant predictor, step halving).
    """
    spherical_cap_guess(design, x)
    code = newton(x, 0.0, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
    if code == status.CONVERGED:
        return code
    local = design.copy()
    target = design[D_CAP_VOLUME]
    fraction = 0.02
    local[D_CAP_VOLUME] = fraction * target
    spherical_cap_guess(local, x)
    code = newton(x, 0.0, local, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
    if code != status.CONVERGED:
        return code
    x_previous = x.copy()
    fraction_previous = -1.0
    x_trial = np.empty(3)
    step = 0.1
    while fraction < 1.0:
        new_fraction = min(1.0, fraction + step)
        for i in range(3):
            if fraction_previous > 0.0:
                slope = (x[i] - x_previous[i]) / (fraction - fraction_previous)
                x_trial[i] = x[i] + slope * (new_fraction - fraction)
            else:
                x_trial[i] = x[i]
        local[D_CAP_VOLUME] = new_fraction * target
        code = newton(x_trial, 0.0, local, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
        if code != status.CONVERGED:
            step *= 0.5
            if step < 1e-4:
                return code
            continue
        x_previous[:] = x
        fraction_previous = fraction
        x[:] = x_trial
        fraction = new_fraction
        step = min(2.0 * step, 0.25)
    return status.CONVERGED


@jit
def evaluate(x, voltage, design, actuator_steps, work, scan):
    """Record the actuator at the solution ``x`` and scan it for the failure conditions."""
    k, vectors, dy, nodes = work[0], work[1], work[2], work[3]
    act_out = np.empty(3)
    code = actuator_part(x[2], voltage, design, actuator_steps, k, vectors, nodes, act_out)
    if code != status.CONVERGED:
        return code
    scan_actuator(nodes, actuator_steps, voltage, design[D_INVERSE_JLIM], k, vectors[0], vectors[2], vectors[3], dy, scan)
    return status.CONVERGED


@jit
def margin(condition, tension_reading, design, scan):
    """Safety margin of a condition, positive while safe: LT (0) hoop stress, EB (1) field gap."""
    if condition == 0:
        if tension_reading == TENSION_OUTER_EDGE:
            return scan[SCAN_FRAME_HOOP]
        return scan[SCAN_MIN_HOOP]
    return design[D_BREAKDOWN] - scan[SCAN_MAX_FIELD]


@jit
def margin_radius(condition, tension_reading, design, scan):
    if condition == 0:
        if tension_reading == TENSION_OUTER_EDGE:
            return design[D_SIZE]
        return scan[SCAN_MIN_HOOP_RADIUS]
    return scan[SCAN_MAX_FIELD_RADIUS]


@jit
def voltage_scale(design):
    """A rough failure voltage: the smaller of the homogeneous LT and EB estimates."""
    prestretch = design[D_PRESTRETCH]
    prestress = gent_stresses(prestretch, prestretch, design[D_INVERSE_JLIM])[0]
    return min(math.sqrt(prestress / prestretch**3), design[D_BREAKDOWN] / prestretch**2)


@jit
def voltage_ceiling(design):
    """Where the ramp gives up looking for a failure: 50 times the larger rough estimate."""
    prestretch = design[D_PRESTRETCH]
    prestress = gent_stresses(prestretch, prestretch, design[D_INVERSE_JLIM])[0]
    return 50.0 * max(math.sqrt(prestress / prestretch**3), design[D_BREAKDOWN] / prestretch**2)


@jit
def failure_root(
    condition,
    tension_reading,
    voltage_a,
    margin_a,
    x_a,
    voltage_b,
    margin_b,
    x_b,
    design,
    steps,
    actuator_steps,
    grading,
    tolerance,
    max_iterations,
    work,
    stats,
    x_root,
    scan,
):
    """The voltage where ``margin`` of ``condition`` vanishes inside ``[voltage_a, voltage_b]``.

    Illinois (modified regula falsi) on the voltage; each trial is a Newton solve warm-started
    by linear interpolation of the bracketing solutions. Returns ``(status, voltage, radius)``;
    ``x_root`` receives the solution there.
    """
    a, fa = voltage_a, margin_a
    b, fb = voltage_b, margin_b
    xa = x_a.copy()
    xb = x_b.copy()
    side = 0
    c = b
    radius = math.nan
    for _ in range(100):
        c_new = b - fb * (b - a) / (fb - fa)
        if not (min(a, b) < c_new < max(a, b)):
            c_new = 0.5 * (a + b)
        weight = (c_new - a) / (b - a)
        for i in range(3):
            x_root[i] = xa[i] + weight * (xb[i] - xa[i])
        code = newton(x_root, c_new, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
        if code == status.CONVERGED:
            code = evaluate(x_root, c_new, design, actuator_steps, work, scan)
        if code != status.CONVERGED:
            return code, c_new, math.nan
        fc = margin(condition, tension_reading, design, scan)
        radius = margin_radius(condition, tension_reading, design, scan)
        done = abs(c_new - c) <= 1e-13 * (1.0 + abs(c_new)) or fc == 0.0
        c = c_new
        if done:
            return status.CONVERGED, c, radius
        if (fc > 0.0) == (fb > 0.0):
            b, fb = c, fc
            xb[:] = x_root
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = b, fb
            xa[:] = xb
            b, fb = c, fc
            xb[:] = x_root
            if side == 1:
                fa *= 0.5
            side = 1
        if abs(b - a) <= 1e-14 * (1.0 + abs(b)):
            return status.CONVERGED, c, radius
    return status.NO_CONVERGENCE, c, radius


@jit
def _store_state(x, design, out, at):
    out[at] = x[0]
    out[at + 1] = x[1]
    out[at + 2] = x[2]
    out[at + 3] = apex_radius_of_curvature(x[0], x[1], design[D_INVERSE_JLIM])


@jit
def lens_edge(x, design, steps, grading, work):
    """``r(1)`` of the lens at the solution ``x`` (over A): the lens radius."""
    k, vectors, no_nodes = work[0], work[1], work[4]
    code, _err = lens_shot(x[0], x[1], design[D_INVERSE_JLIM], steps, grading, k, vectors[0], vectors[1], no_nodes)
    return vectors[1][1]


@jit
def failure_kernel(design, tension_reading, both_modes, steps, actuator_steps, grading, tolerance, max_iterations, out):
    """Rest state, continuation in voltage and the failure-limited state; fills ``out``.

    With ``both_modes`` the continuation goes on after the first failure until the other
    condition is met too (both voltages are then reported; the failure is still the first).
    """
    out[:] = math.nan
    out[F_MODE] = MODE_NONE
    work = make_workspace(actuator_steps)
    stats = np.zeros(5)
    x = np.empty(3)
    scan = np.empty(SCAN_FIELDS)
    code = solve_rest(x, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
    out[F_REST_STATUS] = code
    if code == status.CONVERGED:
        code = evaluate(x, 0.0, design, actuator_steps, work, scan)
    if code != status.CONVERGED:
        out[F_STATUS] = code
        out[F_ITERATIONS : F_LENS_SHOTS + 2] = stats[:3]
        return
    _store_state(x, design, out, F_REST_APEX)
    out[F_REST_EDGE] = lens_edge(x, design, steps, grading, work)
    margins = np.array([margin(0, tension_reading, design, scan), margin(1, tension_reading, design, scan)])
    rest_stiffness = scan[SCAN_MIN_STIFFNESS]
    last_stiffness = rest_stiffness
    found = np.zeros(2, dtype=np.bool_)
    found_voltage = np.full(2, math.inf)
    found_radius = np.full(2, math.nan)
    found_x = np.zeros((2, 3))
    if margins[0] <= 0.0:
        out[F_STATUS] = status.LOSS_OF_TENSION
        out[F_MODE] = MODE_LT
        out[F_VOLTAGE] = 0.0
        out[F_RADIUS] = margin_radius(0, tension_reading, design, scan)
        _store_state(x, design, out, F_APEX)
        return
    scale = voltage_scale(design)
    ceiling = voltage_ceiling(design)
    voltage = 0.0
    previous_voltage = -1.0
    x_previous = x.copy()
    previous_margins = margins.copy()
    x_trial = np.empty(3)
    x_root = np.empty(3)
    trial_margins = np.empty(2)
    step = scale / 8.0
    continuation_steps = 0
    final_code = status.CONVERGED
    root_failed = False
    while True:
        trial_voltage = voltage + step
        for i in range(3):
            if previous_voltage >= 0.0:
                slope = (x[i] - x_previous[i]) / (voltage - previous_voltage)
                x_trial[i] = x[i] + slope * step
            else:
                x_trial[i] = x[i]
        iterations_before = stats[0]
        code = newton(x_trial, trial_voltage, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
        if code == status.CONVERGED:
            code = evaluate(x_trial, trial_voltage, design, actuator_steps, work, scan)
        if code != status.CONVERGED:
            step *= 0.5
            if step < 1e-9 * scale:
                final_code = code
                break
            continue
        continuation_steps += 1
        trial_stiffness = scan[SCAN_MIN_STIFFNESS]
        for condition in range(2):
            trial_margins[condition] = margin(condition, tension_reading, design, scan)
        for condition in range(2):
            if not found[condition] and trial_margins[condition] <= 0.0:
                root_code, root_voltage, root_radius = failure_root(
                    condition,
                    tension_reading,
                    voltage,
                    margins[condition],
                    x,
                    trial_voltage,
                    trial_margins[condition],
                    x_trial,
                    design,
                    steps,
                    actuator_steps,
                    grading,
                    tolerance,
                    max_iterations,
                    work,
                    stats,
                    x_root,
                    scan,
                )
                if root_code != status.CONVERGED:
                    final_code = root_code
                    root_failed = True
                    break
                found[condition] = True
                found_voltage[condition] = root_voltage
                found_radius[condition] = root_radius
                found_x[condition, :] = x_root
        if final_code != status.CONVERGED:
            break
        if found[0] and found[1]:
            break
        if (found[0] or found[1]) and not both_modes:
            break
        if trial_voltage > ceiling:
            final_code = status.NO_FAILURE
            break
        if continuation_steps >= MAX_CONTINUATION_STEPS:
            final_code = status.NO_CONVERGENCE
            break
        x_previous[:] = x
        previous_voltage = voltage
        previous_margins[:] = margins
        x[:] = x_trial
        voltage = trial_voltage
        margins[:] = trial_margins
        last_stiffness = trial_stiffness
        if stats[0] - iterations_before <= 3:
            step = min(1.5 * step, 0.5 * scale)
        # Aim the next step just past the predicted crossing, so the bracket is tight.
        for condition in range(2):
            if not found[condition] and margins[condition] < previous_margins[condition]:
                slope = (margins[condition] - previous_margins[condition]) / (voltage - previous_voltage)
                distance = -margins[condition] / slope
                if distance < step:
                    step = max(1.02 * distance + 1e-6 * scale, 1e-3 * scale)
    out[F_ITERATIONS] = stats[0]
    out[F_LENS_SHOTS] = stats[1]
    out[F_ACTUATOR_SHOTS] = stats[2]
    out[F_STEPS] = continuation_steps
    if (final_code == status.NO_CONVERGENCE or final_code == status.NON_FINITE) and last_stiffness < 0.05 * rest_stiffness:
        # The ramp stalled where ds1/dl1 of eq 19 had nearly vanished: a limit point in phi.
        final_code = status.ELECTROMECHANICAL_INSTABILITY
    out[F_END_STATUS] = final_code
    out[F_END_VOLTAGE] = voltage
    if found[0]:
        out[F_LT_VOLTAGE] = found_voltage[0]
        out[F_LT_RADIUS] = found_radius[0]
    if found[1]:
        out[F_EB_VOLTAGE] = found_voltage[1]
        out[F_EB_RADIUS] = found_radius[1]
    if root_failed:
        # A failure root did not converge: a mode found in the same step may not be the first.
        out[F_STATUS] = final_code
        out[F_MODE] = MODE_NONE
        return
    if not (found[0] or found[1]):
        if final_code == status.ELECTROMECHANICAL_INSTABILITY:
            out[F_STATUS] = status.ELECTROMECHANICAL_INSTABILITY
            out[F_MODE] = MODE_EMI
            out[F_VOLTAGE] = voltage
            _store_state(x, design, out, F_APEX)
            out[F_EDGE] = lens_edge(x, design, steps, grading, work)
        else:
            out[F_STATUS] = final_code
        return
    first = 0 if found_voltage[0] <= found_voltage[1] else 1
    out[F_STATUS] = status.CONVERGED
    out[F_MODE] = MODE_LT if first == 0 else MODE_EB
    out[F_VOLTAGE] = found_voltage[first]
    out[F_RADIUS] = found_radius[first]
    x[:] = found_x[first]
    _store_state(x, design, out, F_APEX)
    out[F_EDGE] = lens_edge(x, design, steps, grading, work)
    newton(x, found_voltage[first], design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
    out[F_ERROR_ESTIMATE] = stats[4]


@jit
def continue_to(x, voltage, target_voltage, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats):
    """Continue the solution ``x`` at ``voltage`` to ``target_voltage`` (secant predictor,
    step halving on failure, growth after easy steps). Returns ``(status, steps taken)``."""
    scale = voltage_scale(design)
    previous_voltage = math.nan
    x_previous = x.copy()
    x_trial = np.empty(3)
    direction = 1.0 if target_voltage >= voltage else -1.0
    step = min(scale / 8.0, abs(target_voltage - voltage))
    taken = 0
    while direction * (target_voltage - voltage) > 0.0:
        trial_voltage = voltage + direction * step
        if direction * (trial_voltage - target_voltage) > 0.0:
            trial_voltage = target_voltage
        for i in range(3):
            if math.isfinite(previous_voltage):
                slope = (x[i] - x_previous[i]) / (voltage - previous_voltage)
                x_trial[i] = x[i] + slope * (trial_voltage - voltage)
            else:
                x_trial[i] = x[i]
        iterations_before = stats[0]
        code = newton(x_trial, trial_voltage, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
        if code != status.CONVERGED:
            step *= 0.5
            if step < 1e-9 * scale:
                return code, taken
            continue
        taken += 1
        x_previous[:] = x
        previous_voltage = voltage
        x[:] = x_trial
        voltage = trial_voltage
        if stats[0] - iterations_before <= 3:
            step = min(1.5 * step, 0.5 * scale)
    return status.CONVERGED, taken


@jit
def _fill_equilibrium(
    code, x, voltage, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats, taken, out
):
    scan = np.empty(SCAN_FIELDS)
    out[:] = math.nan
    if code == status.CONVERGED:
        # A final solve from the converged point fills the error estimate and determinant.
        code = newton(x, voltage, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
    if code == status.CONVERGED:
        code = evaluate(x, voltage, design, actuator_steps, work, scan)
    out[E_STATUS] = code
    out[E_ITERATIONS] = stats[0]
    out[E_LENS_SHOTS] = stats[1]
    out[E_ACTUATOR_SHOTS] = stats[2]
    out[E_STEPS] = taken
    if code != status.CONVERGED:
        return
    out[E_APEX] = x[0]
    out[E_PRESSURE] = x[1]
    out[E_FRAME] = x[2]
    out[E_RHO] = apex_radius_of_curvature(x[0], x[1], design[D_INVERSE_JLIM])
    out[E_EDGE] = lens_edge(x, design, steps, grading, work)
    out[E_ERROR_ESTIMATE] = stats[4]
    out[E_DETERMINANT] = stats[3]
    out[E_SCAN : E_SCAN + SCAN_FIELDS] = scan


@jit
def equilibrium_kernel(design, target_voltage, steps, actuator_steps, grading, tolerance, max_iterations, out, x):
    """The equilibrium at ``target_voltage`` by continuation from the rest state; fills ``out``
    (layout ``E_*``, with the actuator scan from ``E_SCAN``) and the unknowns ``x``.
    """
    work = make_workspace(actuator_steps)
    stats = np.zeros(5)
    code = solve_rest(x, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
    taken = 0
    if code == status.CONVERGED:
        code, taken = continue_to(
            x, 0.0, target_voltage, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats
        )
    _fill_equilibrium(
        code, x, target_voltage, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats, taken, out
    )


@jit
def curve_kernel(design, voltages, steps, actuator_steps, grading, tolerance, max_iterations, out, unknowns):
    """Equilibria along increasing ``voltages`` by one continuation from the rest state.

    ``out[j]`` gets the ``E_*`` layout at ``voltages[j]``, ``unknowns[j]`` the solution x.
    After a failed voltage the rest of the curve is left with that status.
    """
    work = make_workspace(actuator_steps)
    stats = np.zeros(5)
    x = np.empty(3)
    code = solve_rest(x, design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats)
    voltage = 0.0
    for j in range(voltages.shape[0]):
        taken = 0
        if code == status.CONVERGED:
            code, taken = continue_to(
                x, voltage, voltages[j], design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats
            )
            voltage = voltages[j]
        _fill_equilibrium(
            code, x, voltages[j], design, steps, actuator_steps, grading, tolerance, max_iterations, work, stats, taken, out[j]
        )
        unknowns[j, :] = x
        code = int(out[j, E_STATUS])
