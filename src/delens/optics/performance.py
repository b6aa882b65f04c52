"""``delens.optical_performance``: the optics of a solved state, typed and validated."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from delens._core.codes import OpticsStatus, Surface
from delens.optics import kernel as k
from delens.optics.image import encircled_energy_radii
from delens.optics.liquids import Liquid, liquid
from delens.optics.membrane import shell_lens
from delens.optics.result import OpticalPerformance, from_vector
from delens.optics.surface import profile_sag, surface_from_nodes, surface_from_unknowns
from delens.optics.wavefront import gauss_pupil
from delens.solver import DEFAULT_SETTINGS, FailureLimit, Settings, State

#: Pupil rays (Gauss-Legendre in rho^2) and fan rays (uniform in rho) of a trace.
DEFAULT_PUPIL_RAYS = 16
DEFAULT_FAN_RAYS = 33
#: Spatial frequencies of the MTF (cycles/mm) unless given: none (the MTF is opt-in).
DEFAULT_MTF_FREQUENCIES_CPMM = ()
#: Encircled-energy fractions, and the search radius: twice the largest ray aberration plus
#: ``EE_MARGIN`` (in lambda/NA; the Airy pattern holds 99 % of its energy within 10).
ENCIRCLED_FRACTIONS = np.array([0.5, 0.8])
EE_MARGIN = 30.0
#: Largest gap between ``refractive_index`` and a named liquid's ``n_d``.
INDEX_TOLERANCE = 5e-4


def _positive(name: str, value, low: float = 0.0, high: float = math.inf, closed_high: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    inside = value > low and (value <= high if closed_high else value < high)
    if not (math.isfinite(value) and inside):
        upper = f"{high:g}]" if closed_high else f"{high:g})"
        raise ValueError(f"{name} must be in ({low:g}, {upper}, got {value!r}")
    return value


def _flag(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _count(name: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not (low <= value <= high):
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


def check_inputs(lens_radius_mm, refractive_index, wavelength_nm, aperture, aperture_mm, medium_index):
    """Validate the optical inputs (``ValueError`` naming the parameter and its range)."""
    lens_radius_mm = _positive("lens_radius_mm", lens_radius_mm)
    medium_index = _positive("medium_index", medium_index, 0.0)
    refractive_index = _positive("refractive_index", refractive_index, medium_index)
    wavelength_nm = _positive("wavelength_nm", wavelength_nm)
    aperture = _positive("aperture", aperture, 0.0, 1.0, closed_high=True)
    aperture_mm = math.nan if aperture_mm is None else _positive("aperture_mm", aperture_mm)
    return lens_radius_mm, refractive_index, wavelength_nm, aperture, aperture_mm, medium_index


def dispersion_indices(refractive_index: float, dispersion=None, abbe_number=None) -> tuple[float, float]:
    """``(n_F, n_C)`` from ``dispersion`` (a liquid's name, a :class:`Liquid`, or a pair
    ``(n_F, n_C)``) or ``abbe_number`` (``n_F - n_C = (n_d - 1) / V``, placed symmetrically
    about ``n_d``: the power difference and the chromatic aberration are exact to first order
    in the dispersion, each line's power to ``|n_F + n_C - 2 n_d| / 2``); ``(nan, nan)`` if
    neither is given."""
    if dispersion is not None and abbe_number is not None:
        raise ValueError("give dispersion or abbe_number, not both")
    if abbe_number is not None:
        v = _positive("abbe_number", abbe_number)
        half = 0.5 * (refractive_index - 1.0) / v
        return refractive_index + half, refractive_index - half
    if dispersion is None:
        return math.nan, math.nan
    if isinstance(dispersion, str):
        dispersion = liquid(dispersion)
    if isinstance(dispersion, Liquid):
        if abs(dispersion.index_d - refractive_index) > INDEX_TOLERANCE:
            raise ValueError(
                f"refractive_index {refractive_index!r} is not the n_d of {dispersion.name} ({dispersion.index_d:.5f}): "
                f"pass refractive_index=delens.optics.liquid({dispersion.name!r}).index_d"
            )
        return dispersion.index_f, dispersion.index_c
    try:
        index_f, index_c = (float(v) for v in dispersion)
    except (TypeError, ValueError):
        raise ValueError(f"dispersion must be a liquid name, a Liquid or (n_F, n_C), got {dispersion!r}") from None
    if not (math.isfinite(index_f) and math.isfinite(index_c) and index_f > 1.0 and index_c > 1.0):
        raise ValueError(f"dispersion (n_F, n_C) must be finite indices above 1, got {dispersion!r}")
    return index_f, index_c


def _frequencies(mtf_frequencies_cpmm) -> np.ndarray:
    values = np.atleast_1d(np.asarray(mtf_frequencies_cpmm if mtf_frequencies_cpmm is not None else (), dtype=np.float64))
    if values.ndim != 1 or np.any(~np.isfinite(values)) or np.any(values < 0.0):
        raise ValueError(f"mtf_frequencies_cpmm must be non-negative finite numbers, got {mtf_frequencies_cpmm!r}")
    return np.ascontiguousarray(values)


def light_vector(refractive_index, medium_index, wavelength_nm, colour) -> np.ndarray:
    """The kernels' light vector (layout ``delens.optics.kernel.L_*``)."""
    light = np.empty(k.LIGHT_FIELDS)
    light[k.L_INDEX] = refractive_index
    light[k.L_MEDIUM_INDEX] = medium_index
    light[k.L_WAVELENGTH_MM] = wavelength_nm * 1e-6
    light[k.L_INDEX_F], light[k.L_INDEX_C] = colour
    return light


def _trace(arrays, light, radius, pupil_rays, fan_rays, frequencies, encircled_energy, max_strehl):
    """Run the kernel on a surface (``light``: :func:`light_vector`) and the extras asked for:
    ``(out, fan, extra)`` for :func:`delens.optics.result.from_vector`."""
    out = np.full(k.OPTICS_FIELDS, math.nan)
    fan = np.full((fan_rays, len(k.FAN_COLUMNS)), math.nan)
    mtf = np.full(len(frequencies), math.nan)
    mtf_status = np.full(len(frequencies), math.nan)
    coefficients = np.full(pupil_rays, math.nan)
    opt_in = (frequencies, int(max_strehl)) if max_strehl or len(frequencies) else None  # None: nothing opt-in compiled
    k.optics_kernel(*arrays, light, radius, gauss_pupil(pupil_rays), opt_in, (out, fan, mtf, mtf_status, coefficients))
    radii = (math.nan, math.nan)
    if encircled_energy and int(out[k.O_STATUS]) == OpticsStatus.CONVERGED and math.isfinite(out[k.O_RMS_SPOT_UM]):
        scale = out[k.O_NUMERICAL_APERTURE] / light[k.L_WAVELENGTH_MM]  # lambda/NA per mm
        found = np.full(len(ENCIRCLED_FRACTIONS), math.nan)
        encircled_energy_radii(coefficients, ENCIRCLED_FRACTIONS, 2.0 * out[k.O_MAX_RAY_ABERRATION_MM] * scale + EE_MARGIN, found)
        radii = tuple(1000.0 * found / scale)
    return (
        out,
        fan,
        dict(
            mtf=mtf,
            mtf_status=mtf_status,
            frequencies=tuple(frequencies),
            coefficients=coefficients,
            colour=(float(light[k.L_INDEX_F]), float(light[k.L_INDEX_C])),
            encircled=radii,
            requested=dict(max_strehl=bool(max_strehl), encircled_energy=bool(encircled_energy)),
        ),
    )


def surface_performance(
    r,
    sag,
    slope,
    curvature,
    *,
    refractive_index: float,
    aperture_radius_mm: float,
    wavelength_nm: float = 587.6,
    medium_index: float = 1.0,
    pupil_rays: int = DEFAULT_PUPIL_RAYS,
    fan_rays: int = DEFAULT_FAN_RAYS,
    voltage: float = math.nan,
    state_status: str = "given_surface",
    dispersion=None,
    abbe_number=None,
    mtf_frequencies_cpmm=DEFAULT_MTF_FREQUENCIES_CPMM,
    encircled_energy: bool = False,
    max_strehl: bool = False,
) -> OpticalPerformance:
    """Optics of the biconvex lens of a given surface: nodes ``r`` (increasing from 0, mm),
    the sag from the apex ``sag`` (0 at the apex; ``sag[-1]`` is the centre half-thickness
    w0), ``slope = d sag/dr`` and ``curvature = d2 sag/dr2``."""
    arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in (r, sag, slope, curvature)]
    if len({a.shape for a in arrays}) != 1 or arrays[0].ndim != 1 or len(arrays[0]) < 2:
        raise ValueError("r, sag, slope, curvature must be 1-d arrays of one length >= 2")
    if arrays[0][0] != 0.0 or np.any(np.diff(arrays[0]) <= 0.0):
        raise ValueError("r must start at 0 (the apex) and increase")
    if arrays[1][0] != 0.0 or arrays[2][0] != 0.0:
        raise ValueError("sag and slope must be 0 at the apex (r = 0)")
    refractive_index = _positive("refractive_index", refractive_index, medium_index)
    aperture_radius_mm = _positive("aperture_radius_mm", aperture_radius_mm)
    wavelength_nm = _positive("wavelength_nm", wavelength_nm)
    pupil_rays = _count("pupil_rays", pupil_rays, 4, 512)
    fan_rays = _count("fan_rays", fan_rays, 2, 100_000)
    colour = dispersion_indices(refractive_index, dispersion, abbe_number)
    light = light_vector(refractive_index, medium_index, wavelength_nm, colour)
    flags = _flag("encircled_energy", encircled_energy), _flag("max_strehl", max_strehl)
    out, fan, extra = _trace(arrays, light, aperture_radius_mm, pupil_rays, fan_rays, _frequencies(mtf_frequencies_cpmm), *flags)
    return from_vector(
        out,
        fan,
        state_status=state_status,
        voltage=voltage,
        index=refractive_index,
        medium_index=medium_index,
        wavelength_nm=wavelength_nm,
        fan_columns=k.FAN_COLUMNS,
        **extra,
    )


def state_surface(state: State | FailureLimit, lens_radius_mm: float, settings: Settings | None = None):
    """``(code, r, sag, slope, curvature)`` in mm of a solved state's lens (``SURFACE_*`` code).

    From ``state.lens_profile`` if it has one, else by integrating the lens at the state's own
    unknowns ``(apex_stretch, pressure)`` with ``settings.steps`` and ``settings.grading`` (the
    profile kernel's shot: the same nodes as ``profiles=True``, without re-solving); without
    ``settings``, on the lens mesh the state was solved at (``state.steps``: a refined state
    keeps its refined mesh).
    """
    design = state.design
    scale = float(lens_radius_mm) / design.prestretch  # mm per A: a = (b/B) A is lens_radius_mm
    profile = getattr(state, "lens_profile", None)
    if profile is not None:
        n = len(profile["R"]) + 1
        arrays = [np.empty(n) for _ in range(4)]
        columns = [np.ascontiguousarray(profile[c], dtype=np.float64) for c in ("R", "l1", "r", "theta", "z")]
        sag = np.empty(n - 1)
        profile_sag(columns[0], columns[4], state.apex_stretch, state.pressure, design.kernel_material, sag)
        code = surface_from_nodes(*columns[:4], sag, state.apex_stretch, state.pressure, design.kernel_material, scale, *arrays)
    else:
        if settings is None:
            steps = int(getattr(state, "steps", 0)) or DEFAULT_SETTINGS.steps
            grading = float(DEFAULT_SETTINGS.grading)
        else:
            steps, grading = int(settings.steps), float(settings.grading)
        arrays = [np.empty(steps + 1) for _ in range(4)]
        code = surface_from_unknowns(state.apex_stretch, state.pressure, design.kernel_material, steps, grading, scale, *arrays)
    return int(code), *arrays


def _solved(state) -> bool:
    if isinstance(state, State):
        return state.solved
    return state.status == "converged" and math.isfinite(state.apex_stretch) and math.isfinite(state.pressure)


def optical_performance(
    state: State | FailureLimit,
    *,
    lens_radius_mm: float,
    refractive_index: float,
    wavelength_nm: float = 587.6,
    aperture: float = 0.9,
    aperture_mm: float | None = None,
    medium_index: float = 1.0,
    pupil_rays: int = DEFAULT_PUPIL_RAYS,
    fan_rays: int = DEFAULT_FAN_RAYS,
    settings: Settings | None = None,
    dispersion=None,
    abbe_number=None,
    mtf_frequencies_cpmm=DEFAULT_MTF_FREQUENCIES_CPMM,
    encircled_energy: bool = False,
    max_strehl: bool = False,
    membrane_thickness_mm: float | None = None,
    membrane_index: float | None = None,
) -> OpticalPerformance:
    """Power, focal lengths and aberrations of the lens of a solved state (``docs/optics.md``).

    ``state``: a :class:`delens.State` (``rest_state``, ``equilibrium``; with or without its
    profile) or a :class:`delens.FailureLimit` (its failure-limited state). ``lens_radius_mm``:
    the prestretched lens radius ``a`` in mm (the lens as mounted, before the liquid; 3.80 mm in
    the paper's experiment, Sec. V), so a length ``x/a`` is ``x/a * lens_radius_mm`` mm.
    ``refractive_index``: of the liquid, required (the paper gives none; ``docs/optics.md``).
    ``medium_index``: outside the lens (1: air). ``aperture``: the clear aperture radius as a
    fraction of the current lens radius, in (0, 1]; or ``aperture_mm``, a fixed clear aperture
    radius in mm (then the status is "aperture_outside_lens" where the lens is smaller).
    ``wavelength_nm``: for the wavefront in waves (587.6 nm, the helium d line). ``settings``:
    the lens mesh when the state carries no profile (default: the mesh the state was solved at).
    ``dispersion``: the liquid's dispersion for the colour fields, a named liquid
    (:data:`delens.optics.LIQUID_NAMES`; its ``n_d`` must be ``refractive_index``), a
    :class:`delens.optics.Liquid` or ``(n_F, n_C)``; or ``abbe_number``.

    Opt-in (their cost grows with the wavefront error; NaN without them, and
    ``not_computed`` says why): ``mtf_frequencies_cpmm``, where the MTF is computed
    (cycles/mm; none by default); ``max_strehl=True``, the largest Strehl ratio over the focus
    (a scan of up to 65 foci); ``encircled_energy=True``, the 50 % and 80 % radii (a PSF
    integration out to twice the largest ray aberration, seconds to minutes at tens of waves).

    ``membrane_thickness_mm`` (each elastomer layer before stretching) and ``membrane_index``
    (together): the paraxial power and back focus of the lens with its two membrane shells
    (each computed cap the mid-surface of a shell ``membrane_thickness_mm / l0^2`` thick at the
    apex; :mod:`delens.optics.membrane`), as ``membrane_power_diopters`` and
    ``membrane_focus_shift_mm``; the traced fields stay those of the membrane as a surface.
    """
    lens_radius_mm, refractive_index, wavelength_nm, aperture, aperture_mm, medium_index = check_inputs(
        lens_radius_mm, refractive_index, wavelength_nm, aperture, aperture_mm, medium_index
    )
    if not isinstance(state, (State, FailureLimit)):
        raise ValueError(f"state must be a delens.State or delens.FailureLimit, got {type(state).__name__}")
    if settings is not None and not isinstance(settings, Settings):
        raise ValueError(f"settings must be a delens.Settings, got {type(settings).__name__}")
    pupil_rays = _count("pupil_rays", pupil_rays, 4, 512)
    fan_rays = _count("fan_rays", fan_rays, 2, 100_000)
    colour = dispersion_indices(refractive_index, dispersion, abbe_number)
    frequencies = _frequencies(mtf_frequencies_cpmm)
    encircled_energy = _flag("encircled_energy", encircled_energy)
    max_strehl = _flag("max_strehl", max_strehl)
    membrane = _membrane(membrane_thickness_mm, membrane_index, medium_index)
    out = np.full(k.OPTICS_FIELDS, math.nan)
    fan = np.full((fan_rays, len(k.FAN_COLUMNS)), math.nan)
    common = dict(
        voltage=state.voltage,
        index=refractive_index,
        medium_index=medium_index,
        wavelength_nm=wavelength_nm,
        frequencies=tuple(frequencies),
        colour=colour,
    )
    if not _solved(state):
        out[k.O_STATUS] = OpticsStatus.NO_PROFILE
        return from_vector(out, fan, state_status=state.status, fan_columns=k.FAN_COLUMNS, **common)
    code, r, sag, slope, curvature = state_surface(state, lens_radius_mm, settings)
    if code != Surface.OK:
        out[k.O_STATUS] = (
            OpticsStatus.SURFACE_NOT_SINGLE_VALUED if code == Surface.NOT_SINGLE_VALUED else OpticsStatus.LENS_SHOT_FAILED
        )
        return from_vector(out, fan, state_status=state.status, fan_columns=k.FAN_COLUMNS, **common)
    radius = aperture_mm if math.isfinite(aperture_mm) else aperture * r[-1]
    light = light_vector(refractive_index, medium_index, wavelength_nm, colour)
    out, fan, extra = _trace(
        (r, sag, slope, curvature), light, radius, pupil_rays, fan_rays, frequencies, encircled_energy, max_strehl
    )
    result = from_vector(
        out,
        fan,
        state_status=state.status,
        fan_columns=k.FAN_COLUMNS,
        voltage=state.voltage,
        index=refractive_index,
        medium_index=medium_index,
        wavelength_nm=wavelength_nm,
        **extra,
    )
    if membrane is None:
        return result
    return _with_membrane(result, state.apex_stretch, out, *membrane)


def _membrane(membrane_thickness_mm, membrane_index, medium_index):
    """``None`` or ``(layer thickness, index)``, validated (both or neither)."""
    if membrane_thickness_mm is None and membrane_index is None:
        return None
    if membrane_thickness_mm is None or membrane_index is None:
        raise ValueError("give membrane_thickness_mm and membrane_index together (the shells' thickness and index)")
    return _positive("membrane_thickness_mm", membrane_thickness_mm), _positive("membrane_index", membrane_index, medium_index)


def _with_membrane(result, apex_stretch, out, layer_thickness_mm, shell_index):
    """The result with the membrane fields: the apex shell thickness ``H_layer / l0^2`` and the
    paraxial power and back focus of the lens with both shells (:mod:`delens.optics.membrane`)."""
    shell = layer_thickness_mm / (apex_stretch * apex_stretch)
    power, focus = math.nan, math.nan
    w0 = 0.5 * out[k.O_THICKNESS_MM]
    if math.isfinite(out[k.O_POWER_DIOPTERS]) and shell < min(2.0 * w0, 2.0 * abs(out[k.O_APEX_RADIUS_MM])):
        power, focus = shell_lens(out[k.O_APEX_RADIUS_MM], w0, shell, result.refractive_index, shell_index, result.medium_index)
    shift = focus - (w0 + out[k.O_BACK_FOCAL_LENGTH_MM])
    return replace(
        result,
        membrane_index=float(shell_index),
        membrane_shell_thickness_mm=float(shell),
        membrane_power_diopters=1000.0 * power,
        membrane_focus_shift_mm=float(shift) if math.isfinite(shift) else (0.0 if math.isinf(focus) else math.nan),
    )
