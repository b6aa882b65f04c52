"""The accuracy contract measured: error estimates against references over a wide domain.

A census of random designs over the wide domain of issue 10 (b/B 1.1-8, v/a^3 0.002-5,
B/A 1.05-20, J_lim 30..inf) is solved by the fixed-step solver on a ladder of meshes
``(20 m lens, 32 m actuator steps)`` for ``m = 1, 2, 4, 8, 16`` and, on a subset, by the scipy
baseline at rtol 1e-12. For each design and level the table holds the three reported
quantities (rho0/a, phi_fail, rho_min/a), the status, the embedded error estimate and the work
(lens and actuator shots), so that any error estimator can be checked against the true error
(:func:`estimator_ratios`) and any refinement rule costed (:func:`replay`).

The true error of a level is taken against the finest level that converged with the same
mode (16x), whose own error is bounded by its difference to the 8x level; where the scipy
baseline solved the design it is the reference instead (the two are compared too).
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pandas as pd

from delens.design import Design
from delens.solver import Settings, failure_limit
from delens.studies import census

#: The wide domain of issue 10 (the census's: :mod:`delens.studies.census`), J_lim from a list.
PRESTRETCH_RANGE = census.PRESTRETCH_RANGE
VOLUME_RANGE = census.VOLUME_RANGE
SIZE_RANGE = census.SIZE_RANGE
JLIMS = (30.0, 60.0, 120.0, 300.0, 1000.0, math.inf)
#: Mesh multipliers of the ladder over the default (20 lens, 32 actuator steps).
LEVELS = (1, 2, 4, 8, 16)
BASE_STEPS = (20, 32)
QUANTITIES = ("rho0_over_a", "voltage", "rho_min_over_a")


def census_designs(count: int, seed: int = 2013) -> pd.DataFrame:
    """``count`` random designs over the wide domain: b/B uniform, v/a^3 and B/A log-uniform,
    J_lim drawn from :data:`JLIMS` among the values above the Gent invariant of the prestretch
    (J_lim = 30 is possible only below b/B = 4.06): :func:`delens.studies.census.draw_designs`
    with ``jlims``, its ``design`` column named ``design_id``."""
    frame = census.draw_designs(count, seed, jlims=JLIMS)
    return frame[["design", "prestretch", "volume", "size", "jlim"]].rename(columns={"design": "design_id"})


def _design(row) -> Design:
    return census.design_of(row)


def solve_level(row, level: int, tension_loss: str = "anywhere") -> dict:
    """One fixed-step failure solve at ``level`` times the default mesh."""
    settings = Settings(steps=BASE_STEPS[0] * level, actuator_steps=BASE_STEPS[1] * level, rtol=None)
    began = time.perf_counter()
    result = failure_limit(_design(row), tension_loss=tension_loss, settings=settings)
    return dict(
        design_id=int(row.design_id),
        level=int(level),
        steps=settings.steps,
        actuator_steps=settings.actuator_steps,
        status=result.status,
        mode=result.mode,
        rho0_over_a=result.rho0_over_a,
        voltage=result.voltage,
        rho_min_over_a=result.rho_min_over_a,
        embedded_error=result.embedded_error,
        lens_shots=result.lens_shots,
        actuator_shots=result.actuator_shots,
        newton_iterations=result.newton_iterations,
        seconds=time.perf_counter() - began,
    )


#: The target the census ladder is planned for (the default ``Settings.rtol``).
LADDER_TARGET = 1e-6


def _accepted(rows, target: float) -> bool:
    """The refinement rule of :mod:`delens.refine` (factor 1 on the embedded screen) on the
    last of ``rows``, given the one before it."""
    last = rows[-1]
    if last["status"] != "converged":
        return False
    if last["embedded_error"] <= target:
        return True
    if len(rows) > 1 and rows[-2]["status"] == "converged" and rows[-2]["mode"] == last["mode"]:
        diff = max(abs(rows[-2][q] - last[q]) / abs(last[q]) if last[q] != 0 else 0.0 for q in QUANTITIES)
        return 4.0 * diff <= target and last["embedded_error"] <= 10.0 * target
    return False


def design_ladder(row, target: float = LADDER_TARGET) -> list[dict]:
    """The levels of one design that the refinement rule at ``target`` solves, plus a reference
    4x finer than the level it stops at (levels up to 16: a design not accepted at 4x gets 8x
    and 16x, the 16x as the reference of 4x and the 8x decision)."""
    rows = [solve_level(row, 1)]
    if _accepted(rows, target):
        return rows + [solve_level(row, 4)]
    rows.append(solve_level(row, 2))
    if rows[0]["status"] != "converged" and rows[1]["status"] != "converged":
        return rows  # the rule stops: two failures in a row
    if _accepted(rows, target):
        return rows + [solve_level(row, 4), solve_level(row, 8)]
    return rows + [solve_level(row, 4), solve_level(row, 8), solve_level(row, 16)]


def fixed_step_census(designs: pd.DataFrame, levels=LEVELS, *, workers: int = 2, progress=None) -> pd.DataFrame:
    """Every design at every level (:func:`delens.studies.census.map_rows`: threads)."""
    tasks = [(row, level) for row in designs.itertuples(index=False) for level in levels]
    return pd.DataFrame(census.map_rows(lambda t: solve_level(*t), tasks, workers=workers, progress=progress))


def baseline_census(designs: pd.DataFrame, *, rtol: float = 1e-12, timeout: float = 120.0, workers: int = 1) -> pd.DataFrame:
    """The scipy baseline on each design, each run in a worker process stopped after ``timeout``
    wall seconds (status ``"timeout"``): the census's runner,
    :func:`delens.studies.census.baseline_rows`, in this study's column names."""
    rows = census.baseline_rows(designs.rename(columns={"design_id": "design"}), rtol=rtol, timeout=timeout, workers=workers)
    frame = pd.DataFrame(rows).rename(columns={"design": "design_id", "baseline_seconds": "seconds"})
    frame = frame.rename(columns={c: c.removeprefix("baseline_") for c in frame.columns if c.startswith("baseline_")})
    frame["mode"] = frame["mode"].fillna("none")
    return frame[["status", "mode", "rho0_over_a", "voltage", "rho_min_over_a", "detail", "design_id", "seconds"]]


def relative_error(a, b):
    """Worst relative difference over :data:`QUANTITIES` of two frames aligned row by row."""
    errors = [np.abs(np.asarray(a[q], float) - np.asarray(b[q], float)) / np.abs(np.asarray(b[q], float)) for q in QUANTITIES]
    return np.fmax.reduce(errors) if errors else None


def with_errors(fixed: pd.DataFrame, baseline: pd.DataFrame | None = None) -> pd.DataFrame:
    """Add to each fixed-step row its true error ``error`` against the reference, the factor
    by which the reference is finer (``reference_factor``), the reference's own error bound
    ``reference_bound`` and the difference ``difference`` to the next finer level.

    Reference of a design: its finest level, if it converged with the same mode as the row
    (else the row's error is inf: a different failure mode, a false result), bounded by its
    difference to the level below over 2^4 - 1; or the scipy baseline at rtol 1e-12 where that
    converged (``reference`` says which). Rows at the finest level have no reference (NaN).
    """
    out = fixed.sort_values(["design_id", "level"]).reset_index(drop=True)
    finest = out.groupby("design_id")["level"].transform("max")
    ref = out[out["level"] == finest].set_index("design_id")
    below = out[out["level"] == finest // 2].set_index("design_id")
    ref_q = ref.loc[out.design_id, list(QUANTITIES)].reset_index(drop=True)
    ok = ref.loc[out.design_id, "status"].to_numpy() == "converged"
    mode = ref.loc[out.design_id, "mode"].to_numpy()
    source = np.where(ok, "delens_" + (ref.loc[out.design_id, "level"].astype(str).to_numpy()) + "x", "none")
    factor = (ref.loc[out.design_id, "level"].to_numpy() / out["level"].to_numpy()).astype(float)
    bq = below.reindex(ref.index)
    bound = relative_error(bq[list(QUANTITIES)], ref[list(QUANTITIES)]) / 15.0
    bound = pd.Series(np.where((bq.status == "converged") & (bq["mode"] == ref["mode"]), bound, np.nan), index=ref.index)
    if baseline is not None and len(baseline):
        b = baseline.set_index("design_id")
        good = b.index[b.status == "converged"]
        take = out.design_id.isin(good).to_numpy()
        if take.any():
            ids = out.design_id[take]
            ref_q.loc[take, list(QUANTITIES)] = b.loc[ids, list(QUANTITIES)].to_numpy()
            mode = mode.copy()
            mode[take] = b.loc[ids, "mode"].to_numpy()
            ok = ok.copy()
            ok[take] = True
            source = source.copy()
            source[take] = "scipy_1e-12"
            factor[take] = np.inf
    err = relative_error(out, ref_q)
    same = (out["mode"].to_numpy() == mode) & ok
    converged = out["status"].to_numpy() == "converged"
    error = np.where(converged & same, err, np.where(converged & ok, np.inf, np.nan))
    error = np.where((factor > 1.0) | (source == "scipy_1e-12"), error, np.nan)
    out["error"] = error
    out["reference"] = source
    out["reference_factor"] = factor
    out["reference_bound"] = bound.loc[out.design_id].to_numpy()
    nxt = out[["design_id", "level", "status", "mode", *QUANTITIES]].copy()
    nxt["level"] = nxt["level"] // 2
    merged = out[["design_id", "level", "status", "mode", *QUANTITIES]].merge(
        nxt, on=["design_id", "level"], how="left", suffixes=("", "_fine")
    )
    fine = merged[[f"{q}_fine" for q in QUANTITIES]].rename(columns=lambda c: c[:-5])
    diff = relative_error(merged, fine)
    both = (merged["status"] == "converged") & (merged["status_fine"] == "converged") & (merged["mode"] == merged["mode_fine"])
    out["difference"] = np.where(both.to_numpy(), diff, np.nan)
    out["fine_status"] = merged["status_fine"].to_numpy()
    return out


def cost(rows: pd.DataFrame) -> np.ndarray:
    """Work of a solve in right-hand-side-evaluation units: lens shots x lens steps plus
    actuator shots x actuator steps (each step is 6 evaluations for both)."""
    return rows.lens_shots.to_numpy() * rows.steps.to_numpy() + rows.actuator_shots.to_numpy() * rows.actuator_steps.to_numpy()


def replay(
    table: pd.DataFrame,
    *,
    target: float = 1e-8,
    safety: float = 1.0,
    difference_factor: float = 4.0,
    difference_gate: float = 10.0,
    max_level: int = 8,
) -> pd.DataFrame:
    """Replay the refinement rule of :mod:`delens.refine` on a census table (rows of
    :func:`with_errors`): per design the level it stops at, its status, estimate, true error
    and the work it cost (in the units of :func:`cost`, and relative to the default mesh).

    The rule: accept a converged level if ``safety * embedded estimate <= target``, or if it and
    the level below it converged with the same mode and differ by at most ``target``; otherwise
    double the mesh, up to ``max_level``. A design whose first level fails is retried once at
    twice the mesh and stops if that fails too. What is not accepted at ``max_level`` is
    "inaccurate" (if the finest level converged) or the finest level's status.
    """
    table = table.assign(work=cost(table))
    by = {k: g.set_index("level") for k, g in table.groupby("design_id")}
    out = []
    for design_id, g in by.items():
        level, previous, spent, ever = 1, None, 0.0, False
        base_work = g.loc[1, "work"]
        while True:
            row = g.loc[level]
            spent += row.work
            estimate = math.inf
            if row.status == "converged":
                estimate = safety * row.embedded_error
                gated = row.embedded_error <= difference_gate * target
                if gated and previous is not None and previous.status == "converged" and previous["mode"] == row["mode"]:
                    estimate = min(estimate, difference_factor * previous.difference)
            if estimate <= target:
                status = "converged"
                break
            ever = ever or row.status == "converged"
            failed_twice = row.status != "converged" and previous is not None and previous.status != "converged" and not ever
            if level >= max_level or failed_twice or (level * 2 not in g.index):
                status = "inaccurate" if row.status == "converged" else row.status
                break
            previous, level = row, level * 2
        out.append(
            dict(
                design_id=design_id,
                level=level,
                status=status,
                mode=row["mode"],
                estimate=estimate,
                error=row.error,
                reference=row.reference,
                default_status=g.loc[1, "status"],
                work=spent,
                base_work=base_work,
                relative_work=spent / base_work if base_work > 0 else math.nan,
            )
        )
    return pd.DataFrame(out)


def _counts(column, sort_index: bool = False) -> dict:
    counts = column.value_counts()
    if sort_index:
        counts = counts.sort_index()
    return {(k if isinstance(k, str) else int(k)): int(v) for k, v in counts.items()}


def summary(replayed: pd.DataFrame, target: float) -> str:
    """Counts, refinement fraction, cost and the worst converged error of a replay."""
    lines = []
    n = len(replayed)
    lines.append(f"designs: {n}; statuses: {_counts(replayed.status)}")
    refined = replayed["level"] > 1
    started = replayed.default_status == "converged"
    lines.append(
        f"refined beyond the default mesh: {int(refined.sum())} ({100 * refined.mean():.1f} %; of the "
        f"{int(started.sum())} converged at the default mesh: {int((refined & started).sum())}, "
        f"{100 * (refined & started).sum() / max(1, started.sum()):.1f} %); "
        f"work {replayed.work.sum() / replayed.base_work.sum():.3f}x that of the default mesh alone "
        f"(sum of lens shots x lens steps + actuator shots x actuator steps)"
    )
    conv = replayed[replayed.status == "converged"]
    known = conv[np.isfinite(conv.error)]
    if len(known):
        worst = known.loc[known.error.idxmax()]
        lines.append(
            f"converged with a reference: {len(known)} of {len(conv)}; worst error {worst.error:.2e} "
            f"({worst.error / target:.2f} x target) at design {int(worst.design_id)} level {int(worst.level)}; "
            f"above target: {int((known.error > target).sum())}"
        )
    return "\n".join(lines)


def run_census(
    count: int = 2000, seed: int = 2013, out_dir: str = "delens-results/accuracy_census", chunk: int = 100, order=None
) -> None:
    """The fixed-step census in chunks of ``chunk`` designs, one Parquet file per chunk
    (``out_dir/part-<first id>.parquet``; finished chunks are skipped when rerun)."""
    from pathlib import Path

    designs = census_designs(count, seed)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    starts = list(range(0, count, chunk)) if order is None else list(order)
    for start in starts:
        path = Path(out_dir) / f"part-{start:05d}.parquet"
        if path.exists():
            continue
        began = time.perf_counter()
        chunk_designs = list(designs.iloc[start : start + chunk].itertuples(index=False))
        part = pd.DataFrame([r for rows in census.map_rows(design_ladder, chunk_designs, workers=3) for r in rows])
        part = part.merge(designs, on="design_id")
        part.to_parquet(path.with_suffix(".tmp"))
        path.with_suffix(".tmp").rename(path)
        print(
            f"designs {start}-{start + chunk - 1}: {time.perf_counter() - began:.0f} s, load {os.getloadavg()[0]:.2f}", flush=True
        )


#: The committed fixed-step census (the chunks of :func:`run_census` in one file) and its scipy references.
CENSUS_PATH = "results/accuracy_census.parquet"
BASELINE_PATH = "results/accuracy_census_baseline.parquet"


def read_census(path: str = CENSUS_PATH) -> pd.DataFrame:
    """The fixed-step census: one Parquet file, or the directory of chunks :func:`run_census` writes."""
    from pathlib import Path

    path = Path(path)
    if path.is_dir():
        return pd.concat([pd.read_parquet(p) for p in sorted(path.glob("part-*.parquet"))], ignore_index=True)
    return pd.read_parquet(path)


def estimator_table(table: pd.DataFrame) -> pd.DataFrame:
    """Ratios true error / estimate per level: embedded (``error/embedded_error``), the level
    difference as the coarse level's estimate (``error/difference``) and as the fine level's
    (``fine_error/difference``). Rows with a true error above 1e-13 (the roundoff floor) only."""
    t = table[(table["status"] == "converged") & np.isfinite(table["error"]) & (table["error"] > 1e-13)].copy()
    fine = table[["design_id", "level", "error"]].copy()
    fine["level"] = fine["level"] // 2
    t = t.merge(fine.rename(columns={"error": "fine_error"}), on=["design_id", "level"], how="left")
    rows = []
    for level, g in t.groupby("level"):
        for name, ratio in (
            ("error / embedded", g["error"] / g["embedded_error"]),
            ("error / difference", g["error"] / g["difference"]),
            ("fine error / difference", g["fine_error"] / g["difference"]),
        ):
            r = ratio[np.isfinite(ratio)]
            if len(r):
                q = np.quantile(r, [0.5, 0.9, 0.99, 1.0])
                rows.append(dict(level=level, ratio=name, n=len(r), median=q[0], p90=q[1], p99=q[2], max=q[3]))
    return pd.DataFrame(rows)


def report(census_dir: str = CENSUS_PATH, grid_path: str = "delens-results/accuracy_grid_sample.parquet") -> str:
    """The accuracy report: the refinement replayed on the fixed-step census (the old ladder,
    ``max_refinement`` 8; not committed any more: ``docs/results.md``)."""
    from pathlib import Path

    from delens.refine import DIFFERENCE_FACTOR, SAFETY

    lines = []
    raw = read_census(census_dir)
    paths = sorted(Path(census_dir).parent.glob("accuracy_census_baseline*.parquet"))
    baseline = pd.concat([pd.read_parquet(p) for p in paths]).drop_duplicates("design_id") if paths else None
    census = with_errors(raw, baseline)
    n = census.design_id.nunique()
    first = census[census["level"] == 1]
    lines.append(f"Census: {n} designs (seed 2013; b/B 1.1-8, v/a^3 0.002-5 log, B/A 1.05-20 log, J_lim {JLIMS})")
    lines.append(f"  status at the default mesh 20/32: {_counts(first.status)}")
    worst1 = first[np.isfinite(first.error)]
    lines.append(
        f"  fixed default mesh: converged with error > 1e-6: {int((worst1.error > 1e-6).sum())}, > 1e-8: "
        f"{int((worst1.error > 1e-8).sum())} of {len(worst1)} with a reference; worst {worst1.error.max():.2e}"
    )
    target = LADDER_TARGET
    r = replay(census, target=target, safety=SAFETY, difference_factor=DIFFERENCE_FACTOR, max_level=8)
    lines.append(f"Refinement at the default target rtol = {target:g} (screen factor {SAFETY:g}, max_refinement 8):")
    lines += ["  " + x for x in summary(r, target).splitlines()]
    conv = r[r.status == "converged"]
    lines.append(
        f"  converged designs by the factor they stopped at: {_counts(conv['level'], sort_index=True)}; "
        f"false results (converged, reference in another mode): {int(np.isinf(conv.error).sum())}"
    )
    lines.append(
        f"  rescued (no result at the default mesh, converged after refinement): {int(((r.default_status != 'converged') & (r.status == 'converged')).sum())}"
    )
    top = conv[np.isfinite(conv.error)].nlargest(5, "error")
    for row in top.itertuples():
        d = census[(census.design_id == row.design_id) & (census["level"] == 1)].iloc[0]
        lines.append(
            f"    design {row.design_id}: b/B {d.prestretch:.3f} v/a^3 {d.volume:.4g} B/A {d['size']:.3f} J_lim {d.jlim:g} "
            f"{row.mode} at {row.level}x: error {row.error:.2e} ({row.error / target:.3f} x target), estimate {row.estimate:.2e}, reference {row.reference}"
        )
    full = census.groupby("design_id")["level"].transform("nunique") == 5
    sub = census[full]
    if len(sub):
        for t8 in (1e-7, 1e-8):
            r8 = replay(sub, target=t8, safety=SAFETY, difference_factor=DIFFERENCE_FACTOR, max_level=8)
            lines.append(f"At rtol = {t8:g}, on the {sub.design_id.nunique()} census designs solved at every level 1x-16x:")
            lines += ["  " + x for x in summary(r8, t8).splitlines()]
    if baseline is not None:
        own = with_errors(raw)
        finest = own[own.groupby("design_id")["level"].transform("max") == own["level"]].set_index("design_id")
        b = baseline.set_index("design_id")
        good = b.index[(b.status == "converged") & (finest.loc[b.index, "status"] == "converged")]
        gap = relative_error(finest.loc[good], b.loc[good])
        lines.append(
            f"scipy baseline (rtol 1e-12) on {len(b)} census designs (the 10 worst at the default target, the rest random): "
            f"{_counts(b.status)}; the finest delens level vs the baseline: median {np.median(gap):.1e}, max {np.max(gap):.1e} "
            f"(the baseline is the reference of these designs above)"
        )
    lines.append("Estimators (true error / estimate; converged rows with error > 1e-13):")
    lines.append(estimator_table(census).to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    if Path(grid_path).exists():
        grid = with_errors(pd.read_parquet(grid_path))
        lines.append(f"Grid scene sample: {grid.design_id.nunique()} random designs of the 16 000 (levels 1x, 2x, 4x):")
        for t in (1e-6, 1e-7, 1e-8):
            rg = replay(grid, target=t, safety=SAFETY, difference_factor=DIFFERENCE_FACTOR, max_level=2)
            lines.append(f"  rtol {t:g}:")
            lines += ["    " + x for x in summary(rg, t).splitlines()]
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    if sys.argv[1:2] == ["report"]:
        text = report()
        Path = __import__("pathlib").Path
        Path("delens-results").mkdir(exist_ok=True)
        Path("delens-results/accuracy_report.txt").write_text(text + "\n")
        print(text)
    else:
        run_census(order=[int(a) for a in sys.argv[1:]] or None)
