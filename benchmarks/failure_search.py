"""The bordered failure solve against the voltage ramp it replaces, in one run (issue 11).

    python benchmarks/failure_search.py [--designs 2000] [--seed 11] [--grid-workers 2]

On the 15 table cells and ``--designs`` designs drawn from the grid scene's axes (fixed seed),
both searches at the default settings:

- counted work per design (lens shots, actuator shots, Newton iterations: these do not drift
  with the machine's load), medians and means, old/new ratios;
- agreement: same status, mode and location; worst relative difference of phi_fail, rho0/a,
  rho_min/a (issue 11 asks <= 1e-9);
- single-thread designs/s of each, measured back to back, with the load average beside them;
- with ``--grid-workers N`` (N > 0) the whole grid scene (16 000 designs) through the sweep
  driver on N threads, new search only (issue 11's target: >= 3000 designs/s on 2 idle cores;
  issue 25's: >= 8000);
- the new search's work on the grid sample in lens-shot equivalents (an actuator shot at its
  cost relative to a lens shot, measured in this run by ``benchmarks/jacobian_share.py``'s
  ``shot_costs``; issue 25's target: a median <= 12).

Timings on a shared machine are noisy: compare the ratios and the counts, and rerun on an idle
machine for the absolute rates.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from delens._core.codes import Search
from delens._core.direct import failure_search
from delens._core.failure import failure_kernel
from delens._core.records import FAILURE_DTYPE
from delens.design import Design
from delens.solver import DEFAULT_SETTINGS, design_parameters
from delens.studies.tables import table_designs
from delens.sweep.provenance import machine_line

COUNTS = (("lens shots", "lens_shots"), ("actuator shots", "actuator_shots"), ("Newton iterations", "newton_iterations"))
QUANTITIES = (("phi_fail", "voltage"), ("rho0/a", "rest_rho"), ("rho_min/a", "rho"))


def grid_sample(count: int, seed: int) -> list[Design]:
    rng = np.random.default_rng(seed)
    prestretch = np.linspace(1.5, 6.0, 40)
    volume = np.geomspace(0.02, 0.5, 40)
    size = np.linspace(1.5, 6.0, 10)
    return [
        Design(prestretch=prestretch[rng.integers(40)], volume=volume[rng.integers(40)], size=size[rng.integers(10)])
        for _ in range(count)
    ]


def run(kernel, designs: list, tension_reading: int = 0) -> tuple[np.ndarray, float, float]:
    """``(FAILURE_DTYPE records, wall seconds, load average at the end)`` of ``kernel`` on every design."""
    settings = DEFAULT_SETTINGS.kernel_settings()
    out = np.empty(len(designs), FAILURE_DTYPE)
    start = time.perf_counter()
    for i, design in enumerate(designs):
        kernel(design, tension_reading, False, settings, out[i])
    return out, time.perf_counter() - start, os.getloadavg()[0]


def compare(label: str, old: np.ndarray, new: np.ndarray) -> None:
    print(f"\n== {label}: {len(old)} designs")
    same_status = old["status"] == new["status"]
    solved = same_status & (old["status"] == 0)
    same_mode = old["mode"][solved] == new["mode"][solved]
    location = np.abs(old["radius"][solved] - new["radius"][solved]) / np.abs(old["radius"][solved])
    print(
        f"same status {int(same_status.sum())}/{len(old)}; both converged {int(solved.sum())}; same mode "
        f"{int(same_mode.sum())}/{int(solved.sum())}; worst relative location difference {np.max(location, initial=0.0):.2g}"
    )
    worst = []
    for name, field in QUANTITIES:
        diff = np.abs(old[field][solved] - new[field][solved]) / np.abs(old[field][solved])
        worst.append(np.max(diff, initial=0.0))
        print(f"  worst relative difference {name:10s} {worst[-1]:.2g}")
    verdict = "MET" if (same_status.all() and same_mode.all() and max(worst) <= 1e-9) else "NOT MET"
    print(f"  agreement within 1e-9 (same status, mode): {verdict}")
    direct = int((new["search"] == Search.DIRECT).sum())
    print(f"  new search: direct path {direct}, fallback to the ramp {len(new) - direct}")
    for name, field in COUNTS:
        o, n = old[field].astype(float), new[field].astype(float)
        print(
            f"  {name:18s} median old {np.median(o):6.1f} new {np.median(n):6.1f} (ratio {np.median(o) / np.median(n):.2f}); "
            f"mean old {o.mean():6.1f} new {n.mean():6.1f} (ratio {o.mean() / n.mean():.2f})"
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--designs", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--grid-workers", type=int, default=0, help="also run the whole grid scene on this many threads")
    args = parser.parse_args()
    print(machine_line())
    tables = [design_parameters(d) for d in table_designs()]
    sample = [design_parameters(d) for d in grid_sample(args.designs, args.seed)]
    run(failure_kernel, tables[:1])
    run(failure_search, tables[:1])  # compiled / loaded from the cache
    grid_new = None
    for label, vectors in (("15 table cells", tables), (f"grid sample (seed {args.seed})", sample)):
        for reading, name in ((0, "anywhere"), (1, "outer_edge")):
            old, t_old, load_old = run(failure_kernel, vectors, reading)
            new, t_new, load_new = run(failure_search, vectors, reading)
            compare(f"{label}, tension loss {name}", old, new)
            if vectors is sample and reading == 0:
                grid_new = new
            print(
                f"  single thread: old {len(vectors) / t_old:7.0f} designs/s (load {load_old:.2f}), new "
                f"{len(vectors) / t_new:7.0f} designs/s (load {load_new:.2f}); ratio new/old {t_old / t_new:.2f}"
            )
    from jacobian_share import shot_costs

    lens_cost, actuator_cost, _scanned = shot_costs(5)
    ratio = actuator_cost / lens_cost
    equivalents = grid_new["lens_shots"] + ratio * grid_new["actuator_shots"]
    print(
        f"\n== grid sample, new search: lens-shot equivalents per design (an actuator shot = {ratio:.2f} lens shots, "
        f"load {os.getloadavg()[0]:.2f}): median {np.median(equivalents):.1f}, mean {equivalents.mean():.1f} "
        "(issue 25: median <= 12)"
    )
    if args.grid_workers > 0:
        from delens.scenes import scene_path
        from delens.sweep import execute_scene
        from delens.sweep.scene import load_scene

        scene = load_scene(scene_path("grid"))
        with tempfile.TemporaryDirectory() as tmp:
            report = execute_scene(scene, Path(tmp) / "grid.parquet", workers=args.grid_workers, progress=False)
        print(
            f"\n== grid scene, {report.designs} designs on {args.grid_workers} threads: {report.wall_time:.2f} s, "
            f"{report.designs / report.wall_time:.0f} designs/s (load {os.getloadavg()[0]:.2f}); statuses {report.status_counts}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
