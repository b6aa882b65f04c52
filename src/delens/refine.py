"""Per-design mesh refinement to an accuracy target (the accuracy contract, issue 10).

The fixed-step solver stays fixed-step within a solve; the mesh is chosen per design. A design
is first solved at the starting mesh (``Settings.steps``, ``Settings.actuator_steps``: the cheap
defaults). It is accepted when its error estimate is at most the target ``rtol``; otherwise the
mesh is doubled (lens and actuator steps together) and the design solved again, up to
``max_refinement`` times the starting mesh. What cannot be brought below the target there is
reported as ``status = "inaccurate"`` with its estimate (numbers kept, at the finest mesh).

The estimate of a level, for the reported quantities rho0/a, phi_fail and rho_min/a
(worst relative error of the three):

- ``SAFETY`` times the embedded Dormand-Prince estimate of the final solve (the screen: free);
- where the level below was solved too, converged, with the same failure mode, and either
  the screen is within ``DIFFERENCE_GATE`` of the target or the two levels below converged
  with that mode too and the differences shrink by at least ``RATIO_GATE`` per level: the
  smaller of the screen and ``DIFFERENCE_FACTOR`` times the difference between the two levels.
  The difference bounds the finer level's error where the error at least halves when the mesh
  doubles (observed order 4-5: then it over-estimates ~20x), but the census has designs where
  it does not (see ``DIFFERENCE_FACTOR``). Only the finer level's numbers are reported.

A level that fails (no convergence, a shot that hit the Gent limit, ...) is retried at twice
the mesh; a design that fails at two successive levels and never converged stops there with
the finer level's status (a neo-Hookean design's numerical failures go on to ``NUMERICAL_CAP``:
:func:`persistent_designs`). One that converged at a coarser level is refined up to the cap.
Beyond ``NUMERICAL_CAP`` (16x) only designs whose last level converged are refined. The calibration of
``SAFETY`` and the validation of both estimates against references (the scipy baseline at
rtol 1e-12, and 16x finer delens solves) are in :mod:`delens.studies.accuracy` and
``docs/accuracy_contract.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from delens._core.codes import Mode, Status

#: Factor on the embedded estimate (summed local errors of the final solve) that makes it an
#: upper bound of the reported quantities' relative error where it is used as the screen
#: (calibrated on the census of :mod:`delens.studies.accuracy`, see ``docs/accuracy_contract.md``:
#: the embedded estimate over-estimates the error 40x in the median, but by as little as 0.6x
#: (EB-limited designs, J_lim 30-60) where it is below 1e-8).
SAFETY = 1.0
#: Factor on the difference between two levels as the finer level's estimate. The error at
#: least halves per doubling on most designs (then the difference bounds the finer level's
#: error), but not on all: where loss of tension moves between an interior minimum and an end
#: of the actuator, the finer level's error was up to 3.3x the difference on the census.
DIFFERENCE_FACTOR = 4.0
#: The difference counts only where the finer level's embedded estimate is at most this many
#: times the target: on long actuators (B/A 10-19, LT) two coarse levels can agree while both
#: are off (census: the 2x error 69x the 1x-2x difference, both with embedded estimates > 1e-6).
DIFFERENCE_GATE = 10.0
#: The difference also counts, whatever the embedded estimate, where three successive levels
#: converged with one mode and their differences fall at least this much per level (the
#: asymptotic regime): the embedded estimate, the error of the 4th-order solution, grows
#: pessimistic on fine meshes (census designs at v/a^3 > 2: an embedded 3e-6 to 7e-5 at 8x
#: where 8x differs from 16x by 3e-9 to 3e-8).
RATIO_GATE = 0.125
#: Beyond this level only designs whose level below converged are refined (the accurate-enough
#: result of a solved design, not another try at a failed search: a failing search on a 32x mesh
#: costs seconds to minutes).
NUMERICAL_CAP = 16


#: Statuses that end a solve for want of resolution as often as for a physical reason: a design
#: that never converged is refined on to ``max_refinement`` while it ends with one of these
#: (census: b/B 3.692, v/a^3 2.556, B/A 1.529, neo-Hookean ends non_finite, no_convergence,
#: no_convergence at 1x, 2x, 4x and converges at 8x: LT at the frame's runaway; b/B 2.517,
#: v/a^3 4.738, B/A 4.736, J_lim 964 ends gent_limit at 1x and 2x and converges at 8x), and stops
#: after two failed levels otherwise (no_failure_found, loss of tension at rest, ...).
NUMERICAL_FAILURES = (
    Status.GENT_LIMIT,
    Status.LOCKING_STRETCH,
    Status.NO_CONVERGENCE,
    Status.NON_FINITE,
    Status.WORK_LIMIT,
    Status.ELECTROMECHANICAL_INSTABILITY,
)


def numerical_failure(codes) -> np.ndarray:
    """Which status codes are :data:`NUMERICAL_FAILURES`."""
    return np.isin(np.asarray(codes), NUMERICAL_FAILURES)


@dataclass(frozen=True)
class LevelResult:
    """What the refinement needs from the solves of one mesh level (arrays over designs):
    ``converged`` (bool), ``mode`` (int), ``quantities`` ((n, 3): rho0, phi_fail, rho_min in any
    fixed scale), ``embedded`` (the embedded error estimate; NaN where not converged) and
    ``numerical`` (bool: a failure that a finer mesh may cure, :data:`NUMERICAL_FAILURES`;
    ``None`` counts none as such), ``reach`` (the voltage the search got to: the ramp's end
    voltage; NaN where unknown) and ``work`` (the integrator steps the level's solve spent:
    shots times their mesh; ``None``: not counted)."""

    converged: np.ndarray
    mode: np.ndarray
    quantities: np.ndarray
    embedded: np.ndarray
    numerical: np.ndarray | None = None
    reach: np.ndarray | None = None
    work: np.ndarray | None = None


def relative_difference(coarse: np.ndarray, fine: np.ndarray) -> np.ndarray:
    """Worst relative difference over the columns, row by row (0 where both are 0)."""
    scale = np.abs(fine)
    diff = np.abs(coarse - fine)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(diff == 0.0, 0.0, diff / scale)
    return np.max(rel, axis=1)


def estimate(
    level: LevelResult,
    previous: LevelResult | None,
    safety: float = SAFETY,
    difference_factor: float = DIFFERENCE_FACTOR,
    rtol: float = math.inf,
    difference_gate: float = DIFFERENCE_GATE,
    earlier: LevelResult | None = None,
    ratio_gate: float = RATIO_GATE,
) -> np.ndarray:
    """The error estimate of each design at ``level`` (inf where it did not converge); the
    level difference is used where ``level.embedded <= difference_gate * rtol``, or where the
    level ``earlier`` (below ``previous``) converged too, with the same mode, and the
    difference to ``previous`` is at most ``ratio_gate`` times the one before it."""
    screen = np.where(level.converged, safety * level.embedded, math.inf)
    screen = np.where(np.isfinite(screen), screen, math.inf)
    if previous is None:
        return screen
    same = level.converged & previous.converged & (level.mode == previous.mode)
    step = relative_difference(previous.quantities, level.quantities)
    pair = same & (level.embedded <= difference_gate * rtol)
    if earlier is not None:
        before = relative_difference(earlier.quantities, previous.quantities)
        with np.errstate(invalid="ignore"):
            shrinking = same & earlier.converged & (earlier.mode == level.mode) & (step <= ratio_gate * before)
        pair = pair | shrinking
    difference = np.where(pair, difference_factor * step, math.inf)
    difference = np.where(np.isfinite(difference), difference, math.inf)
    return np.minimum(screen, difference)


@dataclass
class Plan:
    """The outcome of :func:`refine` per design: the mesh factor it stopped at, its estimate,
    whether it met the target, the factors that were solved (for the cost), and whether its
    refinement was cut by the design's work budget (``exhausted``: it would have gone on)."""

    factor: np.ndarray
    estimate: np.ndarray
    accurate: np.ndarray
    solved_levels: np.ndarray  # number of levels solved per design
    exhausted: np.ndarray | None = None


def refine(
    solve,
    n: int,
    rtol: float,
    max_refinement: int,
    safety: float = SAFETY,
    difference_factor: float = DIFFERENCE_FACTOR,
    budget: float = math.inf,
    persistent: np.ndarray | None = None,
) -> Plan:
    """Drive the refinement: ``solve(factor, rows)`` solves the designs ``rows`` (an index
    array) at ``factor`` times the starting mesh, keeps the full outputs itself and returns a
    :class:`LevelResult` for those rows. Returns the :class:`Plan`; the caller then takes each
    design's output at ``plan.factor``. ``budget``: the integrator steps a design may spend
    over its levels (:data:`DESIGN_STEP_BUDGET`; counted from ``LevelResult.work``): one that
    has spent them and whose last level failed is not refined further (``plan.exhausted``).
    ``persistent`` (bool per design, None: none): designs whose numerical failures are refined
    on to ``NUMERICAL_CAP`` whether or not their search progresses (:func:`persistent_designs`)."""
    spent = np.zeros(n)
    exhausted = np.zeros(n, dtype=np.bool_)
    factor = np.ones(n, dtype=np.int64)
    best = np.full(n, math.inf)
    accurate = np.zeros(n, dtype=np.bool_)
    solved = np.zeros(n, dtype=np.int64)
    rows = np.arange(n)
    level = solve(1, rows)
    solved[rows] += 1
    if level.work is not None:
        spent[rows] += level.work
    est = estimate(level, None, safety, difference_factor, rtol)
    best[rows] = est
    accurate[rows] = est <= rtol
    failed_before = ~level.converged
    ever_converged = level.converged.copy()
    # The reported level's mode and phi (its finest converged level), for fold_reach_bound.
    reported_mode = np.asarray(level.mode).copy()
    reported_voltage = np.asarray(level.quantities[:, 1], dtype=np.float64).copy()
    previous = level
    earlier = None
    current = 1
    pending = ~accurate
    while current * 2 <= max_refinement and np.any(pending[rows]):
        keep = pending[rows]
        rows, previous = rows[keep], _take(previous, keep)
        earlier = None if earlier is None else _take(earlier, keep)
        failed_before, ever_converged = failed_before[keep], ever_converged[keep]
        current *= 2
        level = solve(current, rows)
        solved[rows] += 1
        if level.work is not None:
            spent[rows] += level.work
        est = estimate(level, previous, safety, difference_factor, rtol, earlier=earlier)
        # A level that fails after a coarser one converged does not replace it: the design
        # reports its finest converged level (inaccurate, numbers kept) unless a finer one converges.
        update = level.converged | ~ever_converged
        factor[rows[update]] = current
        best[rows[update]] = est[update]
        accurate[rows[update]] = est[update] <= rtol
        reported_mode[rows[update]] = np.asarray(level.mode)[update]
        reported_voltage[rows[update]] = np.asarray(level.quantities[:, 1])[update]
        kept = ~update & (reported_mode[rows] == Mode.EMI)
        if level.reach is not None and np.any(kept):
            bound = fold_reach_bound(reported_voltage[rows], level.reach, difference_factor)
            best[rows[kept]] = np.fmax(best[rows[kept]], bound[kept])
        # A design that failed at two successive levels and never converged stops unless its
        # failure is a numerical one (NUMERICAL_FAILURES) whose search got further than at the
        # coarser level (_progressing); one that converged at a coarser level
        # goes on to the cap (census: converged LT at 1x, gent_limit at 2x,
        # electromechanical_instability at 4x, LT at 8x).
        stop = (~level.converged) & failed_before & ~ever_converged & ~_progressing(level, previous, current)
        if persistent is not None and level.numerical is not None and current < NUMERICAL_CAP:
            stop = stop & ~(persistent[rows] & level.numerical)
        if current >= NUMERICAL_CAP:
            stop = stop | ~level.converged
        pending[rows] = ~accurate[rows] & ~stop
        if current * 2 <= max_refinement and level.work is not None:  # the budget cuts what the ladder would go on with
            over = pending[rows] & ~level.converged & (spent[rows] >= budget)
            exhausted[rows[over]] = True
            pending[rows[over]] = False
            # A fold (EMI) not yet accurate is not refined where the next level (at least
            # FOLD_LEVEL_GROWTH times this one's work) would take the design past the budget:
            # it stays `inaccurate` at this level (issue 25, item 5: the fold of each fixed-step
            # mesh converges at second order, 4x the work per level beyond 2x).
            fold = pending[rows] & level.converged & (level.mode == Mode.EMI)
            fold &= spent[rows] + FOLD_LEVEL_GROWTH * level.work > budget
            pending[rows[fold]] = False
        failed_before = ~level.converged
        ever_converged = ever_converged | level.converged
        earlier = previous
        previous = level
    return Plan(factor=factor, estimate=best, accurate=accurate, solved_levels=solved, exhausted=exhausted)


def fold_reach_bound(fold_voltage, reach, difference_factor: float = DIFFERENCE_FACTOR) -> np.ndarray:
    """The estimate a reported end of the branch (mode EMI at ``fold_voltage``, a coarser level's)
    is at least, where a finer level failed after reaching ``reach``: that level's branch goes on
    past the reported end, so the two levels differ by at least ``(reach - phi) / phi``, counted
    as a level difference (``difference_factor`` times it); 0 where the finer level stopped
    short of it or its reach is unknown. Census design 1820 (b/B 6.72, v/a^3 3.65, B/A 1.75,
    J_lim 1322): EMI at 0.1211 on 1x with an estimate of 1.3e-2, while 4x, 8x, 16x reach 0.1378,
    0.1387, 0.1389 and fail."""
    with np.errstate(invalid="ignore"):
        gap = (np.asarray(reach, dtype=np.float64) - fold_voltage) / fold_voltage
    return np.where(gap > 0.0, difference_factor * gap, 0.0)


def persistent_designs(designs) -> np.ndarray:
    """The designs (``DESIGN_DTYPE`` records) whose numerical failures :func:`refine` takes on to
    ``NUMERICAL_CAP``: the neo-Hookean ones (Gent with ``1/J_lim = 0``, the runaway corner's
    model, issue 25, item 4). In that corner a junction boundary layer the coarse actuator meshes
    do not resolve makes the search fail, and reach less, at 4x and 8x where 16x converges (b/B
    15.58, v/a^3 13.26, B/A 56.92: work_limit, work_limit, non_finite, non_finite at 1x-8x, EB
    at 16x within 7.8e-8 of the scipy baseline; docs/model.md, "The runaway corner, measured")."""
    from delens._core.codes import Model

    material = designs["material"]
    return (np.asarray(material["model"]) == Model.GENT) & (np.asarray(material["parameters"])[:, 0] == 0.0)


def _progressing(level: LevelResult, previous: LevelResult, current: int) -> np.ndarray:
    """A numerical failure that goes on to the next level: always up to 4x (the first level
    with the finer actuator ladder: b/B 2.513, v/a^3 2.266, B/A 9.93, J_lim 860 ends
    no_convergence at 1x and 2x, at phi 0.3991 and 0.3988, and converges at 4x), beyond that
    only while its search reaches a higher voltage than at the coarser level (by more than 1e-6
    relative; census: b/B 3.692, v/a^3 2.556, B/A 1.529, neo-Hookean, on the old ladder:
    non_finite at phi 0.2597, no_convergence at 0.2676 and 0.2709, then LT)."""
    if level.numerical is None or level.reach is None or previous.reach is None:
        return np.zeros(level.converged.shape, dtype=np.bool_)
    with np.errstate(invalid="ignore"):
        further = level.reach > previous.reach * (1.0 + 1e-6)
    return level.numerical & (further | (current < 4))


def _take(level: LevelResult, keep: np.ndarray) -> LevelResult:
    numerical = None if level.numerical is None else level.numerical[keep]
    reach = None if level.reach is None else level.reach[keep]
    return LevelResult(level.converged[keep], level.mode[keep], level.quantities[keep], level.embedded[keep], numerical, reach)


#: A level's work over the coarser level's beyond 2x (the actuator steps x4), for the budget of
#: a fold's refinement (:func:`refine`).
FOLD_LEVEL_GROWTH = 4.0
#: The integrator steps (shots times their mesh, over every level solved) after which a design
#: whose last level failed is not refined further (:func:`refine`'s ``budget``): about 2 s of
#: one thread at ~0.3 us a step. It ends ``work_limit`` if no level converged, else
#: ``inaccurate`` at its finest converged level.
DESIGN_STEP_BUDGET = 6_000_000
#: A refinement level above the starting mesh may spend this many Newton iterations (the
#: kernels' budget at that mesh, ``newton.iteration_budget``; nominal steps: 3 lens and 2
#: actuator shots an iteration), and at most LEVEL_STEPS integrator steps, or
#: CONVERGED_LEVEL_STEPS for a design whose last level converged (it starts from that level's
#: solution; where that start fails its checks, a cold search may need more). Census
#: (``benchmarks/hard_designs.py``): the first level that converges after failed ones took
#: 15-200 iterations (design 1422: 197 at 16x, 3.4 M nominal steps; its 32x ramp 91, 6.1 M),
#: the failed ones 3 000-10 000 before the kernels' own budget (25 M steps) ended them.
LEVEL_ITERATIONS = 500
LEVEL_STEPS = 4_000_000
CONVERGED_LEVEL_STEPS = 10_000_000


def level_budget(steps: int, actuator_steps: int, converged_before: bool) -> int:
    """The kernels' step budget of a refinement level (mesh ``steps``/``actuator_steps``):
    :data:`LEVEL_ITERATIONS` iterations, at most :data:`LEVEL_STEPS` (or
    :data:`CONVERGED_LEVEL_STEPS` if the design's last level converged)."""
    cap = CONVERGED_LEVEL_STEPS if converged_before else LEVEL_STEPS
    return int(min(LEVEL_ITERATIONS * (3 * steps + 2 * actuator_steps), cap))


#: The work counters of a failure result, summed over the levels a refined design was solved at.
WORK_COUNTERS = ("newton_iterations", "lens_shots", "actuator_shots", "continuation_steps")


def _ramp_batch(designs, valid, blocks, starts, tension_reading, both_modes, settings, out):
    """:func:`delens._core.failure.failure_kernel` (the voltage ramp) on each design, cold (the
    failure batches' arguments; ``blocks`` and ``starts`` unused)."""
    from delens._core.failure import clear_failure, failure_kernel
    from delens._core.material import material_parameters
    from delens._core.records import DesignParameters

    for i in range(designs.shape[0]):
        if valid[i]:
            record = designs[i]
            material = material_parameters(record["material"]["model"], record["material"]["parameters"])
            design = DesignParameters(*(float(record[name]) for name in DesignParameters._fields[:-1]), material)
            failure_kernel(design, tension_reading, both_modes, settings, out[i])
        else:
            clear_failure(out[i])


def level_starts(records, designs) -> np.ndarray:
    """The starts of a finer level (``WARM_START_DTYPE``, :mod:`delens._core.batch`) from the
    coarser level's ``FAILURE_DTYPE`` records: a converged LT or EB point starts the bordered
    solve of its condition (:func:`delens._core.direct.warm_attempt`, ``predicted_voltage`` NaN:
    a level start), a fold (mode EMI, not the neo-Hookean runaway's limit B/b) the fold solve of
    :func:`delens._core.direct.fold_from_start`; anything else none (the level is solved cold,
    as a start that fails its checks)."""
    from delens._core.batch import no_starts
    from delens._core.codes import Condition

    starts = no_starts(len(records))
    converged = np.asarray(records["status"]) == Status.CONVERGED
    mode = np.asarray(records["mode"])
    fold = converged & (mode == Mode.EMI) & (np.asarray(records["voltage"]) != 1.0 / np.asarray(designs["prestretch"]))
    crossing = converged & ((mode == Mode.LT) | (mode == Mode.EB))
    take = fold | crossing
    for name in ("apex_stretch", "pressure", "frame_stretch", "voltage"):
        starts[name][take] = records[name][take]
    starts["condition"][fold] = Condition.FOLD
    starts["condition"][crossing & (mode == Mode.LT)] = Condition.LOSS_OF_TENSION
    starts["condition"][crossing & (mode == Mode.EB)] = Condition.ELECTRICAL_BREAKDOWN
    return starts


def level_of_records(part, mesh=None) -> LevelResult:
    """The :class:`LevelResult` of a level's ``FAILURE_DTYPE`` records; ``mesh`` (lens steps,
    actuator steps): the level's mesh, for the work (integrator steps) of each record."""
    work = None
    if mesh is not None:
        work = (
            np.asarray(part["lens_shots"], dtype=np.float64) * mesh[0]
            + np.asarray(part["actuator_shots"], dtype=np.float64) * mesh[1]
        )
    return LevelResult(
        converged=np.asarray(part["status"]) == Status.CONVERGED,
        mode=np.array(part["mode"]),
        quantities=np.column_stack([part["rest_rho"], part["voltage"], part["rho"]]),
        embedded=np.array(part["embedded_error"]),
        numerical=numerical_failure(part["status"]),
        reach=np.array(part["end_voltage"]),
        work=work,
    )


def failure_batch_to_target(
    designs, valid, tension_reading: int, both_modes: bool, settings, parallel: bool = False, search: str = "auto", blocks=None
):
    """The failure kernel over a batch of designs (``DESIGN_DTYPE`` records), refined per design
    to ``settings.rtol``. ``blocks``: the warm-start block label of each row (runs of equal labels;
    :mod:`delens._core.batch`), used at the starting mesh when ``settings.warm_block`` > 0; None:
    every design cold (a batch with no grid to define blocks on: results independent of how it
    is cut).

    Returns ``(out, factor, estimate, accurate)``: the ``FAILURE_DTYPE`` records (each at the
    mesh its design stopped at), the mesh factor over the starting mesh, the estimated relative
    error and whether it met the target. ``settings.rtol = None`` solves once at the starting
    mesh (``estimate`` is then the calibrated screen). Rows with ``valid`` false get ``bad_input``.
    ``search="ramp"`` solves each design by the voltage ramp alone (cold, one at a time), as
    ``delens.failure_limit(search="ramp")``. :func:`delens.failure_columns.failure_columns`
    turns the four into result columns.
    """
    from delens._core.batch import failure_batch, failure_batch_parallel, no_starts
    from delens._core.records import FAILURE_DTYPE

    if search not in ("auto", "ramp"):
        raise ValueError(f"search must be 'auto' or 'ramp', got {search!r}")
    kernel = _ramp_batch if search == "ramp" else failure_batch_parallel if parallel else failure_batch
    n = designs.shape[0]
    out = np.empty(n, FAILURE_DTYPE)
    blocks = np.arange(n, dtype=np.int64) if blocks is None else np.ascontiguousarray(blocks, dtype=np.int64)

    if settings.rtol is None:
        kernel(designs, valid, blocks, no_starts(n), tension_reading, both_modes, settings.kernel_settings(), out)
        return out, np.ones(n, dtype=np.int64), estimate(level_of_records(out), None), np.zeros(n, dtype=np.bool_)

    spent = {name: np.zeros(n, dtype=np.int64) for name in WORK_COUNTERS}

    levels = {}
    latest = np.empty(n, FAILURE_DTYPE)  # each design's record at the last level solved
    converged_last = np.zeros(n, dtype=np.bool_)  # the design's last level solved converged

    def solve(factor, rows):
        part = np.empty(len(rows), FAILURE_DTYPE)
        refined = settings.refined(factor)
        kernel_settings = refined.kernel_settings()
        starts = level_starts(latest[rows], designs[rows]) if factor > 1 else no_starts(len(rows))
        # Above the starting mesh each level searches on a budget of its own (level_budget):
        # smaller for a design whose last level failed (no start from it).
        groups = [np.ones(len(rows), dtype=np.bool_)]
        budgets = [kernel_settings.step_budget]
        if factor > 1:
            fresh = ~converged_last[rows]
            groups = [fresh, ~fresh]
            budgets = [
                level_budget(refined.steps, refined.actuator_steps, False),
                level_budget(refined.steps, refined.actuator_steps, True),
            ]
        for group, budget in zip(groups, budgets):
            if not np.any(group):
                continue
            sub = np.empty(int(np.count_nonzero(group)), FAILURE_DTYPE)
            kernel(
                designs[rows[group]],
                np.ascontiguousarray(valid[rows[group]]),
                blocks[rows[group]],
                starts[group],
                tension_reading,
                both_modes,
                kernel_settings._replace(step_budget=int(budget)),
                sub,
            )
            part[group] = sub
        converged_last[rows] = np.asarray(part["status"]) == Status.CONVERGED
        levels[factor] = (rows.copy(), part)
        latest[rows] = part
        for name in WORK_COUNTERS:
            spent[name][rows] += part[name]
        return level_of_records(part, (refined.steps, refined.actuator_steps))

    plan = refine(
        solve,
        n,
        float(settings.rtol),
        int(settings.max_refinement),
        budget=DESIGN_STEP_BUDGET,
        persistent=persistent_designs(designs),
    )
    for factor, (rows, part) in levels.items():  # each design's record at the level it reports
        take = plan.factor[rows] == factor
        out[rows[take]] = part[take]
    for name in WORK_COUNTERS:  # the work of every level solved, not only of the last one
        out[name] = spent[name]
    # A design whose refinement the budget cut and that never converged: its search ran out of
    # work (one that converged at a coarser level reports that level, inaccurate).
    out["status"][plan.exhausted & (out["status"] != Status.CONVERGED)] = Status.WORK_LIMIT
    return out, plan.factor, plan.estimate, plan.accurate
