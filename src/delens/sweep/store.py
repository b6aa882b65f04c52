"""Files of a sweep: atomic writes, chunk names, output paths, metadata, merge, reading."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

import delens
from delens.sweep.provenance import code_fingerprint, machine
from delens.sweep.scene import Scene
from delens.sweep.schema import column_descriptions, schema

_MANIFEST = "_sweep.json"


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


def _table_path(scene: Scene, out) -> Path:
    return Path(out) if out is not None else Path("delens-results") / f"{scene.name}.parquet"


def _stem(table: Path) -> Path:
    return table.with_suffix("") if table.suffix == ".parquet" else table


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
            for key, what in (
                ("fingerprint", "scene"),
                ("code", "solver code"),
                ("chunk_size", "chunk size"),
                ("designs", "number of designs"),
            ):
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


def read_output(path):
    """A sweep output as a pandas DataFrame (file or dataset directory), rows by design_id."""
    import pandas as pd

    frame = pd.read_parquet(path)
    return frame.drop(columns=["chunk"], errors="ignore").reset_index(drop=True)
