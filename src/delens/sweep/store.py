"""Files of a sweep: atomic writes, chunk names, output paths, ownership, metadata, merge, reading.

Writes are atomic (a temp file ``.NAME.PID.tmp`` beside the target, then ``os.replace``); a
temp file left by a killed run is removed by the next run on the same output (it holds the
output's locks, :mod:`delens.sweep.lock`, so no other writer can own it).

Ownership. Every directory delens makes for a sweep (``<stem>.partial/``, its per-output chunk
directories, a dataset's directory) carries the marker file ``.delens-owner`` (JSON: the run id
that made it, the scene and its fingerprint, the chunk size, the number of designs, the layout),
there from the start: the directory is made under a temporary name, the marker written in it,
then the directory renamed into place (:func:`make_owned`). delens writes into, and deletes,
only directories with that marker (and only its own files in them, :func:`remove_owned`), and
files with its metadata; anything else at a path it needs is refused with a one-line
:class:`~delens.sweep.lock.ForeignFile` naming the path. An empty directory holds nothing to
lose: it is taken over.
"""

from __future__ import annotations

import json
import os
import re
import socket
import time
import uuid
import warnings
from dataclasses import asdict
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

import delens
from delens.sweep.lock import ForeignFile
from delens.sweep.manifest import MANIFEST_DIR, chunk_name, file_digest, is_chunk_name, is_record_name
from delens.sweep.provenance import code_fingerprint, machine
from delens.sweep.scene import Scene
from delens.sweep.schema import column_descriptions, schema

_MANIFEST = "_sweep.json"
_chunk_name = chunk_name
#: The ownership marker of a directory delens made (see the module docstring).
OWNER_FILE = ".delens-owner"
OWNER_MARKER = "sweep-directory"
#: Temp files of :func:`_atomic_write` / :func:`_atomic_text`: ``.NAME.PID.tmp``.
_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.\d+\.tmp$")
#: Files delens writes in a directory it owns (besides chunk files and their temp files).
_OWN_FILES = (OWNER_FILE, _MANIFEST, "_common_metadata")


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
        match = _TEMPORARY.match(entry.name)
        if match and entry.is_file(follow_symlinks=False) and (names is None or match["name"] in names):
            os.unlink(entry.path)
            removed += 1
    return removed


# ---------------------------------------------------------------------------------------------
# Ownership of directories (see the module docstring).


def new_run_id() -> str:
    return uuid.uuid4().hex


def owner_record(run_id: str, manifest: dict) -> dict:
    """What the marker of a directory made by run ``run_id`` holds."""
    keys = ("fingerprint", "code", "chunk_size", "designs", "chunks", "outputs", "layout", "scene_name")
    return {
        "delens": OWNER_MARKER,
        "run_id": run_id,
        "created": time.time(),
        "host": socket.gethostname(),
        "pid": os.getpid(),
        **{k: manifest[k] for k in keys if k in manifest},
    }


def read_owner(directory) -> dict | None:
    """The marker of a directory delens made, None if it has none (or is no directory)."""
    try:
        owner = json.loads((Path(directory) / OWNER_FILE).read_text())
    except (OSError, ValueError):
        return None
    return owner if isinstance(owner, dict) and owner.get("delens") == OWNER_MARKER else None


def not_ours(path) -> ForeignFile:
    return ForeignFile(
        f"out: {path} exists and was not made by delens (no {OWNER_FILE} marker in it): refusing to write "
        "into it or delete it; move it away or choose another --out"
    )


def _is_empty_directory(directory: Path) -> bool:
    return directory.is_dir() and not any(directory.iterdir())


def make_owned(directory: Path, owner: dict) -> None:
    """Make ``directory`` with its marker, atomically (made under a temporary name, marked, then
    renamed into place). A directory delens made is kept; an empty one is marked; anything
    else is refused (:class:`ForeignFile`)."""
    directory = Path(directory)
    if directory.exists() or directory.is_symlink():
        if not directory.is_dir():
            raise ForeignFile(f"out: {directory} exists and is not a directory: refusing to replace it")
        if read_owner(directory) is not None:
            return
        if not _is_empty_directory(directory):
            raise not_ours(directory)
        _atomic_text(json.dumps(owner, indent=1), directory / OWNER_FILE)
        return
    directory.parent.mkdir(parents=True, exist_ok=True)
    _remove_abandoned_directories(directory.parent, directory.name)
    temporary = directory.with_name(f".{directory.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmpdir")
    temporary.mkdir()
    try:
        (temporary / OWNER_FILE).write_text(json.dumps(owner, indent=1))
        os.rename(temporary, directory)
    except BaseException:
        (temporary / OWNER_FILE).unlink(missing_ok=True)
        temporary.rmdir()
        raise


def _remove_abandoned_directories(parent: Path, name: str) -> None:
    """Directories ``.NAME.PID.HEX.tmpdir`` of runs killed while making ``NAME`` (only a marker in them)."""
    for entry in parent.glob(f".{name}.*.tmpdir") if parent.is_dir() else ():
        if entry.is_dir() and {e.name for e in entry.iterdir()} <= {OWNER_FILE}:
            (entry / OWNER_FILE).unlink(missing_ok=True)
            entry.rmdir()


def _own_file(name: str) -> bool:
    match = _TEMPORARY.match(name)
    base = match["name"] if match else name
    return base in _OWN_FILES or is_chunk_name(base)


def _own_record(entry: os.DirEntry) -> bool:
    match = _TEMPORARY.match(entry.name)
    base = match["name"] if match else entry.name
    return entry.is_file(follow_symlinks=False) and is_record_name(base)


def _own_entries(directory: Path) -> tuple[list[Path], list[Path], list[Path]]:
    """``(files, owned subdirectories, strays)`` of a directory delens made."""
    files, subdirectories, strays = [], [], []
    for entry in os.scandir(directory):
        path = Path(entry.path)
        if entry.is_dir(follow_symlinks=False):
            if entry.name == MANIFEST_DIR:
                strays += [Path(e.path) for e in os.scandir(path) if not _own_record(e)]
                subdirectories.append(path)
            elif read_owner(path) is not None:
                subdirectories.append(path)
            elif _is_empty_directory(path):
                subdirectories.append(path)
            else:
                strays.append(path)
        elif entry.is_file(follow_symlinks=False) and _own_file(entry.name):
            files.append(path)
        else:
            strays.append(path)
    return files, subdirectories, strays


def strays(directory: Path) -> list[Path]:
    """What a directory delens made holds that delens did not write (recursively)."""
    _files, subdirectories, found = _own_entries(directory)
    for sub in subdirectories:
        found += [] if sub.name == MANIFEST_DIR else strays(sub)
    return found


def remove_owned(directory: Path, strict: bool = True) -> list[Path]:
    """Delete a directory delens made, its own files only, the marker last. Anything else in it
    (a stray) is never deleted: with ``strict`` it is refused before anything is deleted
    (:class:`ForeignFile` naming it), else it is left (with the directories that hold it) and
    returned. A directory without the marker is refused unless empty."""
    directory = Path(directory)
    if not directory.exists():
        return []
    if read_owner(directory) is None:
        if _is_empty_directory(directory):
            directory.rmdir()
            return []
        raise not_ours(directory)
    if strict:
        found = strays(directory)
        if found:
            names = ", ".join(str(p) for p in found[:3]) + (f" and {len(found) - 3} more" if len(found) > 3 else "")
            raise ForeignFile(
                f"out: {directory} holds files delens did not write ({names}): refusing to delete them; move them away"
            )
    files, subdirectories, left = _own_entries(directory)
    for sub in subdirectories:
        if sub.name == MANIFEST_DIR:
            for record in os.scandir(sub):
                if _own_record(record):
                    os.unlink(record.path)
            if _is_empty_directory(sub):
                sub.rmdir()
            else:
                left += [Path(e.path) for e in os.scandir(sub)]
        else:
            left += remove_owned(sub, strict=False)
    for path in files:
        if path.name != OWNER_FILE:
            path.unlink(missing_ok=True)
    if not left:
        (directory / OWNER_FILE).unlink(missing_ok=True)
        directory.rmdir()
    return left


def _table_path(scene: Scene, out) -> Path:
    return Path(out) if out is not None else Path("delens-results") / f"{scene.name}.parquet"


def _stem(table: Path) -> Path:
    return table.with_suffix("") if table.suffix == ".parquet" else table


def partial_path(scene: Scene, out=None) -> Path:
    """The working directory of a file-layout run: ``<stem>.partial`` beside the table path."""
    stem = _stem(_table_path(scene, out))
    return stem.with_name(stem.name + ".partial")


#: The suffix of each output's path after the table's stem.
OUTPUT_SUFFIXES = {
    "table": "",
    "curves": "_curves",
    "lens_profiles": "_lens_profiles",
    "actuator_profiles": "_actuator_profiles",
    "creep": "_creep",
}


def output_paths(scene: Scene, out=None) -> dict[str, Path]:
    """Where the scene's outputs go (see the module docstring)."""
    table = _table_path(scene, out)
    stem = _stem(table)
    paths = {
        "table": table,
        "curves": stem.with_name(stem.name + "_curves.parquet"),
        "lens_profiles": stem.with_name(stem.name + "_lens_profiles.parquet"),
        "actuator_profiles": stem.with_name(stem.name + "_actuator_profiles.parquet"),
        "creep": stem.with_name(stem.name + "_creep.parquet"),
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
        "columns": column_descriptions(output, optics=scene.optics is not None, device=scene.device is not None),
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


def _has_chunks(directory: Path) -> int:
    """How many chunk files and manifest records a directory holds."""
    records = directory / MANIFEST_DIR
    found = sum(1 for e in os.scandir(directory) if is_chunk_name(e.name))
    return found + (sum(1 for e in os.scandir(records) if is_record_name(e.name)) if records.is_dir() else 0)


#: What a resume must find unchanged in the run it resumes.
RESUME_KEYS = (("fingerprint", "scene"), ("code", "solver code"), ("chunk_size", "chunk size"), ("designs", "number of designs"))


def previous_manifest(directory: Path) -> tuple[dict | None, str]:
    """The manifest of the run that wrote a directory: ``(manifest, "_sweep.json")``, else
    rebuilt from its ownership marker ``(marker, "marker")`` where ``_sweep.json`` is missing or
    unreadable, else ``(None, "")``."""
    try:
        previous = json.loads((directory / _MANIFEST).read_text())
        if isinstance(previous, dict) and "fingerprint" in previous:
            return previous, _MANIFEST
    except (OSError, ValueError):
        pass
    owner = read_owner(directory)
    return (owner, "marker") if owner is not None else (None, "")


def previous_spec(path: Path) -> dict | None:
    """The :meth:`~delens.sweep.scene.Scene.spec` of the scene that wrote an output (a dataset
    directory's ``_sweep.json``, else the scene text in a file's metadata); None if unknown."""
    import tomllib

    from delens.sweep.scene import parse_scene

    path = Path(path)
    try:
        if path.is_dir():
            state = json.loads((path / _MANIFEST).read_text())
            if isinstance(state.get("spec"), dict):
                return state["spec"]
            path = next(
                (path / chunk_name(c) for c in range(int(state.get("chunks", 1))) if (path / chunk_name(c)).is_file()), path
            )
        meta = json.loads(pq.read_schema(path).metadata[b"delens"])
        return parse_scene(tomllib.loads(meta["scene_text"])).spec()
    except Exception:  # noqa: BLE001 - an older or unreadable output: only the fingerprints can be named
        return None


def scene_changes(path: Path, spec: dict) -> str:
    """``": [grid] volume: ... -> ..., [solver] steps: 20 -> 16"`` (what differs from the scene
    that wrote ``path``), or "" if that is unknown."""
    previous = previous_spec(path)
    if previous is None:
        return ""
    from delens.sweep.scene import spec_differences

    changes = spec_differences(previous, spec)
    return (": " + "; ".join(changes[:6]) + (f"; and {len(changes) - 6} more" if len(changes) > 6 else "")) if changes else ""


def _prepare(directories: dict[str, Path], manifest: dict, resume: bool, overwrite: bool, owner: dict) -> list[str]:
    """Make the chunk directories (each with its ownership marker, first); check (on resume)
    that they are of the same sweep; clear them only with ``overwrite``. Never deletes or writes
    into anything delens did not make. Returns notes (a ``_sweep.json`` rebuilt)."""
    notes = []
    for key, directory in directories.items():
        manifest_path = directory / _MANIFEST
        if directory.exists() and not directory.is_dir():
            raise ForeignFile(f"out: {directory} exists and is not a directory: refusing to replace it")
        if directory.is_dir() and read_owner(directory) is None and not _is_empty_directory(directory):
            raise not_ours(directory)
        if directory.is_dir() and not resume and _has_chunks(directory):
            if not overwrite:
                chunks = sum(1 for e in os.scandir(directory) if is_chunk_name(e.name))
                raise ValueError(
                    f"out: {directory} holds an unfinished or earlier sweep ({chunks} chunk file(s)); "
                    "rerun with --resume to continue it, or --overwrite to delete it and start again"
                )
            remove_owned(directory, strict=True)
        if resume and directory.is_dir():
            previous, source = previous_manifest(directory)
            for key, what in RESUME_KEYS if previous is not None else ():
                if previous.get(key) != manifest[key]:
                    changes = scene_changes(directory, manifest["spec"]) if key == "fingerprint" and "spec" in manifest else ""
                    what = (
                        f"{what} differs{changes}" if changes else f"{what} differs: {previous.get(key)!r} != {manifest[key]!r}"
                    )
                    raise ValueError(
                        f"resume: {directory} was written by a different sweep (its {what}); rerun with --overwrite to replace it"
                    )
            if source == "marker":
                notes.append(f"{manifest_path}: missing or unreadable; rebuilt from the scene (the directory is this sweep's)")
        make_owned(directory, {**owner, "output": key})
        (directory / MANIFEST_DIR).mkdir(exist_ok=True)
        _remove_temporaries(directory)
        _remove_temporaries(directory / MANIFEST_DIR)
        _atomic_text(json.dumps({**manifest, "complete": False}, indent=1), manifest_path)
    return notes


def _resumed_chunk_size(directories: dict[str, Path], scene: Scene, designs: int) -> int | None:
    """The chunk size of an unfinished run of the same scene in ``directories`` (None if there is none)."""
    directory = next(iter(directories.values()), None)
    previous = previous_manifest(directory)[0] if directory is not None and directory.is_dir() else None
    if previous and previous.get("fingerprint") == scene.fingerprint() and previous.get("designs") == designs:
        return int(previous["chunk_size"])
    return None


def _merged(directory: Path, output: str, chunks: int, metadata: dict[bytes, bytes]) -> pa.Table:
    files = [directory / chunk_name(c) for c in range(chunks)]
    names = pq.read_schema(files[0]).names
    optics, device = "rest_optics_status" in names, "voltage_kv" in names
    table = pa.concat_tables([pq.read_table(f, schema=schema(output, chunk=True, optics=optics, device=device)) for f in files])
    table = table.drop_columns(["chunk"]).replace_schema_metadata(metadata)
    return table.cast(schema(output, optics=optics, device=device).with_metadata(metadata))


#: The manifest record of a merged file ``NAME``: ``.NAME.delens-manifest`` beside it.
FILE_RECORD_SUFFIX = ".delens-manifest"
FILE_RECORD_MARKER = "merged-output"


def file_record_path(path) -> Path:
    path = Path(path)
    return path.with_name(f".{path.name}{FILE_RECORD_SUFFIX}")


def read_file_record(path) -> dict | None:
    """The manifest record of a merged file (None if there is none, or it is not delens's)."""
    try:
        record = json.loads(file_record_path(path).read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and record.get("delens") == FILE_RECORD_MARKER else None


def check_file(path) -> str | None:
    """What is wrong with a merged output file against its manifest record (None: it matches)."""
    path = Path(path)
    record = read_file_record(path)
    if record is None:
        return f"{path}: no manifest record ({file_record_path(path).name}), so it cannot be verified"
    if not path.is_file():
        return f"{path}: missing"
    digest, nbytes = file_digest(path)
    if (digest, nbytes) != (record.get("sha256"), record.get("bytes")):
        return f"{path}: its bytes differ from the SHA-256 of its manifest record (corrupt, or modified)"
    return None


def _write_file_record(path: Path, record: dict) -> None:
    target = file_record_path(path)
    if target.exists() and read_file_record(path) is None:
        raise ForeignFile(f"out: {target} exists and is not a delens manifest record: refusing to replace it; move it away")
    _atomic_text(json.dumps({"delens": FILE_RECORD_MARKER, **record}, indent=1), target)


def remove_file_output(path: Path) -> None:
    """Delete a merged output file of delens (the caller checked its metadata) and its record."""
    path.unlink(missing_ok=True)
    if read_file_record(path) is not None:
        file_record_path(path).unlink(missing_ok=True)


def _merge_all(
    directories: dict[str, Path], paths: dict[str, Path], chunks: int, metadata: dict[str, dict], manifest: dict
) -> None:
    """Merge every output's chunks into its file: all temp files first, then each file's
    manifest record (SHA-256, bytes, rows, fingerprints), then the renames (a kill in between
    leaves records that do not match the files: the output is not complete, and the work
    directory is still there to merge again)."""
    temporaries = {}
    try:
        for key, directory in directories.items():
            paths[key].parent.mkdir(parents=True, exist_ok=True)
            temporaries[key] = _temporary(paths[key])
            table = _merged(directory, key, chunks, metadata[key])
            pq.write_table(table, temporaries[key])
            digest, nbytes = file_digest(temporaries[key])
            record = {
                "file": paths[key].name,
                "output": key,
                "sha256": digest,
                "bytes": nbytes,
                "rows": table.num_rows,
                "designs": manifest["designs"],
                "scene_fingerprint": manifest["fingerprint"],
                "code_fingerprint": manifest["code"],
                "run_id": manifest.get("run_id"),
            }
            _write_file_record(paths[key], record)
        for key, temporary in temporaries.items():
            os.replace(temporary, paths[key])
    except BaseException:
        for temporary in temporaries.values():
            temporary.unlink(missing_ok=True)
        raise


def _dataset_expected(directory: Path) -> dict | None:
    previous, _source = previous_manifest(directory)
    keys = ("fingerprint", "code", "chunk_size", "designs", "chunks")
    return previous if previous is not None and all(k in previous for k in keys) else None


def _read_tables(files: list[Path]):
    import pandas as pd

    if not files:
        return pd.DataFrame()
    return pa.concat_tables([pq.read_table(f) for f in files]).to_pandas()


def _verification_error(path: Path, problems: list[str]) -> ValueError:
    more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
    return ValueError(f"verify: {path} failed verification: {problems[0]}{more}")


def output_key(directory: Path) -> str:
    """Which output a chunk directory holds: its marker says, else its name does."""
    owner = read_owner(directory) or {}
    if owner.get("output") in OUTPUT_SUFFIXES:
        return owner["output"]
    name = directory.name.removesuffix(".parquet")
    if name in OUTPUT_SUFFIXES:  # <stem>.partial/<output>/
        return name
    return next((k for k, suffix in OUTPUT_SUFFIXES.items() if suffix and name.endswith(suffix)), "table")


def read_output(path, *, allow_partial: bool = False, verify: bool = False):
    """A sweep output as a pandas DataFrame (file or dataset directory), rows by design_id.

    A dataset is read from exactly the chunk files its manifest lists (``chunk-NNNNN.parquet``
    for every chunk of ``_sweep.json``): anything else in the directory is never read. A dataset
    whose sweep has not finished (killed, or still running), or a file-layout output of which
    only the ``<stem>.partial`` directory exists, is refused with a ValueError; with
    ``allow_partial=True`` its committed chunks (those with a manifest record) are read, with a
    :class:`PartialOutputWarning`. ``verify=True`` first checks every file against its manifest
    record (SHA-256; for chunks also the chunk index and design ids in the file) and raises a
    ValueError naming the first that fails; it writes nothing (read-only media are fine).
    """
    from delens.sweep import manifest as chunk_manifest

    path = Path(path)
    source = path
    partial_reason = None
    expected = None
    if path.is_dir():
        expected = _dataset_expected(path)
        try:
            complete = bool(json.loads((path / _MANIFEST).read_text()).get("complete"))
        except (OSError, ValueError, AttributeError):
            complete = False
        if expected is None:
            raise ValueError(f"{path} is not a delens sweep output (no readable {_MANIFEST} or {OWNER_FILE})")
        if not complete:
            partial_reason = f"{path} is the output of an unfinished sweep"
    elif not path.exists():
        stem = _stem(path)
        for output, suffix in (
            ("table", ""),
            ("curves", "_curves"),
            ("lens_profiles", "_lens_profiles"),
            ("actuator_profiles", "_actuator_profiles"),
            ("creep", "_creep"),
        ):
            if stem.name.endswith(suffix) and (suffix or output == "table"):
                work = stem.with_name(stem.name[: len(stem.name) - len(suffix)] + ".partial") / output
                if work.is_dir():
                    source = work
                    expected = _dataset_expected(work)
                    partial_reason = f"{path} does not exist yet: its sweep is unfinished ({work} holds its finished chunks)"
                    break
    if partial_reason is not None and not allow_partial:
        raise ValueError(f"{partial_reason}; rerun the sweep with --resume, or read_output(..., allow_partial=True)")
    if partial_reason is not None:
        warnings.warn(f"{partial_reason}: reading the finished chunks only", PartialOutputWarning, stacklevel=2)
    if source.is_dir():
        directory = source
        if verify:
            key = output_key(directory)
            committed_only = partial_reason is not None
            finished, problems = chunk_manifest.verify({key: directory}, expected, remove=False, committed_only=committed_only)
            if problems:
                raise _verification_error(directory, problems)
            chunks = sorted(finished)
        elif partial_reason is None:
            chunks = list(range(expected["chunks"]))
        else:
            chunks = sorted(c for c in range(expected["chunks"]) if chunk_manifest.record_path(directory, c).exists())
        if partial_reason is None and len(chunks) != expected["chunks"]:
            raise ValueError(
                f"verify: {directory}: {expected['chunks'] - len(chunks)} of its {expected['chunks']} chunks are missing"
            )
        files = [directory / chunk_name(c) for c in chunks]
        missing = [f for f in files if not f.is_file()]
        if missing:
            raise ValueError(f"{missing[0]}: missing (the manifest lists it); rerun the sweep with --resume to recompute it")
        frame = _read_tables(files)
    else:
        if verify:
            problem = check_file(path)
            if problem is not None:
                raise _verification_error(path, [problem])
        frame = _read_tables([path])
    frame = frame.drop(columns=["chunk"], errors="ignore")
    if len(frame) and not frame.design_id.is_monotonic_increasing:
        frame = frame.sort_values("design_id", kind="stable")
    return frame.reset_index(drop=True)


def check_output(path) -> tuple[str, list[str]]:
    """Verify a sweep output without writing anything (``delens sweep --check OUT``):
    ``(summary line, problems)``. A dataset: every chunk of its manifest against its record and
    its place (:func:`delens.sweep.manifest.verify` with ``remove=False``), and nothing but
    delens's files in it; a merged file: its SHA-256 against its manifest record."""
    from delens.sweep import manifest as chunk_manifest

    path = Path(path)
    if path.is_dir():
        expected = _dataset_expected(path)
        if expected is None:
            return f"{path}: not a delens sweep output", [f"{path}: no readable {_MANIFEST} or {OWNER_FILE}"]
        try:
            complete = bool(json.loads((path / _MANIFEST).read_text()).get("complete"))
        except (OSError, ValueError, AttributeError):
            complete = False
        finished, problems = chunk_manifest.verify({output_key(path): path}, expected, remove=False)
        missing = [c for c in range(expected["chunks"]) if c not in finished]
        if complete and missing and len(problems) < len(missing):
            problems.append(f"{path}: {len(missing)} of its {expected['chunks']} chunks are missing or failed")
        problems += [f"{p}: not a file of this sweep (never read)" for p in strays(path)] if read_owner(path) else []
        counts: dict[str, int] = {}
        for summary in finished.values():
            for k, v in summary.get("status_counts", {}).items():
                counts[k] = counts.get(k, 0) + v
        designs = sum(s["stop"] - s["start"] for s in finished.values())
        state = "complete" if complete else "unfinished"
        text = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        return (
            f"{path}: {state} dataset, {len(finished)} of {expected['chunks']} chunks verified ({designs} designs: {text})",
            problems,
        )
    if not path.exists():
        return f"{path}: does not exist", [f"{path}: missing"]
    problem = check_file(path)
    try:
        meta = read_metadata(path)
    except Exception:  # noqa: BLE001 - not a Parquet file of delens
        return f"{path}: not a delens sweep output", [f"{path}: no delens metadata"]
    counts = meta.get("status_counts", {})
    text = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    verdict = "verified" if problem is None else "NOT verified"
    return f"{path}: merged file, {verdict} ({meta.get('designs', '?')} designs: {text})", [problem] if problem else []
