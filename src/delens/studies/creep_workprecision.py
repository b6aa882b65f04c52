"""Error against run time for the time stepping of creep solves (issue 22):
``python -m delens.studies.creep_workprecision [--output DIR]``.

The base case of the creep study (b/B 4, v/a^3 0.16, B/A 2.76, the paper's Gent network J_lim
120, Wang et al.'s VHB 4910 branches over their equilibrium modulus) stepped to phi = 0.2 and held
600 s, on the grids of :func:`delens.lens_creep.hold_grid` (a jump, then ``N`` steps growing
geometrically from 1e-3 s, with 1, 10, 60 and 600 s as nodes) for a ladder of ``N``. Per ``N``:
the apex radius rho/a at those four times, its worst relative error against the run at
:data:`REFERENCE_STEPS` steps, the observed order between successive ``N`` (the exponential
update is second order), the lens shots, and the run time (best of :data:`REPEATS`, wall and
process CPU, with the load average beside: the machine is shared). Then the same for the
sweep's quantity, the hold-limited voltage of those four holds (:func:`delens.lens_creep.hold_limits`).

Writes ``DIR/time_steps.csv`` (one row per quantity and ``N``) and prints a summary.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

import delens
from delens.lens_creep import CREEP_SETTINGS, creep_history, hold_grid, hold_limits
from delens.viscoelastic import WANG_2016_VHB4910, WANG_2016_VHB4910_EQUILIBRIUM_PA

DESIGN = delens.Design(prestretch=4.0, volume=0.16, size=2.76)
BRANCHES = WANG_2016_VHB4910.array(WANG_2016_VHB4910_EQUILIBRIUM_PA)
HOLDS = (1.0, 10.0, 60.0, 600.0)
VOLTAGE = 0.2
LADDER = (8, 12, 16, 24, 32, 48, 64, 96, 128)
REFERENCE_STEPS = 1024
REPEATS = 3


def _timed(function):
    best_wall = best_cpu = math.inf
    for _ in range(REPEATS):
        wall, cpu = time.perf_counter(), time.process_time()
        result = function()
        best_wall = min(best_wall, time.perf_counter() - wall)
        best_cpu = min(best_cpu, time.process_time() - cpu)
    return result, best_wall, best_cpu


def curve_at_holds(steps: int):
    """rho/a at the hold times after a step to :data:`VOLTAGE` on ``steps`` steps, and the lens shots."""
    times = hold_grid(HOLDS, steps)
    voltages = np.full(len(times), VOLTAGE)
    voltages[0] = 0.0
    out, _ = creep_history(DESIGN, times, voltages, BRANCHES)
    at = [int(np.flatnonzero(times == hold)[-1]) for hold in HOLDS]
    return out["rho"][at] / DESIGN.prestretch, int(out["lens_shots"].sum())


def ladder(ladder=LADDER, reference_steps=REFERENCE_STEPS) -> pd.DataFrame:
    """The study's rows (see the module docstring)."""
    relaxed = delens.failure_limit(DESIGN, settings=CREEP_SETTINGS).voltage
    reference_curve = curve_at_holds(reference_steps)[0]
    reference_limits = np.array(hold_limits(DESIGN, HOLDS, BRANCHES, steps=reference_steps, relaxed_voltage=relaxed).voltage)
    rows = []
    for quantity in ("rho_over_a", "hold_voltage"):
        previous = None
        for steps in ladder:
            if quantity == "rho_over_a":
                (values, shots), wall, cpu = _timed(lambda: curve_at_holds(steps))  # noqa: B023
                reference = reference_curve
            else:
                limits, wall, cpu = _timed(lambda: hold_limits(DESIGN, HOLDS, BRANCHES, steps=steps, relaxed_voltage=relaxed))  # noqa: B023
                values, shots, reference = np.array(limits.voltage), limits.lens_shots, reference_limits
            error = float(np.max(np.abs(values / reference - 1.0)))
            order = math.log(previous[1] / error) / math.log(steps / previous[0]) if previous and error > 0 else math.nan
            rows.append(
                {
                    "quantity": quantity,
                    "steps": steps,
                    "error": error,
                    "observed_order": order,
                    "lens_shots": shots,
                    "wall_s": wall,
                    "cpu_s": cpu,
                    "load": os.getloadavg()[0],
                    **{f"at_{hold:g}s": float(v) for hold, v in zip(HOLDS, values)},
                }
            )
            previous = (steps, error)
    return pd.DataFrame(rows)


def fitted_order(frame: pd.DataFrame, quantity: str) -> float:
    """The least-squares slope of ``-log(error)`` against ``log(steps)`` over the ladder: the
    observed order (the local orders scatter: the hold times inserted as nodes make the grids
    not nested)."""
    part = frame[(frame.quantity == quantity) & (frame.error > 0.0)]
    return float(-np.polyfit(np.log(part.steps), np.log(part.error), 1)[0])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--output", type=Path, default=Path("delens-results/creep"), help="directory (default ./delens-results/creep)"
    )
    args = parser.parse_args(argv)
    args.output.mkdir(parents=True, exist_ok=True)
    creep_history(DESIGN, [0.0, 0.0, 1.0], [0.0, VOLTAGE, VOLTAGE], BRANCHES)  # compile
    frame = ladder()
    frame.to_csv(args.output / "time_steps.csv", index=False)
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(
            frame[["quantity", "steps", "error", "observed_order", "lens_shots", "wall_s", "cpu_s", "load"]].to_string(
                index=False
            )
        )
    for quantity in ("rho_over_a", "hold_voltage"):
        print(f"{quantity}: observed order (fit over the ladder) {fitted_order(frame, quantity):.2f}")
    print(f"reference: {REFERENCE_STEPS} steps; wrote {args.output / 'time_steps.csv'}")


if __name__ == "__main__":
    main()
