"""The sweep driver: a scene's grid, in chunks, over workers, into Parquet; resumable.

``run_scene(scene, out=None, workers=1, resume=False, progress=True)`` computes what the scene
asks for (see :mod:`delens.scene`) and returns ``{"table" | "curves" | "lens_profiles" |
"actuator_profiles": path}``. The table goes to ``out`` (default ``results/<name>.parquet``,
relative to the working directory), the others beside it: ``<stem>_curves.parquet``,
``<stem>_lens_profiles.parquet``, ``<stem>_actuator_profiles.parquet``.

Chunks. Design ids ``0..N-1`` are cut into chunks of :func:`default_chunk_size` (a function of
N only). Every design is solved independently from its own rest-state guess (no warm start:
the rest solve is ~8% of a design's cost, see the README), so results are bit-identical for
any number of workers or mechanism. Each finished chunk is written at once, atomically (temp
file + ``os.replace``), as ``chunk-NNNNN.parquet`` with an int32 ``chunk`` column: the
partition key is an integer, never a float. A killed sweep rerun with ``resume=True`` keeps
every chunk file on disk and computes only the missing ones.

Layouts. ``layout="file"`` (default for scenes of fewer than :data:`DATASET_MIN_DESIGNS`
designs) keeps the chunks in ``<stem>.partial/<output>/`` and merges them at the end into one
file per output (without the ``chunk`` column). ``layout="dataset"`` (larger scenes) makes
each output path a directory of chunk files plus ``_common_metadata`` and ``_sweep.json``;
``pandas.read_parquet(path)`` reads it whole.

Workers. ``workers=1`` runs in this process. With more: ``mechanism="thread"`` (default)
Python threads, one chunk each at a time, over the core kernels, which release the GIL;
``"process"`` a ``ProcessPoolExecutor`` (spawn; each worker imports delens once and loads the
numba on-disk cache, never compiling per task); ``"prange"`` numba's ``prange`` over the
designs of each chunk (:mod:`delens.batch`; compiled once per process, 5-9 s). Measured on
this 2-core machine, idle, 4000 designs of the grid scene (``benchmarks/bench_sweep.py``):
serial 327 designs/s; 2 threads 646 (parallel efficiency 0.99); 2 prange threads 632 (0.97,
plus the compile); 2 processes 511 (0.78: the workers' start, ~1.6 s, is not amortised).
``scheduler="tcp://HOST:PORT"`` or ``"local:N"``: the chunks as tasks on a Dask cluster
(:mod:`delens.dask_backend`), written here like local ones. ``resume`` without a chunk size keeps
the chunk size of the run it resumes, so local and Dask runs resume each other.

Every row has a ``status``; a NaN appears only in a row whose status (or the column's
description in the file metadata) says why.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import platform
import shutil
import tempfile
import time
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import delens
from delens import status as status_codes
from delens.batch import curve_batch, failure_batch, failure_batch_parallel, profile_batch
from delens.continuation import (
    E_APEX, E_EDGE, E_PRESSURE, E_RHO, E_SCAN, E_STATUS, EQUILIBRIUM_FIELDS, F_ACTUATOR_SHOTS, F_EB_RADIUS,
    F_EB_VOLTAGE, F_EDGE, F_ERROR_ESTIMATE, F_ITERATIONS, F_LENS_SHOTS, F_LT_RADIUS, F_LT_VOLTAGE, F_MODE,
    F_RADIUS, F_REST_EDGE, F_REST_RHO, F_RHO, F_STATUS, F_STEPS, F_VOLTAGE, FAILURE_FIELDS,
)
from delens.design import Design
from delens.profiles import ACTUATOR_COLUMNS, LENS_COLUMNS
from delens.scene import AXES, OUTPUTS, Scene, as_scene
from delens.shooting import (
    SCAN_FRAME_HOOP, SCAN_MAX_FIELD, SCAN_MIN_HOOP, TENSION_OUTER_EDGE,
)
from delens.solver import MODE_NAMES, design_vector, tension_reading_code

#: Scenes with at least this many designs write partitioned dataset directories by default.
DATASET_MIN_DESIGNS = 4096
MECHANISMS = ("thread", "process", "prange")
STATUS_NAMES = tuple(status_codes.ALL_NAMES)
MODE_VALUES = ("LT", "EB", "EMI", "none")
_DICTIONARY = pa.dictionary(pa.int32(), pa.string())
_MANIFEST = "_sweep.json"
_SOLVED_NAMES = ("converged", "loss_of_tension", "electrical_breakdown")

# ---------------------------------------------------------------------------------------------
# Schemas. Column descriptions go into each field's metadata and the file metadata.

_PARAMETERS = [
    ("design_id", pa.int64(), "index of the design in the scene grid (C order over prestretch, volume, size, jlim, breakdown_field)"),
    *[(f"i_{a}", pa.int32(), f"index of the design's {a} on its grid axis") for a in AXES],
    ("prestretch", pa.float64(), "b/B, equibiaxial prestretch"),
    ("volume", pa.float64(), "v/a^3, liquid volume of one cap over the prestretched lens radius cubed"),
    ("size", pa.float64(), "B/A, actuator outer radius over lens radius"),
    ("jlim", pa.float64(), "Gent limit J_lim (eq 16); inf = neo-Hookean"),
    ("breakdown_field", pa.float64(), "breakdown strength over sqrt(mu/eps)"),
]
_NOT_CONVERGED = "NaN unless status is converged"
_TABLE = [
    ("status", _DICTIONARY, "converged (failure limit found) or the reason it was not (delens.status); bad_input: jlim not above the Gent invariant of the prestretch"),
    ("mode", _DICTIONARY, "first failure: LT loss of tension, EB electrical breakdown, EMI electromechanical instability met first (status electromechanical_instability), none"),
    ("voltage", pa.float64(), "failure voltage phi = Phi/(H sqrt(mu/eps)); 0 if the rest state has lost tension; last stable voltage for EMI; NaN if the status is a solver failure"),
    ("radius", pa.float64(), "R/A where the failing condition is met; NaN for EMI and solver failures"),
    ("rho0_over_a", pa.float64(), "rest apex radius of curvature over the prestretched lens radius a; NaN iff the rest state was not solved (status says why)"),
    ("rest_lens_radius_over_a", pa.float64(), "rest lens radius r(A) over a; NaN iff the rest state was not solved"),
    ("rho_min_over_a", pa.float64(), "apex radius of curvature at the failure voltage over a (Table I); NaN if no failure state (status says why)"),
    ("rho_min_over_rho0", pa.float64(), "rho_min / rho0 (Table II); NaN as rho_min_over_a"),
    ("lens_radius_over_a", pa.float64(), "lens radius at the failure voltage over a; NaN as rho_min_over_a (and at rest loss of tension)"),
    ("lt_voltage", pa.float64(), "voltage where loss of tension is met; NaN if not met before the search stopped: with both_modes = false it stops at the first failure, so the other mode's voltage is NaN"),
    ("lt_radius", pa.float64(), "R/A of lt_voltage; NaN as lt_voltage"),
    ("eb_voltage", pa.float64(), "voltage where electrical breakdown is met; NaN if not met before the search stopped (with both_modes = false: at the first failure)"),
    ("eb_radius", pa.float64(), "R/A of eb_voltage; NaN as eb_voltage"),
    ("error_estimate", pa.float64(), f"summed local RK error estimate of the final solve at the failure state; {_NOT_CONVERGED}"),
    ("newton_iterations", pa.int32(), "Newton iterations over the whole search (0 where not reached)"),
    ("lens_shots", pa.int32(), "lens shots over the whole search"),
    ("actuator_shots", pa.int32(), "actuator shots over the whole search"),
    ("continuation_steps", pa.int32(), "accepted continuation steps in voltage"),
]
_SOLVED = "NaN unless the point was solved (status converged, loss_of_tension or electrical_breakdown)"
_CURVES = [
    ("point", pa.int32(), "index of the voltage along the curve"),
    ("voltage", pa.float64(), "phi, points from 0 to failure_voltage (1 + beyond); NaN if the design has no failure voltage (status says why)"),
    ("rho_over_a", pa.float64(), f"apex radius of curvature over a; {_SOLVED}"),
    ("lens_radius_over_a", pa.float64(), f"lens radius over a; {_SOLVED}"),
    ("pressure", pa.float64(), f"p A/(mu H); {_SOLVED}"),
    ("apex_stretch", pa.float64(), f"stretch at the apex; {_SOLVED}"),
    ("min_hoop_stress", pa.float64(), f"minimum hoop stress s2 over the actuator (with Maxwell term); {_SOLVED}"),
    ("max_field", pa.float64(), f"maximum true field phi l1 l2 over the actuator; {_SOLVED}"),
    ("status", _DICTIONARY, "converged; loss_of_tension / electrical_breakdown: solved but beyond that failure (in the scene's tension_loss reading); else the reason it was not solved, or the design's failure-search status when it has no failure voltage"),
    ("failure_mode", _DICTIONARY, "the design's first failure (see the table's mode)"),
    ("failure_voltage", pa.float64(), "the design's phi_fail (see the table's voltage)"),
    ("beyond_failure", pa.bool_(), "voltage > failure_voltage (false when there is none)"),
]
_PROFILE_STATUS = ("status", _DICTIONARY, "status of the state at this voltage (as in the curves); its profile columns are NaN (one row) unless it was solved")
_LENS = [
    ("point", pa.int32(), "index of the voltage in the scene's profile list"),
    ("voltage", pa.float64(), "phi of the profile; NaN if given as a fraction of a phi_fail that was not found (status says why)"),
    *[(c, pa.float64(), f"lens profile column {c} (delens.profiles.LENS_COLUMNS; z with z(A) = 0)") for c in LENS_COLUMNS],
    _PROFILE_STATUS,
]
_ACTUATOR = [
    ("point", pa.int32(), "index of the voltage in the scene's profile list"),
    ("voltage", pa.float64(), "phi of the profile; NaN as for the lens profiles"),
    *[(c, pa.float64(), f"actuator profile column {c} (delens.profiles.ACTUATOR_COLUMNS; e is the true field)") for c in ACTUATOR_COLUMNS],
    _PROFILE_STATUS,
]
_COLUMNS = {"table": _TABLE, "curves": _CURVES, "lens_profiles": _LENS, "actuator_profiles": _ACTUATOR}
_CHUNK_FIELD = ("chunk", pa.int32(), "index of the chunk (partition) the row was computed in")


def schema(output: str, *, chunk: bool = False) -> pa.Schema:
    """The Arrow schema of an output (``chunk=True``: with the partition column, as in datasets)."""
    columns = _PARAMETERS + _COLUMNS[output] + ([_CHUNK_FIELD] if chunk else [])
    return pa.schema([pa.field(n, t, metadata={"description": d}) for n, t, d in columns])


def column_descriptions(output: str) -> dict[str, str]:
    return {n: d for n, _t, d in _PARAMETERS + _COLUMNS[output]}


# ---------------------------------------------------------------------------------------------
# Computing one chunk.


def default_chunk_size(designs: int) -> int:
    """Designs per chunk: about 32 chunks, at most 512 designs (a function of the count only)."""
    return int(min(512, max(1, math.ceil(designs / 32))))


def _dictionary(names, values) -> pa.DictionaryArray:
    lookup = {n: i for i, n in enumerate(values)}
    return pa.DictionaryArray.from_arrays(pa.array([lookup[n] for n in names], pa.int32()), pa.array(list(values)))


def _status_names(codes) -> list[str]:
    return [status_codes.name(int(c)) for c in codes]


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
    return pa.Table.from_pydict(columns, schema=schema(output, chunk=True))


def _point_status(equilibria: np.ndarray, designs: np.ndarray, tension_reading: int) -> list[str]:
    """Status names of states (rows ``E_*``) in the scene's reading of loss of tension."""
    names = []
    hoop_index = E_SCAN + (SCAN_FRAME_HOOP if tension_reading == TENSION_OUTER_EDGE else SCAN_MIN_HOOP)
    for row, design in zip(equilibria, designs):
        code = int(row[E_STATUS])
        if code == status_codes.CONVERGED:
            if row[hoop_index] <= 0.0:
                names.append("loss_of_tension")
            elif row[E_SCAN + SCAN_MAX_FIELD] >= design[4]:
                names.append("electrical_breakdown")
            else:
                names.append("converged")
        else:
            names.append(status_codes.name(code))
    return names


def compute_chunk(scene: Scene, chunk: int, start: int, stop: int, parallel: bool = False):
    """Compute designs ``start..stop-1`` of the scene: ``(tables by output, status counts, seconds)``.

    Only what the scene asks for: the failure kernel runs iff some output needs phi_fail,
    the curve continuation iff curves are asked, profiles iff profiles are asked.
    """
    began = time.perf_counter()
    ids = np.arange(start, stop, dtype=np.int64)
    n = len(ids)
    params = _parameter_columns(scene, ids)
    designs = np.full((n, 5), np.nan)
    valid = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        try:
            design = Design(**{a: float(params[a][i]) for a in AXES})
        except ValueError:
            continue
        designs[i] = design_vector(design)
        valid[i] = True
    settings = scene.settings.kernel_arguments()
    tension_reading = tension_reading_code(scene.tension_loss)
    tables = {}
    counts: Counter = Counter()
    prestretch = params["prestretch"]

    failure = None
    if scene.needs_failure:
        failure = np.empty((n, FAILURE_FIELDS))
        kernel = failure_batch_parallel if parallel else failure_batch
        kernel(designs, valid, tension_reading, scene.both_modes, *settings, failure)
        failure_status = _status_names(failure[:, F_STATUS])
        counts.update(failure_status)
        failure_mode = [MODE_NAMES[int(m)] for m in failure[:, F_MODE]]
        phi_fail = failure[:, F_VOLTAGE]

    if scene.table:
        rho0 = failure[:, F_REST_RHO] / prestretch
        rho = failure[:, F_RHO] / prestretch
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(np.isfinite(rho0), rho / rho0, np.nan)
        columns = dict(params)
        columns.update(
            status=_dictionary(failure_status, STATUS_NAMES), mode=_dictionary(failure_mode, MODE_VALUES),
            voltage=failure[:, F_VOLTAGE], radius=failure[:, F_RADIUS], rho0_over_a=rho0,
            rest_lens_radius_over_a=failure[:, F_REST_EDGE] / prestretch, rho_min_over_a=rho, rho_min_over_rho0=ratio,
            lens_radius_over_a=failure[:, F_EDGE] / prestretch, lt_voltage=failure[:, F_LT_VOLTAGE],
            lt_radius=failure[:, F_LT_RADIUS], eb_voltage=failure[:, F_EB_VOLTAGE], eb_radius=failure[:, F_EB_RADIUS],
            error_estimate=failure[:, F_ERROR_ESTIMATE], newton_iterations=_counter(failure[:, F_ITERATIONS]),
            lens_shots=_counter(failure[:, F_LENS_SHOTS]), actuator_shots=_counter(failure[:, F_ACTUATOR_SHOTS]),
            continuation_steps=_counter(failure[:, F_STEPS]),
        )
        tables["table"] = _table("table", columns, chunk)

    def states(voltages):
        equilibria = np.empty(voltages.shape + (EQUILIBRIUM_FIELDS,))
        unknowns = np.empty(voltages.shape + (3,))
        curve_batch(designs, valid, voltages, *settings, equilibria, unknowns)
        names = [_point_status(equilibria[i], np.repeat(designs[i:i + 1], voltages.shape[1], 0), tension_reading) for i in range(n)]
        for i in range(n):
            if not valid[i]:
                names[i] = ["bad_input"] * voltages.shape[1]
            elif not np.all(np.isfinite(voltages[i])):
                names[i] = [failure_status[i]] * voltages.shape[1]
        return equilibria, unknowns, names

    if scene.curves is not None:
        points, beyond = scene.curves.points, scene.curves.beyond
        voltages = np.full((n, points), np.nan)
        for i in range(n):
            if valid[i] and math.isfinite(phi_fail[i]):
                voltages[i] = np.linspace(0.0, phi_fail[i] * (1.0 + beyond), points)
        equilibria, _unknowns, names = states(voltages)
        a = np.repeat(prestretch, points)
        flat = equilibria.reshape(n * points, EQUILIBRIUM_FIELDS)
        columns = _parameter_columns(scene, ids, repeat=points)
        failure_voltage = np.repeat(phi_fail, points)
        flat_voltages = voltages.reshape(-1)
        columns.update(
            point=np.tile(np.arange(points, dtype=np.int32), n), voltage=flat_voltages,
            rho_over_a=flat[:, E_RHO] / a, lens_radius_over_a=flat[:, E_EDGE] / a, pressure=flat[:, E_PRESSURE],
            apex_stretch=flat[:, E_APEX], min_hoop_stress=flat[:, E_SCAN + SCAN_MIN_HOOP],
            max_field=flat[:, E_SCAN + SCAN_MAX_FIELD],
            status=_dictionary([s for row in names for s in row], STATUS_NAMES),
            failure_mode=_dictionary(np.repeat(failure_mode, points), MODE_VALUES), failure_voltage=failure_voltage,
            beyond_failure=np.where(np.isfinite(flat_voltages), flat_voltages > failure_voltage, False),
        )
        tables["curves"] = _table("curves", columns, chunk)

    if scene.profiles is not None:
        values = np.asarray(scene.profiles.values, dtype=np.float64)
        m = len(values)
        if scene.profiles.voltages is not None:
            voltages = np.tile(values, (n, 1))
        else:
            voltages = np.full((n, m), np.nan)
            for i in range(n):
                if valid[i] and math.isfinite(phi_fail[i]):
                    voltages[i] = values * phi_fail[i]
        equilibria, unknowns, names = states(voltages)
        if failure is None:
            counts.update(s for row in names for s in row)
        steps, actuator_steps, grading = scene.settings.steps, scene.settings.actuator_steps, scene.settings.grading
        lens = np.empty((n, m, steps, len(LENS_COLUMNS)))
        actuator = np.empty((n, m, actuator_steps + 1, len(ACTUATOR_COLUMNS)))
        codes = profile_batch(designs, voltages, equilibria, unknowns, steps, actuator_steps, grading, lens, actuator)
        for profile, profile_columns, output in (
            (lens, LENS_COLUMNS, "lens_profiles"), (actuator, ACTUATOR_COLUMNS, "actuator_profiles"),
        ):
            blocks, counts_per_point, point_index, point_voltage, point_status = [], [], [], [], []
            for i in range(n):
                for j in range(m):
                    solved = codes[i, j] == status_codes.CONVERGED
                    block = profile[i, j] if solved else np.full((1, profile.shape[3]), np.nan)
                    name = names[i][j]
                    if not solved and name in _SOLVED_NAMES:  # solved state, but its profile failed
                        name = status_codes.name(codes[i, j])
                    blocks.append(block)
                    counts_per_point.append(len(block))
                    point_index += [j] * len(block)
                    point_voltage += [voltages[i, j]] * len(block)
                    point_status += [name] * len(block)
            data = np.vstack(blocks)
            columns = {k: np.repeat(np.repeat(v, m), counts_per_point) for k, v in params.items()}
            columns["design_id"] = np.repeat(np.repeat(ids, m), counts_per_point)
            columns.update(point=np.array(point_index, dtype=np.int32), voltage=np.array(point_voltage, dtype=np.float64))
            for c, name in enumerate(profile_columns):
                columns[name] = data[:, c]
            columns["status"] = _dictionary(point_status, STATUS_NAMES)
            tables[output] = _table(output, columns, chunk)
    return tables, dict(counts), time.perf_counter() - began


# ---------------------------------------------------------------------------------------------
# Files.


def _atomic_write(table: pa.Table, path: Path) -> None:
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, temporary)
    os.replace(temporary, path)


def _atomic_text(text: str, path: Path) -> None:
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    temporary.write_text(text)
    os.replace(temporary, path)


def _chunk_name(chunk: int) -> str:
    return f"chunk-{chunk:05d}.parquet"


#: The modules whose code the results depend on (their hash guards a resume, see :func:`code_fingerprint`).
SOLVER_MODULES = (
    "actuator", "batch", "continuation", "design", "lens", "material", "profiles", "rk45", "scene", "shooting",
    "shots", "solver", "status", "sweep", "tableau",
)


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 over the source of :data:`SOLVER_MODULES`: a resumed sweep must not mix chunks
    computed by different solver code (the version number does not change with every edit)."""
    digest = hashlib.sha256()
    package = Path(__file__).resolve().parent
    for name in SOLVER_MODULES:
        digest.update(name.encode())
        digest.update((package / f"{name}.py").read_bytes())
    return digest.hexdigest()


def machine() -> dict:
    return {
        "platform": platform.platform(), "machine": platform.machine(), "processor": platform.processor(),
        "cpu_count": os.cpu_count(), "python": platform.python_version(),
    }


def _table_path(scene: Scene, out) -> Path:
    return Path(out) if out is not None else Path("results") / f"{scene.name}.parquet"


def _stem(table: Path) -> Path:
    return table.with_suffix("") if table.suffix == ".parquet" else table


def output_paths(scene: Scene, out=None) -> dict[str, Path]:
    """Where the scene's outputs go (see the module docstring)."""
    table = _table_path(scene, out)
    stem = _stem(table)
    paths = {
        "table": table, "curves": stem.with_name(stem.name + "_curves.parquet"),
        "lens_profiles": stem.with_name(stem.name + "_lens_profiles.parquet"),
        "actuator_profiles": stem.with_name(stem.name + "_actuator_profiles.parquet"),
    }
    return {k: paths[k] for k in scene.outputs}


def _metadata(scene: Scene, output: str, extra: dict) -> dict[bytes, bytes]:
    meta = {
        "delens_version": delens.__version__,
        "scene_name": scene.name,
        "scene_path": str(scene.path) if scene.path else None,
        "scene_text": scene.text,
        "scene_fingerprint": scene.fingerprint(),
        "code_fingerprint": code_fingerprint(),
        "settings": asdict(scene.settings),
        "failure": {"tension_loss": scene.tension_loss, "both_modes": scene.both_modes},
        "machine": machine(),
        "output": output,
        "columns": column_descriptions(output),
        "nan_policy": "a NaN appears only where the row's status or the column description says why",
    }
    meta.update(extra)
    return {b"delens": json.dumps(meta, default=str).encode()}


def read_metadata(path) -> dict:
    """The ``delens`` metadata of a sweep output (a file, or a dataset's ``_common_metadata``)."""
    path = Path(path)
    if path.is_dir():
        path = path / "_common_metadata"
    return json.loads(pq.read_schema(path).metadata[b"delens"])


# ---------------------------------------------------------------------------------------------
# The run.


@dataclass
class SweepReport:
    """What a run did: output paths, designs, status counts (design level), wall time."""

    scene: str
    paths: dict[str, Path]
    designs: int
    computed: int
    resumed: int
    status_counts: dict[str, int]
    wall_time: float
    workers: int
    mechanism: str
    chunk_size: int
    compute_seconds: float = 0.0
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        failures = {k: v for k, v in sorted(self.status_counts.items()) if k != "converged"}
        failed = ", ".join(f"{k} {v}" for k, v in failures.items()) or "none"
        rate = self.computed / self.wall_time if self.wall_time > 0 else math.nan
        resumed = f", {self.resumed} resumed" if self.resumed else ""
        return (
            f"{self.scene}: {self.designs} points ({self.computed} computed{resumed}), "
            f"converged {self.status_counts.get('converged', 0)}, failures: {failed}; "
            f"wall time {self.wall_time:.2f} s ({rate:.1f} points/s, {self.workers} worker(s), {self.mechanism})"
        )


_WORKER_SCENE: Scene | None = None


def _init_worker(scene: Scene) -> None:
    global _WORKER_SCENE
    _WORKER_SCENE = scene
    # Load the cached kernels now (from numba's on-disk cache), not inside the first task.
    compute_chunk(scene, -1, 0, 1)


def _worker_chunk(chunk: int, start: int, stop: int):
    return chunk, compute_chunk(_WORKER_SCENE, chunk, start, stop)


def _prepare(directories: dict[str, Path], manifest: dict, resume: bool) -> set[int]:
    """Make the chunk directories; on resume return the chunks already finished in all of them."""
    done = None
    for directory in directories.values():
        manifest_path = directory / _MANIFEST
        if directory.exists() and not resume:
            if directory.is_dir() and (manifest_path.exists() or not any(directory.iterdir())):
                shutil.rmtree(directory)
            else:
                raise ValueError(f"out: refusing to overwrite {directory}: not a delens sweep output")
        if resume and manifest_path.exists():
            previous = json.loads(manifest_path.read_text())
            for key, what in (("fingerprint", "scene"), ("code", "solver code"), ("chunk_size", "chunk size"),
                              ("designs", "number of designs")):
                if previous.get(key) != manifest[key]:
                    raise ValueError(
                        f"resume: {directory} was written by a different sweep (its {what} differs: "
                        f"{previous.get(key)!r} != {manifest[key]!r}); rerun without --resume"
                    )
            finished = {int(p.name[6:11]) for p in directory.glob("chunk-*.parquet")}
        else:
            if directory.exists() and not directory.is_dir():
                raise ValueError(f"out: {directory} exists and is not a directory")
            finished = set()
        directory.mkdir(parents=True, exist_ok=True)
        _atomic_text(json.dumps(manifest, indent=1), manifest_path)
        done = finished if done is None else done & finished
    return done or set()


def _resumed_chunk_size(directories: dict[str, Path], scene: Scene, designs: int) -> int | None:
    """The chunk size of an unfinished run of the same scene in ``directories`` (None if there is none)."""
    try:
        previous = json.loads((next(iter(directories.values())) / _MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if previous.get("fingerprint") == scene.fingerprint() and previous.get("designs") == designs:
        return int(previous["chunk_size"])
    return None


def _merge(directory: Path, output: str, path: Path, metadata: dict[bytes, bytes]) -> None:
    files = sorted(directory.glob("chunk-*.parquet"))
    table = pa.concat_tables([pq.read_table(f, schema=schema(output, chunk=True)) for f in files])
    table = table.drop_columns(["chunk"]).replace_schema_metadata(metadata)
    table = table.cast(schema(output).with_metadata(metadata))
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(table, path)


def execute_scene(scene, out=None, workers: int = 1, resume: bool = False, progress: bool = True, *,
                  mechanism: str = "thread", chunk_size: int | None = None, layout: str = "auto",
                  scheduler: str | None = None) -> SweepReport:
    """Run a scene (see :func:`run_scene`) and report what was done."""
    began = time.perf_counter()
    scene = as_scene(scene)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not (1 <= workers <= 256):
        raise ValueError(f"workers must be an integer in [1, 256], got {workers!r}")
    workers = int(workers)
    if scheduler is not None:  # the Dask backend (delens.dask_backend); fails here if dask is missing
        from delens import dask_backend

        dask_backend.check_scheduler(scheduler)
        mechanism = "dask"
    elif mechanism not in MECHANISMS:
        raise ValueError(f"mechanism must be one of {MECHANISMS}, got {mechanism!r}")
    if layout not in ("auto", "file", "dataset"):
        raise ValueError(f"layout must be 'auto', 'file' or 'dataset', got {layout!r}")
    designs = scene.size
    chosen_chunk_size = chunk_size is not None
    if not chosen_chunk_size:
        chunk_size = dask_backend.chunk_size(designs) if mechanism == "dask" else default_chunk_size(designs)
    chunk_size = int(chunk_size)
    if not (1 <= chunk_size <= 1_000_000):
        raise ValueError(f"chunk_size must be in [1, 1000000], got {chunk_size}")
    if layout == "auto":
        layout = "dataset" if designs >= DATASET_MIN_DESIGNS else "file"
    paths = output_paths(scene, out)
    if layout == "file":
        stem = _stem(_table_path(scene, out))
        work = stem.with_name(stem.name + ".partial")
        directories = {k: work / k for k in paths}
    else:
        work = None
        directories = dict(paths)
    if resume and not chosen_chunk_size:  # a resume keeps the chunks of the run it resumes (any backend)
        chunk_size = _resumed_chunk_size(directories, scene, designs) or chunk_size
    chunks = [(c, s, min(s + chunk_size, designs)) for c, s in enumerate(range(0, designs, chunk_size))]
    manifest = {
        "fingerprint": scene.fingerprint(), "code": code_fingerprint(), "chunk_size": chunk_size, "designs": designs,
        "chunks": len(chunks),
        "outputs": list(paths), "layout": layout, "delens_version": delens.__version__, "scene_name": scene.name,
    }
    report = SweepReport(scene.name, paths, designs, 0, 0, {}, 0.0, workers,
                         mechanism if workers > 1 or mechanism == "dask" else "serial", chunk_size)

    if resume and layout == "file" and not work.exists() and all(p.is_file() for p in paths.values()):
        try:
            previous = read_metadata(next(iter(paths.values())))
        except (OSError, KeyError, ValueError, pa.ArrowInvalid):
            previous = {}
        if previous.get("scene_fingerprint") == manifest["fingerprint"] and previous.get("code_fingerprint") == manifest["code"]:
            report.resumed = designs
            report.status_counts = previous.get("status_counts", {})
            report.notes.append("already complete")
            report.wall_time = time.perf_counter() - began
            return report

    finished = _prepare(directories, manifest, resume)
    counts: Counter = Counter()
    first = next(iter(directories.values()))
    for chunk in sorted(finished):
        meta = pq.read_schema(first / _chunk_name(chunk)).metadata or {}
        counts.update(json.loads(meta.get(b"delens_chunk", b"{}")).get("status_counts", {}))
    pending = [c for c in chunks if c[0] not in finished]
    report.resumed = sum(stop - start for c, start, stop in chunks if c in finished)

    def write(chunk: int, result) -> None:
        tables, chunk_counts, seconds = result
        counts.update(chunk_counts)
        report.compute_seconds += seconds
        extra = {b"delens_chunk": json.dumps({"chunk": chunk, "status_counts": chunk_counts, "seconds": seconds}).encode()}
        # The first output is written last: its file marks the chunk as finished for the counts.
        for key in reversed(list(directories)):
            table = tables[key]
            metadata = _metadata(scene, key, {"chunk": chunk, "chunk_seconds": seconds, "chunk_size": chunk_size})
            _atomic_write(table.replace_schema_metadata({**metadata, **extra}), directories[key] / _chunk_name(chunk))

    from tqdm.auto import tqdm

    bar = tqdm(total=designs, initial=report.resumed, unit="design", desc=scene.name, disable=not progress,
               dynamic_ncols=True, smoothing=0.1)
    try:
        if mechanism == "dask":
            report.workers = dask_backend.run_chunks(scene, pending, write, bar.update, scheduler)
        elif workers == 1 or mechanism == "prange":
            if mechanism == "prange" and workers > 1:
                import numba

                numba.set_num_threads(min(workers, numba.config.NUMBA_NUM_THREADS))
            for chunk, start, stop in pending:
                write(chunk, compute_chunk(scene, chunk, start, stop, parallel=mechanism == "prange" and workers > 1))
                bar.update(stop - start)
        else:
            if mechanism == "process":
                executor = ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_init_worker, initargs=(scene,))
                submit = lambda c, s, e: executor.submit(_worker_chunk, c, s, e)  # noqa: E731
            else:
                executor = ThreadPoolExecutor(workers)
                submit = lambda c, s, e: executor.submit(lambda: (c, compute_chunk(scene, c, s, e)))  # noqa: E731
            with executor:
                sizes = {}
                futures = set()
                for chunk, start, stop in pending:
                    future = submit(chunk, start, stop)
                    sizes[future] = stop - start
                    futures.add(future)
                try:
                    while futures:
                        done, futures = wait(futures, return_when=FIRST_COMPLETED)
                        for future in done:
                            chunk, result = future.result()
                            write(chunk, result)
                            bar.update(sizes[future])
                except BaseException:
                    for future in futures:
                        future.cancel()
                    raise
    finally:
        bar.close()
    report.computed = sum(stop - start for _c, start, stop in pending)
    report.status_counts = dict(sorted(counts.items()))
    report.wall_time = time.perf_counter() - began
    extra = {
        "wall_time_s": report.wall_time, "compute_seconds": report.compute_seconds, "workers": workers,
        "mechanism": report.mechanism, "chunk_size": chunk_size, "chunks": len(chunks), "designs": designs,
        "computed_designs": report.computed, "resumed_designs": report.resumed, "status_counts": report.status_counts,
        "layout": layout,
    }
    for key, directory in directories.items():
        metadata = _metadata(scene, key, extra)
        if layout == "file":
            _merge(directory, key, paths[key], metadata)
        else:
            pq.write_metadata(schema(key, chunk=True).with_metadata(metadata), directory / "_common_metadata")
            _atomic_text(json.dumps({**manifest, **extra, "complete": True}, indent=1, default=str), directory / _MANIFEST)
    if work is not None:
        shutil.rmtree(work)
    return report


def run_scene(scene_path_or_dict, out=None, workers: int = 1, resume: bool = False, progress: bool = True, **options) -> dict[str, Path]:
    """Run a scene and return ``{output: path}`` for the outputs it asks for.

    ``scene_path_or_dict``: a scene file, a scene dict (as ``tomllib`` reads one) or a Scene.
    ``out``: the table path (default ``results/<name>.parquet``). ``workers``: threads (or
    processes, ``mechanism=...``). ``resume``: keep the finished chunks of a killed run.
    Options: ``mechanism`` ("thread" (default), "process", "prange"), ``chunk_size``, ``layout``
    ("auto", "file", "dataset"), ``scheduler`` (a Dask scheduler address or "local:N",
    see :mod:`delens.dask_backend`).
    """
    return execute_scene(scene_path_or_dict, out, workers, resume, progress, **options).paths


def read_output(path):
    """A sweep output as a pandas DataFrame (file or dataset directory), rows by design_id."""
    import pandas as pd

    frame = pd.read_parquet(path)
    return frame.drop(columns=["chunk"], errors="ignore").reset_index(drop=True)


def tables_frame(scene="sweeps/tables.toml", *, tension_loss: str | None = None, settings=None, workers: int = 1,
                 out=None, progress: bool = False):
    """The frame :func:`delens.tables.format_tables` takes, computed by the tables scene.

    ``tension_loss`` and ``settings`` (a :class:`delens.Settings`) override the scene's; the
    Parquet goes to ``out`` (default: a temporary directory, removed afterwards).
    """
    import tomllib

    from delens.scene import find_scene, parse_scene
    from delens.tables import published_tables

    path = find_scene(scene)
    text = path.read_text()
    data = tomllib.loads(text)
    if tension_loss is not None:
        data.setdefault("failure", {})["tension_loss"] = tension_loss
    if settings is not None:
        data["solver"] = asdict(settings)
    parsed = parse_scene(data, text=text if (tension_loss is None and settings is None) else None, path=path)
    with tempfile.TemporaryDirectory() as scratch:
        target = out if out is not None else Path(scratch) / f"{parsed.name}.parquet"
        table = read_output(run_scene(parsed, target, workers=workers, progress=progress)["table"])
    table = table.assign(status=table.status.astype(str), mode=table["mode"].astype(str))
    computed = table[["volume", "prestretch", "status", "mode", "voltage", "radius", "rho0_over_a", "rho_min_over_a", "rho_min_over_rho0"]]
    computed = computed.rename(columns={"rho_min_over_a": "computed_rho_min_over_a", "rho_min_over_rho0": "computed_rho_min_over_rho0"})
    computed = computed.sort_values(["volume", "prestretch"], kind="stable").reset_index(drop=True)
    published = published_tables().rename(
        columns={"rho_min_over_a": "published_rho_min_over_a", "rho_min_over_rho0": "published_rho_min_over_rho0"}
    )
    return computed.merge(published, on=["volume", "prestretch"], how="left")


__all__ = [
    "DATASET_MIN_DESIGNS", "OUTPUTS", "SweepReport", "compute_chunk", "default_chunk_size", "execute_scene",
    "output_paths", "read_metadata", "read_output", "run_scene", "schema", "tables_frame",
]
