"""Numerical stability on stiff and extreme designs, with the work-precision machinery.

Cases (issue 4, item 5): Gent stress lock-up (``J_lim`` just above the invariant of the
prestretch, ``I = 2 l^2 + l^-4 - 3``, eq 16), prestretch 6 (failure by electrical breakdown),
tiny and large volumes ``v/a^3 = 0.005, 0.5``, short and long actuators ``B/A = 1.2, 10``, and
the neo-Hookean limit ``J_lim = inf``. For each: the fixed-step ladder, the scipy baseline at
its tightest tolerance and the Richardson extrapolation as references, the smallest step count
from which every finer rung is within ``target`` (relative) of the reference, the error at the
default settings, and every run's named status.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import pandas as pd

from delens.design import Design, prestretch_invariant
from delens.solver import DEFAULT_SETTINGS, Settings, failure_limit
from delens.studies.workprecision import (
    SOLVER_BASELINE,
    SOLVER_GRADED,
    BaselineRunner,
    error_table,
    references,
    run_fixed_step,
)

STABILITY_STEPS = (4, 8, 16, 32, 64, 128, 256, 512, 1024)
STABILITY_RTOL = 1e-12
TARGET = 1e-6
#: Wall seconds after which a baseline run is stopped (status "timeout").
BASELINE_TIMEOUT = 600.0


@dataclass(frozen=True)
class Case:
    name: str
    design: Design
    note: str = ""


def stability_cases() -> list[Case]:
    """The stiff and extreme cases; all others as the base cell b/B=4, v/a^3=0.16, B/A=2.76."""
    invariant_4 = prestretch_invariant(4.0)
    base = dict(prestretch=4.0, volume=0.16, size=2.76)
    return [
        Case("base cell", Design(**base), "reference point"),
        Case(
            "lock-up, Jlim = 1.05 I",
            Design(**{**base, "jlim": 1.05 * invariant_4}),
            f"I(b/B=4) = {invariant_4:.2f}: Gent stress lock-up",
        ),
        Case("lock-up, Jlim = 1.2 I", Design(**{**base, "jlim": 1.2 * invariant_4}), "stiffening"),
        Case(
            "prestretch 6 (breakdown)",
            Design(prestretch=6.0, volume=0.16, size=2.76),
            f"I(b/B=6) = {prestretch_invariant(6.0):.1f} of Jlim 120; fails by EB",
        ),
        Case("prestretch 6, v/a^3 = 0.22", Design(prestretch=6.0, volume=0.22, size=2.76), "worst table cell"),
        Case("v/a^3 = 0.005", Design(**{**base, "volume": 0.005}), "nearly flat lens, rho huge"),
        Case("v/a^3 = 0.5", Design(**{**base, "volume": 0.5}), "deep cap"),
        Case("B/A = 1.2", Design(**{**base, "size": 1.2}), "short actuator"),
        Case("B/A = 10", Design(**{**base, "size": 10.0}), "long actuator"),
        Case("Jlim = inf", Design(**{**base, "jlim": math.inf}), "neo-Hookean"),
    ]


def run_stability(
    cases=None,
    *,
    steps=STABILITY_STEPS,
    rtol: float = STABILITY_RTOL,
    target: float = TARGET,
    default_settings: Settings | None = None,
    baseline: bool = True,
    tension_loss: str = "anywhere",
    baseline_timeout: float | None = BASELINE_TIMEOUT,
    extra_settings=(),
    progress=None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run every case; returns ``(summary, errors)``: one summary row per case, and the long
    error table (one row per solver, setting, case and quantity) as in the study.
    ``extra_settings``: further Settings (e.g. proposed defaults) whose error is reported too."""
    cases = stability_cases() if cases is None else list(cases)
    # The fixed-step defaults (20/32): the column "error at 20/32" is one solve at that mesh.
    default_settings = replace(DEFAULT_SETTINGS, rtol=None) if default_settings is None else default_settings
    steps = tuple(sorted({int(n) for n in steps}))
    failure_limit(cases[0].design)  # compile before timing
    designs = [c.design for c in cases]
    fixed_rows, base_rows, default_rows = [], [], []
    runner = BaselineRunner(baseline_timeout if baseline else None)
    for cell, case in enumerate(cases):
        for n in steps:
            row = run_fixed_step(
                case.design,
                Settings(
                    steps=n,
                    actuator_steps=n,
                    grading=default_settings.grading,
                    tolerance=default_settings.tolerance,
                    max_iterations=default_settings.max_iterations,
                    rtol=None,
                ),
                cell=cell,
                tension_loss=tension_loss,
                repeats=1,
            )
            fixed_rows.append(row)
            if progress:
                progress(row)
        default_rows.append(
            run_fixed_step(case.design, default_settings, cell=cell, tension_loss=tension_loss, repeats=5, solver="rk45_default")
        )
        for extra in extra_settings:
            default_rows.append(
                run_fixed_step(case.design, extra, cell=cell, tension_loss=tension_loss, repeats=5, solver=_extra_name(extra))
            )
        if baseline:
            row = runner(case.design, rtol, cell=cell, tension_loss=tension_loss)
            base_rows.append(row)
            if progress:
                progress(row)
    runner.close()
    fixed = pd.DataFrame(fixed_rows)
    base = pd.DataFrame(base_rows) if base_rows else None
    refs = references(fixed, base, designs, richardson_steps=256)
    runs = pd.concat([fixed, pd.DataFrame(default_rows)] + ([base] if base is not None else []), ignore_index=True)
    errors = error_table(runs, refs)
    errors["case"] = errors.cell.map(lambda c: cases[c].name)
    summary = [_summarise(cell, case, errors, refs, steps, target, extra_settings) for cell, case in enumerate(cases)]
    return pd.DataFrame(summary), errors


def _extra_name(settings: Settings) -> str:
    return f"rk45_{settings.steps}_{settings.actuator_steps}"


def _worst(errors: pd.DataFrame) -> float:
    if errors.empty or errors.error.isna().any():
        return math.nan
    return float(errors.error.max())


def _summarise(cell: int, case: Case, errors: pd.DataFrame, refs: pd.DataFrame, steps, target: float, extra_settings=()) -> dict:
    mine = errors[errors.cell == cell]
    ladder = mine[mine.solver == SOLVER_GRADED]
    statuses = ladder.groupby("steps").status.first()
    failed = {int(n): s for n, s in statuses.items() if s != "converged"}
    worst = {int(n): _worst(g) for n, g in ladder.groupby("steps")}
    converged_from = None
    for n in sorted(worst, reverse=True):  # the smallest N from which every finer rung is within target
        if worst[n] <= target:
            converged_from = n
        else:
            break
    default = mine[mine.solver == "rk45_default"]
    base = mine[mine.solver == SOLVER_BASELINE]
    ref = refs[refs.cell == cell].set_index("quantity")
    default_first = default.iloc[0] if len(default) else None
    base_first = base.iloc[0] if len(base) else None
    extras = {}
    for extra in extra_settings:
        rows = mine[mine.solver == _extra_name(extra)]
        extras[f"error_{extra.steps}_{extra.actuator_steps}"] = _worst(rows)
        extras[f"status_{extra.steps}_{extra.actuator_steps}"] = rows.status.iloc[0] if len(rows) else "not_run"
    return dict(
        case=case.name,
        note=case.note,
        prestretch=case.design.prestretch,
        volume=case.design.volume,
        size=case.design.size,
        jlim=case.design.jlim,
        default_status=default_first.status if default_first is not None else "not_run",
        mode=default_first["mode"] if default_first is not None else "none",
        voltage=float(ref.loc["voltage", "reference"]),
        rho0_over_a=float(ref.loc["rho0_over_a", "reference"]),
        rho_min_over_a=float(ref.loc["rho_min_over_a", "reference"]),
        reference_kind=str(ref.loc["voltage", "reference_kind"]),
        ladder_failures="; ".join(f"N={n}: {s}" for n, s in failed.items()) or "none",
        converged_from_steps=converged_from if converged_from is not None else -1,
        default_error=_worst(default),
        default_time_ms=1e3 * float(default_first.time_s) if default_first is not None else math.nan,
        baseline_status=base_first.status if base_first is not None else "not_run",
        baseline_time_s=float(base_first.time_s) if base_first is not None else math.nan,
        reference_difference=float(ref.reference_difference.max()) if ref.reference_difference.notna().all() else math.nan,
        worst_error_by_steps=" ".join(f"{n}:{worst[n]:.0e}" for n in sorted(worst)),
        **extras,
    )


def _fmt(value: float, spec: str) -> str:
    return format(value, spec) if isinstance(value, (int, float)) and math.isfinite(value) else "n/a"


def markdown_table(summary: pd.DataFrame, settings: Settings | None = None, target: float = TARGET) -> str:
    """The stability table in Markdown (results/stability.md, shown in docs/accuracy.md). Errors
    are the worst relative error over rho0/a, phi_fail and rho_min/a against the reference
    (baseline at rtol 1e-12)."""
    settings = DEFAULT_SETTINGS if settings is None else settings
    extra = [c[len("error_") :] for c in summary.columns if c.startswith("error_")]
    head = (
        f"| case | b/B | v/a^3 | B/A | Jlim | status (mode) at defaults | phi_fail | rho_min/a | "
        f"within {target:.0e} from N | error at {settings.steps}/{settings.actuator_steps} | "
        + "".join(f"error at {e.replace('_', '/')} | " for e in extra)
        + f"failed rungs | baseline (rtol {STABILITY_RTOL:.0e}) | baseline vs Richardson | ms/solve |"
    )
    lines = [head, "|" + "|".join("---" for _ in range(head.count("|") - 1)) + "|"]
    for _, r in summary.iterrows():
        jlim = "inf" if math.isinf(r.jlim) else f"{r.jlim:.4g}"
        within = f"{int(r.converged_from_steps)}" if r.converged_from_steps > 0 else "never"
        extras = "".join(f"{_fmt(r['error_' + e], '.1e')} | " for e in extra)
        lines.append(
            f"| {r.case} | {r.prestretch:g} | {r.volume:g} | {r['size']:g} | {jlim} | {r.default_status} ({r['mode']}) | "
            f"{_fmt(r.voltage, '.6f')} | {_fmt(r.rho_min_over_a, '.5g')} | {within} | {_fmt(r.default_error, '.1e')} | {extras}"
            f"{r.ladder_failures} | {r.baseline_status} | {_fmt(r.reference_difference, '.0e')} | {_fmt(r.default_time_ms, '.2f')} |"
        )
    return "\n".join(lines)
