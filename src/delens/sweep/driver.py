"""The sweep driver: a scene's grid, in chunks, over workers, into Parquet; resumable.

``run_scene(scene, out=None, workers=1, resume=False, progress=True)`` computes what the scene
asks for (see :mod:`delens.sweep.scene`) and returns ``{"table" | "curves" | "lens_profiles" |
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
designs of each chunk (:mod:`delens._core.batch`; compiled once per process, 5-9 s). Measured on
this 2-core machine, idle, 4000 designs of the grid scene (``benchmarks/bench_sweep.py``):
serial 327 designs/s; 2 threads 646 (parallel efficiency 0.99); 2 prange threads 632 (0.97,
plus the compile); 2 processes 511 (0.78: the workers' start, ~1.6 s, is not amortised).
``scheduler="tcp://HOST:PORT"`` or ``"local:N"``: the chunks as tasks on a Dask cluster
(:mod:`delens.sweep.dask`), written here like local ones. ``resume`` without a chunk size keeps
the chunk size of the run it resumes, so local and Dask runs resume each other.

Every row has a ``status``; a NaN appears only in a row whose status (or the column's
description in the file metadata) says why.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import delens
from delens.sweep.chunk import compute_chunk, default_chunk_size
from delens.sweep.provenance import code_fingerprint
from delens.sweep.scene import Scene, as_scene
from delens.sweep.schema import schema
from delens.sweep.store import (
    _MANIFEST,
    _atomic_text,
    _atomic_write,
    _chunk_name,
    _merge,
    _metadata,
    _prepare,
    _resumed_chunk_size,
    _stem,
    _table_path,
    output_paths,
    read_metadata,
)

#: Scenes with at least this many designs write partitioned dataset directories by default.
DATASET_MIN_DESIGNS = 4096
MECHANISMS = ("thread", "process", "prange")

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


def execute_scene(
    scene,
    out=None,
    workers: int = 1,
    resume: bool = False,
    progress: bool = True,
    *,
    mechanism: str = "thread",
    chunk_size: int | None = None,
    layout: str = "auto",
    scheduler: str | None = None,
) -> SweepReport:
    """Run a scene (see :func:`run_scene`) and report what was done."""
    began = time.perf_counter()
    scene = as_scene(scene)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not (1 <= workers <= 256):
        raise ValueError(f"workers must be an integer in [1, 256], got {workers!r}")
    workers = int(workers)
    if scheduler is not None:  # the Dask backend (delens.sweep.dask); fails here if dask is missing
        from delens.sweep import dask as dask_backend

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
        "fingerprint": scene.fingerprint(),
        "code": code_fingerprint(),
        "chunk_size": chunk_size,
        "designs": designs,
        "chunks": len(chunks),
        "outputs": list(paths),
        "layout": layout,
        "delens_version": delens.__version__,
        "scene_name": scene.name,
    }
    report = SweepReport(
        scene.name,
        paths,
        designs,
        0,
        0,
        {},
        0.0,
        workers,
        mechanism if workers > 1 or mechanism == "dask" else "serial",
        chunk_size,
    )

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

    bar = tqdm(
        total=designs,
        initial=report.resumed,
        unit="design",
        desc=scene.name,
        disable=not progress,
        dynamic_ncols=True,
        smoothing=0.1,
    )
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
                executor = ProcessPoolExecutor(
                    workers, mp_context=get_context("spawn"), initializer=_init_worker, initargs=(scene,)
                )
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
        "wall_time_s": report.wall_time,
        "compute_seconds": report.compute_seconds,
        "workers": workers,
        "mechanism": report.mechanism,
        "chunk_size": chunk_size,
        "chunks": len(chunks),
        "designs": designs,
        "computed_designs": report.computed,
        "resumed_designs": report.resumed,
        "status_counts": report.status_counts,
        "layout": layout,
    }
    for key, directory in directories.items():
        metadata = _metadata(scene, key, extra)
        if layout == "file":
            _merge(directory, key, paths[key], metadata)
        else:
            pq.write_metadata(
                schema(key, chunk=True, optics=scene.optics is not None).with_metadata(metadata), directory / "_common_metadata"
            )
            _atomic_text(json.dumps({**manifest, **extra, "complete": True}, indent=1, default=str), directory / _MANIFEST)
    if work is not None:
        shutil.rmtree(work)
    return report


def run_scene(
    scene_path_or_dict, out=None, workers: int = 1, resume: bool = False, progress: bool = True, **options
) -> dict[str, Path]:
    """Run a scene and return ``{output: path}`` for the outputs it asks for.

    ``scene_path_or_dict``: a scene file, a scene dict (as ``tomllib`` reads one) or a Scene.
    ``out``: the table path (default ``results/<name>.parquet``). ``workers``: threads (or
    processes, ``mechanism=...``). ``resume``: keep the finished chunks of a killed run.
    Options: ``mechanism`` ("thread" (default), "process", "prange"), ``chunk_size``, ``layout``
    ("auto", "file", "dataset"), ``scheduler`` (a Dask scheduler address or "local:N",
    see :mod:`delens.sweep.dask`).
    """
    return execute_scene(scene_path_or_dict, out, workers, resume, progress, **options).paths
