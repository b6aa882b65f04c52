"""Overhead of the Dask backend against the local drivers (2 workers each) on one 3200-design grid.

Run on demand on an idle machine: ``python benchmarks/dask_overhead.py`` (prints one JSON line per run).
"""

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import distributed

from delens.sweep import dask as dask_backend
from delens.sweep import execute_scene, read_output

GRID = {
    "scene": {"name": "bench"},
    "grid": {
        "prestretch": {"linspace": [1.5, 6.0, 20]},
        "volume": {"geomspace": [0.02, 0.5, 20]},
        "size": {"linspace": [1.5, 6.0, 8]},
    },
    "outputs": {"table": True},
}


def load():
    return os.getloadavg()[0]


def run(label, **kw):
    with tempfile.TemporaryDirectory() as d:
        l0 = load()
        t = time.perf_counter()
        r = execute_scene(GRID, Path(d) / "b.parquet", progress=False, **kw)
        wall = time.perf_counter() - t
        rows = len(read_output(r.paths["table"]))
    rec = dict(
        label=label,
        wall=round(wall, 3),
        compute=round(r.compute_seconds, 3),
        chunk=r.chunk_size,
        designs=r.designs,
        rows=rows,
        workers=r.workers,
        load_before=round(l0, 2),
        load_after=round(load(), 2),
    )
    print(json.dumps(rec), flush=True)
    return rec


if __name__ == "__main__":
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    with (
        distributed.LocalCluster(**dask_backend.local_cluster_options(2)) as cluster,
        distributed.Client(cluster, set_as_default=False) as client,
    ):
        addr = cluster.scheduler_address
        run("warm-cluster-first-touch", scheduler=addr)  # loads the cache in those workers (via the plugin)
        for i in range(repeats):
            t = time.perf_counter()
            futures = [client.submit(abs, -k, pure=False) for k in range(1000)]
            for f in distributed.as_completed(futures, loop=client.loop):
                f.result()
            print(
                json.dumps(dict(label="1000 no-op tasks", wall=round(time.perf_counter() - t, 3), load=round(load(), 2))),
                flush=True,
            )
            del futures
            if i == 0:
                run("serial", workers=1)
            run("process-2", workers=2, mechanism="process")
            run("dask-local:2 (incl. cluster start)", scheduler="local:2")
            run("dask-running-cluster-2", scheduler=addr)
            # per-task overhead: the same 3200 designs in 1-design chunks vs 100-design chunks, warm cluster
            run("dask-running-cluster-2 chunk=4", scheduler=addr, chunk_size=4)
            run("process-2 chunk=4", workers=2, mechanism="process", chunk_size=4)
