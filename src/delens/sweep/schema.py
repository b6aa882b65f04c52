"""The Arrow schemas of the sweep outputs, with a description of every column."""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from delens._core.codes import STATUS_TEXTS, Mode, Search, Status
from delens._core.profiles import ACTUATOR_COLUMNS, LENS_COLUMNS
from delens.optics import columns as optics_columns
from delens.sweep import creep as creep_columns
from delens.sweep import physical
from delens.sweep.scene import AXES, Scene

STATUS_NAMES = STATUS_TEXTS
MODE_VALUES = Mode.texts()
SEARCH_VALUES = Search.texts()
_DICTIONARY = pa.dictionary(pa.int32(), pa.string())

# ---------------------------------------------------------------------------------------------
# Schemas. Column descriptions go into each field's metadata and the file metadata.

_PARAMETERS = [
    (
        "design_id",
        pa.int64(),
        "index of the design in the scene grid (C order over prestretch, volume, size, jlim, breakdown_field)",
    ),
    *[(f"i_{a}", pa.int32(), f"index of the design's {a} on its grid axis") for a in AXES],
    ("prestretch", pa.float64(), "b/B, equibiaxial prestretch"),
    ("volume", pa.float64(), "v/a^3, liquid volume of one cap over the prestretched lens radius cubed"),
    ("size", pa.float64(), "B/A, actuator outer radius over lens radius"),
    ("jlim", pa.float64(), "Gent limit J_lim (eq 16); inf = neo-Hookean"),
    ("breakdown_field", pa.float64(), "breakdown strength over sqrt(mu/eps)"),
]
_NOT_CONVERGED = "NaN unless status is converged"
_REASON = (
    "reason",
    pa.string(),
    "why the design could not be computed, for rows whose status is bad_input (the ValueError of delens.Design) or error (the exception the solver raised); null otherwise",
)
_TABLE = [
    (
        "status",
        _DICTIONARY,
        "converged (failure limit found) or the reason it was not (delens._core.codes.Status); bad_input: a design delens.Design refuses (see reason); error: the solver raised (see reason)",
    ),
    _REASON,
    (
        "mode",
        _DICTIONARY,
        "first failure: LT loss of tension, EB electrical breakdown, EMI electromechanical instability (the branch folds, or the neo-Hookean frame runs away, before LT and EB), none",
    ),
    (
        "voltage",
        pa.float64(),
        "failure voltage phi = Phi/(H sqrt(mu/eps)); 0 if the rest state has lost tension; last stable voltage for EMI; NaN if the status is a solver failure",
    ),
    (
        "radius",
        pa.float64(),
        "R/A where the failing condition is met (for EMI: where ds1/dl1 is least, as emi_radius); NaN for solver failures",
    ),
    (
        "rho0_over_a",
        pa.float64(),
        "rest apex radius of curvature over the prestretched lens radius a; NaN iff the rest state was not solved (status says why)",
    ),
    ("rest_lens_radius_over_a", pa.float64(), "rest lens radius r(A) over a; NaN iff the rest state was not solved"),
    (
        "rho_min_over_a",
        pa.float64(),
        "apex radius of curvature at the failure voltage over a (Table I); NaN if no failure state (status says why)",
    ),
    ("rho_min_over_rho0", pa.float64(), "rho_min / rho0 (Table II); NaN as rho_min_over_a"),
    (
        "lens_radius_over_a",
        pa.float64(),
        "lens radius at the failure voltage over a; NaN as rho_min_over_a (and at rest loss of tension)",
    ),
    (
        "lt_voltage",
        pa.float64(),
        "voltage where loss of tension is met; NaN if not met before the search stopped: with both_modes = false it stops at the first failure, so the other mode's voltage is NaN",
    ),
    ("lt_radius", pa.float64(), "R/A of lt_voltage; NaN as lt_voltage"),
    (
        "eb_voltage",
        pa.float64(),
        "voltage where electrical breakdown is met; NaN if not met before the search stopped (with both_modes = false: at the first failure)",
    ),
    ("eb_radius", pa.float64(), "R/A of eb_voltage; NaN as eb_voltage"),
    (
        "emi_voltage",
        pa.float64(),
        "voltage of the electromechanical instability where the search followed the equilibrium branch to its end (a fold in phi, or the neo-Hookean frame runaway's limit B/b); NaN if the search stopped before",
    ),
    ("emi_radius", pa.float64(), "R/A where ds1/dl1 is least at emi_voltage; NaN as emi_voltage"),
    (
        "embedded_error",
        pa.float64(),
        f"summed local RK error estimate of the final solve at the failure state (raw, embedded); {_NOT_CONVERGED}",
    ),
    (
        "estimated_error",
        pa.float64(),
        "estimated worst relative error of rho0_over_a, voltage and rho_min_over_a (delens.refine: calibrated embedded estimate, or the difference to the next coarser mesh); NaN unless status is converged or inaccurate",
    ),
    (
        "steps",
        pa.int32(),
        "RK45 steps on the lens of the mesh the row was solved at (the starting mesh times the refinement factor; 0 for bad_input)",
    ),
    (
        "actuator_steps",
        pa.int32(),
        "RK45 steps on the actuator of the mesh the row was solved at (the starting mesh times the square of the refinement factor; 0 for bad_input)",
    ),
    (
        "newton_iterations",
        pa.int32(),
        "Newton iterations over the whole search, summed over the meshes a refined design was solved at (0 where not reached)",
    ),
    (
        "lens_shots",
        pa.int32(),
        "lens shots over the whole search, summed over the refinement levels (a shot at twice the mesh costs twice)",
    ),
    ("actuator_shots", pa.int32(), "actuator shots over the whole search, summed over the refinement levels"),
    ("continuation_steps", pa.int32(), "accepted continuation steps in voltage"),
    (
        "search",
        _DICTIONARY,
        "which path solved the design: direct (bordered Newton solve of the failure point), ramp (voltage continuation and failure roots, the fallback), none (bad input)",
    ),
]
_SOLVED = "NaN unless the point was solved (status converged, loss_of_tension or electrical_breakdown)"
_CURVES = [
    ("point", pa.int32(), "index of the voltage along the curve"),
    (
        "voltage",
        pa.float64(),
        "phi, points from 0 to failure_voltage (1 + beyond); NaN if the design has no failure voltage (status says why)",
    ),
    ("rho_over_a", pa.float64(), f"apex radius of curvature over a; {_SOLVED}"),
    ("lens_radius_over_a", pa.float64(), f"lens radius over a; {_SOLVED}"),
    ("pressure", pa.float64(), f"p A/(mu H); {_SOLVED}"),
    ("apex_stretch", pa.float64(), f"stretch at the apex; {_SOLVED}"),
    ("min_hoop_stress", pa.float64(), f"minimum hoop stress s2 over the actuator (with Maxwell term); {_SOLVED}"),
    ("max_field", pa.float64(), f"maximum true field phi l1 l2 over the actuator; {_SOLVED}"),
    (
        "status",
        _DICTIONARY,
        "converged; loss_of_tension / electrical_breakdown: solved but beyond that failure (in the scene's tension_loss reading); else the reason it was not solved, or the design's failure-search status when it has no failure voltage",
    ),
    _REASON,
    ("failure_mode", _DICTIONARY, "the design's first failure (see the table's mode)"),
    ("failure_voltage", pa.float64(), "the design's phi_fail (see the table's voltage)"),
    ("beyond_failure", pa.bool_(), "voltage > failure_voltage (false when there is none)"),
]
_PROFILE_STATUS = (
    "status",
    _DICTIONARY,
    "status of the state at this voltage (as in the curves); its profile columns are NaN (one row) unless it was solved",
)
_PROFILE_FIELDS = [_PROFILE_STATUS, _REASON]
_LENS = [
    ("point", pa.int32(), "index of the voltage in the scene's profile list"),
    (
        "voltage",
        pa.float64(),
        "phi of the profile; NaN if given as a fraction of a phi_fail that was not found (status says why)",
    ),
    *[(c, pa.float64(), f"lens profile column {c} (delens._core.profiles.LENS_COLUMNS; z with z(A) = 0)") for c in LENS_COLUMNS],
    *_PROFILE_FIELDS,
]
_ACTUATOR = [
    ("point", pa.int32(), "index of the voltage in the scene's profile list"),
    ("voltage", pa.float64(), "phi of the profile; NaN as for the lens profiles"),
    *[
        (c, pa.float64(), f"actuator profile column {c} (delens._core.profiles.ACTUATOR_COLUMNS; e is the true field)")
        for c in ACTUATOR_COLUMNS
    ],
    *_PROFILE_FIELDS,
]
_COLUMNS = {
    "table": _TABLE,
    "curves": _CURVES,
    "lens_profiles": _LENS,
    "actuator_profiles": _ACTUATOR,
    "creep": creep_columns.FIELDS,
}
_CHUNK_FIELD = ("chunk", pa.int32(), "index of the chunk (partition) the row was computed in")


def _extra(output: str, optics: bool, device: bool) -> list:
    """The table's optional columns: the physical ones of a ``[device]``, the optical ones of
    ``[outputs] optics``."""
    if output != "table":
        return []
    return (physical.FIELDS if device else []) + (optics_columns.FIELDS if optics else [])


def schema(output: str, *, chunk: bool = False, optics: bool = False, device: bool = False) -> pa.Schema:
    """The Arrow schema of an output (``chunk=True``: with the partition column, as in datasets;
    ``optics=True``: the table with the optical columns of ``[outputs] optics``; ``device=True``:
    with the physical columns of a ``[device]``, :mod:`delens.sweep.physical`)."""
    columns = _PARAMETERS + _COLUMNS[output] + _extra(output, optics, device) + ([_CHUNK_FIELD] if chunk else [])
    return pa.schema([pa.field(n, t, metadata={"description": d}) for n, t, d in columns])


def scene_schema(scene: Scene, output: str, *, chunk: bool = False) -> pa.Schema:
    """:func:`schema` of a scene's output (its optional columns as the scene asks)."""
    return schema(output, chunk=chunk, optics=scene.optics is not None, device=scene.device is not None)


def column_descriptions(output: str, optics: bool = False, device: bool = False) -> dict[str, str]:
    return {n: d for n, _t, d in _PARAMETERS + _COLUMNS[output] + _extra(output, optics, device)}


def _dictionary(names, values) -> pa.DictionaryArray:
    lookup = {n: i for i, n in enumerate(values)}
    return pa.DictionaryArray.from_arrays(pa.array([lookup[n] for n in names], pa.int32()), pa.array(list(values)))


def _status_names(codes) -> list[str]:
    return [Status.text_of(c) for c in codes]


def _counter(values) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    return np.where(np.isfinite(values), values, 0.0).astype(np.int32)


def _parameter_columns(scene: Scene, design_ids: np.ndarray, repeat=None) -> dict:
    indices = scene.grid_indices(design_ids)
    columns = {"design_id": design_ids.astype(np.int64)}
    for a, index in zip(AXES, indices):
        columns[f"i_{a}"] = index.astype(np.int32)
    for a, index in zip(AXES, indices):
        columns[a] = scene.axes[a][index]
    if repeat is not None:
        columns = {k: np.repeat(v, repeat) for k, v in columns.items()}
    return columns


def _table(output: str, columns: dict, chunk: int) -> pa.Table:
    columns = dict(columns)
    columns["chunk"] = np.full(len(columns["design_id"]), chunk, dtype=np.int32)
    columns.setdefault("reason", pa.nulls(len(columns["design_id"]), pa.string()))
    optics, device = "rest_optics_status" in columns, "voltage_kv" in columns
    return pa.Table.from_pydict(columns, schema=schema(output, chunk=True, optics=optics, device=device))
