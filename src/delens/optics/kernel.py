"""One state's optics as a vector of numbers (numba): the path of both the API and the sweeps.

:func:`optics_kernel` takes a surface (:mod:`delens.optics.surface`, lengths in mm) and fills
``out`` (layout ``O_*``): paraxial quantities from the apex curvature and centre thickness, then
the exact trace of a Gauss pupil (RMS, Zernike, exact Strehl ratio) and a uniform fan
(longitudinal spherical aberration, the check of the pupil's wavefront series, and the brackets
of the wavefront's interior extremes, which are root-found by tracing: the peak-to-valley over
the continuous pupil). :func:`unknowns_kernel` first integrates the lens at ``(l0, P)``.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.codes import FocusScan, MtfStatus, OpticsStatus, Ray, Surface
from delens._core.material import jit_separate, record_material
from delens.optics.compiled import jit
from delens.optics.image import derivative_maxima, otf
from delens.optics.paraxial import seidel_spherical, thick_lens
from delens.optics.pupil import (
    legendre_series,
    max_strehl,
    max_strehl_reference,
    panel_count,
    series_value,
    strehl_error_bound,
    strehl_ratio,
)
from delens.optics.raytrace import axis_crossing, trace_ray
from delens.optics.surface import surface_from_unknowns
from delens.optics.wavefront import (
    aberrations,
    best_focus,
    marechal_strehl,
    pupil_rms,
    sphere_distance,
    sphere_path,
    zernike_terms,
)

# Layout of the output vector.
(
    O_STATUS,
    O_POWER_DIOPTERS,
    O_FOCAL_LENGTH_MM,
    O_BACK_FOCAL_LENGTH_MM,
    O_F_NUMBER,
    O_APEX_RADIUS_MM,
    O_THICKNESS_MM,
    O_LENS_RADIUS_MM,
    O_APERTURE_RADIUS_MM,
    O_RMS_WAVES,
    O_PEAK_TO_VALLEY_WAVES,
    O_MARECHAL_STREHL,
    O_LSA_MM,
    O_BEST_FOCUS_SHIFT_MM,
    O_ZERNIKE_DEFOCUS,
    O_ZERNIKE_SPHERICAL,
    O_ZERNIKE_SECONDARY,
    O_SEIDEL_W040_WAVES,
    O_RAYS,
    O_STREHL,
    O_STREHL_ERROR,
    O_MAX_STREHL,
    O_MAX_STREHL_FOCUS_SHIFT_MM,
    O_WAVEFRONT_FIT_ERROR_WAVES,
    O_SAMPLED_PEAK_TO_VALLEY_WAVES,
    O_RMS_PARAXIAL_WAVES,
    O_NUMERICAL_APERTURE,
    O_RMS_SPOT_UM,
    O_SPOT_FOCUS_SHIFT_MM,
    O_MAX_RAY_ABERRATION_MM,
    O_POWER_F_DIOPTERS,
    O_POWER_C_DIOPTERS,
    O_CHROMATIC_ABERRATION_MM,
) = range(33)
OPTICS_FIELDS = 33
#: Layout of the light vector: the liquid's index, the medium's, the wavelength (mm) and the
#: liquid's indices at the F and C lines (NaN: no colour fields).
(L_INDEX, L_MEDIUM_INDEX, L_WAVELENGTH_MM, L_INDEX_F, L_INDEX_C) = range(5)
LIGHT_FIELDS = 5
#: Illinois iterations for a stationary point of the wavefront (a ray through the focus).
EXTREME_ITERATIONS = 100
#: Columns of the fan output: pupil coordinate, entrance height (mm), axis crossing minus the
#: paraxial focus (mm), wave aberration at the best focus (waves).
FAN_COLUMNS = ("pupil", "height_mm", "longitudinal_aberration_mm", "opd_waves")


@jit
def _ray_status(code):
    """The optics status of a ray that did not make it (an integer: stored in the float output)."""
    if code == Ray.TOTAL_INTERNAL_REFLECTION:
        return OpticsStatus.TOTAL_INTERNAL_REFLECTION.value
    if code == Ray.OUTSIDE_LENS:
        return OpticsStatus.APERTURE_OUTSIDE_LENS.value
    return OpticsStatus.RAY_MISSED_SURFACE.value


@jit
def transverse_aberration(y, t, dy, dt, focus):
    """Height at which the exit ray crosses the plane ``t = focus``."""
    return y + (focus - t) * dy / dt


#: Relative tolerance in height of a stationary point: ``W`` is stationary there, so a height
#: error ``d`` moves it by ``W'' d^2 / 2``, at rounding for ``d`` ~ 1e-8 of the height.
EXTREME_TOLERANCE = 1e-8


@jit_separate
def stationary_wavefront(r, sag, slope, curvature, low, high, e_low, e_high, index, medium_index, focus, chief_path, vertex):
    """The wave aberration (in length) at an interior extreme between entrance heights ``low``
    and ``high``, where the transverse aberration at the focus changes sign (``e_low``,
    ``e_high``): a ray normal to the reference sphere passes through its centre, so ``dW/dh = 0``
    exactly there (Malus-Dupin). Illinois method on the traced ray's transverse aberration, to
    ``EXTREME_TOLERANCE`` of the height; NaN if a ray is lost."""
    a, fa, b, fb = low, e_low, high, e_high
    side = 0
    w = math.nan
    for _ in range(EXTREME_ITERATIONS):
        c = b - fb * (b - a) / (fb - fa)
        code, y, t, dy, dt, path = trace_ray(r, sag, slope, curvature, c, index, medium_index)
        if code != Ray.OK:
            return math.nan
        w = sphere_path(y, t, dy, dt, path, focus, vertex, medium_index) - chief_path
        fc = transverse_aberration(y, t, dy, dt, focus)
        if fc == 0.0 or abs(c - b) <= EXTREME_TOLERANCE * (abs(b) + abs(high)):
            break
        if (fc > 0.0) == (fb > 0.0):
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = b, fb
            b, fb = c, fc
            if side == 1:
                fa *= 0.5
            side = 1
    return w


#: What :func:`trace_surface` leaves for :func:`opt_in_fields` where it did not stop early: the
#: chief ray's optical path, the focus bracket, the exit pupil, the least-RMS and paraxial foci,
#: whether there is an image plane (the MTF's), whether the pupil integral was computed.
NOT_TRACED = (math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, False, False)


@jit_separate
def trace_surface(r, sag, slope, curvature, light, aperture_radius, pupil, outputs, exit_rays):
    """The default fields of :func:`optics_kernel` (everything but the opt-in largest Strehl
    ratio and MTF, left NaN): ``(status, traced)``, ``traced`` for :func:`opt_in_fields`
    (:data:`NOT_TRACED` where the trace stopped early). ``exit_rays``: scratch of
    ``(pupil rays + fan rays, 5)``, the exit rays (rows ``y, t, dy, dt, path``).
    """
    gauss_rho, gauss_weights = pupil
    out, fan, mtf, mtf_status, coefficients = outputs
    index = light[L_INDEX]
    medium_index = light[L_MEDIUM_INDEX]
    wavelength_mm = light[L_WAVELENGTH_MM]
    for i in range(OPTICS_FIELDS):
        out[i] = math.nan
    for i in range(mtf.shape[0]):
        mtf[i] = math.nan
        mtf_status[i] = MtfStatus.NOT_TRACED.value
    for i in range(coefficients.shape[0]):
        coefficients[i] = math.nan
    for i in range(fan.shape[0]):
        for j in range(fan.shape[1]):
            fan[i, j] = math.nan
    edge = r[r.shape[0] - 1]
    w0 = sag[sag.shape[0] - 1]
    apex_curvature = curvature[0]
    power, focal_length, back_focal_length = thick_lens(apex_curvature, 2.0 * w0, index, medium_index)
    out[O_POWER_DIOPTERS] = 1000.0 * power
    out[O_FOCAL_LENGTH_MM] = focal_length
    out[O_BACK_FOCAL_LENGTH_MM] = back_focal_length
    out[O_F_NUMBER] = focal_length / (2.0 * aperture_radius)
    out[O_APEX_RADIUS_MM] = 1.0 / apex_curvature if apex_curvature != 0.0 else math.inf
    out[O_THICKNESS_MM] = 2.0 * w0
    out[O_LENS_RADIUS_MM] = edge
    out[O_APERTURE_RADIUS_MM] = aperture_radius
    out[O_SEIDEL_W040_WAVES] = (
        seidel_spherical(apex_curvature, 2.0 * w0, index, medium_index, aperture_radius) / 8.0 / wavelength_mm
    )
    out[O_RAYS] = 0.0
    if math.isfinite(light[L_INDEX_F]) and math.isfinite(light[L_INDEX_C]):
        power_f, _focal_f, back_f = thick_lens(apex_curvature, 2.0 * w0, light[L_INDEX_F], medium_index)
        power_c, _focal_c, back_c = thick_lens(apex_curvature, 2.0 * w0, light[L_INDEX_C], medium_index)
        out[O_POWER_F_DIOPTERS] = 1000.0 * power_f
        out[O_POWER_C_DIOPTERS] = 1000.0 * power_c
        out[O_CHROMATIC_ABERRATION_MM] = back_c - back_f if math.isfinite(back_c - back_f) else 0.0
    if not (0.0 < aperture_radius <= edge):
        out[O_STATUS] = OpticsStatus.APERTURE_OUTSIDE_LENS.value
        return OpticsStatus.APERTURE_OUTSIDE_LENS.value, NOT_TRACED
    # Exact trace: the Gauss pupil (RMS, Zernike) and the fan (peak-to-valley, LSA).
    count = gauss_rho.shape[0]
    fan_count = fan.shape[0]
    rays = 0
    for i in range(count + fan_count):
        rho = gauss_rho[i] if i < count else (i - count) / (fan_count - 1.0)
        code, y, t, dy, dt, path = trace_ray(r, sag, slope, curvature, rho * aperture_radius, index, medium_index)
        rays += 1
        if code != Ray.OK:
            out[O_RAYS] = rays
            status = _ray_status(code)
            out[O_STATUS] = status
            return status, NOT_TRACED
        exit_rays[i, 0] = y
        exit_rays[i, 1] = t
        exit_rays[i, 2] = dy
        exit_rays[i, 3] = dt
        exit_rays[i, 4] = path
    out[O_RAYS] = rays
    low = math.nan
    high = math.nan
    # The reference sphere passes through the centre of the paraxial exit pupil: the stop (the
    # entrance heights' plane, the front apex) imaged by the back surface, inside the lens.
    exit_pupil = w0
    if w0 > 0.0:
        exit_pupil = w0 + medium_index / ((index - medium_index) * apex_curvature - index / (2.0 * w0))
    chief_path = 2.0 * index * w0 + medium_index * (exit_pupil - w0)
    paraxial_focus = w0 + back_focal_length
    marginal = exit_rays[count + fan_count - 1]
    marginal_focus = axis_crossing(marginal[0], marginal[1], marginal[2], marginal[3])
    values = np.empty(count + fan_count)
    gauss_rays = exit_rays[:count]
    gauss_values = values[:count]
    if math.isinf(paraxial_focus):  # a flat membrane: afocal, the reference is a plane
        focus = math.inf
        out[O_LSA_MM] = 0.0
        out[O_BEST_FOCUS_SHIFT_MM] = 0.0
    else:
        out[O_LSA_MM] = marginal_focus - paraxial_focus
        spread = abs(marginal_focus - paraxial_focus) + 1e-9 * abs(focal_length)
        low = min(marginal_focus, paraxial_focus) - 0.5 * spread
        high = max(marginal_focus, paraxial_focus) + 0.5 * spread
        focus = best_focus(gauss_rays, gauss_weights, low, high, exit_pupil, medium_index)
        if not math.isfinite(focus):
            out[O_STATUS] = OpticsStatus.BEST_FOCUS_NOT_FOUND.value
            return OpticsStatus.BEST_FOCUS_NOT_FOUND.value, NOT_TRACED
        out[O_BEST_FOCUS_SHIFT_MM] = focus - paraxial_focus
    aberrations(exit_rays, chief_path, focus, exit_pupil, medium_index, values)
    for i in range(count + fan_count):
        values[i] /= wavelength_mm
        if not math.isfinite(values[i]):  # a ray misses the reference sphere at the best focus
            out[O_STATUS] = OpticsStatus.BEST_FOCUS_NOT_FOUND.value
            return OpticsStatus.BEST_FOCUS_NOT_FOUND.value, NOT_TRACED
    mean, rms = pupil_rms(gauss_values, gauss_weights)
    defocus, primary, secondary = zernike_terms(gauss_values, gauss_rho, gauss_weights)
    highest = -math.inf
    lowest = math.inf
    for i in range(count + fan_count):
        highest = max(highest, values[i])
        lowest = min(lowest, values[i])
    out[O_SAMPLED_PEAK_TO_VALLEY_WAVES] = highest - lowest
    # Peak-to-valley over the continuous pupil: the ends, and every interior extreme between fan
    # rays whose transverse aberrations at the focus differ in sign, root-found.
    if math.isfinite(focus):
        height = aperture_radius / (fan_count - 1.0)
        previous = math.nan
        for i in range(1, fan_count):
            e = exit_rays[count + i]
            current = transverse_aberration(e[0], e[1], e[2], e[3], focus)
            if i > 1 and (current > 0.0) != (previous > 0.0) and current != 0.0 and previous != 0.0:
                w = (
                    stationary_wavefront(
                        r,
                        sag,
                        slope,
                        curvature,
                        (i - 1) * height,
                        i * height,
                        previous,
                        current,
                        index,
                        medium_index,
                        focus,
                        chief_path,
                        exit_pupil,
                    )
                    / wavelength_mm
                )
                rays += 1
                if not math.isfinite(w):
                    out[O_STATUS] = OpticsStatus.BEST_FOCUS_NOT_FOUND.value
                    return OpticsStatus.BEST_FOCUS_NOT_FOUND.value, NOT_TRACED
                highest = max(highest, w)
                lowest = min(lowest, w)
            previous = current
    out[O_RMS_WAVES] = rms
    out[O_PEAK_TO_VALLEY_WAVES] = highest - lowest
    out[O_MARECHAL_STREHL] = marechal_strehl(rms)
    # The exact Strehl ratio at the least-RMS focus from the Gauss rays' Legendre series; its
    # error from the series' largest deviation at the fan rays.
    legendre_series(gauss_values, gauss_rho, gauss_weights, coefficients)
    fit_error = 0.0
    for i in range(fan_count):
        rho = i / (fan_count - 1.0)
        fit_error = max(fit_error, abs(series_value(coefficients, rho * rho) - values[count + i]))
    strehl = strehl_ratio(coefficients)
    integrable = panel_count(coefficients) > 0  # else the Strehl ratio is NaN: not computed
    out[O_STREHL] = strehl
    out[O_WAVEFRONT_FIT_ERROR_WAVES] = fit_error
    out[O_STREHL_ERROR] = strehl_error_bound(strehl, fit_error)
    # The other convention: the reference sphere at the paraxial focus, piston and Zernike
    # defocus fitted out.
    if math.isinf(focus):
        out[O_RMS_PARAXIAL_WAVES] = rms
    else:
        paraxial = np.empty(count)
        aberrations(gauss_rays, chief_path, paraxial_focus, exit_pupil, medium_index, paraxial)
        mean = 0.0
        power = 0.0
        square = 0.0
        for i in range(count):
            v = paraxial[i] / wavelength_mm
            mean += gauss_weights[i] * v
            power += gauss_weights[i] * v * math.sqrt(3.0) * (2.0 * gauss_rho[i] ** 2 - 1.0)
            square += gauss_weights[i] * v * v
        out[O_RMS_PARAXIAL_WAVES] = math.sqrt(max(square - mean * mean - power * power, 0.0))
    # Image space: the numerical aperture of the marginal ray; the geometric spot, whose RMS
    # radius over the pupil (Gauss rays) is least at the focus -sum(w a k) / sum(w k^2) for the
    # heights a + t k of the rays on the plane at t; the largest ray aberration on the fan at
    # the least-RMS focus.
    marginal_ray = exit_rays[count + fan_count - 1]
    numerical_aperture = medium_index * abs(marginal_ray[2])
    out[O_NUMERICAL_APERTURE] = numerical_aperture
    sum_ak = 0.0
    sum_kk = 0.0
    for i in range(count):
        e = exit_rays[i]
        k_i = e[2] / e[3]
        a_i = e[0] - e[1] * k_i
        sum_ak += gauss_weights[i] * a_i * k_i
        sum_kk += gauss_weights[i] * k_i * k_i
    if sum_kk > 0.0 and math.isfinite(focus):
        plane = -sum_ak / sum_kk
        spread = 0.0
        for i in range(count):
            e = exit_rays[i]
            height = transverse_aberration(e[0], e[1], e[2], e[3], plane)
            spread += gauss_weights[i] * height * height
        out[O_RMS_SPOT_UM] = 1000.0 * math.sqrt(spread)
        out[O_SPOT_FOCUS_SHIFT_MM] = plane - paraxial_focus
        largest = 0.0
        for i in range(fan_count):
            e = exit_rays[count + i]
            largest = max(largest, abs(transverse_aberration(e[0], e[1], e[2], e[3], focus)))
        out[O_MAX_RAY_ABERRATION_MM] = largest
    else:  # afocal: no image plane
        out[O_RMS_SPOT_UM] = math.inf
        out[O_SPOT_FOCUS_SHIFT_MM] = 0.0
        out[O_MAX_RAY_ABERRATION_MM] = 0.0
    out[O_ZERNIKE_DEFOCUS] = defocus
    out[O_ZERNIKE_SPHERICAL] = primary
    out[O_ZERNIKE_SECONDARY] = secondary
    imaged = bool(sum_kk > 0.0 and math.isfinite(focus))
    traced = (chief_path, low, high, exit_pupil, focus, paraxial_focus, imaged, integrable)
    for i in range(fan_count):
        e = exit_rays[count + i]
        rho = i / (fan_count - 1.0)
        fan[i, 0] = rho
        fan[i, 1] = rho * aperture_radius
        fan[i, 2] = (axis_crossing(e[0], e[1], e[2], e[3]) - paraxial_focus) if i > 0 else 0.0
        fan[i, 3] = values[count + i]
    out[O_RAYS] = rays
    for i in range(OPTICS_FIELDS):
        if i == O_POWER_F_DIOPTERS or i == O_POWER_C_DIOPTERS or i == O_CHROMATIC_ABERRATION_MM:
            continue  # NaN without a dispersion
        if i == O_MAX_STREHL or i == O_MAX_STREHL_FOCUS_SHIFT_MM:
            continue  # opt-in: opt_in_fields
        if (i == O_STREHL or i == O_STREHL_ERROR) and not integrable:
            continue  # beyond the pupil rule's panels: not computed
        if i == O_RMS_SPOT_UM and math.isinf(out[i]):
            continue  # a flat membrane has no focus
        if i != O_STATUS and i != O_FOCAL_LENGTH_MM and i != O_BACK_FOCAL_LENGTH_MM and i != O_F_NUMBER and i != O_APEX_RADIUS_MM:
            if not math.isfinite(out[i]):  # inf is the flat membrane's focal length, nothing else
                out[O_STATUS] = OpticsStatus.NON_FINITE.value
                return OpticsStatus.NON_FINITE.value, traced
    out[O_STATUS] = OpticsStatus.CONVERGED.value
    return OpticsStatus.CONVERGED.value, traced


@jit_separate
def opt_in_fields(light, pupil, opt_in, outputs, exit_rays, status, traced):
    """The opt-in fields after :func:`trace_surface` (its ``status`` and ``traced``): the
    largest Strehl ratio over the focus and the MTF; ``opt_in = (frequencies, scan_focus)``
    (:func:`optics_kernel`). Returns the status: ``NON_FINITE`` also where an asked-for largest
    Strehl ratio is not finite (with the MTF then cleared, as for any non-finite field)."""
    frequencies, scan_focus = opt_in
    if status != OpticsStatus.CONVERGED and status != OpticsStatus.NON_FINITE:
        return status  # stopped before the pupil: nothing to add
    chief_path, low, high, exit_pupil, focus, paraxial_focus, imaged, integrable = traced
    gauss_rho, gauss_weights = pupil
    out, _fan, mtf, mtf_status, coefficients = outputs
    medium_index = light[L_MEDIUM_INDEX]
    wavelength_mm = light[L_WAVELENGTH_MM]
    gauss_rays = exit_rays[: gauss_rho.shape[0]]
    strehl = out[O_STREHL]
    if not scan_focus:
        pass  # the largest Strehl ratio over the focus: not asked for (NaN)
    elif math.isinf(focus):
        out[O_MAX_STREHL] = strehl
        out[O_MAX_STREHL_FOCUS_SHIFT_MM] = 0.0
    else:
        e = exit_rays[exit_rays.shape[0] - 1]
        edge_rate = abs(medium_index * sphere_distance(e[0], e[1], e[2], e[3], focus, exit_pupil)[1]) / wavelength_mm
        if scan_focus == FocusScan.REFERENCE:
            best, at, _evaluations = max_strehl_reference(
                gauss_rays, chief_path, low, high, edge_rate, exit_pupil, medium_index, wavelength_mm,
                gauss_rho, gauss_weights, focus, strehl,
            )  # fmt: skip
        else:
            best, at, _evaluations = max_strehl(
                gauss_rays, chief_path, low, high, edge_rate, exit_pupil, medium_index, wavelength_mm,
                gauss_rho, gauss_weights, focus, strehl,
            )  # fmt: skip
        out[O_MAX_STREHL] = best
        out[O_MAX_STREHL_FOCUS_SHIFT_MM] = at - paraxial_focus
    if imaged:
        numerical_aperture = out[O_NUMERICAL_APERTURE]
        # The MTF at the given frequencies: nu = f lambda / (2 NA).
        hessian = derivative_maxima(coefficients)[1] if frequencies.shape[0] > 0 else 0.0
        for j in range(frequencies.shape[0]):
            nu = frequencies[j] * wavelength_mm / (2.0 * numerical_aperture)
            mtf[j] = abs(otf(coefficients, nu, hessian))
            mtf_status[j] = MtfStatus.COMPUTED.value if math.isfinite(mtf[j]) else MtfStatus.OVER_WORK_LIMIT.value
    else:  # afocal: no image plane
        for j in range(frequencies.shape[0]):
            mtf_status[j] = MtfStatus.AFOCAL.value
    if status == OpticsStatus.CONVERGED and scan_focus and integrable:
        if not (math.isfinite(out[O_MAX_STREHL]) and math.isfinite(out[O_MAX_STREHL_FOCUS_SHIFT_MM])):
            status = OpticsStatus.NON_FINITE.value
            out[O_STATUS] = status
    if status == OpticsStatus.NON_FINITE:
        for j in range(mtf.shape[0]):
            mtf[j] = math.nan
            mtf_status[j] = MtfStatus.NOT_TRACED.value
    return status


@jit
def optics_kernel(r, sag, slope, curvature, light, aperture_radius, pupil, opt_in, outputs):
    """Optics of the biconvex lens of surface ``(r, sag, slope, curvature)`` (mm) into ``out``;
    returns the status code.

    ``pupil = (gauss_rho, gauss_weights)``, the Gauss pupil rays; ``outputs = (out, fan, mtf,
    mtf_status, coefficients)``, filled here.

    ``light``: the indices and wavelength (layout ``L_*``); ``aperture_radius`` (mm) is the
    clear aperture; ``fan`` has one row per fan ray (columns ``FAN_COLUMNS``, pupil coordinates
    uniform on [0, 1]) and at least 2 rows; ``coefficients``: the Legendre series of the
    wavefront at the least-RMS focus (:mod:`delens.optics.pupil`; the size of the Gauss pupil).
    ``opt_in``: ``None`` (the default fields only: the largest Strehl ratio and the MTF NaN), or
    ``(frequencies, scan_focus)``: ``mtf[j]``, the MTF at ``frequencies[j]`` (cycles/mm), and
    ``mtf_status[j]`` its :class:`MtfStatus` code; ``scan_focus``, the largest Strehl ratio over
    the focus (a :class:`FocusScan` code: ``SEARCH``; ``REFERENCE``, by the reference path, the
    check; ``NONE``: NaN). ``opt_in is None`` is a type, so numba removes the opt-in branch
    before typing it: a default call compiles none of the opt-in kernels (docs/speed.md).
    Paraxial fields are set whenever the surface is valid; the traced fields are NaN unless the
    status is ``CONVERGED``, and then only the Strehl fields (beyond the pupil rule's panels),
    the largest Strehl ratio (not asked for) and the MTF (``mtf_status``) can be NaN.
    """
    exit_rays = np.empty((pupil[0].shape[0] + outputs[1].shape[0], 5))
    status, traced = trace_surface(r, sag, slope, curvature, light, aperture_radius, pupil, outputs, exit_rays)
    if opt_in is not None:
        status = opt_in_fields(light, pupil, opt_in, outputs, exit_rays, status, traced)
    return status


@jit
def unknowns_kernel(
    apex_stretch,
    pressure,
    material,
    steps,
    grading,
    scale,
    light,
    aperture,
    aperture_mm,
    pupil,
    opt_in,
    outputs,
):
    """Optics of the lens at the unknowns ``(l0, P)``: integrate it (``steps``, ``grading``),
    scale lengths over ``A`` by ``scale`` (mm per A), then :func:`optics_kernel` (``opt_in``
    its). The clear aperture is ``aperture_mm`` if finite, else ``aperture`` times the lens radius."""
    n = steps + 1
    r = np.empty(n)
    sag = np.empty(n)
    slope = np.empty(n)
    curvature = np.empty(n)
    status = OpticsStatus.NO_PROFILE.value
    if math.isfinite(apex_stretch) and math.isfinite(pressure):
        code = surface_from_unknowns(apex_stretch, pressure, material, steps, grading, scale, r, sag, slope, curvature)
        if code == Surface.OK:
            radius = aperture_mm if math.isfinite(aperture_mm) else aperture * r[n - 1]
            return optics_kernel(r, sag, slope, curvature, light, radius, pupil, opt_in, outputs)
        status = (
            OpticsStatus.SURFACE_NOT_SINGLE_VALUED.value
            if code == Surface.NOT_SINGLE_VALUED
            else OpticsStatus.LENS_SHOT_FAILED.value
        )
    out, _fan, mtf, mtf_status, _coefficients = outputs
    for i in range(OPTICS_FIELDS):
        out[i] = math.nan
    for i in range(mtf.shape[0]):
        mtf[i] = math.nan
        mtf_status[i] = MtfStatus.NOT_TRACED.value
    out[O_STATUS] = status
    return status


@jit
def table_kernel(
    prestretch,
    materials,
    valid,
    unknowns,
    steps,
    grading,
    lens_radius_mm,
    light,
    aperture,
    aperture_mm,
    pupil,
    opt_in,
    fan_rays,
    out,
    mtf,
    mtf_status,
):
    """Optics of two states per design (a sweep's table): design ``i`` has the prestretch
    ``prestretch[i]`` and the material ``materials[i]`` (a MATERIAL_DTYPE record); ``unknowns[i]`` holds ``(l0, P)`` at
    rest and at the failure limit (NaN where there is no such state, or ``valid[i]`` false);
    ``out[i, 0]`` and ``out[i, 1]`` get the ``O_*`` vectors, ``mtf[i, 0]`` and ``mtf[i, 1]``
    the MTF at the frequencies of ``opt_in`` (``mtf_status`` its codes; ``opt_in``: of
    :func:`optics_kernel`)."""
    fan = np.empty((fan_rays, 4))
    coefficients = np.empty(pupil[0].shape[0])
    for i in range(prestretch.shape[0]):
        for state in range(2):
            l0 = unknowns[i, 2 * state] if valid[i] else math.nan
            unknowns_kernel(
                l0,
                unknowns[i, 2 * state + 1],
                record_material(materials[i]),
                steps,
                grading,
                lens_radius_mm / prestretch[i],
                light,
                aperture,
                aperture_mm,
                pupil,
                opt_in,
                (out[i, state], fan, mtf[i, state], mtf_status[i, state], coefficients),
            )
