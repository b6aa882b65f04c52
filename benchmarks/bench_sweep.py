"""Throughput of the sweep driver: designs per second of the grid scene on 1 and 2 workers.

Run on demand (not collected by the test suite), on an otherwise idle machine::

    pytest benchmarks/bench_sweep.py -s      (benchmarks/pytest.ini turns pytest-benchmark on)

Each case runs the grid scene once (16000 designs: about a minute on one core) and
prints designs/s, the wall time, the summed per-chunk compute time, the load average and the
CPU time other processes used meanwhile (from /proc/stat: if it is not ~0, the machine was
not idle and the numbers, the parallel efficiency above all, are not meaningful).
``DELENS_BENCH_STRIDE=k`` keeps every k-th prestretch and volume of the grid, for a quicker
run. The parallel efficiency of a 2-worker case is ``rate(2) / (2 rate(1))``.
"""

from __future__ import annotations

import os
import resource
import time
from pathlib import Path

import pytest

from delens.scenes import scene_path
from delens.sweep import execute_scene
from delens.sweep.scene import load_scene, parse_scene


def busy_cpu_seconds() -> float:
    """CPU seconds the whole machine has spent busy since boot (Linux /proc/stat; NaN elsewhere)."""
    try:
        fields = [float(v) for v in open("/proc/stat").readline().split()[1:]]
    except OSError:
        return float("nan")
    idle = fields[3] + fields[4]  # idle + iowait
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def own_cpu_seconds() -> float:
    """CPU seconds of this process and its reaped children (the pool's workers)."""
    return sum(
        getattr(resource.getrusage(who), f)
        for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
        for f in ("ru_utime", "ru_stime")
    )


GRID = Path(scene_path("tables")).parent / "grid.toml"
RATES: dict[str, float] = {}


def grid_scene():
    scene = load_scene(GRID)
    stride = int(os.environ.get("DELENS_BENCH_STRIDE", "1"))
    if stride == 1:
        return scene
    data = {
        "scene": {"name": f"grid_stride{stride}"},
        "grid": {
            a: scene.axes[a][:: stride if a in ("prestretch", "volume") else 1].tolist() for a in ("prestretch", "volume", "size")
        },
        "outputs": {"table": True},
    }
    return parse_scene(data)


@pytest.fixture(scope="module")
def scene():
    scene = grid_scene()
    # compile / load every kernel once, outside the timings
    tiny = {
        "scene": {"name": "warm"},
        "grid": {"prestretch": [4.0], "volume": [0.16], "size": [2.76]},
        "outputs": {"table": True},
    }
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        execute_scene(tiny, Path(scratch) / "warm.parquet", progress=False)
        execute_scene(tiny, Path(scratch) / "warm2.parquet", progress=False, workers=2, mechanism="prange")
    return scene


@pytest.mark.parametrize("workers, mechanism", [(1, "process"), (2, "process"), (2, "thread"), (2, "prange")])
def bench_grid_throughput(benchmark, scene, tmp_path, workers, mechanism):
    load_before = os.getloadavg()
    busy_before, own_before = busy_cpu_seconds(), own_cpu_seconds()
    reports = []

    def run():
        reports.append(
            execute_scene(
                scene,
                tmp_path / f"grid_{workers}_{mechanism}.parquet",
                workers=workers,
                mechanism=mechanism,
                progress=False,
                layout="dataset",
            )
        )

    began = time.perf_counter()
    benchmark.pedantic(run, rounds=1, iterations=1)
    wall = time.perf_counter() - began
    # CPU time other processes took from the machine during the run: a fair measurement needs ~0
    foreign = (busy_cpu_seconds() - busy_before) - (own_cpu_seconds() - own_before)
    report = reports[-1]
    rate = report.designs / wall
    key = f"{workers}/{mechanism if workers > 1 else 'serial'}"
    RATES[key] = rate
    efficiency = rate / (workers * RATES["1/serial"]) if "1/serial" in RATES else float("nan")
    benchmark.extra_info.update(
        designs=report.designs,
        designs_per_second=rate,
        wall_time_s=wall,
        compute_seconds=report.compute_seconds,
        load_before=load_before,
        load_after=os.getloadavg(),
        efficiency=efficiency,
        status_counts=report.status_counts,
        foreign_cpu_seconds=foreign,
    )
    print(
        f"\n{scene.name} {key}: {report.designs} designs in {wall:.1f} s = {rate:.0f} designs/s "
        f"({1e3 * workers / rate:.2f} ms/design/core; chunk compute {report.compute_seconds:.1f} s); "
        f"parallel efficiency {efficiency:.2f}; load {load_before[0]:.2f} -> {os.getloadavg()[0]:.2f}, "
        f"CPU used by other processes meanwhile {foreign:.1f} s ({foreign / wall:.0%} of a core); "
        f"statuses {report.status_counts}"
    )
