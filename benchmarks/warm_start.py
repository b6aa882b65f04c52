"""Warm starts against cold solves, in one run (issue 11, item 5; blocks on the grid: issue 25).

    python benchmarks/warm_start.py [--workers 2] [--blocks 64,16,256]

The grid scene (``delens sweep grid``, 16 000 designs) at its settings (the accuracy target
``rtol = 1e-6`` included) through the sweep's chunk computation (:func:`delens.explore.compute_scene`,
``--workers`` threads, default chunks), once with ``warm_block = 0`` (every design cold) and
once per ``--blocks`` value; the 15 table cells, and ``--census`` random designs of the
census's wide domain (the worst case: no near neighbours), as one batch each the same ways. Printed for
each: median and mean lens shots, actuator shots and Newton iterations per design, designs/s
with the load average beside it; and the agreement of every warm run with the cold one (same
status and mode; worst relative difference of phi_fail, rho0/a, rho_min/a; issue 11 asks
1e-9). Counts do not drift with the machine's load; rates do (the runs alternate cold, warm,
so a load change shows in the ``--repeat`` spread).
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np

from delens._core.codes import Mode
from delens._core.records import DESIGN_DTYPE, nan_records
from delens.explore import compute_scene
from delens.refine import failure_batch_to_target
from delens.scenes import scene_path
from delens.solver import design_parameters
from delens.studies.census import design_of, draw_designs
from delens.studies.tables import table_designs
from delens.sweep.provenance import machine_line
from delens.sweep.scene import load_scene
from delens.sweep.schema import _status_names

COUNTS = ("lens_shots", "actuator_shots", "newton_iterations")
QUANTITIES = (("phi_fail", "voltage"), ("rho0/a", "rho0_over_a"), ("rho_min/a", "rho_min_over_a"))


def grid_run(scene, block: int, workers: int) -> tuple[dict, float, float]:
    """The grid's table columns at ``warm_block = block``, wall seconds, load average after."""
    warm_scene = replace(scene, settings=replace(scene.settings, warm_block=block))
    began = time.perf_counter()
    table = compute_scene(warm_scene, workers=workers)["table"]
    seconds = time.perf_counter() - began
    columns = {name: table[name].to_numpy(zero_copy_only=False) for name in table.column_names}
    columns["status"] = np.asarray(table["status"].to_pylist())
    columns["mode"] = np.asarray(table["mode"].to_pylist())
    return columns, seconds, os.getloadavg()[0]


def table_run(settings, block: int, cells=None) -> tuple[dict, float, float]:
    """The 15 table cells (or ``cells``) as one batch (one thread) at ``warm_block = block``."""
    cells = table_designs() if cells is None else cells
    designs = nan_records(len(cells), DESIGN_DTYPE)
    for i, design in enumerate(cells):
        designs[i] = design_parameters(design)
    valid = np.ones(len(cells), dtype=np.bool_)
    began = time.perf_counter()
    blocks = np.arange(len(cells)) // max(1, block)  # consecutive blocks (a batch without a grid)
    out, _factor, _estimate, _accurate = failure_batch_to_target(
        designs, valid, 0, False, replace(settings, warm_block=block), blocks=blocks
    )
    seconds = time.perf_counter() - began
    prestretch = np.array([d.prestretch for d in cells])
    columns = {name: np.array(out[name]) for name in COUNTS}
    columns.update(
        status=np.array(_status_names(out["status"])),
        mode=np.array([Mode.text_of(m) for m in out["mode"]]),
        voltage=np.array(out["voltage"]),
        rho0_over_a=out["rest_rho"] / prestretch,
        rho_min_over_a=out["rho"] / prestretch,
    )
    return columns, seconds, os.getloadavg()[0]


def work_line(label: str, columns: dict, seconds: float, load: float) -> str:
    n = len(columns["status"])
    parts = [f"{label:>10s}: {n / seconds:7.0f} designs/s ({seconds:.2f} s, load {load:.2f})"]
    for name in COUNTS:
        values = columns[name].astype(float)
        parts.append(f"{name.replace('_', ' ')} median {np.median(values):.1f} mean {values.mean():.2f}")
    return "; ".join(parts)


def agreement(cold: dict, warm: dict) -> tuple[bool, str]:
    same_status = cold["status"] == warm["status"]
    solved = same_status & (cold["status"] == "converged")
    same_mode = cold["mode"][solved] == warm["mode"][solved]
    worst = {}
    for name, key in QUANTITIES:
        a, b = cold[key][solved], warm[key][solved]
        with np.errstate(invalid="ignore", divide="ignore"):
            diff = np.where(a == b, 0.0, np.abs(a - b) / np.abs(a))
        worst[name] = float(np.max(diff, initial=0.0))
    met = bool(same_status.all() and same_mode.all() and max(worst.values()) <= 1e-9)
    text = (
        f"same status {int(same_status.sum())}/{len(same_status)}, same mode {int(same_mode.sum())}/{int(solved.sum())}; "
        + ", ".join(f"worst {k} {v:.2g}" for k, v in worst.items())
        + f"; identical rows {int(np.sum(cold['voltage'] == warm['voltage']))}; within 1e-9: {'MET' if met else 'NOT MET'}"
    )
    return met, text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--blocks", default="64", help="comma-separated warm_block values to compare with 0 (cold)")
    parser.add_argument("--repeat", type=int, default=1, help="alternate cold and warm this many times (rates)")
    parser.add_argument("--census", type=int, default=300, help="random wide-domain designs (the census's draw) as one batch")
    args = parser.parse_args()
    blocks = [int(b) for b in args.blocks.split(",")]
    print(machine_line())
    scene = load_scene(scene_path("grid"))
    small = replace(scene, axes={**scene.axes, "prestretch": scene.axes["prestretch"][:1]})
    for block in [0, *blocks]:  # compile / load the caches
        grid_run(small, block, args.workers)
        table_run(scene.settings, block)

    print("\n== 15 table cells, one batch, one thread")
    cold, seconds, load = table_run(scene.settings, 0)
    print(work_line("cold", cold, seconds, load))
    for block in blocks:
        warm, seconds, load = table_run(scene.settings, block)
        print(work_line(f"warm {block}", warm, seconds, load))
        print("  " + agreement(cold, warm)[1])

    census = [design_of(row) for row in draw_designs(args.census).itertuples()]
    print(f"\n== {len(census)} random designs over the census's wide domain (no near neighbours), one batch, one thread")
    cold, seconds, load = table_run(scene.settings, 0, census)
    print(work_line("cold", cold, seconds, load))
    for block in blocks:
        warm, seconds, load = table_run(scene.settings, block, census)
        print(work_line(f"warm {block}", warm, seconds, load))
        print("  " + agreement(cold, warm)[1])

    print(f"\n== grid scene, {scene.size} designs, {args.workers} threads, default chunks")
    for repeat in range(args.repeat):
        cold, seconds, load = grid_run(scene, 0, args.workers)
        print(work_line("cold", cold, seconds, load))
        for block in blocks:
            warm, seconds, load = grid_run(scene, block, args.workers)
            print(work_line(f"warm {block}", warm, seconds, load))
            if repeat == 0:
                print("  " + agreement(cold, warm)[1])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
