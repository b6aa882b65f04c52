"""One design never stops a sweep: :func:`compute_isolated` wraps :func:`~delens.sweep.chunk.compute_chunk`.

If the batch kernels raise for a chunk (e.g. a ZeroDivisionError or OverflowError from
extreme values inside the compiled solver), the chunk is recomputed design by design and only
the designs that raise become rows with the status ``error`` and the exception in ``reason``.
Rows of status ``bad_input`` get the ValueError of :class:`delens.Design` in ``reason``. The
other rows are exactly those of ``compute_chunk`` (bit for bit).
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from delens.design import Design
from delens.sweep import creep as creep_columns
from delens.sweep import physical
from delens.sweep.chunk import compute_chunk
from delens.sweep.scene import AXES, Scene
from delens.sweep.schema import MODE_VALUES, SEARCH_VALUES, STATUS_NAMES, _dictionary, _parameter_columns, scene_schema


def _rows_per_design(scene: Scene, output: str) -> int:
    if output == "table":
        return 1
    if output == "curves":
        return scene.curves.points
    if output == "creep":
        return scene.creep.rows
    return len(scene.profiles.values)


def error_tables(scene: Scene, chunk: int, design_id: int, reason: str) -> dict[str, pa.Table]:
    """Rows of status ``error`` (NaN values, zero counters) for one design in every output."""
    tables = {}
    ids = np.array([design_id], dtype=np.int64)
    for output in scene.outputs:
        rows = _rows_per_design(scene, output)
        columns = _parameter_columns(scene, ids, repeat=rows)
        target = scene_schema(scene, output, chunk=True)
        if output == "table" and scene.device is not None:  # the design's axes in mm and uL
            columns.update(physical.parameter_columns(scene.device, columns))
        if output == "creep":  # the per-row program columns, and error rows of the creep's own vocabulary
            columns.update(creep_columns.error_columns(scene.creep, 1, "error", reason))
        for field in target:
            if field.name in columns:
                continue
            if field.name == "point":
                columns["point"] = np.arange(rows, dtype=np.int32)
            elif field.name == "voltage" and output != "table" and output != "curves" and scene.profiles.voltages is not None:
                columns["voltage"] = np.asarray(scene.profiles.values, dtype=np.float64)
            elif field.name == "status":
                columns["status"] = _dictionary(["error"] * rows, STATUS_NAMES)
            elif field.name in ("mode", "failure_mode"):
                columns[field.name] = _dictionary(["none"] * rows, MODE_VALUES)
            elif field.name == "search":
                columns["search"] = _dictionary(["none"] * rows, SEARCH_VALUES)
            elif field.name == "reason":
                columns["reason"] = pa.array([reason] * rows, pa.string())
            elif field.name == "chunk":
                columns["chunk"] = np.full(rows, chunk, dtype=np.int32)
            elif pa.types.is_floating(field.type):
                columns[field.name] = np.full(rows, np.nan)
            elif pa.types.is_integer(field.type):
                columns[field.name] = np.zeros(rows, dtype=np.int32)
            elif pa.types.is_boolean(field.type):
                columns[field.name] = np.zeros(rows, dtype=np.bool_)
            else:  # pragma: no cover - a new column type needs a value here
                raise TypeError(f"error_tables: no error value for column {field.name} ({field.type})")
        tables[output] = pa.Table.from_pydict(columns, schema=target)
    return tables


def _bad_input_reason(row: dict) -> str:
    try:
        Design(**{a: float(row[a]) for a in AXES})
    except ValueError as error:
        return str(error)
    return "refused by the solver's input check"  # pragma: no cover - the kernel agrees with Design


def with_reasons(tables: dict[str, pa.Table]) -> dict[str, pa.Table]:
    """Fill ``reason`` of the ``bad_input`` rows (the message of :class:`delens.Design`)."""
    out = {}
    for output, table in tables.items():
        bad = pc.equal(pc.cast(table.column("status"), pa.string()), "bad_input")
        if not pc.any(bad).as_py():
            out[output] = table
            continue
        reasons = table.column("reason").to_pylist()
        cache: dict[int, str] = {}
        for i in np.flatnonzero(bad.to_numpy(zero_copy_only=False)):
            design_id = table.column("design_id")[int(i)].as_py()
            if design_id not in cache:
                cache[design_id] = _bad_input_reason({a: table.column(a)[int(i)].as_py() for a in AXES})
            if reasons[i] is None:
                reasons[i] = cache[design_id]
        index = table.schema.get_field_index("reason")
        out[output] = table.set_column(index, table.schema.field(index), pa.array(reasons, pa.string()))
    return out


def _design_by_design(scene: Scene, chunk: int, start: int, stop: int):
    parts: dict[str, list[pa.Table]] = {k: [] for k in scene.outputs}
    counts: Counter = Counter()
    began = time.perf_counter()
    for design_id in range(start, stop):
        try:
            tables, design_counts, _seconds = compute_chunk(scene, chunk, design_id, design_id + 1)
        except Exception as error:  # noqa: BLE001 - any exception of one design becomes its row's status
            tables = error_tables(scene, chunk, design_id, f"{type(error).__name__}: {error}")
            design_counts = {"error": 1 if scene.needs_failure else len(scene.profiles.values)}
        counts.update(design_counts)
        for key, table in tables.items():
            parts[key].append(table)
    tables = {k: pa.concat_tables(v) for k, v in parts.items()}
    return tables, dict(counts), time.perf_counter() - began


def compute_isolated(scene: Scene, chunk: int, start: int, stop: int, parallel: bool = False):
    """:func:`~delens.sweep.chunk.compute_chunk`, with every design isolated (see the module)."""
    try:
        tables, counts, seconds = compute_chunk(scene, chunk, start, stop, parallel=parallel)
    except Exception:  # noqa: BLE001 - a batch kernel raised for some design: find it
        tables, counts, seconds = _design_by_design(scene, chunk, start, stop)
    return with_reasons(tables), counts, seconds
