"""Sweeps: a scene's grid, in chunks, over workers, into Parquet (resumable).

Layer rule: may import :mod:`delens._core`, the API (:mod:`delens.design`, :mod:`delens.solver`)
and :mod:`delens.scenes`; never :mod:`delens.studies` or :mod:`delens.cli`. Within the layer:
``scene`` and ``schema`` <- ``chunk`` <- ``isolate``; ``manifest``, ``lock`` <- ``store`` <- ``driver``; ``dask`` uses ``chunk`` and
``provenance``, and only ``driver`` imports ``dask`` (lazily).
"""

from delens.sweep.chunk import compute_chunk, default_chunk_size
from delens.sweep.driver import (
    DATASET_MIN_DESIGNS,
    MAX_DESIGNS,
    MECHANISMS,
    GridTooLarge,
    SweepInterrupted,
    SweepReport,
    execute_scene,
    run_scene,
)
from delens.sweep.isolate import compute_isolated
from delens.sweep.lock import OutputLocked
from delens.sweep.provenance import code_fingerprint
from delens.sweep.scene import OUTPUTS
from delens.sweep.schema import schema
from delens.sweep.store import PartialOutputWarning, output_paths, read_metadata, read_output

__all__ = [
    "DATASET_MIN_DESIGNS",
    "MAX_DESIGNS",
    "GridTooLarge",
    "OutputLocked",
    "PartialOutputWarning",
    "SweepInterrupted",
    "compute_isolated",
    "MECHANISMS",
    "OUTPUTS",
    "SweepReport",
    "code_fingerprint",
    "compute_chunk",
    "default_chunk_size",
    "execute_scene",
    "output_paths",
    "read_metadata",
    "read_output",
    "run_scene",
    "schema",
]
