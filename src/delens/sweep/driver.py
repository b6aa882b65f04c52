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
partition key is an integer, never a float. The chunk is committed by its manifest record
(:mod:`delens.sweep.manifest`: fingerprints, design range, rows, SHA-256 of every output's
file), written after the files of all its outputs. A killed sweep rerun with ``resume=True``
verifies every chunk on disk against its record, keeps those that match and recomputes the
others (missing, truncated, corrupt, misplaced, of another scene), with a warning naming each.

Safety. One writer per path: :class:`~delens.sweep.lock.OutputLocks` (``.<stem>.delens-lock``
for every output path, taken in sorted order before the first write) refuses a second run on
any path the first writes while it is alive (a stale lock of a killed run is taken over, with a
warning). Only directories with delens's ownership marker are written into or deleted
(:mod:`delens.sweep.store`). Nothing existing is deleted without ``overwrite=True``: the same
finished sweep again is a no-op ("already complete"; a dataset is verified chunk by chunk), a
finished sweep of another scene or code, or an unfinished one without ``resume``, is refused.
Temp files of killed runs are removed. Every design is isolated
(:func:`delens.sweep.isolate.compute_isolated`): an exception in one design is that row's
status ``error`` with the exception in ``reason``.

Layouts. ``layout="file"`` (default for scenes of fewer than :data:`DATASET_MIN_DESIGNS`
designs) keeps the chunks in ``<stem>.partial/<output>/`` and merges them at the end into one
file per output (without the ``chunk`` column), all outputs renamed into place together.
``layout="dataset"`` (larger scenes) makes each output path a directory of chunk files plus
``_common_metadata``, ``_sweep.json`` (``"complete": true`` once finished) and ``_manifest/``;
``pandas.read_parquet(path)`` reads it whole; :func:`~delens.sweep.store.read_output` refuses
an unfinished one unless ``allow_partial=True``. A resume keeps the layout and chunk size of
the run it resumes.

Workers. ``workers=1`` runs in this process; ``"auto"`` or -1 every core. With more:
``mechanism="thread"`` (default) Python threads, one chunk each at a time, over the core
kernels, which release the GIL; ``"process"`` a ``ProcessPoolExecutor`` (spawn; each worker
imports delens once and loads the numba on-disk cache, never compiling per task; a worker
exits when the driver dies); ``"prange"`` numba's ``prange`` over the designs of each chunk
(:mod:`delens._core.batch`; compiled once per process, 5-9 s). Chunks are submitted lazily,
:data:`QUEUE_PER_WORKER` per worker in flight, so any grid starts at once in bounded memory;
grids above :data:`MAX_DESIGNS` designs need ``yes=True`` (the refusal carries a time estimate
from a short timed sample). Ctrl-C (SIGINT) stops submitting, keeps the chunks that finish
within :data:`INTERRUPT_GRACE` s, abandons the rest and raises :class:`SweepInterrupted`
("N chunks kept; rerun with --resume"). Measured on this 2-core machine, idle, 4000 designs
of the grid scene (``benchmarks/bench_sweep.py``): serial 327 designs/s; 2 threads 646
(parallel efficiency 0.99); 2 prange threads 632 (0.97, plus the compile); 2 processes 511
(0.78: the workers' start, ~1.6 s, is not amortised). ``scheduler="tcp://HOST:PORT"`` or
``"local:N"``: the chunks as tasks on a Dask cluster (:mod:`delens.sweep.dask`), written here
like local ones.

Every row has a ``status``; a NaN appears only in a row whose status (or the column's
description in the file metadata) says why.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

import delens
from delens.sweep import manifest as chunk_manifest
from delens.sweep.chunk import default_chunk_size
from delens.sweep.isolate import compute_isolated
from delens.sweep.lock import ForeignFile, OutputLocks
from delens.sweep.manifest import StrayFileWarning
from delens.sweep.provenance import code_fingerprint
from delens.sweep.scene import MAX_GRID, Scene, as_scene
from delens.sweep.schema import scene_schema
from delens.sweep.store import (
    _MANIFEST,
    _atomic_text,
    _atomic_write,
    _chunk_name,
    _merge_all,
    _metadata,
    _prepare,
    _remove_temporaries,
    _resumed_chunk_size,
    check_file,
    make_owned,
    new_run_id,
    not_ours,
    output_paths,
    owner_record,
    partial_path,
    read_metadata,
    read_owner,
    remove_file_output,
    remove_owned,
    scene_changes,
    strays,
)

#: Scenes with at least this many designs write partitioned dataset directories by default.
DATASET_MIN_DESIGNS = 4096
#: Grids above this many designs run only when confirmed (``yes=True``, ``--yes``).
MAX_DESIGNS = 10_000_000
MECHANISMS = ("thread", "process", "prange")
#: Seconds an interrupted run waits for its running chunks (to keep them) before abandoning them.
INTERRUPT_GRACE = 1.0
#: Chunks queued per worker (lazy submission: memory stays bounded whatever the grid size).
QUEUE_PER_WORKER = 2
#: Statuses of designs that were not computed (the sweep ran, but these rows hold no result).
UNCOMPUTED = ("bad_input", "error", "non_finite", "no_convergence")

# ---------------------------------------------------------------------------------------------
# The run.


class SweepInterrupted(KeyboardInterrupt):
    """A sweep stopped by Ctrl-C (SIGINT): the finished chunks are on disk, resumable."""

    def __init__(self, kept: int, chunks: int, out: Path, abandoned: int = 0):
        self.kept, self.chunks, self.out, self.abandoned = kept, chunks, out, abandoned
        super().__init__(f"interrupted: {kept} chunks kept ({kept} of {chunks}, in {out}); rerun with --resume")


class GridTooLarge(ValueError):
    """A grid above :data:`MAX_DESIGNS` designs that was not confirmed."""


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
    mode_counts: dict[str, int] = field(default_factory=dict)
    counted: str = "designs"

    @property
    def uncomputed(self) -> int:
        """Designs (or points) with a status of :data:`UNCOMPUTED`."""
        return sum(self.status_counts.get(k, 0) for k in UNCOMPUTED)

    def summary(self) -> str:
        converged = self.status_counts.get("converged", 0)
        inaccurate = self.status_counts.get("inaccurate", 0)
        others = {k: v for k, v in sorted(self.status_counts.items()) if k not in ("converged", "inaccurate") and v}
        not_converged = ", ".join(f"{k} {v}" for k, v in others.items()) or "none"
        modes = ", ".join(f"{k} {v}" for k, v in self.mode_counts.items() if v and k != "none")
        rate = self.computed / self.wall_time if self.wall_time > 0 else math.nan
        resumed = f", {self.resumed} resumed" if self.resumed else ""
        first = f"; first failure by mode: {modes}" if modes else ""
        unit = "" if self.counted == "designs" else f" (counted by {self.counted})"
        return (
            f"{self.scene}: {self.designs} designs ({self.computed} computed{resumed}); "
            f"converged {converged}{unit}{first}; inaccurate {inaccurate} (accuracy target not met); "
            f"not converged: {not_converged}; "
            f"wall time {self.wall_time:.2f} s ({rate:.1f} designs/s, {self.workers} worker(s), {self.mechanism})"
        )


def resolve_workers(workers) -> int:
    """``"auto"`` or ``-1``: every core this process may use; else an integer in [1, 256]."""
    if workers == "auto" or (isinstance(workers, (int, np.integer)) and not isinstance(workers, bool) and workers == -1):
        try:
            return max(1, min(256, len(os.sched_getaffinity(0))))
        except AttributeError:  # pragma: no cover - not Linux
            return max(1, min(256, os.cpu_count() or 1))
    if isinstance(workers, str) and workers.lstrip("-").isdigit():
        return resolve_workers(int(workers))
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not (1 <= workers <= 256):
        raise ValueError(f"workers must be 'auto', -1 (all cores) or an integer in [1, 256], got {workers!r}")
    return int(workers)


_WORKER_SCENE: Scene | None = None


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:  # the driver died (kill -9): do not linger
            os._exit(1)


def _init_worker(scene: Scene, parent: int) -> None:
    global _WORKER_SCENE
    _WORKER_SCENE = scene
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    # Load the cached kernels now (from numba's on-disk cache), not inside the first task.
    compute_isolated(scene, -1, 0, 1)


def _worker_chunk(chunk: int, start: int, stop: int):
    return chunk, compute_isolated(_WORKER_SCENE, chunk, start, stop)


def estimate_seconds(scene: Scene, workers: int, budget: float = 1.0, samples: int = 64) -> tuple[float, int]:
    """``(estimated run time in s, designs timed)`` from a short timed sample of designs spread
    over the grid (the first one is not timed: it loads the kernels)."""
    last = scene.size - 1  # in Python integers: spread over the grid without float rounding past it
    ids = np.unique(np.array([last * k // max(1, samples - 1) for k in range(samples)], dtype=np.int64))
    compute_isolated(scene, -1, int(ids[0]), int(ids[0]) + 1)
    began = time.perf_counter()
    timed = 0
    for design_id in ids[1:] if len(ids) > 1 else ids:
        compute_isolated(scene, -1, int(design_id), int(design_id) + 1)
        timed += 1
        if time.perf_counter() - began > budget:
            break
    per_design = (time.perf_counter() - began) / timed
    return per_design * scene.size / workers, timed


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 3 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def _mode_counts(tables: dict) -> dict[str, int]:
    """First-failure modes of the designs of a chunk (from the table, else the curves)."""
    if "table" in tables:
        column = tables["table"].column("mode")
    elif "curves" in tables:
        curves = tables["curves"]
        column = curves.filter(pc.equal(curves.column("point"), 0)).column("failure_mode")
    else:
        return {}
    counts = pc.value_counts(pc.cast(column, pa.string()))
    return {item["values"].as_py(): item["counts"].as_py() for item in counts}


def _is_delens_file(path: Path) -> dict | None:
    try:
        return read_metadata(path)
    except Exception:  # noqa: BLE001 - unreadable or not ours
        return None


def _existing_layout(paths: dict[str, Path], work: Path) -> str | None:
    if read_owner(work) is not None:
        return "file"
    if all(read_owner(p) is not None for p in paths.values()):
        return "dataset"
    if all(p.is_file() for p in paths.values()):
        return "file"
    return None


def execute_scene(
    scene,
    out=None,
    workers=1,
    resume: bool = False,
    progress: bool = True,
    *,
    mechanism: str = "thread",
    chunk_size: int | None = None,
    layout: str = "auto",
    scheduler: str | None = None,
    overwrite: bool = False,
    yes: bool = False,
) -> SweepReport:
    """Run a scene (see :func:`run_scene`) and report what was done."""
    began = time.perf_counter()
    scene = as_scene(scene)
    workers = resolve_workers(workers)
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other: keep the finished chunks, or delete them")
    if scheduler is not None:  # the Dask backend (delens.sweep.dask); fails here if dask is missing
        from delens.sweep import dask as dask_backend

        dask_backend.check_scheduler(scheduler)
        mechanism = "dask"
    elif mechanism not in MECHANISMS:
        raise ValueError(f"mechanism must be one of {MECHANISMS}, got {mechanism!r}")
    if layout not in ("auto", "file", "dataset"):
        raise ValueError(f"layout must be 'auto', 'file' or 'dataset', got {layout!r}")
    designs = scene.size  # a Python integer (no wrap-around), checked before anything is built or timed
    if designs > MAX_GRID:
        raise GridTooLarge(
            f"the grid has {designs} designs ({designs:.3g}): design ids are int64, at most {MAX_GRID}; "
            "split it into several scenes"
        )
    chosen_chunk_size = chunk_size is not None
    if not chosen_chunk_size:
        chunk_size = dask_backend.chunk_size(designs) if mechanism == "dask" else default_chunk_size(designs)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or not (1 <= chunk_size <= 1_000_000):
        raise ValueError(f"chunk_size must be an integer in [1, 1000000], got {chunk_size!r}")
    chunk_size = int(chunk_size)

    notes: list[str] = []
    if designs > MAX_DESIGNS:
        estimate, timed = estimate_seconds(scene, workers if mechanism != "dask" else 1)
        text = (
            f"the grid has {designs:.3g} designs (more than {MAX_DESIGNS:.0e}); estimated time "
            f"{_duration(estimate)} on {workers} worker(s) (from a timed sample of {timed} designs)"
        )
        if not yes:
            raise GridTooLarge(f"{text}; pass --yes (yes=True) to run it")
        print(f"delens sweep: {text}", file=sys.stderr, flush=True)
        notes.append(text)

    paths = output_paths(scene, out)
    work = partial_path(scene, out)
    run_id = new_run_id()
    # every path this run writes (the work directory goes with the table's), locked before the first write
    with OutputLocks(paths.values(), scene.name, run_id):
        for path in paths.values():
            _remove_temporaries(path.parent, tuple(p.name for p in paths.values()))
        existing = _existing_layout(paths, work)
        if resume and existing is not None and existing != layout:
            if layout != "auto":
                notes.append(f"layout {existing}: the layout of the run it resumes (not {layout})")
            layout = existing
        if layout == "auto":
            layout = "dataset" if designs >= DATASET_MIN_DESIGNS else "file"
        directories = {k: work / k for k in paths} if layout == "file" else dict(paths)
        if resume and not chosen_chunk_size:  # a resume keeps the chunks of the run it resumes (any backend)
            chunk_size = _resumed_chunk_size(directories, scene, designs) or chunk_size
        chunks = -(-designs // chunk_size)
        manifest = {
            "fingerprint": scene.fingerprint(),
            "code": code_fingerprint(),
            "chunk_size": chunk_size,
            "designs": designs,
            "chunks": chunks,
            "outputs": list(paths),
            "layout": layout,
            "delens_version": delens.__version__,
            "scene_name": scene.name,
            "run_id": run_id,
            "spec": scene.spec(),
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
            notes=notes,
            counted="designs" if scene.needs_failure else "profile points",
        )
        done = _complete_output(scene, paths, work, layout, manifest, overwrite)
        if done is not None and layout == "dataset":  # verify its chunks (and recompute bad ones)
            resume = True
        elif done is not None:
            report.resumed = designs
            report.status_counts = done.get("status_counts", {})
            report.mode_counts = done.get("mode_counts", {})
            report.notes.append("already complete")
            if done.get("unverified"):
                report.notes.append(f"not verified: {done['unverified']}")
            report.wall_time = time.perf_counter() - began
            return report
        _run(scene, report, paths, work, directories, manifest, layout, resume, overwrite, scheduler, progress, began)
        if done is not None and report.computed == 0:
            report.notes.append("already complete (every chunk verified)")
    report.wall_time = time.perf_counter() - began
    return report


def _complete_output(scene: Scene, paths, work: Path, layout: str, manifest: dict, overwrite: bool) -> dict | None:
    """The metadata of a complete output of the same scene and code (nothing to do), None if
    there is none; refuses to replace another complete sweep without ``overwrite``, and never
    replaces what delens did not make."""
    found = []
    for path in paths.values():
        if not path.exists() or (path.is_dir() and not any(path.iterdir())):
            continue
        if path.is_dir():
            if read_owner(path) is None:
                raise not_ours(path)
            try:
                state = json.loads((path / _MANIFEST).read_text())
            except (OSError, ValueError):
                state = {}
            if state.get("complete"):
                found.append((path, state.get("fingerprint"), state.get("code"), state))
            elif layout == "file":  # an unfinished dataset where a file is to go
                if not overwrite:
                    raise ValueError(
                        f"out: {path} holds an unfinished dataset-layout sweep; rerun with --resume to continue it "
                        "(in its layout), or --overwrite to delete it"
                    )
                remove_owned(path, strict=True)
        else:
            meta = _is_delens_file(path)
            if meta is None:
                raise ForeignFile(f"out: refusing to overwrite {path}: not a delens sweep output (no delens metadata)")
            found.append((path, meta.get("scene_fingerprint"), meta.get("code_fingerprint"), meta))
    if not found:
        return None
    same = all(f == manifest["fingerprint"] and c == manifest["code"] for _p, f, c, _m in found)
    right_layout = all(p.is_dir() == (layout == "dataset") for p, *_ in found)
    if same and len(found) == len(paths) and right_layout and not overwrite and layout == "dataset":
        return found[0][3]  # its chunks are verified by the caller
    if same and len(found) == len(paths) and right_layout and not overwrite:
        problems = {path: check_file(path) for path, *_ in found}
        if all(problem is None for problem in problems.values()):
            if work.exists():  # a kill during the final cleanup: finish it
                remove_owned(work, strict=False)
            return found[0][3]
        if not work.exists():  # no chunks to merge again: the file itself is wrong
            path, problem = next((p, q) for p, q in problems.items() if q is not None)
            if "no manifest record" in problem:  # written by a delens without records
                return dict(found[0][3], unverified=problem)
            raise ValueError(f"out: {problem}; rerun with --overwrite to recompute it")
    if overwrite:
        for path, *_ in found:
            if path.is_dir() and layout == "file":
                remove_owned(path, strict=True)
            elif path.is_file() and layout == "dataset":
                remove_file_output(path)
        return None
    if same and right_layout:  # the same sweep, unfinished (e.g. killed while merging): this run replaces them
        return None
    path, fingerprint, code, meta = next(
        (x for x in found if (x[1], x[2]) != (manifest["fingerprint"], manifest["code"])), found[0]
    )
    what = (
        "another scene"
        if fingerprint != manifest["fingerprint"]
        else ("other solver code" if code != manifest["code"] else "another layout")
    )
    changes = scene_changes(path, manifest["spec"]) if fingerprint != manifest["fingerprint"] else ""
    raise ValueError(
        f"out: {path} holds a finished sweep of {what} (scene {meta.get('scene_name', '?')}{changes}); "
        "pass --overwrite (overwrite=True) to replace it, or choose another --out"
    )


def _run(scene, report, paths, work, directories, manifest, layout, resume, overwrite, scheduler, progress, began) -> None:
    owner = owner_record(manifest["run_id"], manifest)
    if layout == "file":  # the work directory: delens's (with its marker) or made now
        if overwrite:
            remove_owned(work, strict=True)
        make_owned(work, owner)
    report.notes += _prepare(directories, manifest, resume, overwrite, owner)
    designs, chunk_size, chunks = manifest["designs"], manifest["chunk_size"], manifest["chunks"]
    finished, problems = chunk_manifest.verify(directories, manifest)
    chunk_manifest.warn_problems(problems)
    report.notes += [f"{p}; recomputed" for p in problems]
    for directory in directories.values():  # files delens did not write: never read, never deleted
        for stray in strays(directory):
            warnings.warn(f"{stray}: not a file of this sweep; ignored (never read)", StrayFileWarning, stacklevel=3)
            report.notes.append(f"{stray}: not a file of this sweep; ignored")
    counts: Counter = Counter()
    modes: Counter = Counter()
    for summary in finished.values():  # read from the verified files, not from the records
        counts.update(summary.get("status_counts", {}))
        modes.update(summary.get("mode_counts", {}))
    report.resumed = sum(r["stop"] - r["start"] for r in finished.values())
    committed = set(finished)

    def bounds(chunk: int) -> tuple[int, int, int]:
        return chunk, chunk * chunk_size, min((chunk + 1) * chunk_size, designs)

    pending = (bounds(c) for c in range(chunks) if c not in finished)

    def write(chunk: int, result) -> None:
        tables, chunk_counts, seconds = result
        _c, start, stop = bounds(chunk)
        chunk_modes = _mode_counts(tables)
        embedded = {"chunk": chunk, "start": start, "stop": stop, "status_counts": chunk_counts, "mode_counts": chunk_modes}
        extra = {b"delens_chunk": json.dumps({**embedded, "seconds": seconds}).encode()}
        outputs = {}
        for directory in directories.values():
            chunk_manifest.record_path(directory, chunk).unlink(missing_ok=True)
        try:
            for key, directory in directories.items():
                metadata = _metadata(scene, key, {"chunk": chunk, "chunk_seconds": seconds, "chunk_size": chunk_size})
                path = directory / _chunk_name(chunk)
                sha, nbytes = _atomic_write(tables[key].replace_schema_metadata({**metadata, **extra}), path)
                outputs[key] = {"file": path.name, "rows": tables[key].num_rows, "bytes": nbytes, "sha256": sha}
            record = chunk_manifest.make_record(
                manifest, chunk, start, stop, outputs, chunk_counts, {"mode_counts": chunk_modes, "seconds": seconds}
            )
            text = json.dumps(record, indent=1)
            for directory in directories.values():  # the commit: a record in every output directory
                _atomic_text(text, chunk_manifest.record_path(directory, chunk))
        except BaseException:  # not committed (disk full, Ctrl-C while writing): leave no half of it
            for directory in directories.values():
                chunk_manifest.record_path(directory, chunk).unlink(missing_ok=True)
                (directory / _chunk_name(chunk)).unlink(missing_ok=True)
            raise
        counts.update(chunk_counts)
        modes.update(chunk_modes)
        report.compute_seconds += seconds
        report.computed += stop - start
        committed.add(chunk)

    bar = _Bar(designs, report.resumed, scene.name, progress)
    where = work if layout == "file" else next(iter(paths.values()))
    try:
        if scheduler is not None:
            from delens.sweep import dask as dask_backend

            used = dask_backend.run_chunks(scene, pending, write, bar.update, scheduler)  # lazily read
            kind, value = dask_backend.parse_scheduler(scheduler)
            report.workers = max(used, value) if kind == "local" else used
        elif report.workers == 1 or report.mechanism == "prange":
            if report.mechanism == "prange":
                import numba

                numba.set_num_threads(min(report.workers, numba.config.NUMBA_NUM_THREADS))
            for chunk, start, stop in pending:
                write(chunk, compute_isolated(scene, chunk, start, stop, parallel=report.mechanism == "prange"))
                bar.update(stop - start)
        else:
            _run_pool(scene, report, pending, write, bar)
    except KeyboardInterrupt as interrupt:
        abandoned = getattr(interrupt, "abandoned", 0)
        raise SweepInterrupted(len(committed), chunks, where, abandoned) from None
    finally:
        bar.close()
    report.status_counts = dict(sorted(counts.items()))
    report.mode_counts = dict(sorted(modes.items()))
    _finish(scene, report, paths, work, directories, manifest, layout, began)


class WorkerLost(ValueError):
    """A worker process died twice while computing the same chunk (a ValueError: one line, exit 2)."""


def _run_pool(scene, report, pending, write, bar) -> None:
    """Chunks over a thread or process pool, submitted lazily (at most QUEUE_PER_WORKER per
    worker in flight); on Ctrl-C keep what finishes within INTERRUPT_GRACE s, abandon the rest.
    A process worker that dies breaks the pool (``BrokenProcessPool`` for every chunk in
    flight): a new pool is started and those chunks are retried once; a chunk in flight when a
    pool breaks a second time is a :class:`WorkerLost`, with the resume hint."""
    workers = report.workers
    pool: dict = {}

    def start_pool() -> None:
        if report.mechanism == "process":
            executor = ProcessPoolExecutor(
                workers, mp_context=get_context("spawn"), initializer=_init_worker, initargs=(scene, os.getpid())
            )
            pool["submit"] = lambda c, s, e: executor.submit(_worker_chunk, c, s, e)
        else:
            executor = ThreadPoolExecutor(workers, thread_name_prefix="delens-chunk")
            pool["submit"] = lambda c, s, e: executor.submit(lambda: (c, compute_isolated(scene, c, s, e)))
        pool["executor"] = executor

    def stop_pool() -> None:
        executor = pool["executor"]
        if report.mechanism == "process":
            for process in list((getattr(executor, "_processes", None) or {}).values()):
                process.terminate()
        executor.shutdown(wait=False, cancel_futures=True)

    start_pool()
    inflight: dict = {}
    retry: list = []
    attempts: Counter = Counter()

    def restart(broken: list) -> None:
        """A worker died: every chunk in flight is lost with the pool; retry each once on a new one."""
        broken = sorted(set(broken) | set(inflight.values()))
        inflight.clear()
        stop_pool()
        for chunk, start, stop in broken:
            attempts[chunk] += 1
            if attempts[chunk] > 1:
                raise WorkerLost(
                    f"a worker process died twice while computing chunk {chunk} (designs {start}..{stop - 1}; "
                    "killed, or out of memory?); the finished chunks are kept: rerun with --resume"
                )
        retry[:0] = broken
        start_pool()

    def top_up() -> None:
        while len(inflight) < QUEUE_PER_WORKER * workers:
            spec = retry.pop(0) if retry else next(pending, None)
            if spec is None:
                return
            try:
                inflight[pool["submit"](*spec)] = spec
            except BrokenProcessPool:  # the pool broke before this chunk got into it: not an attempt of it
                retry.insert(0, spec)
                restart([])

    def collect(done) -> None:
        broken = []
        for future in done:
            spec = inflight.pop(future)
            try:
                _chunk, result = future.result()
            except BrokenProcessPool:
                broken.append(spec)
                continue
            write(spec[0], result)
            bar.update(spec[2] - spec[1])
        if broken:
            restart(broken)

    try:
        top_up()
        while inflight:
            done, _ = wait(list(inflight), timeout=0.25, return_when=FIRST_COMPLETED)
            collect(done)
            top_up()
    except KeyboardInterrupt as interrupt:
        for future in list(inflight):
            if future.cancel():
                del inflight[future]
        try:  # keep the chunks that finish within the grace period (a second Ctrl-C: abandon at once)
            deadline = time.monotonic() + INTERRUPT_GRACE
            while inflight and time.monotonic() < deadline:
                done, _ = wait(list(inflight), timeout=max(0.0, deadline - time.monotonic()), return_when=FIRST_COMPLETED)
                collect(done)
        except (KeyboardInterrupt, WorkerLost):
            pass
        interrupt.abandoned = len(inflight)
        stop_pool()
        raise
    except BaseException:
        stop_pool()
        raise
    pool["executor"].shutdown(wait=True)


class _Bar:
    """The progress bar (tqdm): designs done; its rate and ETA start after the first chunk (the
    first one may include loading or compiling the kernels)."""

    def __init__(self, total: int, initial: int, name: str, enabled: bool):
        from tqdm.auto import tqdm

        from delens.progress import DELAY

        self.first = True
        self.bar = tqdm(
            total=total,
            initial=initial,
            unit="design",
            desc=name,
            disable=not enabled,
            dynamic_ncols=True,
            smoothing=0.1,
            delay=DELAY,  # work shorter than this shows no bar
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}, first chunk]",
        )

    def update(self, n: int) -> None:
        if self.first and not self.bar.disable:
            self.first = False
            done = self.bar.n + n
            waited = self.bar._time() - self.bar.start_t
            self.bar.bar_format = None  # tqdm's default: rate and ETA
            self.bar.reset(self.bar.total)
            self.bar.n = self.bar.last_print_n = self.bar.initial = done
            if waited >= self.bar.delay:  # long work: show the bar now (reset restarted tqdm's delay clock)
                self.bar.delay = 0.0
                self.bar.refresh()
            return
        self.first = False
        self.bar.update(n)

    def close(self) -> None:
        self.bar.close()


def _finish(scene, report, paths, work, directories, manifest, layout, began) -> None:
    report.wall_time = time.perf_counter() - began
    extra = {
        "wall_time_s": report.wall_time,
        "compute_seconds": report.compute_seconds,
        "workers": report.workers,
        "mechanism": report.mechanism,
        "chunk_size": manifest["chunk_size"],
        "chunks": manifest["chunks"],
        "designs": manifest["designs"],
        "computed_designs": report.computed,
        "resumed_designs": report.resumed,
        "status_counts": report.status_counts,
        "mode_counts": report.mode_counts,
        "layout": layout,
    }
    metadata = {key: _metadata(scene, key, extra) for key in directories}
    if layout == "file":
        _merge_all(directories, paths, manifest["chunks"], metadata, manifest)
        left = remove_owned(work, strict=False)
        if left:
            warnings.warn(
                f"{work}: left in place, it holds files delens did not write ({', '.join(map(str, left[:3]))})",
                StrayFileWarning,
                stacklevel=2,
            )
    else:
        for key, directory in directories.items():
            pq.write_metadata(
                scene_schema(scene, key, chunk=True).with_metadata(metadata[key]),
                directory / "_common_metadata",
            )
        for directory in directories.values():
            _atomic_text(json.dumps({**manifest, **extra, "complete": True}, indent=1, default=str), directory / _MANIFEST)


def run_scene(scene_path_or_dict, out=None, workers=1, resume: bool = False, progress: bool = True, **options) -> dict[str, Path]:
    """Run a scene and return ``{output: path}`` for the outputs it asks for.

    ``scene_path_or_dict``: a scene file, a scene dict (as ``tomllib`` reads one) or a Scene.
    ``out``: the table path (default ``results/<name>.parquet``). ``workers``: threads (or
    processes, ``mechanism=...``); ``"auto"`` or -1 for every core. ``resume``: keep the finished
    (and verified) chunks of a killed run. Options: ``mechanism`` ("thread" (default), "process",
    "prange"), ``chunk_size``, ``layout`` ("auto", "file", "dataset"), ``scheduler`` (a Dask
    scheduler address or "local:N", see :mod:`delens.sweep.dask`), ``overwrite`` (replace an
    existing output; without it an existing output is never deleted), ``yes`` (run a grid of
    more than :data:`MAX_DESIGNS` designs).
    """
    return execute_scene(scene_path_or_dict, out, workers, resume, progress, **options).paths
