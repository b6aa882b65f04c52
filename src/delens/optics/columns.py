"""The optical columns of a sweep's table: ``[outputs] optics = {...}`` in a scene.

Per design, the lens at rest and at the failure-limited state (the failure kernel's own
unknowns ``(l0, P)`` of both states: one lens shot each, then :func:`delens.optics.kernel.optics_kernel`):
power, focal length, the tuning range (diopters, and as a fraction of the rest focal length),
the RMS and peak-to-valley wavefront error, the exact Strehl ratio at the least-RMS focus, the
geometric RMS spot and, with a dispersion (``liquid`` or ``abbe_number``), the chromatic power
difference and longitudinal chromatic aberration, at both ends. Opt-in, because their cost
grows with the wavefront error (a strongly aberrated lens costs them 10-1000x the rest):
``max_strehl = true`` (the largest Strehl ratio over the focus) and ``mtf_cpmm = f`` (the MTF at
``f`` cycles/mm, with its status column). The encircled energy is not a column (a PSF
integration per state: ``delens.optical_performance`` has it). A scene without ``optics``
computes none of this.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import pyarrow as pa

from delens._core.codes import MtfStatus, Status
from delens.optics import kernel as k
from delens.optics.image import OTF_MAX_WAVES
from delens.optics.liquids import LIQUID_NAMES, liquid
from delens.optics.performance import DEFAULT_FAN_RAYS, DEFAULT_PUPIL_RAYS, check_inputs, dispersion_indices, light_vector
from delens.optics.pupil import MAX_PANELS
from delens.optics.result import ALL_STATUS_NAMES, CONVENTION_TEXT
from delens.optics.wavefront import gauss_pupil

KEYS = (
    "lens_radius_mm",
    "refractive_index",
    "wavelength_nm",
    "aperture",
    "aperture_mm",
    "medium_index",
    "mtf_cpmm",
    "max_strehl",
    "abbe_number",
    "liquid",
)
REQUIRED = ("lens_radius_mm",)


@dataclass(frozen=True)
class OpticsSpec:
    """The optical inputs of a scene (as :func:`delens.optical_performance` takes them)."""

    lens_radius_mm: float
    refractive_index: float
    wavelength_nm: float = 587.6
    aperture: float = 0.9
    aperture_mm: float | None = None
    medium_index: float = 1.0
    mtf_cpmm: float | None = None
    max_strehl: bool = False
    abbe_number: float | None = None
    liquid: str | None = None

    def spec(self) -> dict:
        return asdict(self)

    def colour(self) -> tuple[float, float]:
        """``(n_F, n_C)`` of the liquid (NaN without a dispersion)."""
        return dispersion_indices(self.refractive_index, self.liquid, self.abbe_number)


def parse_optics(where: str, value) -> OpticsSpec:
    """An :class:`OpticsSpec` from a scene's inline table; ``ValueError`` naming the key."""
    if not isinstance(value, dict):
        raise ValueError(f"scene {where}: must be a table {{ lens_radius_mm = ..., refractive_index = ... }}, got {value!r}")
    for key in value:
        if key not in KEYS:
            raise ValueError(f"scene {where}: unknown key {key!r} (valid keys: {', '.join(KEYS)})")
    for key in REQUIRED:
        if key not in value:
            raise ValueError(f"scene {where}: {key} is required (valid keys: {', '.join(KEYS)})")
    if "refractive_index" not in value and "liquid" not in value:
        raise ValueError(f"scene {where}: refractive_index is required, or a liquid (valid keys: {', '.join(KEYS)})")
    for key, v in value.items():
        if key == "liquid":
            if v not in LIQUID_NAMES:
                raise ValueError(f"scene {where}.liquid: must be one of {', '.join(LIQUID_NAMES)}, got {v!r}")
            continue
        if key == "max_strehl":
            if not isinstance(v, bool):
                raise ValueError(f"scene {where}.max_strehl: must be true or false, got {v!r}")
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"scene {where}.{key}: must be a number, got {v!r}")
    values = {key: (v if key in ("liquid", "max_strehl") else float(v)) for key, v in value.items()}
    if "liquid" in values and "refractive_index" not in values:
        values["refractive_index"] = liquid(values["liquid"]).index_d
    spec = OpticsSpec(**values)
    try:
        check_inputs(
            spec.lens_radius_mm, spec.refractive_index, spec.wavelength_nm, spec.aperture, spec.aperture_mm, spec.medium_index
        )
        if spec.mtf_cpmm is not None and not (math.isfinite(spec.mtf_cpmm) and spec.mtf_cpmm >= 0.0):
            raise ValueError(f"mtf_cpmm must be a non-negative number, got {spec.mtf_cpmm!r}")
        spec.colour()
    except ValueError as error:
        raise ValueError(f"scene {where}: {error}") from None
    return spec


_STATUS = pa.dictionary(pa.int32(), pa.string())
_TRACED = "NaN unless its optics status is converged"
_PARAXIAL = "NaN iff its optics status is no_profile, surface_not_single_valued or lens_shot_failed"
_LEAST_RMS = CONVENTION_TEXT["least_rms_focus"]
#: The table's optical columns: (name, Arrow type, description).
FIELDS = [
    (
        "rest_optics_status",
        _STATUS,
        "optics of the rest lens (delens.optical_performance): converged, or total_internal_reflection, aperture_outside_lens, ray_missed_surface, surface_not_single_valued, lens_shot_failed, best_focus_not_found, non_finite, no_profile (no rest state: see status)",
    ),
    (
        "failure_optics_status",
        _STATUS,
        "optics of the lens at the failure limit, as rest_optics_status (no_profile: no failure state, see status)",
    ),
    ("rest_power_diopters", pa.float64(), f"paraxial power of the rest lens, 1/m (thick lens, n_m/f'); {_PARAXIAL}"),
    ("failure_power_diopters", pa.float64(), f"paraxial power at the failure limit, 1/m; {_PARAXIAL}"),
    ("rest_focal_length_mm", pa.float64(), f"effective focal length f' of the rest lens, mm; {_PARAXIAL}"),
    ("failure_focal_length_mm", pa.float64(), f"effective focal length at the failure limit, mm; {_PARAXIAL}"),
    ("tuning_range_diopters", pa.float64(), "failure_power_diopters - rest_power_diopters; NaN if either is NaN"),
    (
        "focal_length_change",
        pa.float64(),
        "(rest_focal_length_mm - failure_focal_length_mm) / rest_focal_length_mm, the tuning range as a fraction of the rest focal length; NaN if either is NaN",
    ),
    (
        "rest_rms_wavefront_waves",
        pa.float64(),
        f"RMS wavefront error of the rest lens, waves, convention least_rms_focus ({_LEAST_RMS}); {_TRACED}",
    ),
    (
        "failure_rms_wavefront_waves",
        pa.float64(),
        f"RMS wavefront error at the failure limit, waves, convention least_rms_focus; {_TRACED}",
    ),
]
for _state, _where in (("rest", "of the rest lens"), ("failure", "at the failure limit")):
    FIELDS += [
        (
            f"{_state}_peak_to_valley_waves",
            pa.float64(),
            f"peak-to-valley wavefront error {_where} over the continuous pupil, waves, convention least_rms_focus; {_TRACED}",
        ),
        (
            f"{_state}_rms_wavefront_paraxial_waves",
            pa.float64(),
            f"RMS wavefront error {_where}, waves, convention paraxial_focus ({CONVENTION_TEXT['paraxial_focus']}); {_TRACED}",
        ),
        (
            f"{_state}_strehl",
            pa.float64(),
            f"exact Strehl ratio |<exp(2 pi i W)>|^2 {_where}, convention least_rms_focus; {_TRACED}, and NaN where "
            f"the pupil integral would need over {MAX_PANELS} panels (not computed)",
        ),
        (
            f"{_state}_max_strehl",
            pa.float64(),
            f"largest exact Strehl ratio {_where} over the focus, convention max_strehl_focus; NaN unless the scene's "
            f"optics has max_strehl = true; {_TRACED}",
        ),
        (
            f"{_state}_mtf",
            pa.float64(),
            f"diffraction MTF {_where} at the scene's mtf_cpmm (cycles/mm), convention least_rms_focus; NaN unless "
            f"{_state}_mtf_status is computed",
        ),
        (
            f"{_state}_mtf_status",
            _STATUS,
            f"the MTF {_where}: computed, not_requested (no mtf_cpmm in the scene's optics), not_traced (see "
            f"{_state}_optics_status), over_work_limit (the pupil's phase difference at that frequency changes by more "
            f"than {OTF_MAX_WAVES:g} waves: not computed), afocal (a flat membrane)",
        ),
        (
            f"{_state}_rms_spot_radius_um",
            pa.float64(),
            f"geometric RMS spot radius {_where}, um, convention least_rms_spot_plane ({CONVENTION_TEXT['least_rms_spot_plane']}); "
            f"{_TRACED}",
        ),
        (
            f"{_state}_chromatic_power_diopters",
            pa.float64(),
            f"paraxial power at the F line minus at the C line {_where}, 1/m; NaN without liquid or abbe_number; {_PARAXIAL}",
        ),
        (
            f"{_state}_chromatic_aberration_mm",
            pa.float64(),
            f"longitudinal chromatic aberration {_where}: back focal length at C minus at F, mm; NaN without liquid or abbe_number",
        ),
    ]
FIELD_NAMES = tuple(name for name, _t, _d in FIELDS)


def arrow_fields() -> list[pa.Field]:
    return [pa.field(n, t, metadata={"description": d}) for n, t, d in FIELDS]


def _status_array(codes, names=ALL_STATUS_NAMES) -> pa.DictionaryArray:
    indices = pa.array(np.asarray(codes, dtype=np.int32), pa.int32())
    return pa.DictionaryArray.from_arrays(indices, pa.array(list(names)))


def from_failure(spec: OpticsSpec, designs, valid, failure, steps, grading: float) -> dict:
    """The optical columns of a sweep chunk: ``designs`` a ``DESIGN_DTYPE`` record array,
    ``failure`` the failure kernel's ``FAILURE_DTYPE`` records (its rest and failure unknowns,
    NaN'd where that state was not converged); ``steps`` the lens steps, one for all or one per
    design (the mesh each design was solved at)."""
    unknowns = np.stack(
        [failure["rest_apex_stretch"], failure["rest_pressure"], failure["apex_stretch"], failure["pressure"]], axis=1
    ).astype(np.float64)
    unknowns[np.asarray(failure["rest_status"]) != Status.CONVERGED, :2] = np.nan
    unknowns[np.asarray(failure["status"]) != Status.CONVERGED, 2:] = np.nan
    return compute(spec, designs["prestretch"], designs["material"], valid, unknowns, steps, grading)[1]


def compute(spec: OpticsSpec, prestretch, materials, valid, unknowns, steps: int, grading: float):
    """``(out, columns)``: the raw ``(n, 2, OPTICS_FIELDS)`` kernel output and the table's optical
    columns (numpy arrays, status columns as Arrow dictionaries) for ``n`` designs.

    ``prestretch``, ``materials``: per design (b/B, a MATERIAL_DTYPE record); ``valid``: bool per design;
    ``unknowns``: ``(n, 4)`` = rest ``(l0, P)``, failure ``(l0, P)`` (NaN where there is none);
    ``steps``: the lens steps, an int or one per design.
    """
    prestretch = np.ascontiguousarray(prestretch, dtype=np.float64)
    n = prestretch.shape[0]
    frequencies = np.array([] if spec.mtf_cpmm is None else [spec.mtf_cpmm], dtype=np.float64)
    out = np.empty((n, 2, k.OPTICS_FIELDS))
    mtf = np.full((n, 2, 1), math.nan)
    mtf_status = np.full((n, 2, 1), float(MtfStatus.NOT_REQUESTED))
    light = light_vector(spec.refractive_index, spec.medium_index, spec.wavelength_nm, spec.colour())
    rho, weights = gauss_pupil(DEFAULT_PUPIL_RAYS)
    aperture_mm = math.nan if spec.aperture_mm is None else spec.aperture_mm
    materials = np.ascontiguousarray(materials)
    valid = np.ascontiguousarray(valid, dtype=np.bool_)
    unknowns = np.ascontiguousarray(unknowns, dtype=np.float64)
    # FocusScan.SEARCH or NONE; None: no opt-in column, none of their kernels compiled
    opt_in = (frequencies, int(spec.max_strehl)) if spec.max_strehl or len(frequencies) else None
    per_design = np.broadcast_to(np.asarray(steps, dtype=np.int64), (n,))
    for mesh in np.unique(per_design):  # one kernel call per lens mesh
        rows = np.flatnonzero(per_design == mesh)
        part = np.empty((len(rows), 2, k.OPTICS_FIELDS))
        part_mtf = np.empty((len(rows), 2, len(frequencies)))
        part_status = np.empty((len(rows), 2, len(frequencies)))
        k.table_kernel(
            np.ascontiguousarray(prestretch[rows]),
            np.ascontiguousarray(materials[rows]),
            np.ascontiguousarray(valid[rows]),
            np.ascontiguousarray(unknowns[rows]),
            int(mesh),
            float(grading),
            spec.lens_radius_mm,
            light,
            spec.aperture,
            aperture_mm,
            (rho, weights),
            opt_in,
            DEFAULT_FAN_RAYS,
            part,
            part_mtf,
            part_status,
        )
        out[rows] = part
        if len(frequencies):
            mtf[rows] = part_mtf
            mtf_status[rows] = part_status
    rest, failure = out[:, 0], out[:, 1]
    f_rest, f_fail = rest[:, k.O_FOCAL_LENGTH_MM], failure[:, k.O_FOCAL_LENGTH_MM]
    with np.errstate(invalid="ignore", divide="ignore"):
        change = (f_rest - f_fail) / f_rest
    columns = {
        "rest_optics_status": _status_array(rest[:, k.O_STATUS]),
        "failure_optics_status": _status_array(failure[:, k.O_STATUS]),
        "rest_power_diopters": rest[:, k.O_POWER_DIOPTERS].copy(),
        "failure_power_diopters": failure[:, k.O_POWER_DIOPTERS].copy(),
        "rest_focal_length_mm": f_rest.copy(),
        "failure_focal_length_mm": f_fail.copy(),
        "tuning_range_diopters": failure[:, k.O_POWER_DIOPTERS] - rest[:, k.O_POWER_DIOPTERS],
        "focal_length_change": change,
        "rest_rms_wavefront_waves": rest[:, k.O_RMS_WAVES].copy(),
        "failure_rms_wavefront_waves": failure[:, k.O_RMS_WAVES].copy(),
    }
    for state, values in (("rest", rest), ("failure", failure)):
        columns[f"{state}_peak_to_valley_waves"] = values[:, k.O_PEAK_TO_VALLEY_WAVES].copy()
        columns[f"{state}_rms_wavefront_paraxial_waves"] = values[:, k.O_RMS_PARAXIAL_WAVES].copy()
        columns[f"{state}_strehl"] = values[:, k.O_STREHL].copy()
        columns[f"{state}_max_strehl"] = values[:, k.O_MAX_STREHL].copy()
        columns[f"{state}_mtf"] = mtf[:, 0 if state == "rest" else 1, 0].copy()
        columns[f"{state}_mtf_status"] = _status_array(mtf_status[:, 0 if state == "rest" else 1, 0], MtfStatus.texts())
        columns[f"{state}_rms_spot_radius_um"] = values[:, k.O_RMS_SPOT_UM].copy()
        columns[f"{state}_chromatic_power_diopters"] = values[:, k.O_POWER_F_DIOPTERS] - values[:, k.O_POWER_C_DIOPTERS]
        columns[f"{state}_chromatic_aberration_mm"] = values[:, k.O_CHROMATIC_ABERRATION_MM].copy()
    return out, columns
