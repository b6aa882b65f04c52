"""Throughput of the sweep driver: designs per second of the grid scene on 1 and 2 workers.

Run on demand (not collected by the test suite), on an otherwise idle machine::

    pytest benchmarks/bench_sweep.py --benchmark-enable -s

Each case runs ``sweeps/grid.toml`` once (16000 designs: about a minute on one core) and
prints designs/s, the wall time, the summed per-chunk compute time and the load average
before and after (other processes on the machine make the numbers meaningless: check it).
``DELENS_BENCH_STRIDE=k`` keeps every k-th prestretch and volume of the grid, for a quicker
run. The parallel efficiency of a 2-worker case is ``rate(2) / (2 rate(1))``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from delens.scene import load_scene, parse_scene
from delens.sweep import execute_scene

GRID = Path(__file__).resolve().parents[1] / "sweeps" / "grid.toml"
RATES: dict[str, float] = {}


def grid_scene():
    scene = load_scene(GRID)
    stride = int(os.environ.get("DELENS_BENCH_STRIDE", "1"))
    if stride == 1:
        return scene
    data = {
        "scene": {"name": f"grid_stride{stride}"},
        "grid": {a: scene.axes[a][::stride if a in ("prestretch", "volume") else 1].tolist() for a in ("prestretch", "volume", "size")},
        "outputs": {"table": True},
    }
    return parse_scene(data)


@pytest.fixture(scope="module")
def scene():
    scene = grid_scene()
    # compile / load every kernel once, outside the timings
    tiny = {"scene": {"name": "warm"}, "grid": {"prestretch": [4.0], "volume": [0.16], "size": [2.76]}, "outputs": {"table": True}}
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        execute_scene(tiny, Path(scratch) / "warm.parquet", progress=False)
        execute_scene(tiny, Path(scratch) / "warm2.parquet", progress=False, workers=2, mechanism="prange")
    return scene


@pytest.mark.parametrize("workers, mechanism", [(1, "process"), (2, "process"), (2, "thread"), (2, "prange")])
def test_grid_throughput(benchmark, scene, tmp_path, workers, mechanism):
    load_before = os.getloadavg()
    reports = []

    def run():
        reports.append(execute_scene(scene, tmp_path / f"grid_{workers}_{mechanism}.parquet", workers=workers,
                                     mechanism=mechanism, progress=False, layout="dataset"))

    began = time.perf_counter()
    benchmark.pedantic(run, rounds=1, iterations=1)
    wall = time.perf_counter() - began
    report = reports[-1]
    rate = report.designs / wall
    key = f"{workers}/{mechanism if workers > 1 else 'serial'}"
    RATES[key] = rate
    efficiency = rate / (workers * RATES["1/serial"]) if "1/serial" in RATES else float("nan")
    benchmark.extra_info.update(designs=report.designs, designs_per_second=rate, wall_time_s=wall,
                                compute_seconds=report.compute_seconds, load_before=load_before,
                                load_after=os.getloadavg(), efficiency=efficiency, status_counts=report.status_counts)
    print(f"\n{scene.name} {key}: {report.designs} designs in {wall:.1f} s = {rate:.0f} designs/s "
          f"({1e3 * workers / rate:.2f} ms/design/core; chunk compute {report.compute_seconds:.1f} s); "
          f"parallel efficiency {efficiency:.2f}; load {load_before[0]:.2f} -> {os.getloadavg()[0]:.2f}; "
          f"statuses {report.status_counts}")
