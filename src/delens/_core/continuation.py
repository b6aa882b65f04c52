"""Rest state and continuation in voltage: the equilibrium and the characteristic curve kernels.

Every kernel call is bounded: a continuation takes at most :data:`MAX_CONTINUATION_STEPS`
accepted steps, and all Newton solves of one call share :func:`delens._core.newton.iteration_budget`
iterations; past either the call ends with ``Status.WORK_LIMIT``. The failure search (Sec. V
of the paper) is in :mod:`delens._core.failure`.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.arrays import copy_into
from delens._core.codes import Model, Status
from delens._core.lens import apex_radius_of_curvature
from delens._core.material import jit, jit_separate, locking_status, membrane_stresses
from delens._core.newton import actuator_part, make_workspace, newton
from delens._core.records import SCAN_DTYPE, DesignParameters
from delens._core.shots import lens_shot, scan_actuator

#: A continuation that needs more accepted steps than this ends with ``Status.WORK_LIMIT``.
MAX_CONTINUATION_STEPS = 2000


@jit
def spherical_cap_guess(design, x):
    """Rest-state initial guess: homogeneous prestretch and the spherical cap of the volume.

    The cap over the prestretched radius ``a`` with volume ``v`` has height ``w`` from
    ``v = pi w (3 a^2 + w^2) / 6`` and radius ``rho = (a^2 + w^2) / (2 w)``; Laplace's law gives
    ``P = s1 / (l0 rho)``.
    """
    a = design.prestretch
    volume = design.cap_volume
    w = 2.0 * volume / (math.pi * a * a)
    for _ in range(50):
        f = math.pi * w * (3.0 * a * a + w * w) / 6.0 - volume
        w -= f / (0.5 * math.pi * (a * a + w * w))
    rho = (a * a + w * w) / (2.0 * w)
    l0 = a * math.sqrt(1.0 + (w / a) ** 2)
    s = membrane_stresses(l0, l0, design.material)[0]
    x[0] = l0
    x[1] = s / (l0 * rho)
    x[2] = a


@jit
def with_cap_volume(design, cap_volume):
    """The design with another cap volume (the volume continuation of :func:`solve_rest`)."""
    return DesignParameters(
        design.prestretch, cap_volume, design.size, design.inverse_jlim, design.breakdown_field, design.material
    )


#: A volume continuation of the rest state that stops with the apex's invariant above this
#: fraction of J_lim is reported as ``Status.GENT_LIMIT``: the membrane cannot hold more liquid
#: before its Gent limit (census: 36 designs, J_lim 31-218, b/B 2.7-7.7, v/a^3 1-5, stopped at
#: I/J_lim = 0.93-0.98 with the pressure rising steeply; the scipy baseline timed out on all).
GENT_REST_RATIO = 0.9


@jit
def rest_failure(code, x, design):
    """The status of a volume continuation that stopped at the last converged state ``x``: the
    Gent limit if the apex is near it (:data:`GENT_REST_RATIO`), else the solver's ``code``."""
    apex = x[0]
    material = design.material
    if material.model == Model.GENT:
        inverse_jlim = material.parameters[0]
        invariant = 2.0 * apex * apex + apex**-4 - 3.0
        if inverse_jlim > 0.0 and invariant * inverse_jlim > GENT_REST_RATIO:
            return Status.GENT_LIMIT
    elif 1.0 - membrane_stresses(apex, apex, material)[5] > GENT_REST_RATIO:  # a locking model near its limit
        return locking_status(material)
    return code


@jit
def least_mean_area_stretch(cap_volume):
    """A lower bound of the mean area stretch ``l1 l2`` of the lens membrane holding
    ``cap_volume`` (over A^3), whatever its edge radius: the membrane's area over the area
    ``pi`` of its reference disc, at least that of the hemisphere of this volume (among the
    surfaces spanning a circle and enclosing a given volume with its disc the spherical cap has
    the least area, and among the caps of one volume the hemisphere: ``2 pi a_h^2``,
    ``a_h = (3 v / 2 pi)^(1/3)``)."""
    hemisphere = (3.0 * cap_volume / (2.0 * math.pi)) ** (1.0 / 3.0)
    return 2.0 * hemisphere * hemisphere


@jit
def locked_at_rest(design):
    """The status of a rest state that cannot exist (``GENT_LIMIT``, ``LOCKING_STRETCH``) or
    ``CONVERGED`` (no verdict): some point of the lens membrane has an area stretch ``l1 l2`` at
    least the mean :func:`least_mean_area_stretch`, and the locking models (Gent, Arruda-Boyce)
    lock on ``I1 = l1^2 + l2^2 + (l1 l2)^-2``, least, at a given area stretch, in the equibiaxial
    state: locked there (``q <= 0``), the membrane cannot hold the volume. A bound, found
    before any shot (census, Arruda-Boyce: 5 of the 6 rest states that lock). Only where the
    mean is at least 1: ``I1 >= 2 J + J^-2`` at an area stretch ``J``, increasing in ``J`` from
    ``J = 1`` on only (below 1 a point stretched more than the mean may have the smaller
    ``I1``: no verdict; census, Gent: 21 designs with a rest state have a mean below 1 and
    ``q <= 0`` there)."""
    mean = least_mean_area_stretch(design.cap_volume)
    if not (mean >= 1.0):
        return Status.CONVERGED
    stretch = math.sqrt(mean)
    q = membrane_stresses(stretch, stretch, design.material)[5]
    if q <= 0.0:  # a finite q <= 0 (NaN or -inf: no verdict)
        return locking_status(design.material) if q > -math.inf else Status.CONVERGED
    return Status.CONVERGED


@jit_separate
def solve_rest(x, design, settings, work):
    """The rest state (phi = 0) at the prescribed volume, into ``x``.

    None where the volume cannot be held below the locking stretch (:func:`locked_at_rest`, no
    shot). Newton from the spherical-cap guess; if that fails, continuation in the volume from a
    small fraction of it (secant predictor, step halving). A continuation that stops near the
    Gent limit at the apex ends ``GENT_LIMIT`` (:func:`rest_failure`).
    """
    spherical_cap_guess(design, x)
    locked = locked_at_rest(design)
    if locked != Status.CONVERGED:
        return locked
    code = newton(x, 0.0, design, settings, work)
    if code == Status.CONVERGED or code == Status.WORK_LIMIT:
        return code
    target = design.cap_volume
    fraction = 0.02
    local = with_cap_volume(design, fraction * target)
    spherical_cap_guess(local, x)
    code = newton(x, 0.0, local, settings, work)
    if code != Status.CONVERGED:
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
        local = with_cap_volume(design, new_fraction * target)
        code = newton(x_trial, 0.0, local, settings, work)
        if code == Status.WORK_LIMIT:
            return code
        if code != Status.CONVERGED:
            step *= 0.5
            if step < 1e-4:
                return rest_failure(code, x, design)
            continue
        copy_into(x_previous, x)
        fraction_previous = fraction
        copy_into(x, x_trial)
        fraction = new_fraction
        step = min(2.0 * step, 0.25)
    return Status.CONVERGED


@jit
def make_scan():
    """A one-record array of :data:`delens._core.records.SCAN_DTYPE`, NaN until filled (see
    :func:`delens._core.newton.make_counters` for why an array)."""
    scan = np.empty(1, SCAN_DTYPE)
    scan[0].min_hoop_stress = math.nan
    scan[0].min_hoop_stress_radius = math.nan
    scan[0].frame_hoop_stress = math.nan
    scan[0].max_field = math.nan
    scan[0].max_field_radius = math.nan
    scan[0].frame_field = math.nan
    scan[0].min_stiffness = math.nan
    scan[0].max_gent_ratio = math.nan
    return scan


@jit
def scan_recorded(voltage, design, settings, work, scan):
    """Scan the actuator nodes the last recorded actuator shot left in ``work.nodes`` for the
    failure conditions, into ``scan[0]``."""
    scan_actuator(
        work.nodes,
        settings.actuator_steps,
        voltage,
        design.material,
        work.k,
        work.y_stage,
        work.y_start,
        work.y_try,
        work.dy,
        scan[0],
    )


@jit
def evaluate(x, voltage, design, settings, work, scan):
    """Record the actuator at the solution ``x`` and scan it for the failure conditions."""
    code, _radius, _force, _error = actuator_part(x[2], voltage, design, settings, work, work.nodes)
    if code != Status.CONVERGED:
        return code
    scan_recorded(voltage, design, settings, work, scan)
    return Status.CONVERGED


@jit
def lens_edge(x, design, settings, work):
    """``r(1)`` of the lens at the solution ``x`` (over A): the lens radius."""
    lens_shot(x[0], x[1], design.material, settings.steps, settings.grading, work.k, work.y_stage, work.y, work.no_nodes)
    return work.y[1]


@jit
def voltage_scale(design):
    """A rough failure voltage: the smaller of the homogeneous LT and EB estimates (the
    continuation's step scale)."""
    prestretch = design.prestretch
    prestress = membrane_stresses(prestretch, prestretch, design.material)[0]
    return min(math.sqrt(prestress / prestretch**3), design.breakdown_field / prestretch**2)


@jit_separate
def continue_to(x, voltage, target_voltage, design, settings, work):
    """Continue the solution ``x`` at ``voltage`` to ``target_voltage`` (secant predictor,
    step halving on failure, growth after easy steps). Returns ``(status, steps taken)``;
    ``WORK_LIMIT`` after :data:`MAX_CONTINUATION_STEPS` steps or when the Newton budget is spent."""
    scale = voltage_scale(design)
    previous_voltage = math.nan
    x_previous = x.copy()
    x_trial = np.empty(3)
    direction = 1.0 if target_voltage >= voltage else -1.0
    step = min(scale / 8.0, abs(target_voltage - voltage))
    taken = 0
    while direction * (target_voltage - voltage) > 0.0:
        if taken >= MAX_CONTINUATION_STEPS:
            return Status.WORK_LIMIT, taken
        trial_voltage = voltage + direction * step
        if direction * (trial_voltage - target_voltage) > 0.0:
            trial_voltage = target_voltage
        for i in range(3):
            if math.isfinite(previous_voltage):
                slope = (x[i] - x_previous[i]) / (voltage - previous_voltage)
                x_trial[i] = x[i] + slope * (trial_voltage - voltage)
            else:
                x_trial[i] = x[i]
        iterations_before = work.counters[0].newton_iterations
        code = newton(x_trial, trial_voltage, design, settings, work)
        if code == Status.WORK_LIMIT:
            return code, taken
        if code != Status.CONVERGED:
            step *= 0.5
            if step < 1e-9 * scale:
                return code, taken
            continue
        taken += 1
        copy_into(x_previous, x)
        previous_voltage = voltage
        copy_into(x, x_trial)
        voltage = trial_voltage
        if work.counters[0].newton_iterations - iterations_before <= 3:
            step = min(1.5 * step, 0.5 * scale)
    return Status.CONVERGED, taken


@jit
def clear_equilibrium(out):
    """NaN in every float field, zero counters (``status`` is set by the caller)."""
    out.apex_stretch = math.nan
    out.pressure = math.nan
    out.frame_stretch = math.nan
    out.rho = math.nan
    out.lens_radius = math.nan
    out.newton_iterations = 0
    out.lens_shots = 0
    out.actuator_shots = 0
    out.continuation_steps = 0
    out.embedded_error = math.nan
    out.determinant = math.nan
    out.min_hoop_stress = math.nan
    out.min_hoop_stress_radius = math.nan
    out.frame_hoop_stress = math.nan
    out.max_field = math.nan
    out.max_field_radius = math.nan
    out.frame_field = math.nan
    out.min_stiffness = math.nan
    out.max_gent_ratio = math.nan


@jit
def _fill_equilibrium(code, x, voltage, design, settings, work, taken, out):
    counters = work.counters
    scan = make_scan()
    clear_equilibrium(out)
    if code == Status.CONVERGED:
        # A final solve from the converged point fills the error estimate and determinant.
        code = newton(x, voltage, design, settings, work)
    if code == Status.CONVERGED:
        code = evaluate(x, voltage, design, settings, work, scan)
    out.status = code
    out.newton_iterations = counters[0].newton_iterations
    out.lens_shots = counters[0].lens_shots
    out.actuator_shots = counters[0].actuator_shots
    out.continuation_steps = taken
    if code != Status.CONVERGED:
        return
    out.apex_stretch = x[0]
    out.pressure = x[1]
    out.frame_stretch = x[2]
    out.rho = apex_radius_of_curvature(x[0], x[1], design.material)
    out.lens_radius = lens_edge(x, design, settings, work)
    out.embedded_error = counters[0].embedded_error
    out.determinant = counters[0].determinant
    out.min_hoop_stress = scan[0].min_hoop_stress
    out.min_hoop_stress_radius = scan[0].min_hoop_stress_radius
    out.frame_hoop_stress = scan[0].frame_hoop_stress
    out.max_field = scan[0].max_field
    out.max_field_radius = scan[0].max_field_radius
    out.frame_field = scan[0].frame_field
    out.min_stiffness = scan[0].min_stiffness
    out.max_gent_ratio = scan[0].max_gent_ratio


@jit_separate
def equilibrium_kernel(design, target_voltage, settings, out, x):
    """The equilibrium at ``target_voltage`` by continuation from the rest state; fills the
    record ``out`` (:data:`delens._core.records.EQUILIBRIUM_DTYPE`) and the unknowns ``x``."""
    work = make_workspace(settings.actuator_steps)
    code = solve_rest(x, design, settings, work)
    taken = 0
    if code == Status.CONVERGED:
        code, taken = continue_to(x, 0.0, target_voltage, design, settings, work)
    _fill_equilibrium(code, x, target_voltage, design, settings, work, taken, out)


@jit_separate
def curve_kernel(design, voltages, settings, out, unknowns):
    """Equilibria along increasing ``voltages`` by one continuation from the rest state.

    ``out[j]`` (an :data:`~delens._core.records.EQUILIBRIUM_DTYPE` record) is the state at
    ``voltages[j]``, ``unknowns[j]`` its solution x. After a failed voltage the rest of the
    curve is left with that status; the counters are cumulative along the curve.
    """
    work = make_workspace(settings.actuator_steps)
    x = np.empty(3)
    code = solve_rest(x, design, settings, work)
    voltage = 0.0
    for j in range(voltages.shape[0]):
        taken = 0
        if code == Status.CONVERGED:
            code, taken = continue_to(x, voltage, voltages[j], design, settings, work)
            voltage = voltages[j]
        _fill_equilibrium(code, x, voltages[j], design, settings, work, taken, out[j])
        copy_into(unknowns[j], x)
        code = out[j].status
