"""``delens bench``: the core benchmarks and the speed ratio against the scipy baseline.

Everything is measured in this one run, after compilation: a rest state, one failure-limited
cell, the 15-cell table, a 1000-design grid (the failure kernel in a loop), and the scipy
baseline on the same cells at matched error. Matched error: per cell, each solver at its
cheapest setting whose worst relative error over rho0/a, phi_fail and rho_min/a is <= the
target (default 1e-6), against the Richardson extrapolation of the fixed-step solver at N =
128/256 (which agrees with the baseline at rtol 1e-12 to ~1e-11, see ``delens converge``).
Both stop at the first failure (``both_modes=False``, ``find_both=False``). The fixed-step
solver is also timed at its default settings, which are far more accurate than the target
(a conservative ratio, printed beside the matched one); the verdict is on the matched ratio. Times are best of ``--repeats`` for the fixed-step solver, one run for
the baseline; the load average is printed beside them (this machine is shared).
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

import delens
from delens import baseline as scipy_baseline
from delens import workprecision as wp
from delens.commands.converge import machine_line
from delens.continuation import FAILURE_FIELDS, F_STATUS, failure_kernel
from delens.solver import DEFAULT_SETTINGS, Settings, design_vector

FIXED_LADDER = (4, 6, 8, 12, 16, 24, 32, 48, 64)
BASELINE_LADDER = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
GOAL = 500.0


def add_arguments(parser) -> None:
    parser.add_argument("--cells", choices=["base", "table"], default="table",
                        help="the base cell only, or the 15 table cells (default %(default)s)")
    parser.add_argument("--target", type=float, default=1e-6, help="matched relative error (default %(default)s)")
    parser.add_argument("--repeats", type=int, default=5, help="timing repeats of the fixed-step runs (best of)")
    parser.add_argument("--grid", type=int, default=1000, help="designs in the grid benchmark (0 to skip)")
    parser.add_argument("--csv", help="also write the per-cell results to this CSV file")


def best_times(function, repeats: int) -> tuple[float, float]:
    """Best wall and best CPU time of ``repeats`` calls."""
    wall = cpu = math.inf
    for _ in range(max(1, repeats)):
        _, w, c = wp.timed(function)
        wall, cpu = min(wall, w), min(cpu, c)
    return wall, cpu


def best_time(function, repeats: int) -> float:
    return best_times(function, repeats)[0]


def grid_designs(count: int) -> list[delens.Design]:
    """``count`` designs over b/B in [2, 6], v/a^3 in [0.05, 0.25], B/A in [1.5, 5] (a cube)."""
    side = max(1, round(count ** (1.0 / 3.0)))
    designs = [delens.Design(p, v, s) for p in np.linspace(2, 6, side) for v in np.linspace(0.05, 0.25, side)
               for s in np.linspace(1.5, 5.0, side)]
    return designs[:count] if len(designs) >= count else designs


def run_grid(vectors, settings: Settings) -> int:
    """The failure kernel over the design vectors; returns the number of converged designs."""
    out = np.empty(FAILURE_FIELDS)
    converged = 0
    arguments = settings.kernel_arguments()
    for vector in vectors:
        failure_kernel(vector, 0, False, *arguments, out)
        converged += int(out[F_STATUS]) == 0
    return converged


def _worst_error(values: dict, reference: dict) -> float:
    worst = 0.0
    for q in wp.QUANTITIES:
        error = abs(values[q] - reference[q]) / abs(reference[q])
        if not (error <= worst):
            worst = error if math.isfinite(error) else math.inf
    return worst


def measure_cell(design, target: float, repeats: int) -> dict:
    """Both solvers on one cell at matched error, plus the fixed-step solver at its defaults."""
    coarse = delens.failure_limit(design, settings=Settings(steps=128, actuator_steps=128))
    fine = delens.failure_limit(design, settings=Settings(steps=256, actuator_steps=256))
    row = dict(cell=wp.cell_label(design), status="ok")
    if coarse.status != "converged" or fine.status != "converged":
        row["status"] = f"reference:{fine.status}"
        return row
    reference = {q: getattr(fine, q) + (getattr(fine, q) - getattr(coarse, q)) / 31.0 for q in wp.QUANTITIES}
    result = delens.failure_limit(design)
    row["default_time_s"], row["default_cpu_s"] = best_times(lambda: delens.failure_limit(design), repeats)
    row["default_error"] = _worst_error({q: getattr(result, q) for q in wp.QUANTITIES}, reference) if result.status == "converged" else math.nan
    row["fixed_steps"] = -1
    for n in FIXED_LADDER:
        settings = Settings(steps=n, actuator_steps=n)
        result = delens.failure_limit(design, settings=settings)
        if result.status == "converged" and _worst_error({q: getattr(result, q) for q in wp.QUANTITIES}, reference) <= target:
            row["fixed_steps"] = n
            row["fixed_error"] = _worst_error({q: getattr(result, q) for q in wp.QUANTITIES}, reference)
            row["fixed_time_s"], row["fixed_cpu_s"] = best_times(lambda: delens.failure_limit(design, settings=settings), repeats)
            break
    row["baseline_rtol"] = math.nan
    for rtol in BASELINE_LADDER:
        result, elapsed, cpu = wp.timed(lambda: scipy_baseline.failure_limit(design, rtol=rtol))
        if result.status == "converged" and _worst_error({q: getattr(result, q) for q in wp.QUANTITIES}, reference) <= target:
            row.update(baseline_rtol=rtol, baseline_time_s=elapsed, baseline_cpu_s=cpu, baseline_nfev=result.nfev,
                       baseline_error=_worst_error({q: getattr(result, q) for q in wp.QUANTITIES}, reference))
            break
    if row["fixed_steps"] < 0 or not math.isfinite(row["baseline_rtol"]):
        row["status"] = "target_not_reached:" + ("fixed" if row["fixed_steps"] < 0 else "baseline")
        return row
    row["ratio_matched"] = row["baseline_time_s"] / row["fixed_time_s"]
    row["ratio_defaults"] = row["baseline_time_s"] / row["default_time_s"]
    row["ratio_cpu_defaults"] = row["baseline_cpu_s"] / row["default_cpu_s"]
    row["ratio_cpu_matched"] = row["baseline_cpu_s"] / row["fixed_cpu_s"]
    row["load"] = os.getloadavg()[0]
    return row


def run(args) -> int:
    import pandas as pd

    if not (0.0 < args.target < 1e-2):
        raise ValueError(f"--target must be in (0, 1e-2), got {args.target}")
    if args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
    if args.grid < 0:
        raise ValueError(f"--grid must be >= 0, got {args.grid}")
    print(machine_line())
    print(f"delens {delens.__version__}; default settings {DEFAULT_SETTINGS}")
    base = delens.Design(prestretch=4.0, volume=0.16, size=2.76)
    start = time.perf_counter()
    delens.failure_limit(base)
    delens.rest_state(base)
    print(f"compile / cache load: {time.perf_counter() - start:.2f} s")
    rest = best_time(lambda: delens.rest_state(base), args.repeats)
    cell = best_time(lambda: delens.failure_limit(base), args.repeats)
    table = wp.table_designs()
    table_time = best_time(lambda: [delens.failure_limit(d) for d in table], max(1, args.repeats // 2))
    print(f"fixed-step, default settings: rest state {1e3 * rest:.3f} ms; failure-limited base cell {1e3 * cell:.3f} ms; "
          f"15-cell table {1e3 * table_time:.1f} ms (load {os.getloadavg()[0]:.2f})")
    if args.grid:
        designs = grid_designs(args.grid)
        vectors = [design_vector(d) for d in designs]
        start = time.perf_counter()
        converged = run_grid(vectors, DEFAULT_SETTINGS)
        elapsed = time.perf_counter() - start
        print(f"grid of {len(designs)} designs (failure kernel, one core): {elapsed:.2f} s, {1e3 * elapsed / len(designs):.3f} ms "
              f"per design, {converged}/{len(designs)} converged (load {os.getloadavg()[0]:.2f})")
    cells = [base] if args.cells == "base" else table
    print(f"matched error {args.target:.0e} (worst of rho0/a, phi_fail, rho_min/a vs Richardson N=128/256), per cell:")
    rows = []
    for design in cells:
        row = measure_cell(design, args.target, args.repeats)
        rows.append(row)
        if row["status"] != "ok":
            print(f"  {row['cell']:26s} {row['status']}")
            continue
        print(f"  {row['cell']:26s} fixed N={row['fixed_steps']:3d} {1e3 * row['fixed_time_s']:7.3f} ms (err {row['fixed_error']:.0e}); "
              f"defaults {1e3 * row['default_time_s']:7.3f} ms (err {row['default_error']:.0e}); scipy rtol={row['baseline_rtol']:.0e} "
              f"{row['baseline_time_s']:6.2f} s (err {row['baseline_error']:.0e}); ratio {row['ratio_matched']:7.0f}x matched, "
              f"{row['ratio_defaults']:6.0f}x at defaults; CPU-time ratio "
              f"{row['ratio_cpu_matched']:6.0f}x matched, {row['ratio_cpu_defaults']:6.0f}x at defaults (load {row['load']:.2f})", flush=True)
    frame = pd.DataFrame(rows)
    ok = frame[frame.status == "ok"]
    if args.csv:
        frame.to_csv(args.csv, index=False)
    if ok.empty:
        print("VERDICT: no cell reached the target with both solvers")
        return 1
    total_scipy, total_fixed, total_default = ok.baseline_time_s.sum(), ok.fixed_time_s.sum(), ok.default_time_s.sum()
    print(f"speed ratio scipy/fixed at matched {args.target:.0e}: per cell min {ok.ratio_matched.min():.0f}x, median "
          f"{ok.ratio_matched.median():.0f}x; at the defaults min {ok.ratio_defaults.min():.0f}x, median {ok.ratio_defaults.median():.0f}x; "
          f"all {len(ok)} cells: scipy {total_scipy:.1f} s vs fixed {1e3 * total_fixed:.1f} ms (matched) / {1e3 * total_default:.1f} ms (defaults)")
    print(f"CPU-time ratio (robust to the load): matched min {ok.ratio_cpu_matched.min():.0f}x, median "
          f"{ok.ratio_cpu_matched.median():.0f}x; at the defaults min {ok.ratio_cpu_defaults.min():.0f}x, median "
          f"{ok.ratio_cpu_defaults.median():.0f}x")
    worst, worst_cpu = ok.ratio_matched.min(), ok.ratio_cpu_matched.min()
    verdict = "MET" if worst >= GOAL and worst_cpu >= GOAL and len(ok) == len(frame) else "NOT MET"
    print(f"VERDICT: goal >= {GOAL:.0f}x per cell at matched {args.target:.0e} {verdict} (lowest per-cell ratio: wall {worst:.0f}x, "
          f"CPU {worst_cpu:.0f}x; {len(frame) - len(ok)} cells failed). At the default settings, {100 * (ok.default_error.max() / args.target):.0f}% "
          f"of the target error at worst, the lowest ratio is {ok.ratio_defaults.min():.0f}x. Timings on a shared machine, "
          f"load average now {os.getloadavg()[0]:.2f}")
    return 0
