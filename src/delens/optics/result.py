"""The result of :func:`delens.optical_performance` and the names of its statuses."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from delens._core.codes import MtfStatus, OpticsStatus
from delens.optics import kernel as k
from delens.optics.pupil import MAX_PANELS, PANEL_WAVES
from delens.results import ResultMixin

#: Status names by code: ``converged`` (every ray traced), or why the exact trace stopped
#: (:class:`delens._core.codes.OpticsStatus`).
STATUS_NAMES = {code: code.text for code in OpticsStatus}
#: Every optical status name, in code order (the dictionary of the sweep's status columns).
ALL_STATUS_NAMES = OpticsStatus.texts()


#: What each optical status means, in words (``OpticalPerformance.message``).
STATUS_MESSAGES = {
    "converged": "converged: every ray of the clear aperture was traced and the wavefront found at the best focus",
    "total_internal_reflection": "not traced: a ray of the clear aperture is totally internally reflected at the back surface",
    "aperture_outside_lens": "not traced: the clear aperture is larger than the lens",
    "ray_missed_surface": "not traced: a ray of the clear aperture misses the back surface",
    "no_profile": "no optics: the state was not solved (state_status says why)",
    "surface_not_single_valued": "no optics: the cap is past a hemisphere, z(r) is not a function",
    "lens_shot_failed": "no optics: the lens integration failed",
    "best_focus_not_found": (
        "not traced: the RMS wavefront error has no minimum in the focus bracket, or a ray misses the reference sphere there"
    ),
    "non_finite": "not traced: a traced quantity came out inf or NaN",
}


#: The wavefront conventions, by name: where the reference sphere (or image plane) of a quantity is.
CONVENTION_TEXT = {
    "least_rms_focus": (
        "reference sphere through the centre of the paraxial exit pupil, centred on the axis at the focus of "
        "least RMS wavefront error (the lens-design programs' best-focus RMS)"
    ),
    "paraxial_focus": "reference sphere centred at the paraxial focus, piston and Zernike defocus fitted out",
    "max_strehl_focus": "reference sphere centred at the focus of the largest Strehl ratio",
    "least_rms_spot_plane": "image plane of the least geometric RMS spot radius (rays, no reference sphere)",
    "paraxial_image_plane": "measured from the paraxial focus (back focal point)",
}
#: The convention of every focus-dependent field of :class:`OpticalPerformance`.
CONVENTIONS = {
    "rms_wavefront_waves": "least_rms_focus",
    "peak_to_valley_waves": "least_rms_focus",
    "zernike": "least_rms_focus",
    "strehl": "least_rms_focus",
    "strehl_error": "least_rms_focus",
    "marechal_strehl": "least_rms_focus",
    "diffraction_limited": "least_rms_focus",
    "wavefront_fit_error_waves": "least_rms_focus",
    "mtf": "least_rms_focus",
    "ee50_radius_um": "least_rms_focus",
    "ee80_radius_um": "least_rms_focus",
    "max_ray_aberration_mm": "least_rms_focus",
    "ray_fan": "least_rms_focus",
    "pupil_wavefront": "least_rms_focus",
    "rms_wavefront_paraxial_waves": "paraxial_focus",
    "max_strehl": "max_strehl_focus",
    "rms_spot_radius_um": "least_rms_spot_plane",
    "longitudinal_spherical_aberration_mm": "paraxial_image_plane",
    "best_focus_shift_mm": "paraxial_image_plane",
    "max_strehl_focus_shift_mm": "paraxial_image_plane",
    "spot_focus_shift_mm": "paraxial_image_plane",
}


def status_name(code: float) -> str:
    return OpticsStatus.text_of(code)


@dataclass(frozen=True)
class OpticalPerformance(ResultMixin):
    """Optics of the symmetric biconvex lens of one solved state (``docs/optics.md``).

    Lengths in mm, power in diopters (1/m, ``n_m / f'``), wavefront quantities in waves at
    ``wavelength_nm``. ``status`` is "converged" when every ray of the aperture was traced, else
    the reason: "total_internal_reflection" (a ray of the aperture is trapped at the back
    surface), "aperture_outside_lens" (the clear aperture exceeds the lens), "ray_missed_surface",
    "surface_not_single_valued" (the cap is past a hemisphere, z(r) not a function),
    "lens_shot_failed", "best_focus_not_found" (the RMS has no minimum between the marginal and
    paraxial foci, widened by half their distance, or a ray misses the reference sphere there),
    "non_finite" (a traced quantity came out inf or NaN), "no_profile" (the state was not solved:
    ``state_status`` says why).
    The paraxial fields (power to ``f_number``, ``seidel_w040_waves``) are set whenever the
    surface exists; the traced ones (``rms_wavefront_waves`` to ``zernike``) are NaN unless
    ``status`` is "converged". ``focal_length_mm`` is ``inf`` (power 0) for a flat membrane.

    ``peak_to_valley_waves`` is over the continuous pupil (the interior extremes root-found).
    ``strehl``: the exact Strehl ratio ``|<exp(2 pi i W)>|^2`` at the least-RMS focus (the
    reference of every wavefront field), ``strehl_error`` its error estimate (from
    ``wavefront_fit_error_waves``, the largest deviation of the pupil's wavefront series from
    the traced fan rays); ``max_strehl`` the largest over the focus, at ``max_strehl_focus_shift_mm``
    from the paraxial focus; ``marechal_strehl`` the Marechal approximation ``exp(-(2 pi sigma)^2)``
    (meaningless at more than ~0.1 wave RMS). ``diffraction_limited``: the Marechal criterion,
    RMS ``<= 1/14`` wave.

    ``rms_wavefront_paraxial_waves``: the other usual convention, the reference sphere centred
    at the paraxial focus with piston and Zernike defocus fitted out (the least-RMS focus is the
    reference of every other wavefront field).

    Image (at the least-RMS focus): ``numerical_aperture`` ``n_m sin u'`` of the marginal ray;
    ``mtf`` the diffraction MTF by frequency (keys ``"<f>_cpmm"``, cycles/mm), sagittal =
    tangential on axis; ``ee50_radius_um``, ``ee80_radius_um`` the radii holding 50 % and 80 %
    of the PSF's energy (NaN unless asked for); ``rms_spot_radius_um`` the geometric RMS spot
    radius at its own best focus, ``spot_focus_shift_mm`` from the paraxial focus;
    ``max_ray_aberration_mm`` the largest transverse ray aberration at the least-RMS focus.
    Colour (NaN without a dispersion): paraxial ``power_f_diopters``, ``power_c_diopters`` at
    the F (486.13 nm) and C (656.27 nm) lines, ``longitudinal_chromatic_aberration_mm`` the
    back focal length at C minus at F; ``index_f``, ``index_c`` the indices used.
    Membrane (NaN unless ``membrane_thickness_mm`` and ``membrane_index`` are given; paraxial):
    ``membrane_shell_thickness_mm`` each shell's thickness at the apex, ``membrane_power_diopters``
    the power of the lens with both shells, ``membrane_focus_shift_mm`` its back focal point minus
    that of the membrane as a surface.
    ``pupil_wavefront``: the wavefront's Legendre coefficients in ``2 rho^2 - 1`` (waves), for
    :meth:`mtf_at` and :meth:`psf_at`. ``not_computed``: for a converged state, every image
    field left NaN (``max_strehl``, ``ee50_radius_um``, ``mtf_<f>_cpmm``, ...) and why (not
    asked for, or beyond the stated work limit of its rule).

    ``zernike``: the rotationally symmetric Zernike coefficients (Noll-normalised, waves) of the
    wave aberration against the reference sphere at the best focus: ``defocus`` (Z4, near 0 by
    the choice of focus), ``primary_spherical`` (Z11), ``secondary_spherical`` (Z22).
    ``longitudinal_spherical_aberration_mm``: the marginal ray's axis crossing minus the
    paraxial focus (negative: under-corrected); ``best_focus_shift_mm`` the best focus minus the
    paraxial focus. ``ray_fan``: arrays over a uniform fan of pupil coordinates.
    """

    status: str
    state_status: str
    voltage: float
    refractive_index: float
    medium_index: float
    wavelength_nm: float
    power_diopters: float
    focal_length_mm: float
    back_focal_length_mm: float
    f_number: float
    apex_radius_of_curvature_mm: float
    center_thickness_mm: float
    lens_radius_mm: float
    aperture_radius_mm: float
    rms_wavefront_waves: float
    peak_to_valley_waves: float
    strehl: float
    strehl_error: float
    max_strehl: float
    max_strehl_focus_shift_mm: float
    marechal_strehl: float
    wavefront_fit_error_waves: float
    diffraction_limited: bool
    longitudinal_spherical_aberration_mm: float
    best_focus_shift_mm: float
    zernike: dict
    seidel_w040_waves: float
    rays_traced: int
    rms_wavefront_paraxial_waves: float = math.nan
    numerical_aperture: float = math.nan
    mtf: dict = field(default_factory=dict)
    ee50_radius_um: float = math.nan
    ee80_radius_um: float = math.nan
    rms_spot_radius_um: float = math.nan
    spot_focus_shift_mm: float = math.nan
    max_ray_aberration_mm: float = math.nan
    index_f: float = math.nan
    index_c: float = math.nan
    power_f_diopters: float = math.nan
    power_c_diopters: float = math.nan
    longitudinal_chromatic_aberration_mm: float = math.nan
    membrane_index: float = math.nan
    membrane_shell_thickness_mm: float = math.nan
    membrane_power_diopters: float = math.nan
    membrane_focus_shift_mm: float = math.nan
    ray_fan: dict | None = field(default=None, repr=False)
    pupil_wavefront: object = field(default=None, repr=False)
    not_computed: dict = field(default_factory=dict, repr=False)

    @staticmethod
    def convention(name: str) -> str:
        """The wavefront convention of the field ``name`` in words (:data:`CONVENTIONS`)."""
        if name not in CONVENTIONS:
            raise ValueError(f"{name!r} has no focus convention: one of {', '.join(CONVENTIONS)}")
        return f"{CONVENTIONS[name]}: {CONVENTION_TEXT[CONVENTIONS[name]]}"

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def message(self) -> str:
        """What ``status`` means, in words."""
        return STATUS_MESSAGES.get(self.status, self.status.replace("_", " "))

    def to_dict(self) -> dict:
        """Flat dict of every field (``zernike`` spelled out as ``zernike_defocus``, ...; the ray
        fan, arrays, and ``not_computed`` left out: they are on the object), then ``success`` and ``message``; numbers
        stay numbers (``pd.DataFrame([o.to_dict() for o in results])`` has numeric columns)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("ray_fan", "pupil_wavefront", "not_computed"):
                continue
            if isinstance(value, dict):
                out.update({f"{f.name}_{key}": item for key, item in value.items()})
            else:
                out[f.name] = value
        out["success"] = self.success
        out["message"] = self.message
        return out

    def mtf_at(self, frequencies_cpmm):
        """The diffraction MTF at the least-RMS focus at ``frequencies_cpmm`` (cycles/mm, an
        array); NaN unless ``status`` is "converged"."""
        from delens.optics.image import derivative_maxima, otf

        frequencies = np.atleast_1d(np.asarray(frequencies_cpmm, dtype=np.float64))
        if not self.converged or self.pupil_wavefront is None:
            return np.full(frequencies.shape, math.nan)
        _slope, hessian = derivative_maxima(self.pupil_wavefront)
        scale = self.wavelength_nm * 1e-6 / (2.0 * self.numerical_aperture)
        return np.array([abs(otf(self.pupil_wavefront, f * scale, hessian)) for f in frequencies])

    def psf_at(self, radii_um):
        """The PSF at the least-RMS focus at ``radii_um`` (an array), normalised to the
        unaberrated peak (so its value at 0 is the Strehl ratio)."""
        from delens.optics.image import psf_intensity, pupil_for_radius

        radii = np.atleast_1d(np.asarray(radii_um, dtype=np.float64))
        if not self.converged or self.pupil_wavefront is None:
            return np.full(radii.shape, math.nan)
        units = radii * 1e-3 * self.numerical_aperture / (self.wavelength_nm * 1e-6)  # in lambda/NA
        rho, weights, real, imaginary = pupil_for_radius(self.pupil_wavefront, float(np.max(np.abs(units))))
        return np.array([psf_intensity(r, rho, weights, real, imaginary) for r in units])

    def __repr__(self) -> str:
        return (
            f"OpticalPerformance(status={self.status}, power_diopters={self.power_diopters:.6g}, "
            f"rms_wavefront_waves={self.rms_wavefront_waves:.6g}, strehl={self.strehl:.6g})"
        )


def from_vector(
    out,
    fan,
    *,
    state_status: str,
    voltage: float,
    index: float,
    medium_index: float,
    wavelength_nm: float,
    fan_columns,
    mtf=None,
    frequencies=(),
    coefficients=None,
    colour=(math.nan, math.nan),
    encircled=(math.nan, math.nan),
    mtf_status=None,
    requested=None,
):
    """Wrap the kernel output ``out`` (layout ``delens.optics.kernel.O_*``), its fan, the MTF
    at ``frequencies`` and the pupil's wavefront series."""
    values = [float(v) for v in out]
    status = status_name(values[k.O_STATUS])
    rms = values[k.O_RMS_WAVES]
    fan_dict = None
    not_computed = {}
    if status == "converged":
        fan_dict = {c: fan[:, i].copy() for i, c in enumerate(fan_columns)}
        not_computed = _not_computed(values, encircled, frequencies, mtf_status, requested or {})
    return OpticalPerformance(
        status=status,
        state_status=state_status,
        voltage=float(voltage),
        refractive_index=float(index),
        medium_index=float(medium_index),
        wavelength_nm=float(wavelength_nm),
        power_diopters=values[k.O_POWER_DIOPTERS],
        focal_length_mm=values[k.O_FOCAL_LENGTH_MM],
        back_focal_length_mm=values[k.O_BACK_FOCAL_LENGTH_MM],
        f_number=values[k.O_F_NUMBER],
        apex_radius_of_curvature_mm=values[k.O_APEX_RADIUS_MM],
        center_thickness_mm=values[k.O_THICKNESS_MM],
        lens_radius_mm=values[k.O_LENS_RADIUS_MM],
        aperture_radius_mm=values[k.O_APERTURE_RADIUS_MM],
        rms_wavefront_waves=rms,
        peak_to_valley_waves=values[k.O_PEAK_TO_VALLEY_WAVES],
        strehl=values[k.O_STREHL],
        strehl_error=values[k.O_STREHL_ERROR],
        max_strehl=values[k.O_MAX_STREHL],
        max_strehl_focus_shift_mm=values[k.O_MAX_STREHL_FOCUS_SHIFT_MM],
        marechal_strehl=values[k.O_MARECHAL_STREHL],
        wavefront_fit_error_waves=values[k.O_WAVEFRONT_FIT_ERROR_WAVES],
        diffraction_limited=bool(math.isfinite(rms) and rms <= 1.0 / 14.0),
        longitudinal_spherical_aberration_mm=values[k.O_LSA_MM],
        best_focus_shift_mm=values[k.O_BEST_FOCUS_SHIFT_MM],
        zernike={
            "defocus": values[k.O_ZERNIKE_DEFOCUS],
            "primary_spherical": values[k.O_ZERNIKE_SPHERICAL],
            "secondary_spherical": values[k.O_ZERNIKE_SECONDARY],
        },
        seidel_w040_waves=values[k.O_SEIDEL_W040_WAVES],
        rays_traced=int(values[k.O_RAYS]) if math.isfinite(values[k.O_RAYS]) else 0,
        rms_wavefront_paraxial_waves=values[k.O_RMS_PARAXIAL_WAVES],
        numerical_aperture=values[k.O_NUMERICAL_APERTURE],
        mtf={f"{f:g}_cpmm": float(mtf[i]) if mtf is not None else math.nan for i, f in enumerate(frequencies)},
        ee50_radius_um=float(encircled[0]),
        ee80_radius_um=float(encircled[1]),
        rms_spot_radius_um=values[k.O_RMS_SPOT_UM],
        spot_focus_shift_mm=values[k.O_SPOT_FOCUS_SHIFT_MM],
        max_ray_aberration_mm=values[k.O_MAX_RAY_ABERRATION_MM],
        index_f=float(colour[0]),
        index_c=float(colour[1]),
        power_f_diopters=values[k.O_POWER_F_DIOPTERS],
        power_c_diopters=values[k.O_POWER_C_DIOPTERS],
        longitudinal_chromatic_aberration_mm=values[k.O_CHROMATIC_ABERRATION_MM],
        ray_fan=fan_dict,
        pupil_wavefront=None if coefficients is None or status != "converged" else np.array(coefficients, dtype=np.float64),
        not_computed=not_computed,
    )


#: Why the exact Strehl ratio of a converged state is NaN (the only case: :func:`delens.optics.pupil.strehl_ratio`).
STREHL_OVER_LIMIT = (
    f"not computed: the pupil integral would need more than {MAX_PANELS} panels (a bound of the wavefront's slope "
    f"over {MAX_PANELS * PANEL_WAVES:g} waves per unit rho^2)"
)


def _not_computed(values, encircled, frequencies, mtf_status, requested) -> dict:
    """The image fields of a converged state left NaN, and why."""
    from delens.optics.image import MTF_STATUS_MESSAGES

    reasons = {}
    if math.isnan(values[k.O_STREHL]):
        reasons["strehl"] = reasons["strehl_error"] = STREHL_OVER_LIMIT
    if not requested.get("max_strehl", False):
        reasons["max_strehl"] = reasons["max_strehl_focus_shift_mm"] = "not requested: max_strehl=True computes it"
    elif math.isnan(values[k.O_MAX_STREHL]):
        reasons["max_strehl"] = reasons["max_strehl_focus_shift_mm"] = STREHL_OVER_LIMIT
    if not requested.get("encircled_energy", False):
        reasons["ee50_radius_um"] = reasons["ee80_radius_um"] = "not requested: encircled_energy=True computes it"
    else:
        for name, value in zip(("ee50_radius_um", "ee80_radius_um"), encircled):
            if math.isnan(value):
                reasons[name] = "not computed: the energy is not reached within the search radius"
    for i, f in enumerate(frequencies):
        code = MtfStatus(int(mtf_status[i])) if mtf_status is not None else MtfStatus.COMPUTED
        if code != MtfStatus.COMPUTED:
            reasons[f"mtf_{f:g}_cpmm"] = MTF_STATUS_MESSAGES[code.text]
    return reasons
