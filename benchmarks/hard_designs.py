"""The census's hard designs: CPU time and work per design and per mesh level (issue 25, items 4, 5).

    python benchmarks/hard_designs.py [--model gent|ogden|arruda_boyce|mooney_rivlin|all]
        [--over 2.0] [--designs 1225,1793] [--emi] [--levels]

Each design is solved as ``delens.failure_limit`` solves it (the refinement of
:mod:`delens.refine` over the batch kernel of one design, cold), one design at a time on this
thread; printed per design: the status, mode, mesh factor, estimate, the thread CPU time and the
work (Newton iterations, lens and actuator shots, and integrator steps: shots times their mesh,
the count that bounds a design's time), with the time the census recorded
(``delens_seconds`` of ``results/census*.parquet``, wall time on a loaded machine) beside it.
``--levels`` prints every mesh level solved (status, search path, voltage reached, work, CPU).
The designs: those the census recorded as slower than ``--over`` seconds (default 2), or the
census indices ``--designs``; ``--emi`` the EMI designs of issue 25, item 5 (Gent, tension loss
ignored, no breakdown). The load average is printed beside each figure: CPU time drifts with the
load (shared cores), the work counts do not.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np
import pandas as pd

from delens import Design, Settings
from delens._core import batch as core_batch
from delens._core.codes import Mode, Search, Status, Tension
from delens._core.records import DESIGN_DTYPE
from delens.refine import WORK_COUNTERS, failure_batch_to_target
from delens.solver import design_parameters
from delens.studies.census import census_path, design_of, draw_designs

#: Issue 25, item 5: Gent designs that end at the electromechanical instability with tension
#: loss ignored and no breakdown (b/B, v/a^3, B/A, J_lim).
EMI_DESIGNS = (
    (1.5, 0.16, 2.76, 120.0),
    (1.3, 0.1, 3.0, 120.0),
    (2.0, 0.16, 2.76, 120.0),
)
CENSUS_SIZES = {"gent": 2000, "ogden": 150, "arruda_boyce": 150, "mooney_rivlin": 150}


def load() -> str:
    return open("/proc/loadavg").read().split()[0]


def solve_traced(design: Design, tension: int = Tension.ANYWHERE, settings: Settings | None = None):
    """``failure_limit``'s refinement on one design (:func:`delens.refine.failure_batch_to_target`
    on a batch of one, cold), each level's kernel call timed (thread CPU time). Returns
    ``(final record, factor, accurate, estimate, levels)``: ``levels`` a list of
    ``(factor, record, cpu seconds)``."""
    settings = Settings(warm_block=0) if settings is None else settings
    designs = np.empty(1, DESIGN_DTYPE)
    designs[0] = design_parameters(design)
    valid = np.ones(1, dtype=np.bool_)
    levels = []
    kernel = core_batch.failure_batch

    def traced(*args):
        began = time.thread_time()
        kernel(*args)
        seconds = time.thread_time() - began
        kernel_settings, part = args[-2], args[-1]
        factor = kernel_settings.steps // settings.steps
        levels.append((factor, part[0].copy(), seconds))

    core_batch.failure_batch = traced
    try:
        out, factor, estimate, accurate = failure_batch_to_target(designs, valid, int(tension), False, settings)
    finally:
        core_batch.failure_batch = kernel
    return out[0], int(factor[0]), bool(accurate[0]), float(estimate[0]), levels


def steps_of(settings: Settings, factor: int, record) -> int:
    lens, actuator = settings.mesh_at(factor)
    return int(record["lens_shots"]) * int(lens) + int(record["actuator_shots"]) * int(actuator)


def status_text(record, accurate: bool) -> str:
    status = Status(int(record["status"])).name.lower()
    if status == "converged" and not accurate:
        return "inaccurate"
    return status


def report(label: str, design: Design, tension: int, recorded: float, show_levels: bool) -> dict:
    settings = Settings(warm_block=0)
    final, factor, accurate, estimate, levels = solve_traced(design, tension, settings)
    work = {name: sum(int(record[name]) for _, record, _ in levels) for name in WORK_COUNTERS}
    steps = sum(steps_of(settings, factor, record) for factor, record, _ in levels)
    cpu = sum(seconds for _, _, seconds in levels)
    status = status_text(final, accurate)
    mode = Mode(int(final["mode"])).name
    print(
        f"{label:>22} {status:>30} {mode:>4} {factor:>3}x est {estimate:9.2e} "
        f"phi {final['voltage']:.7f} cpu {cpu:7.3f} s (census {recorded:6.2f} s) "
        f"newton {work['newton_iterations']:>6} lens {work['lens_shots']:>6} act {work['actuator_shots']:>6} "
        f"steps {steps / 1e6:7.2f}M load {load()}",
        flush=True,
    )
    if show_levels:
        for factor, record, seconds in levels:
            print(
                f"{'':>22}   {factor:>3}x {Status(int(record['status'])).name.lower():>30} {Mode(int(record['mode'])).name:>4} "
                f"{Search(int(record['search'])).name.lower():>6} phi {record['voltage']:.9f} reach {record['end_voltage']:.7f} "
                f"rho {record['rho']:.9g} emb {record['embedded_error']:8.1e} cpu {seconds:7.3f} newton {record['newton_iterations']:>6} "
                f"lens {record['lens_shots']:>6} act {record['actuator_shots']:>6} steps {steps_of(settings, factor, record) / 1e6:7.2f}M",
                flush=True,
            )
    return dict(label=label, status=status, mode=mode, cpu=cpu, recorded=recorded, steps=steps, **work)


def whole_census(model: str, workers: int, out: str = "/tmp") -> None:
    """Every design of a model's census through ``delens.failure_limit``, on ``workers`` threads,
    each design's thread CPU time and integrator steps; compared with the census's statuses and
    values (``results/census*.parquet``): the converged designs lost and gained, the status
    changes, the largest change of a value of a design converged in both, the time."""
    from concurrent.futures import ThreadPoolExecutor

    from delens import failure_limit

    frame = census_frame(model)
    recorded = pd.read_parquet(census_path(model))

    def one(row):
        began = time.thread_time()
        result = failure_limit(design_of(row))
        seconds = time.thread_time() - began
        steps = int(result.lens_shots) * int(result.steps) + int(result.actuator_shots) * int(result.actuator_steps)
        return dict(
            design=int(row.design),
            status=result.status,
            mode=result.mode,
            voltage=result.voltage,
            rho0=result.rho0_over_a,
            rho_min=result.rho_min_over_a,
            cpu=seconds,
            newton=int(result.newton_iterations),
            lens=int(result.lens_shots),
            steps_at_most=steps,
        )

    print(f"census {model}: {len(frame)} designs on {workers} threads, load {load()}", flush=True)
    # The designs without a result in the census first (the slow ones), each row written as it
    # ends (a run stopped early keeps what it solved).
    frame = frame.assign(_first=frame.delens_status != "converged").sort_values(["_first", "design"], ascending=[False, True])
    partial = os.path.join(out, f"hard_designs_census_{model}.csv")
    began = time.time()
    with ThreadPoolExecutor(max_workers=workers) as pool, open(partial, "w") as sink:
        rows = []
        for row in pool.map(one, list(frame.itertuples())):
            rows.append(row)
            if len(rows) == 1:
                sink.write(",".join(row) + "\n")
            sink.write(",".join(str(value) for value in row.values()) + "\n")
            sink.flush()
    now = pd.DataFrame(rows).merge(
        recorded[
            [
                "design",
                "delens_status",
                "delens_mode",
                "delens_voltage",
                "delens_rho0_over_a",
                "delens_rho_min_over_a",
                "delens_seconds",
            ]
        ],
        on="design",
    )
    now.to_parquet(os.path.join(out, f"hard_designs_census_{model}.parquet"))
    was = now.delens_status == "converged"
    is_ = now.status == "converged"
    both = was & is_
    change = max(
        float((abs(now.voltage - now.delens_voltage) / abs(now.delens_voltage))[both].max()),
        float((abs(now.rho0 - now.delens_rho0_over_a) / abs(now.delens_rho0_over_a))[both].max()),
        float((abs(now.rho_min - now.delens_rho_min_over_a) / abs(now.delens_rho_min_over_a))[both].max()),
    )
    print(f"wall {time.time() - began:.0f} s, load {load()}")
    print(
        f"converged: census {int(was.sum())}, now {int(is_.sum())}; lost {int((was & ~is_).sum())}, gained {int((~was & is_).sum())}"
    )
    print(
        f"mode changed among converged in both: {int((both & (now['mode'] != now.delens_mode)).sum())}; largest relative change of a value: {change:.2e}"
    )
    print(
        f"solver CPU: total {now.cpu.sum():.1f} s (census recorded {now.delens_seconds.sum():.1f} s wall), worst {now.cpu.max():.2f} s, over 2 s: {int((now.cpu > 2).sum())}"
    )
    transitions = now[now.status != now.delens_status].groupby(["delens_status", "status"]).size()
    print("status changes (census -> now):")
    print(transitions.to_string())
    slow = now.sort_values("cpu", ascending=False).head(15)
    print(
        slow[
            ["design", "delens_status", "status", "mode", "cpu", "delens_seconds", "newton", "lens", "steps_at_most"]
        ].to_string()
    )
    lost = now[was & ~is_]
    if len(lost):
        print("lost:")
        print(lost[["design", "delens_status", "status", "delens_voltage", "cpu"]].to_string())


def census_frame(model: str) -> pd.DataFrame:
    """The census's designs (drawn again: the same draw) with the status and time it recorded."""
    solved = pd.read_parquet(census_path(model))[["design", "delens_status", "delens_seconds"]]
    drawn = draw_designs(CENSUS_SIZES[model], model=model)
    return drawn.merge(solved, on="design")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="gent")
    parser.add_argument("--over", type=float, default=2.0)
    parser.add_argument("--designs", default="")
    parser.add_argument("--emi", action="store_true")
    parser.add_argument("--levels", action="store_true")
    parser.add_argument("--census", action="store_true", help="every design of --model's census (not only the slow ones)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", default="/tmp", help="directory of --census's per-design table")
    args = parser.parse_args()
    print(f"pid {os.getpid()} load {load()}", flush=True)
    if args.census:
        for model in list(CENSUS_SIZES) if args.model == "all" else [args.model]:
            whole_census(model, args.workers, args.out)
        return
    rows = []
    if args.emi:
        for prestretch, volume, size, jlim in EMI_DESIGNS:
            design = Design(prestretch, volume, size, jlim=jlim, breakdown_field=math.inf)
            label = f"emi {prestretch:g}/{volume:g}/{size:g}"
            rows.append(report(label, design, Tension.IGNORED, math.nan, args.levels))
    else:
        models = list(CENSUS_SIZES) if args.model == "all" else [args.model]
        for model in models:
            frame = census_frame(model)
            if args.designs:
                frame = frame[frame.design.isin([int(d) for d in args.designs.split(",")])]
            else:
                frame = frame[frame.delens_seconds > args.over]
            frame = frame.sort_values("delens_seconds", ascending=False)
            for row in frame.itertuples():
                label = f"{model} {row.design}"
                rows.append(report(label, design_of(row), Tension.ANYWHERE, float(row.delens_seconds), args.levels))
    if rows:
        table = pd.DataFrame(rows)
        print(
            f"designs {len(table)}: cpu total {table.cpu.sum():.1f} s, worst {table.cpu.max():.2f} s, over 2 s: "
            f"{int((table.cpu > 2.0).sum())}; census recorded {table.recorded.sum():.1f} s; "
            f"steps {table.steps.sum() / 1e6:.1f}M; load {load()}"
        )
        print(table.status.value_counts().to_string())


if __name__ == "__main__":
    main()
