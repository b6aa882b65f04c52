"""``delens converge [SCENE]``: the work-precision study (error against run time).

Default cells: the 15 of Tables I/II (B/A = 2.76, v/a^3 in 0.07, 0.16, 0.22, b/B in 2..6); a
scene file gives its ``[grid]`` instead. Writes into ``--output`` (default ``./delens-results``,
not the tracked ``results/``): ``work_precision.parquet`` (one row per solver, setting, cell,
quantity), ``work_precision.png``, ``convergence_order.csv`` and
``work_precision_references.csv``; with ``--defaults`` also ``default_settings_scan.csv``;
``--stability`` runs the stiff and extreme cases instead and writes ``stability.csv`` and its
Markdown table; ``--census`` the census of random designs (:mod:`delens.studies.census`,
``census.parquet``, ``census.md``). The committed copies in ``results/`` are rewritten by ``--output results``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from delens.cli.options import add_overwrite, refuse_existing, tension_loss_argument, workers_argument
from delens.studies import workprecision as wp
from delens.studies.tables import table_designs
from delens.sweep.provenance import machine_line


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"expected a comma-separated list of numbers, got {text!r}") from None


def _ints(text: str) -> list[int]:
    values = _floats(text)
    if any(v != int(v) for v in values):
        raise ValueError(f"expected integers, got {text!r}")
    return [int(v) for v in values]


def add_arguments(parser) -> None:
    parser.add_argument("scene", nargs="?", help="scene file (TOML) whose [grid] gives the cells; default: the 15 table cells")
    parser.add_argument(
        "--steps",
        default=",".join(map(str, wp.DEFAULT_STEPS)),
        help="fixed-step ladder, steps per ODE segment (default %(default)s)",
    )
    parser.add_argument(
        "--uniform-steps",
        default=None,
        help="ladder of the uniform-mesh (grading 1) line; default: the --steps ladder; '' to skip",
    )
    parser.add_argument(
        "--rtols", default=",".join(f"{r:g}" for r in wp.DEFAULT_RTOLS), help="scipy baseline tolerances (default %(default)s)"
    )
    parser.add_argument("--no-baseline", action="store_true", help="skip the scipy baseline (Richardson reference only)")
    parser.add_argument(
        "--baseline-timeout",
        type=float,
        default=600.0,
        help="stop a baseline run after this many wall seconds, status 'timeout' (0: never; default %(default)s)",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="timing repeats of a fixed-step run, best of (stops once 0.1 s is spent; default %(default)s)",
    )
    parser.add_argument(
        "--max-seconds",
        type=float,
        default=2.0,
        help="stop a cell's fixed-step ladder after a rung slower than this (default %(default)s s)",
    )
    tension_loss_argument(parser)
    parser.add_argument(
        "--out",
        "--output",
        dest="output",
        default="delens-results",
        help="output directory (default %(default)s, outside the tracked results/; "
        "`python -m delens.studies.regenerate` rewrites the committed results)",
    )
    parser.add_argument("--no-plot", action="store_true", help="do not draw work_precision.png")
    add_overwrite(parser)
    parser.add_argument(
        "--defaults",
        action="store_true",
        help="also scan (lens steps, actuator steps, Newton tolerance) for the cheapest 1e-6 settings",
    )
    parser.add_argument("--target", type=float, default=1e-6, help="error target of --defaults (default %(default)s)")
    parser.add_argument("--margin", type=float, default=10.0, help="safety factor of --defaults (default %(default)s)")
    parser.add_argument("--stability", action="store_true", help="run the stiff/extreme cases table instead")
    parser.add_argument(
        "--census",
        action="store_true",
        help="run the census instead: random designs over the wide domain, delens and the scipy baseline "
        "(writes OUTPUT/census.parquet and OUTPUT/census.md)",
    )
    parser.add_argument(
        "--census-model",
        choices=("gent", "mooney_rivlin", "arruda_boyce", "ogden"),
        default="gent",
        help="with --census: the membrane model of the drawn designs (gent includes the neo-Hookean fifth; the others "
        "write OUTPUT/census_MODEL.parquet and .md; default %(default)s)",
    )
    parser.add_argument("--census-size", type=int, default=2000, help="with --census: designs drawn (default %(default)s)")
    parser.add_argument("--census-seed", type=int, default=20131104, help="with --census: the seed (default %(default)s)")
    parser.add_argument(
        "--census-sample",
        type=int,
        default=100,
        help="with --census: baseline runs on this many random designs that delens solved (default %(default)s)",
    )
    parser.add_argument(
        "--census-rtol", type=float, default=1e-10, help="with --census: baseline relative tolerance (default %(default)s)"
    )
    parser.add_argument(
        "--workers",
        type=workers_argument,
        default="auto",
        help="with --census: delens threads and parallel baseline processes, an integer or auto (default: auto, every "
        "core); the work-precision timings always run on one thread",
    )
    parser.add_argument(
        "--compare",
        default="20/12,20/24",
        help="with --stability: further LENS/ACTUATOR step counts whose errors are tabulated (default %(default)s)",
    )


def _progress(row) -> None:
    if row["solver"] == wp.SOLVER_BASELINE or row["status"] != "converged":
        setting = f"rtol={row['setting']:.0e}" if row["solver"] == wp.SOLVER_BASELINE else f"N={int(row['setting'])}"
        print(
            f"  {row['solver']:13s} {setting:10s} [{row['cell_label']}] {row['status']} {row['time_s']:.3g} s "
            f"(load {row['load']:.2f})",
            flush=True,
        )


def _timeout(args) -> float | None:
    if args.baseline_timeout < 0:
        raise ValueError(f"--baseline-timeout must be >= 0, got {args.baseline_timeout}")
    return args.baseline_timeout or None


def _compare(text: str) -> list:
    from delens.solver import Settings

    settings = []
    for item in filter(None, (t.strip() for t in text.split(","))):
        try:
            lens, actuator = (int(v) for v in item.split("/"))
        except ValueError:
            raise ValueError(f"--compare takes LENS/ACTUATOR step counts like 20/12, got {item!r}") from None
        settings.append(Settings(steps=lens, actuator_steps=actuator, rtol=None))
    return settings


def run_stability(args) -> int:
    from delens.studies import stability

    print(machine_line())
    start = time.perf_counter()
    summary, errors = stability.run_stability(
        baseline=not args.no_baseline,
        tension_loss=args.tension_loss,
        baseline_timeout=_timeout(args),
        extra_settings=_compare(args.compare),
        progress=_progress,
    )
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    summary.to_csv(out / "stability.csv", index=False)
    errors.to_parquet(out / "stability_runs.parquet", index=False)
    table = stability.markdown_table(summary)
    (out / "stability.md").write_text(table + "\n")
    print(table)
    print(
        f"wall time {time.perf_counter() - start:.1f} s; wrote {out / 'stability.csv'}, {out / 'stability.md'}, "
        f"{out / 'stability_runs.parquet'}"
    )
    bad = summary[summary.default_status != "converged"]
    for _, r in bad.iterrows():
        print(f"VERDICT stability: {r.case}: status {r.default_status} at the default settings")
    if bad.empty:
        print(f"VERDICT stability: all {len(summary)} cases converged at the default settings")
    return 0


def run_census(args) -> int:
    from delens.studies import census

    print(machine_line())
    start = time.perf_counter()
    out = Path(args.output)
    timeout = _timeout(args)

    def progress(row) -> None:
        if row["baseline_status"] != "converged":
            print(f"  baseline design {row['design']}: {row['baseline_status']} {row['baseline_seconds']:.3g} s", flush=True)

    frame = census.run_census(
        args.census_size,
        args.census_seed,
        baseline_sample=args.census_sample,
        baseline_rtol=args.census_rtol,
        baseline_timeout=timeout,
        tension_loss=args.tension_loss,
        workers=args.workers,
        out=census.census_path(args.census_model, out),
        progress=progress,
        bar=True,
        model=args.census_model,
    )
    table = census.census_tables(frame)
    parquet = census.census_path(args.census_model, out)
    parquet.with_suffix(".md").write_text(table + "\n")
    print(table)
    print(f"wall time {time.perf_counter() - start:.1f} s; wrote {parquet}, {parquet.with_suffix('.md')}")
    return 0


#: The files each mode writes into --out.
OUTPUTS = {
    "stability": ("stability.csv", "stability.md", "stability_runs.parquet"),
    "census": ("census.parquet", "census.md"),
    "work_precision": (
        "work_precision.parquet",
        "convergence_order.csv",
        "work_precision_references.csv",
        "work_precision.png",
        "work_precision_report.txt",
    ),
}


def run(args) -> int:
    mode = "stability" if args.stability else "census" if args.census else "work_precision"
    names = OUTPUTS[mode]
    if mode == "census" and args.census_model != "gent":
        names = tuple(name.replace("census", f"census_{args.census_model}") for name in names)
    refuse_existing([Path(args.output) / name for name in names], args.overwrite)
    if args.stability:
        return run_stability(args)
    if args.census:
        return run_census(args)
    designs = wp.scene_designs(args.scene) if args.scene else table_designs()
    steps = _ints(args.steps)
    uniform = steps if args.uniform_steps is None else _ints(args.uniform_steps)
    rtols = [] if args.no_baseline else _floats(args.rtols)
    if any(not (0.0 < r < 1e-2) for r in rtols):
        raise ValueError(f"rtols must be in (0, 1e-2), got {rtols}")
    if args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
    print(machine_line())
    print(
        f"cells: {len(designs)}; fixed-step ladder {steps} (graded g=3) and {uniform} (uniform g=1); "
        f"scipy rtols {rtols or 'none'}"
    )
    start = time.perf_counter()
    study = wp.run_study(
        designs,
        steps=steps,
        uniform_steps=uniform,
        rtols=rtols,
        tension_loss=args.tension_loss,
        repeats=args.repeats,
        max_seconds_per_run=args.max_seconds,
        baseline_timeout=_timeout(args),
        progress=_progress,
    )
    paths = wp.write_study(study, args.output, plot=not args.no_plot)
    text = [
        machine_line(),
        f"study wall time {time.perf_counter() - start:.1f} s; cells {len(designs)}; ladder {steps}; "
        f"uniform {uniform}; rtols {rtols or 'none'}",
        report(study),
    ]
    if args.defaults:
        text.append(defaults_report(designs, study, args))
    paths["report"] = Path(args.output) / "work_precision_report.txt"
    paths["report"].write_text("\n".join(text) + "\n")
    print("\n".join(text[1:]))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def report(study: wp.Study) -> str:
    """The printed summary of a study: references, orders, slopes, speed ratios, verdict."""
    lines = []
    refs = study.references
    lines.append(
        "references (relative difference baseline vs Richardson, per quantity): "
        + ", ".join(f"{wp.QUANTITY_LABELS[q]} max {g.reference_difference.max():.1e}" for q, g in refs.groupby("quantity"))
    )
    orders = study.orders
    summary = wp.order_summary(orders)
    lines.append(
        "observed order of convergence, median over cells [min, max] (formal order 5): fit = slope of log error "
        "vs log N (N >= 8, error against Richardson above its floor); local = log2(e_N/e_2N); "
        "difference = log2(|f_N - f_2N| / |f_2N - f_4N|), reference-free, labelled by N:"
    )
    for solver in (wp.SOLVER_GRADED, wp.SOLVER_UNIFORM):
        for q in wp.QUANTITIES:
            sub = summary[(summary.solver == solver) & (summary.quantity == q)]
            if sub.empty:
                continue
            fit = sub[sub.kind == "fit"]
            fit_text = (
                f"fit {fit['median'].iloc[0]:.2f} [{fit['min'].iloc[0]:.2f}, {fit['max'].iloc[0]:.2f}]" if len(fit) else "fit n/a"
            )
            local = " ".join(f"{int(r.steps_low)}:{r['median']:.2f}" for _, r in sub[sub.kind == "local"].iterrows())
            difference = " ".join(f"{int(r.steps_low)}:{r['median']:.2f}" for _, r in sub[sub.kind == "difference"].iterrows())
            lines.append(f"  {solver:13s} {wp.QUANTITY_LABELS[q]:10s} {fit_text}")
            lines.append(f"  {'':13s} {'':10s}   local {local}")
            lines.append(f"  {'':13s} {'':10s}   difference {difference}")
    for solver, group in orders[orders.solver.str.startswith("lens_shot")].groupby("solver"):
        text = " ".join(f"{int(r.steps_low)}:{r.order:.2f}" for _, r in group.iterrows())
        lines.append(f"  {solver:13s} lens shot alone ({group.cell_label.iloc[0]}, rest l0 and P): local {text}")
    for solver in (wp.SOLVER_GRADED, wp.SOLVER_UNIFORM):
        slope = wp.work_precision_slope(study.errors, solver)
        if math.isfinite(slope):
            lines.append(f"work-precision slope d log(time) / d log(error), {solver}: {slope:.3f} (5th order: -0.200)")
    ratios = wp.speed_ratios(study.errors)
    if len(ratios):
        lines.append("speed ratio scipy / fixed-step (graded), each at its cheapest setting reaching the target on the cell:")
        for target, g in ratios.groupby("target"):
            ok = g[g.status == "ok"]
            if ok.empty:
                lines.append(f"  target {target:.0e}: not reached by both ({g.status.iloc[0]})")
                continue
            lines.append(
                f"  target {target:.0e}: wall median {ok.ratio.median():7.0f}x, min {ok.ratio.min():7.0f}x "
                f"({ok.loc[ok.ratio.idxmin(), 'cell_label']}); CPU median {ok.ratio_cpu.median():7.0f}x, "
                f"min {ok.ratio_cpu.min():7.0f}x; RHS evaluations median {ok.ratio_rhs.median():5.0f}x; "
                f"{len(ok)}/{len(g)} cells"
            )
        lines.append("  (wall-clock ratios measured on a shared machine: see the load column; CPU-time ratios are steadier)")
        below = ratios[(ratios.status == "ok") & (ratios.ratio <= 1.0)]
        lines.append(
            "fixed-step faster than scipy at every target and cell"
            if below.empty
            else f"fixed-step NOT faster on {len(below)} (target, cell) pairs"
        )
    lines.extend(wp.verdict_lines(study.runs, study.references))
    return "\n".join(lines)


def defaults_report(designs, study: wp.Study, args) -> str:
    reference = {(int(r.cell), r.quantity): float(r.reference) for _, r in study.references.iterrows()}
    scan, choice = wp.choose_defaults(
        designs, target=args.target, margin=args.margin, reference=reference, tension_loss=args.tension_loss
    )
    out = Path(args.output) / "default_settings_scan.csv"
    scan.to_csv(out, index=False)
    lines = [
        f"defaults scan ({len(scan)} candidates x {len(designs)} cells, lens steps x actuator steps x Newton tolerance) "
        f"written to {out}"
    ]
    current = scan[
        (scan.steps == wp.Settings().steps)
        & (scan.actuator_steps == wp.Settings().actuator_steps)
        & (scan.tolerance == wp.Settings().tolerance)
    ]
    for _, r in current.iterrows():
        lines.append(
            f"  current defaults {r.steps}/{r.actuator_steps} tol {r.tolerance:.0e}: worst error {r.worst_error:.1e} "
            f"({r.worst_at}), {r.rhs_evaluations} RHS evaluations over the cells, median {1e3 * r.median_time_s:.2f} ms"
        )
    good = scan[scan.meets_target].sort_values("rhs_evaluations").head(6)
    lines.append(f"  cheapest candidates with worst error <= {args.target:.0e}/{args.margin:g}:")
    for _, r in good.iterrows():
        lines.append(
            f"    steps={r.steps:3d} actuator_steps={r.actuator_steps:3d} tol={r.tolerance:.0e}: worst {r.worst_error:.1e} "
            f"({r.worst_at}); {r.rhs_evaluations} RHS evaluations; median {1e3 * r.median_time_s:.2f} ms (load {r.load:.1f})"
        )
    if choice["status"] != "ok":
        lines.append(f"DEFAULTS: no candidate reaches {args.target:.0e}/{args.margin:g} on every cell")
        return "\n".join(lines)
    lines.append(
        f"DEFAULTS: steps={choice['steps']}, actuator_steps={choice['actuator_steps']}, tolerance={choice['tolerance']:.0e}: "
        f"worst relative error {choice['worst_error']:.1e} ({choice['worst_at']}) <= {args.target:.0e}/{args.margin:g}; "
        f"median {1e3 * choice['median_time_s']:.2f} ms per cell"
    )
    return "\n".join(lines)
