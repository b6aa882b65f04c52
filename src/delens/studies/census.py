"""The census: random designs over the wide domain, solved by delens and checked by scipy.

``draw_designs`` draws the designs (fixed seed, so the census is reproducible);
``run_census`` solves each with :func:`delens.failure_limit` at the default settings and, for
every design without a delens result plus a random sample of the others, with the scipy
baseline (:mod:`delens.reference.scipy_baseline`, each run in a worker process stopped after
``baseline_timeout`` seconds, so one design cannot hang the census). ``load_census`` reads
``results/census.parquet`` back; ``census_tables`` gives the Markdown tables (statuses by
region; designs where one solver finds a result and the other does not, with the reason).

Domain (issue 11): ``b/B`` in 1.1-8, ``v/a^3`` in 0.002-5 (log-uniform), ``B/A`` in 1.05-20
(log-uniform), ``J_lim`` from 30 to infinity: a fifth of the designs neo-Hookean, the rest
``J_lim`` log-uniform from ``max(30, 1.05 I_p)`` to 3000, where ``I_p = 2 (b/B)^2 + (b/B)^-4 - 3``
is the Gent invariant of the prestretch (a smaller ``J_lim`` is not a valid design: the
prestretched membrane would be beyond its Gent limit).

The census runs per material model (issue 21): ``model`` in :data:`MODELS_DRAWN`. Design ``i``
has the same geometry (b/B, v/a^3, B/A) under every model; the model's constants are drawn after
it (:func:`draw_designs`). This module is the one census implementation: the fixed-step accuracy
census of :mod:`delens.studies.accuracy` draws, builds, maps and checks its designs with the
functions here (:func:`draw_designs` with ``jlims``, :func:`design_of`, :func:`map_rows`,
:func:`baseline_rows`).
"""

from __future__ import annotations

import math
import re
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from delens.design import Design, prestretch_invariant

#: Defaults of the census.
CENSUS_SIZE = 2000
CENSUS_SEED = 20131104
BASELINE_SAMPLE = 100
BASELINE_RTOL = 1e-10
BASELINE_TIMEOUT = 120.0
#: Relative agreement asked of delens where the baseline converges (issue 11).
AGREEMENT = 1e-6

PRESTRETCH_RANGE = (1.1, 8.0)
VOLUME_RANGE = (0.002, 5.0)
SIZE_RANGE = (1.05, 20.0)
JLIM_RANGE = (30.0, 3000.0)
NEO_HOOKEAN_FRACTION = 0.2

#: Region bins for the status table.
PRESTRETCH_BINS = (1.1, 2.0, 4.0, 8.0)
VOLUME_BINS = (0.002, 0.05, 0.5, 5.0)

COMPARED = ("voltage", "rho0_over_a", "rho_min_over_a")
DEFAULT_PATH = Path("results") / "census.parquet"

#: The material models a census draws (keys of :data:`delens.materials.MODELS`; neo-Hookean is
#: the Gent census's ``J_lim = inf`` fifth).
MODELS_DRAWN = ("gent", "mooney_rivlin", "arruda_boyce", "ogden")
#: Mooney-Rivlin: ``C2 / (C1 + C2)`` uniform in this range (0 is neo-Hookean).
C2_FRACTION_RANGE = (0.0, 0.5)
#: Arruda-Boyce: the locking stretch log-uniform from ``max(lower, 1.05 x`` the chain stretch of
#: the prestretch ``sqrt(I1/3))`` to ``max(upper, 2 x`` that).
LOCKING_STRETCH_RANGE = (2.0, 15.0)
#: Ogden, two terms: ``alpha_1`` uniform in this range, and a second term ``alpha_2 = -2`` carrying
#: the fraction :data:`OGDEN_SECOND_FRACTION_RANGE` of the small-strain modulus (a Mooney-Rivlin-
#: like ``I2`` term; every ``mu_p alpha_p > 0``).
OGDEN_ALPHA_RANGE = (1.0, 5.0)
OGDEN_SECOND_ALPHA = -2.0
OGDEN_SECOND_FRACTION_RANGE = (0.0, 0.3)
#: The material columns of a drawn design (NaN where a model does not use one).
MATERIAL_COLUMNS = ("c2_fraction", "locking_stretch", "ogden_alpha_1", "ogden_second_fraction")


def census_path(model: str = "gent", directory: str | Path = "results") -> Path:
    """Where a model's census is written: ``census.parquet`` for Gent (and neo-Hookean),
    ``census_<model>.parquet`` for the others."""
    _check_model(model)
    return Path(directory) / ("census.parquet" if model == "gent" else f"census_{model}.parquet")


def _check_model(model: str) -> None:
    if model not in MODELS_DRAWN:
        raise ValueError(f"model must be one of {MODELS_DRAWN}, got {model!r}")


def chain_stretch(prestretch: float) -> float:
    """``sqrt(I1/3)`` of the equibiaxial prestretch (the Arruda-Boyce chain stretch)."""
    return math.sqrt((2.0 * prestretch**2 + prestretch**-4) / 3.0)


def draw_designs(count: int = CENSUS_SIZE, seed: int = CENSUS_SEED, *, model: str = "gent", jlims=None) -> pd.DataFrame:
    """``count`` random designs over the wide domain (one row each: ``design`` index,
    ``prestretch``, ``volume``, ``size``, ``jlim``, ``breakdown_field``, ``model``, the
    :data:`MATERIAL_COLUMNS`, ``region``).

    ``jlims`` (Gent only): draw ``J_lim`` from these values, among those above the prestretch's
    Gent invariant, one design at a time (the draw of the fixed-step accuracy census, seed 2013);
    ``None``: the census's draw (a fifth neo-Hookean, the rest log-uniform)."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    _check_model(model)
    if jlims is not None:
        if model != "gent":
            raise ValueError(f"jlims is for the Gent model only, got model {model!r}")
        return _with_columns(_draw_from_jlims(count, seed, tuple(jlims)), model, None)
    rng = np.random.default_rng(seed)
    prestretch = rng.uniform(*PRESTRETCH_RANGE, count)
    volume = np.exp(rng.uniform(math.log(VOLUME_RANGE[0]), math.log(VOLUME_RANGE[1]), count))
    size = np.exp(rng.uniform(math.log(SIZE_RANGE[0]), math.log(SIZE_RANGE[1]), count))
    neo = rng.uniform(0.0, 1.0, count) < NEO_HOOKEAN_FRACTION
    u = rng.uniform(0.0, 1.0, count)
    jlim = np.empty(count)
    for i in range(count):
        low = max(JLIM_RANGE[0], 1.05 * prestretch_invariant(float(prestretch[i])))
        high = max(JLIM_RANGE[1], 2.0 * low)
        jlim[i] = math.inf if neo[i] else math.exp(math.log(low) + u[i] * (math.log(high) - math.log(low)))
    frame = pd.DataFrame(
        dict(
            design=np.arange(count, dtype=np.int64),
            prestretch=prestretch,
            volume=volume,
            size=size,
            jlim=jlim,
        )
    )
    return _with_columns(frame, model, rng)


def _draw_from_jlims(count: int, seed: int, jlims: tuple) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(count):
        prestretch = float(rng.uniform(*PRESTRETCH_RANGE))
        volume = float(math.exp(rng.uniform(math.log(VOLUME_RANGE[0]), math.log(VOLUME_RANGE[1]))))
        size = float(math.exp(rng.uniform(math.log(SIZE_RANGE[0]), math.log(SIZE_RANGE[1]))))
        allowed = [j for j in jlims if j > prestretch_invariant(prestretch)]
        jlim = float(allowed[int(rng.integers(len(allowed)))])
        rows.append(dict(design=i, prestretch=prestretch, volume=volume, size=size, jlim=jlim))
    return pd.DataFrame(rows)


def _with_columns(frame: pd.DataFrame, model: str, rng) -> pd.DataFrame:
    """The breakdown field, the model and its constants (drawn from ``rng`` after the geometry,
    so that design ``i`` has the same geometry under every model), the region label."""
    count = len(frame)
    frame["breakdown_field"] = np.full(count, Design.__dataclass_fields__["breakdown_field"].default)
    frame["model"] = model
    for column in MATERIAL_COLUMNS:
        frame[column] = np.nan
    if model != "gent":
        frame["jlim"] = math.inf
    if model == "mooney_rivlin":
        frame["c2_fraction"] = rng.uniform(*C2_FRACTION_RANGE, count)
    elif model == "arruda_boyce":
        u = rng.uniform(0.0, 1.0, count)
        low = np.array([max(LOCKING_STRETCH_RANGE[0], 1.05 * chain_stretch(p)) for p in frame.prestretch])
        high = np.maximum(LOCKING_STRETCH_RANGE[1], 2.0 * low)
        frame["locking_stretch"] = np.exp(np.log(low) + u * (np.log(high) - np.log(low)))
    elif model == "ogden":
        frame["ogden_alpha_1"] = rng.uniform(*OGDEN_ALPHA_RANGE, count)
        frame["ogden_second_fraction"] = rng.uniform(*OGDEN_SECOND_FRACTION_RANGE, count)
    frame["region"] = region_labels(frame)
    return frame


def material_of(row):
    """The :class:`delens.materials.Material` of a drawn design (None for Gent: ``jlim`` says it).
    Moduli are in units of the small-strain shear modulus (only ratios enter the solve)."""
    from delens.materials import Material

    model = getattr(row, "model", "gent")
    if model == "gent":
        return None
    if model == "mooney_rivlin":
        f = float(row.c2_fraction)
        constants = {"c1_pa": 0.5 * (1.0 - f), "c2_pa": 0.5 * f}
    elif model == "arruda_boyce":
        constants = {"g_eq_pa": 1.0, "locking_stretch": float(row.locking_stretch)}
    elif model == "ogden":
        alpha, f = float(row.ogden_alpha_1), float(row.ogden_second_fraction)
        constants = {
            "mu_1_pa": 2.0 * (1.0 - f) / alpha,
            "alpha_1": alpha,
            "mu_2_pa": 2.0 * f / OGDEN_SECOND_ALPHA,
            "alpha_2": OGDEN_SECOND_ALPHA,
        }
    else:
        raise ValueError(f"model must be one of {MODELS_DRAWN}, got {model!r}")
    return Material(name=f"census_{model}", model=model, constants=constants, relative_permittivity=1.0)


def region_labels(frame: pd.DataFrame) -> list[str]:
    """``"b/B [lo,hi) v/a^3 [lo,hi)"`` labels of the status table."""
    p = pd.cut(frame.prestretch, PRESTRETCH_BINS, right=False, include_lowest=True)
    v = pd.cut(frame.volume, VOLUME_BINS, right=False, include_lowest=True)
    return [f"b/B [{a.left:g},{a.right:g}) v/a^3 [{b.left:g},{b.right:g})" for a, b in zip(p, v)]


def design_of(row) -> Design:
    """The :class:`~delens.design.Design` of one drawn row (any model)."""
    material = material_of(row)
    return Design(
        prestretch=float(row.prestretch),
        volume=float(row.volume),
        size=float(row.size),
        jlim=float(row.jlim) if material is None else math.inf,
        breakdown_field=float(getattr(row, "breakdown_field", Design.__dataclass_fields__["breakdown_field"].default)),
        material=material,
    )


def map_rows(function, rows, *, workers: int = 1, bar: bool = False, desc: str = "designs", progress=None) -> list:
    """``function`` over ``rows`` on ``workers`` threads (the kernels release the GIL), results in
    the order of ``rows``; ``bar``: a progress bar; ``progress(k, total)`` every 500 rows."""
    rows = list(rows)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = pool.map(function, rows)
        if bar:
            from delens.progress import tqdm

            results = tqdm(results, total=len(rows), desc=desc, unit="design")
        out = []
        for k, result in enumerate(results):
            out.append(result)
            if progress and k % 500 == 0:
                progress(k, len(rows))
    return out


def solve_delens(
    designs: pd.DataFrame, *, tension_loss: str = "anywhere", settings=None, workers: int = 1, bar: bool = False
) -> pd.DataFrame:
    """delens on every design: status, mode, the compared quantities, work counts, search path.
    ``workers`` threads (the kernels release the GIL; rows stay in design order); ``bar``: a
    progress bar. ``delens_seconds`` is each design's own wall time."""
    from delens.solver import failure_limit

    def solve(row):
        wall = time.perf_counter()
        result = failure_limit(design_of(row), tension_loss=tension_loss, settings=settings)
        return dict(
            design=int(row.design),
            delens_status=result.status,
            delens_mode=result.mode,
            delens_voltage=result.voltage,
            delens_radius=result.radius,
            delens_rho0_over_a=result.rho0_over_a,
            delens_rho_min_over_a=result.rho_min_over_a,
            delens_continuation_end=result.continuation_end,
            delens_search=getattr(result, "search", "continuation"),
            delens_newton_iterations=result.newton_iterations,
            delens_lens_shots=result.lens_shots,
            delens_seconds=time.perf_counter() - wall,
        )

    return pd.DataFrame(map_rows(solve, designs.itertuples(), workers=workers, bar=bar, desc="delens"))


def baseline_rows(
    designs: pd.DataFrame, *, tension_loss: str = "anywhere", rtol: float, timeout: float | None, workers: int = 1, progress=None
) -> list[dict]:
    """The scipy baseline on every design (``baseline_*`` columns), each run in a worker process
    stopped after ``timeout`` wall seconds (:class:`delens.studies.workprecision.BaselineRunner`),
    ``workers`` processes; rows in the order of ``designs`` within each worker's share."""
    from delens.studies.workprecision import BaselineRunner

    workers = max(1, min(workers, len(designs)))
    chunks = [designs.iloc[i::workers] for i in range(workers)]

    def work(chunk):
        out = []
        with BaselineRunner(timeout) as runner:
            for row in chunk.itertuples():
                result = runner(design_of(row), rtol, cell=int(row.design), tension_loss=tension_loss)
                record = dict(
                    design=int(row.design),
                    baseline_status=result["status"],
                    baseline_mode=result["mode"],
                    baseline_voltage=result["voltage"],
                    baseline_rho0_over_a=result["rho0_over_a"],
                    baseline_rho_min_over_a=result["rho_min_over_a"],
                    baseline_detail=str(result.get("detail", "")),
                    baseline_seconds=result["time_s"],
                    baseline_rtol=rtol,
                )
                out.append(record)
                if progress:
                    progress(record)
        return out

    with ThreadPoolExecutor(max_workers=workers) as pool:
        parts = list(pool.map(work, chunks))
    return [r for part in parts for r in part]


def run_census(
    count: int = CENSUS_SIZE,
    seed: int = CENSUS_SEED,
    *,
    baseline_sample: int = BASELINE_SAMPLE,
    baseline_rtol: float = BASELINE_RTOL,
    baseline_timeout: float | None = BASELINE_TIMEOUT,
    tension_loss: str = "anywhere",
    workers: int = 2,
    out: str | Path | None = DEFAULT_PATH,
    reuse_baseline: bool = True,
    progress=None,
    bar: bool = False,
    model: str = "gent",
) -> pd.DataFrame:
    """Run the census (or load what can be reused) and write it to ``out`` (Parquet).

    Baseline rows already in ``out`` for the same design, tension reading and ``baseline_rtol``
    are reused (the baseline does not change when delens does), so re-running the census after
    a change of delens costs only the new baseline runs. delens runs on ``workers`` threads
    (``bar``: with a progress bar), the baseline in ``workers`` processes.
    """
    if baseline_sample < 0:
        raise ValueError(f"baseline_sample must be >= 0, got {baseline_sample}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    designs = draw_designs(count, seed, model=model)
    solved = solve_delens(designs, tension_loss=tension_loss, workers=workers, bar=bar)
    frame = designs.merge(solved, on="design")
    rng = np.random.default_rng(seed + 1)
    no_result = frame.delens_status != "converged"
    others = frame.index[~no_result].to_numpy()
    sample = rng.choice(others, size=min(baseline_sample, others.size), replace=False) if others.size else np.array([], int)
    frame["baseline_reason"] = ""
    frame.loc[no_result, "baseline_reason"] = "no_delens_result"
    frame.loc[sample, "baseline_reason"] = "random_sample"
    cached = pd.DataFrame()
    if reuse_baseline and out is not None and Path(out).exists():
        old = pd.read_parquet(out)
        keep = (old.baseline_status.notna()) & (old.baseline_rtol == baseline_rtol) & (old.tension_loss == tension_loss)
        old = old[keep]
        key = ["design", "prestretch", "volume", "size", "jlim"] + [c for c in MATERIAL_COLUMNS if c in old]
        same = old.merge(frame[key], on=key)
        cached = same[[c for c in same.columns if c.startswith("baseline_") and c != "baseline_reason"] + ["design"]]
        # Designs a baseline was run for earlier (e.g. without a delens result then) stay compared.
        earlier = frame.design.isin(cached.design) & (frame.baseline_reason == "")
        frame.loc[earlier, "baseline_reason"] = "earlier_run"
    wanted = frame[frame.baseline_reason != ""]
    todo = wanted[~wanted.design.isin(cached.design if not cached.empty else [])]
    rows = baseline_rows(
        todo, tension_loss=tension_loss, rtol=baseline_rtol, timeout=baseline_timeout, workers=workers, progress=progress
    )
    baseline = pd.concat([cached, pd.DataFrame(rows)], ignore_index=True) if rows or not cached.empty else pd.DataFrame()
    if not baseline.empty:
        frame = frame.merge(baseline, on="design", how="left")
    else:
        for column in ("status", "mode", "detail"):
            frame[f"baseline_{column}"] = None
        for column in ("voltage", "rho0_over_a", "rho_min_over_a", "seconds", "rtol"):
            frame[f"baseline_{column}"] = math.nan
    frame["tension_loss"] = tension_loss
    frame["seed"] = seed
    frame["baseline_timeout"] = math.nan if baseline_timeout is None else float(baseline_timeout)
    for q in COMPARED:
        d, b = frame[f"delens_{q}"], frame[f"baseline_{q}"]
        frame[f"difference_{q}"] = (d - b).abs() / b.abs()
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        frame.to_parquet(out, index=False)
    return frame


def load_census(path: str | Path = DEFAULT_PATH) -> pd.DataFrame:
    """The census written by :func:`run_census`."""
    return pd.read_parquet(path)


def _reason(row) -> str:
    """The physical or numerical reason for a design without a result in one solver."""
    if row.delens_status != "converged":
        text = f"delens: {row.delens_status}"
        if row.delens_continuation_end not in ("converged", "not_started"):
            text += f" (ramp ended: {row.delens_continuation_end})"
    else:
        text = f"delens: {row.delens_mode} at {row.delens_voltage:.6g}"
    base = row.baseline_status if isinstance(row.baseline_status, str) else "not run"
    text += f"; baseline: {base}"
    if isinstance(row.baseline_detail, str) and row.baseline_detail:
        text += f" ({row.baseline_detail})"
    return text


def physical_reason(row) -> str:
    """Why delens ends a design without a failure point, in the model's terms."""
    end = row.delens_continuation_end
    if row.delens_status == "gent_limit":
        if end == "not_started":
            return "Gent limit reached at rest: the membrane cannot hold the volume"
        return "Gent limit reached under voltage before LT or EB"
    if row.delens_status == "locking_stretch":
        if end == "not_started":
            return "locking stretch reached at rest: the membrane cannot hold the volume"
        return "locking stretch reached under voltage before LT or EB"
    if row.delens_status == "electromechanical_instability":
        return "the branch ends singular (ds1/dl1 -> 0) before LT or EB, not located"
    if row.delens_status == "no_failure_found":
        return "no failure below the voltage ceiling"
    if row.delens_status == "inaccurate":
        return "solved, but the accuracy target not met by the cap of the ladder"
    if end == "not_started":
        return "rest state not found"
    return "the voltage search stopped (numerical: not resolved by the meshes of the ladder)"


def material_text(row) -> str:
    """The material of a census row in a few characters (``J_lim 120``, ``C2/(C1+C2) 0.31``, ...)."""
    model = getattr(row, "model", "gent")
    if model == "mooney_rivlin":
        return f"C2/(C1+C2) {row.c2_fraction:.3g}"
    if model == "arruda_boyce":
        return f"lambda_L {row.locking_stretch:.4g}"
    if model == "ogden":
        return f"alpha_1 {row.ogden_alpha_1:.3g}, I2 share {row.ogden_second_fraction:.3g}"
    return f"J_lim {row.jlim:.4g}"


#: How far below a delens EMI (relative) the baseline's continuation may stop for the two to
#: agree: the baseline steps towards the instability and stops where its corrector fails, just
#: below it (the tests of the frame and interior ends allow 1e-5 absolute, looser at these phi).
EMI_GAP = 1e-5
_STOPPED = re.compile(r"continuation stopped at phi = ([0-9.eE+-]+)")


def baseline_stopped_voltage(detail) -> float:
    """The phi where the baseline's continuation stopped, from its ``detail`` text (6
    significant digits, as the census stores it); NaN if it did not stop short."""
    match = _STOPPED.search(detail) if isinstance(detail, str) else None
    return float(match.group(1)) if match else math.nan


def emi_checks(checked: pd.DataFrame) -> pd.DataFrame:
    """The designs delens ends converged at the electromechanical instability whose baseline
    stopped on it: the stopping voltage ``stopped`` (6 digits), ``gap`` = (EMI - stopped) / EMI
    and ``agree``: the stopping voltage's rounding interval (half a unit of its 6th digit) meets
    ``[EMI (1 - EMI_GAP), EMI]`` (the baseline's solutions lie below the maximum of phi)."""
    emi = checked[
        (checked.delens_status == "converged")
        & (checked.delens_mode == "EMI")
        & (checked.baseline_status == "electromechanical_instability")
    ].copy()
    stopped = np.array([baseline_stopped_voltage(d) for d in emi.baseline_detail], dtype=np.float64)
    emi["stopped"] = stopped
    # Half a unit of the 6th significant digit on each side; below a power of ten (a stop
    # printed "0.1" may be 0.09999995) the lower side is the decade below's.
    with np.errstate(divide="ignore", invalid="ignore"):
        above = 0.5 * 10.0 ** (np.floor(np.log10(stopped)) - 5.0)
        below = 0.5 * 10.0 ** (np.floor(np.log10(stopped * (1.0 - 1e-9))) - 5.0)
    emi["gap"] = (emi.delens_voltage - emi.stopped) / emi.delens_voltage
    low, high = stopped - below, stopped + above
    emi["agree"] = (low <= emi.delens_voltage) & (high >= emi.delens_voltage * (1.0 - EMI_GAP))
    return emi


def one_sided_designs(checked: pd.DataFrame, emi: pd.DataFrame) -> pd.DataFrame:
    """The designs where one solver converges and the other does not, less the delens EMI ends
    that agree with the baseline's stopping voltage (``emi``, :func:`emi_checks`): a disagreeing
    one stays listed."""
    one_sided = checked[(checked.delens_status == "converged") != (checked.baseline_status == "converged")]
    return one_sided[~one_sided.design.isin(emi.design[emi.agree])]


def census_tables(frame: pd.DataFrame) -> str:
    """Markdown: statuses by region, the baseline comparison, the one-sided designs."""
    lines = []
    rtols = sorted(set(frame.baseline_rtol.dropna()))
    timeout = frame["baseline_timeout"].iloc[0] if "baseline_timeout" in frame else math.nan
    model = frame["model"].iloc[0] if "model" in frame else "gent"
    lines.append(
        f"Census of the {model} model: {len(frame)} designs (seed {int(frame.seed.iloc[0])}), tension loss {frame.tension_loss.iloc[0]}; "
        f"delens at its default settings; scipy baseline at rtol {', '.join(f'{r:g}' for r in rtols) or '-'}, "
        f"stopped after {timeout:g} s wall time per design. delens search paths: "
        + ", ".join(f"{k} {v}" for k, v in frame.delens_search.value_counts().items())
        + "\n"
    )
    counts = pd.crosstab(frame.region, frame.delens_status)
    lines.append("Statuses of delens by region (counts):\n")
    lines.append("| region | " + " | ".join(counts.columns) + " | designs |")
    lines.append("|---|" + "---|" * (len(counts.columns) + 1))
    for region, row in counts.iterrows():
        lines.append(f"| {region} | " + " | ".join(str(int(v)) for v in row) + f" | {int(row.sum())} |")
    total = counts.sum()
    lines.append("| all | " + " | ".join(str(int(v)) for v in total) + f" | {int(total.sum())} |")
    checked = frame[frame.baseline_status.notna()]
    both = checked[(checked.delens_status == "converged") & (checked.baseline_status == "converged")]
    lines.append("")
    lines.append(
        f"Baseline runs: {len(checked)} ({int((checked.baseline_reason == 'no_delens_result').sum())} designs without a "
        f"delens result, {int((checked.baseline_reason == 'random_sample').sum())} random others, "
        f"{int((checked.baseline_reason == 'earlier_run').sum())} run earlier); "
        f"baseline statuses: " + ", ".join(f"{k} {v}" for k, v in checked.baseline_status.value_counts().items())
    )
    if len(both):
        same_mode = (both.delens_mode == both.baseline_mode).mean()
        worst = {q: float(both[f"difference_{q}"].max()) for q in COMPARED}
        lines.append(
            f"Both converged: {len(both)}; same mode in {same_mode:.1%}; worst relative difference "
            + ", ".join(f"{q} {v:.2g}" for q, v in worst.items())
            + f" (asked: same mode within {AGREEMENT:g})"
        )
    emi = emi_checks(checked)
    one_sided = one_sided_designs(checked, emi)
    mismatched = both[
        (both.delens_mode != both.baseline_mode) | (both[[f"difference_{q}" for q in COMPARED]].max(axis=1) > AGREEMENT)
    ]
    lines.append("")
    lines.append(
        f"delens EMI (converged) where the baseline's continuation stops on the instability: {len(emi)}; "
        f"stopping voltage within {EMI_GAP:g} below the EMI (relative; to the 6 digits of the baseline's detail): "
        f"{int(emi.agree.sum())}" + (f", largest gap {emi.gap.abs().max():.2g}" if len(emi) else "")
    )
    for row in emi[~emi.agree].itertuples():
        lines.append(
            f"- design {row.design} (b/B {row.prestretch:.4g}, v/a^3 {row.volume:.4g}, B/A {row.size:.4g}, {material_text(row)}): "
            f"delens EMI {row.delens_voltage:.9g}, baseline stopped at {row.stopped:.6g}"
        )
    lines.append("")
    lines.append(f"Designs where one solver finds a result and the other does not: {len(one_sided)}")
    if len(one_sided):
        lines.append("")
        lines.append("| design | b/B | v/a^3 | B/A | material | reason |")
        lines.append("|---|---|---|---|---|---|")
        for row in one_sided.itertuples():
            lines.append(
                f"| {row.design} | {row.prestretch:.4g} | {row.volume:.4g} | {row.size:.4g} | {material_text(row)} | {_reason(row)} |"
            )
    lines.append("")
    lines.append(f"Designs where both converge but disagree (mode, or > {AGREEMENT:g} relative): {len(mismatched)}")
    for row in mismatched.itertuples():
        lines.append(
            f"- design {row.design} (b/B {row.prestretch:.4g}, v/a^3 {row.volume:.4g}, B/A {row.size:.4g}, {material_text(row)}): "
            f"delens {row.delens_mode} {row.delens_voltage:.9g}, baseline {row.baseline_mode} {row.baseline_voltage:.9g}"
        )
    neither = checked[(checked.delens_status != "converged") & (checked.baseline_status != "converged")]
    lines.append("")
    lines.append(f"Designs where neither finds a failure point: {len(neither)}")
    if len(neither):
        reasons = neither.apply(
            lambda r: f"{physical_reason(r)} (delens {r.delens_status} / baseline {r.baseline_status})", axis=1
        ).value_counts()
        for reason, n in reasons.items():
            lines.append(f"- {n}: {reason}")
    return "\n".join(lines)
