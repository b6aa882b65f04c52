"""Sweeps: a scene's grid, in chunks, over workers, into Parquet (resumable).

Layer rule: may import :mod:`delens._core`, the API (:mod:`delens.design`, :mod:`delens.solver`)
and :mod:`delens.scenes`; never :mod:`delens.studies` or :mod:`delens.cli`. Within the layer:
``scene`` and ``schema`` <- ``chunk`` <- ``store`` <- ``driver``; ``dask`` uses ``chunk`` and
``provenance``, and only ``driver`` imports ``dask`` (lazily).
"""

from delens.sweep.chunk import compute_chunk, default_chunk_size
from delens.sweep.driver import DATASET_MIN_DESIGNS, MECHANISMS, SweepReport, execute_scene, run_scene
from delens.sweep.provenance import code_fingerprint
from delens.sweep.scene import OUTPUTS
from delens.sweep.schema import schema
from delens.sweep.store import output_paths, read_metadata, read_output

__all__ = [
    "DATASET_MIN_DESIGNS",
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
