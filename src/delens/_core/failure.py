"""The failure voltage of a design as a root, along a voltage ramp from the rest state.

Failure (Sec. V of the paper): loss of tension (LT), the hoop stress ``s2`` of the actuator
(with its Maxwell term) reaching 0, anywhere in the actuator or only at the frame; electrical
breakdown (EB), the true field ``e = phi l1 l2`` reaching the breakdown strength anywhere.
Each condition is a continuous function of the voltage; the failure voltage is its root, found
by the Illinois method inside the bracket the continuation brings, not read off a grid.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.arrays import copy_into
from delens._core.bordered import margin, margin_radius
from delens._core.branch import clear_branch_end, follow_branch, make_crossings
from delens._core.codes import BranchEnd, Mode, Search, Status
from delens._core.continuation import (
    MAX_CONTINUATION_STEPS,
    evaluate,
    lens_edge,
    make_scan,
    solve_rest,
    voltage_scale,
)
from delens._core.illinois import illinois_update, secant_point
from delens._core.interior_end import interior_end_from
from delens._core.lens import apex_radius_of_curvature
from delens._core.material import jit, jit_separate, membrane_stresses
from delens._core.newton import clear_counters, make_workspace, newton
from delens._core.records import BRANCH_END_DTYPE, NO_BREAKDOWN

#: The ramp hands the branch to :func:`delens._core.branch.follow_branch` once its voltage step
#: has been halved below this fraction of the voltage scale without a converged solve.
BRANCH_SWITCH = 1e-4


@jit
def voltage_ceiling(design):
    """Where the ramp gives up looking for a failure: 50 times the larger rough estimate."""
    prestretch = design.prestretch
    prestress = membrane_stresses(prestretch, prestretch, design.material)[0]
    return 50.0 * max(math.sqrt(prestress / prestretch**3), design.breakdown_field / prestretch**2)


@jit_separate
def failure_root(condition, tension_reading, end_a, end_b, design, settings, work, x_root, scan):
    """The voltage where ``margin`` of ``condition`` vanishes between the bracket's ends
    ``end_a`` and ``end_b``, each ``(voltage, margin, solution x)``.

    Illinois (modified regula falsi, :mod:`delens._core.illinois`) on the voltage; each trial
    is a Newton solve warm-started by linear interpolation of the bracketing solutions. Returns
    ``(status, voltage, radius)``; ``x_root`` receives the solution there.
    """
    a, fa, x_a = end_a
    b, fb, x_b = end_b
    xa = x_a.copy()
    xb = x_b.copy()
    side = 0
    c = b
    radius = math.nan
    for _ in range(100):
        c_new = secant_point(a, fa, b, fb)
        if not (min(a, b) < c_new < max(a, b)):
            c_new = 0.5 * (a + b)
        weight = (c_new - a) / (b - a)
        for i in range(3):
            x_root[i] = xa[i] + weight * (xb[i] - xa[i])
        code = newton(x_root, c_new, design, settings, work)
        if code == Status.CONVERGED:
            code = evaluate(x_root, c_new, design, settings, work, scan)
        if code != Status.CONVERGED:
            return code, c_new, math.nan
        fc = margin(condition, tension_reading, design, scan)
        radius = margin_radius(condition, tension_reading, design, scan)
        done = abs(c_new - c) <= 1e-13 * (1.0 + abs(c_new)) or fc == 0.0
        c = c_new
        if done:
            return Status.CONVERGED, c, radius
        a, fa, b, fb, side, moved = illinois_update(a, fa, b, fb, c, fc, side)
        if moved:
            copy_into(xa, xb)
        copy_into(xb, x_root)
        if abs(b - a) <= 1e-14 * (1.0 + abs(b)):
            return Status.CONVERGED, c, radius
    return Status.NO_CONVERGENCE, c, radius


@jit
def clear_failure(out):
    """The record before a solve: NaN numbers, zero counters, nothing found, nothing run."""
    out.status = Status.BAD_INPUT
    out.mode = Mode.NONE
    out.voltage = math.nan
    out.radius = math.nan
    out.rest_apex_stretch = math.nan
    out.rest_pressure = math.nan
    out.rest_frame_stretch = math.nan
    out.rest_rho = math.nan
    out.rest_lens_radius = math.nan
    out.apex_stretch = math.nan
    out.pressure = math.nan
    out.frame_stretch = math.nan
    out.rho = math.nan
    out.lens_radius = math.nan
    out.lt_voltage = math.nan
    out.lt_radius = math.nan
    out.eb_voltage = math.nan
    out.eb_radius = math.nan
    out.newton_iterations = 0
    out.lens_shots = 0
    out.actuator_shots = 0
    out.continuation_steps = 0
    out.embedded_error = math.nan
    out.rest_status = Status.NOT_STARTED
    out.end_status = Status.NOT_STARTED
    out.end_voltage = math.nan
    out.emi_voltage = math.nan
    out.emi_radius = math.nan
    out.search = Search.NONE


@jit
def _store_failure_state(x, design, out):
    out.apex_stretch = x[0]
    out.pressure = x[1]
    out.frame_stretch = x[2]
    out.rho = apex_radius_of_curvature(x[0], x[1], design.material)


@jit
def _store_counters(counters, out):
    out.newton_iterations = counters[0].newton_iterations
    out.lens_shots = counters[0].lens_shots
    out.actuator_shots = counters[0].actuator_shots


@jit
def failure_kernel(design, tension_reading, both_modes, settings, out):
    """:func:`ramp_search` in a workspace of its own."""
    ramp_search(design, tension_reading, both_modes, settings, make_workspace(settings.actuator_steps), out)


@jit_separate
def ramp_search(design, tension_reading, both_modes, settings, work, out):
    """Rest state, continuation in voltage and the failure-limited state; fills the record
    ``out`` (:data:`delens._core.records.FAILURE_DTYPE`). The counters of ``work`` start at zero
    (a budget of its own).

    With ``both_modes`` the continuation goes on after the first failure until the other
    condition is met too (both voltages are then reported; the failure is still the first).
    A ramp that stops short of any failure tries the branch's end inside the actuator from its
    last state (:func:`delens._core.interior_end.interior_end_from`).
    """
    clear_failure(out)
    out.search = Search.RAMP
    clear_counters(work)
    counters = work.counters
    x = np.empty(3)
    scan = make_scan()
    code = solve_rest(x, design, settings, work)
    out.rest_status = code
    if code == Status.CONVERGED:
        code = evaluate(x, 0.0, design, settings, work, scan)
    if code != Status.CONVERGED:
        out.status = code
        _store_counters(counters, out)
        return
    out.rest_apex_stretch = x[0]
    out.rest_pressure = x[1]
    out.rest_frame_stretch = x[2]
    out.rest_rho = apex_radius_of_curvature(x[0], x[1], design.material)
    out.rest_lens_radius = lens_edge(x, design, settings, work)
    margins = np.array([margin(0, tension_reading, design, scan), margin(1, tension_reading, design, scan)])
    crossings = make_crossings()
    found = crossings.found
    found_voltage = crossings.voltage
    found_radius = crossings.radius
    found_x = crossings.state
    if margins[0] <= 0.0:
        out.status = Status.LOSS_OF_TENSION
        out.mode = Mode.LT
        out.voltage = 0.0
        out.radius = margin_radius(0, tension_reading, design, scan)
        _store_failure_state(x, design, out)
        _store_counters(counters, out)  # the rest state's work (the ramp did not start)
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
    final_code = Status.CONVERGED
    root_failed = False
    stalled = False
    while True:
        trial_voltage = voltage + step
        for i in range(3):
            if previous_voltage >= 0.0:
                slope = (x[i] - x_previous[i]) / (voltage - previous_voltage)
                x_trial[i] = x[i] + slope * step
            else:
                x_trial[i] = x[i]
        iterations_before = counters[0].newton_iterations
        code = newton(x_trial, trial_voltage, design, settings, work)
        if code == Status.CONVERGED:
            code = evaluate(x_trial, trial_voltage, design, settings, work, scan)
        if code == Status.WORK_LIMIT:
            final_code = code
            break
        if code != Status.CONVERGED:
            step *= 0.5
            if step < BRANCH_SWITCH * scale:
                final_code = code
                stalled = previous_voltage >= 0.0
                break
            continue
        continuation_steps += 1
        for condition in range(2):
            trial_margins[condition] = margin(condition, tension_reading, design, scan)
        for condition in range(2):
            if not found[condition] and trial_margins[condition] <= 0.0:
                root_code, root_voltage, root_radius = failure_root(
                    condition,
                    tension_reading,
                    (voltage, margins[condition], x),
                    (trial_voltage, trial_margins[condition], x_trial),
                    design,
                    settings,
                    work,
                    x_root,
                    scan,
                )
                if root_code != Status.CONVERGED:
                    final_code = root_code
                    root_failed = True
                    break
                found[condition] = True
                found_voltage[condition] = root_voltage
                found_radius[condition] = root_radius
                copy_into(found_x[condition], x_root)
        if final_code != Status.CONVERGED:
            break
        if found[0] and found[1]:
            break
        if (found[0] or found[1]) and not both_modes:
            break
        if trial_voltage > ceiling:
            final_code = Status.NO_FAILURE
            break
        if continuation_steps >= MAX_CONTINUATION_STEPS:
            final_code = Status.WORK_LIMIT
            break
        copy_into(x_previous, x)
        previous_voltage = voltage
        copy_into(previous_margins, margins)
        copy_into(x, x_trial)
        voltage = trial_voltage
        copy_into(margins, trial_margins)
        if counters[0].newton_iterations - iterations_before <= 3:
            step = min(1.5 * step, 0.5 * scale)
        # Aim the next step just past the predicted crossing, so the bracket is tight.
        for condition in range(2):
            if not found[condition] and margins[condition] < previous_margins[condition]:
                slope = (margins[condition] - previous_margins[condition]) / (voltage - previous_voltage)
                distance = -margins[condition] / slope
                if distance < step:
                    step = max(1.02 * distance + 1e-6 * scale, 1e-3 * scale)
    end = np.empty(1, BRANCH_END_DTYPE)
    clear_branch_end(end)
    if stalled:
        # The voltage stopped being a good parameter: follow the branch on (delens._core.branch).
        z_previous = np.empty(4)
        z_current = np.empty(4)
        copy_into(z_previous[:3], x_previous)
        z_previous[3] = previous_voltage
        copy_into(z_current[:3], x)
        z_current[3] = voltage
        final_code, branch_steps, voltage = follow_branch(
            z_previous, z_current, tension_reading, both_modes, design, settings, work, crossings, end
        )
        continuation_steps += branch_steps
    _store_counters(counters, out)
    out.continuation_steps = continuation_steps
    if end[0].kind != BranchEnd.NONE:
        final_code = Status.ELECTROMECHANICAL_INSTABILITY
        out.emi_voltage = end[0].voltage
        out.emi_radius = end[0].radius
    out.end_status = final_code
    out.end_voltage = voltage
    if found[0]:
        out.lt_voltage = found_voltage[0]
        out.lt_radius = found_radius[0]
    if found[1]:
        out.eb_voltage = found_voltage[1]
        out.eb_radius = found_radius[1]
    if root_failed:
        # A failure root did not converge: a mode found in the same step may not be the first.
        out.status = final_code
        out.mode = Mode.NONE
        return
    if end[0].kind == BranchEnd.ASYMPTOTE and design.breakdown_field < NO_BREAKDOWN and not (found[0] or found[1]):
        # On the frame's runaway the field phi l1(B) b/B grows without bound: a finite breakdown
        # strength is reached before the limit, on a part of the branch this mesh did not resolve.
        out.status = Status.ELECTROMECHANICAL_INSTABILITY
        out.mode = Mode.NONE
        return
    if end[0].kind != BranchEnd.NONE and end[0].voltage < min(found_voltage[0], found_voltage[1]):
        # The branch ends in the instability before LT or EB: the EMI is the first failure.
        out.status = Status.CONVERGED
        out.mode = Mode.EMI
        out.voltage = end[0].voltage
        out.radius = end[0].radius
        x[0] = end[0].apex_stretch
        x[1] = end[0].pressure
        x[2] = end[0].frame_stretch
        _store_failure_state(x, design, out)
        out.lens_radius = lens_edge(x, design, settings, work)
        if end[0].kind == BranchEnd.FOLD:
            newton(x, end[0].voltage, design, settings, work)
        else:
            # The limit voltage is exact; the state is the last one followed (below the limit).
            newton(x, voltage, design, settings, work)
        out.embedded_error = counters[0].embedded_error
        return
    if not (found[0] or found[1]):
        out.status = final_code
        if final_code != Status.NO_FAILURE and continuation_steps > 0:
            # The ramp stopped short of any failure: the branch may end inside the actuator.
            if stalled:
                copy_into(x, z_current[:3])
            interior_end_from(x, voltage, design, tension_reading, settings, work, out)
        return
    first = 0 if found_voltage[0] <= found_voltage[1] else 1
    out.status = Status.CONVERGED
    out.mode = Mode.LT if first == 0 else Mode.EB
    out.voltage = found_voltage[first]
    out.radius = found_radius[first]
    copy_into(x, found_x[first])
    _store_failure_state(x, design, out)
    out.lens_radius = lens_edge(x, design, settings, work)
    newton(x, found_voltage[first], design, settings, work)
    out.embedded_error = counters[0].embedded_error
