"""Files of a sweep: atomic writes, chunk names, output paths, metadata, merge, reading.

Writes are atomic (a temp file ``.NAME.PID.tmp`` beside the target, then ``os.replace``); a
temp file left by a killed run is removed by the next run on the same output (it holds the
output's lock, :mod:`delens.sweep.lock`, so no other writer can own it).
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
from dataclasses import asdict
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

import delens
from delens.sweep.manifest import MANIFEST_DIR, chunk_index, chunk_name, file_digest
from delens.sweep.provenance import code_fingerprint, machine
from delens.sweep.scene import Scene
from delens.sweep.schema import column_descriptions, schema

_MANIFEST = "_sweep.json"
_chunk_name = chunk_name


class PartialOutputWarning(UserWarning):
    """A sweep output read before its sweep finished."""


def _temporary(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _atomic_write(table: pa.Table, path: Path) -> tuple[str, int]:
    """Write a Parquet file atomically; returns ``(sha256, bytes)`` of what was written."""
    temporary = _temporary(path)
    try:
        pq.write_table(table, temporary)
        digest = file_digest(temporary)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return digest


def _atomic_text(text: str, path: Path) -> None:
    temporary = _temporary(path)
    try:
        temporary.write_text(text)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def _remove_temporaries(directory: Path, names: tuple[str, ...] | None = None) -> int:
    """Remove the temp files ``.*.tmp`` of killed runs in ``directory`` (only those of ``names``
    if given); returns how many."""
    if not directory.is_dir():
        return 0
    removed = 0
    for entry in os.scandir(directory):
        if entry.name.startswith(".") and entry.name.endswith(".tmp") and entry.is_file():
            if names is None or any(entry.name.startswith(f".{n}.") for n in names):
                os.unlink(entry.path)
                removed += 1
    return removed


def _table_path(scene: Scene, out) -> Path:
    return Path(out) if out is not None else Path("delens-results") / f"{scene.name}.parquet"


def _stem(table: Path) -> Path:
    return table.with_suffix("") if table.suffix == ".parquet" else table


def lock_path(scene: Scene, out=None) -> Path:
    """The lock file of a scene's outputs: ``<stem>.lock`` beside the table path."""
    stem = _stem(_table_path(scene, out))
    return stem.with_name(stem.name + ".lock")


def partial_path(scene: Scene, out=None) -> Path:
    """The working directory of a file-layout run: ``<stem>.partial`` beside the table path."""
    stem = _stem(_table_path(scene, out))
    return stem.with_name(stem.name + ".partial")


def output_paths(scene: Scene, out=None) -> dict[str, Path]:
    """Where the scene's outputs go (see the module docstring)."""
    table = _table_path(scene, out)
    stem = _stem(table)
    paths = {
        "table": table,
        "curves": stem.with_name(stem.name + "_curves.parquet"),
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
        "columns": column_descriptions(output, optics=scene.optics is not None),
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


def _is_sweep_directory(directory: Path) -> bool:
    return directory.is_dir() and ((directory / _MANIFEST).exists() or not any(directory.iterdir()))


def _prepare(directories: dict[str, Path], manifest: dict, resume: bool, overwrite: bool) -> None:
    """Make the chunk directories; check (on resume) that they are of the same sweep; clear them
    only with ``overwrite``. Never deletes anything that is not a delens sweep output."""
    for directory in directories.values():
        manifest_path = directory / _MANIFEST
        if directory.exists() and not directory.is_dir():
            raise ValueError(f"out: {directory} exists and is not a directory")
        if directory.exists() and not _is_sweep_directory(directory):
            raise ValueError(f"out: refusing to overwrite {directory}: not a delens sweep output")
        if directory.exists() and not resume and any(directory.iterdir()):
            if not overwrite:
                chunks = sum(1 for e in os.scandir(directory) if chunk_index(e.name) is not None)
                raise ValueError(
                    f"out: {directory} holds an unfinished or earlier sweep ({chunks} chunk file(s)); "
                    "rerun with --resume to continue it, or --overwrite to delete it and start again"
                )
            shutil.rmtree(directory)
        if resume and manifest_path.exists():
            try:
                previous = json.loads(manifest_path.read_text())
            except ValueError:
                previous = {}
            for key, what in (
                ("fingerprint", "scene"),
                ("code", "solver code"),
                ("chunk_size", "chunk size"),
                ("designs", "number of designs"),
            ):
                if previous.get(key) != manifest[key]:
                    raise ValueError(
                        f"resume: {directory} was written by a different sweep (its {what} differs: "
                        f"{previous.get(key)!r} != {manifest[key]!r}); rerun with --overwrite to replace it"
                    )
        directory.mkdir(parents=True, exist_ok=True)
        (directory / MANIFEST_DIR).mkdir(exist_ok=True)
        _remove_temporaries(directory)
        _remove_temporaries(directory / MANIFEST_DIR)
        _atomic_text(json.dumps({**manifest, "complete": False}, indent=1), manifest_path)


def _previous_manifest(directories: dict[str, Path]) -> dict | None:
    try:
        return json.loads((next(iter(directories.values())) / _MANIFEST).read_text())
    except (OSError, ValueError, StopIteration):
        return None


def _resumed_chunk_size(directories: dict[str, Path], scene: Scene, designs: int) -> int | None:
    """The chunk size of an unfinished run of the same scene in ``directories`` (None if there is none)."""
    previous = _previous_manifest(directories)
    if previous and previous.get("fingerprint") == scene.fingerprint() and previous.get("designs") == designs:
        return int(previous["chunk_size"])
    return None


def _merged(directory: Path, output: str, chunks: int, metadata: dict[bytes, bytes]) -> pa.Table:
    files = [directory / chunk_name(c) for c in range(chunks)]
    optics = "rest_optics_status" in pq.read_schema(files[0]).names
    table = pa.concat_tables([pq.read_table(f, schema=schema(output, chunk=True, optics=optics)) for f in files])
    table = table.drop_columns(["chunk"]).replace_schema_metadata(metadata)
    return table.cast(schema(output, optics=optics).with_metadata(metadata))


def _merge_all(directories: dict[str, Path], paths: dict[str, Path], chunks: int, metadata: dict[str, dict]) -> None:
    """Merge every output's chunks into its file: all temp files first, then the renames."""
    temporaries = {}
    try:
        for key, directory in directories.items():
            paths[key].parent.mkdir(parents=True, exist_ok=True)
            temporaries[key] = _temporary(paths[key])
            pq.write_table(_merged(directory, key, chunks, metadata[key]), temporaries[key])
        for key, temporary in temporaries.items():
            os.replace(temporary, paths[key])
    except BaseException:
        for temporary in temporaries.values():
            temporary.unlink(missing_ok=True)
        raise


def read_output(path, *, allow_partial: bool = False):
    """A sweep output as a pandas DataFrame (file or dataset directory), rows by design_id.

    A dataset whose sweep has not finished (killed, or still running), or a file-layout output
    of which only the ``<stem>.partial`` directory exists, is refused with a ValueError; with
    ``allow_partial=True`` its finished chunks are read, with a :class:`PartialOutputWarning`.
    """
    import pandas as pd

    path = Path(path)
    source = path
    partial_reason = None
    if path.is_dir():
        try:
            state = json.loads((path / _MANIFEST).read_text())
        except (OSError, ValueError):
            state = {}
        if state and not state.get("complete"):
            partial_reason = f"{path} is the output of an unfinished sweep"
    elif not path.exists():
        stem = _stem(path)
        for output, suffix in (
            ("table", ""),
            ("curves", "_curves"),
            ("lens_profiles", "_lens_profiles"),
            ("actuator_profiles", "_actuator_profiles"),
        ):
            if stem.name.endswith(suffix) and (suffix or output == "table"):
                work = stem.with_name(stem.name[: len(stem.name) - len(suffix)] + ".partial") / output
                if work.is_dir():
                    source = work
                    partial_reason = f"{path} does not exist yet: its sweep is unfinished ({work} holds its finished chunks)"
                    break
    if partial_reason is not None:
        if not allow_partial:
            raise ValueError(f"{partial_reason}; rerun the sweep with --resume, or read_output(..., allow_partial=True)")
        warnings.warn(f"{partial_reason}: reading the finished chunks only", PartialOutputWarning, stacklevel=2)
        files = sorted(
            (e.path for e in os.scandir(source) if chunk_index(e.name) is not None), key=lambda p: chunk_index(Path(p).name)
        )
        if not files:
            return pd.DataFrame()
        frame = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
    else:
        frame = pd.read_parquet(source)
    frame = frame.drop(columns=["chunk"], errors="ignore")
    if len(frame) and not frame.design_id.is_monotonic_increasing:
        frame = frame.sort_values("design_id", kind="stable")
    return frame.reset_index(drop=True)
