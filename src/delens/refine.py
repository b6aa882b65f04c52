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
the finer level's status. One that converged at a coarser level is refined up to the cap.
Beyond ``NUMERICAL_CAP`` (16x) only designs whose last level converged are refined. The calibration of
``SAFETY`` and the validation of both estimates against references (the scipy baseline at
rtol 1e-12, and 16x finer delens solves) are in :mod:`delens.studies.accuracy` and
``docs/accuracy_contract.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from delens._core.codes import Status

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
    ``None`` counts none as such) and ``reach`` (the voltage the search got to: the ramp's end
    voltage; NaN where unknown)."""

    converged: np.ndarray
    mode: np.ndarray
    quantities: np.ndarray
    embedded: np.ndarray
    numerical: np.ndarray | None = None
    reach: np.ndarray | None = None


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
    whether it met the target, and the factors that were solved (for the cost)."""

    factor: np.ndarray
    estimate: np.ndarray
    accurate: np.ndarray
    solved_levels: np.ndarray  # number of levels solved per design


def refine(
    solve, n: int, rtol: float, max_refinement: int, safety: float = SAFETY, difference_factor: float = DIFFERENCE_FACTOR
) -> Plan:
    """Drive the refinement: ``solve(factor, rows)`` solves the designs ``rows`` (an index
    array) at ``factor`` times the starting mesh, keeps the full outputs itself and returns a
    :class:`LevelResult` for those rows. Returns the :class:`Plan`; the caller then takes each
    design's output at ``plan.factor``."""
    factor = np.ones(n, dtype=np.int64)
    best = np.full(n, math.inf)
    accurate = np.zeros(n, dtype=np.bool_)
    solved = np.zeros(n, dtype=np.int64)
    rows = np.arange(n)
    level = solve(1, rows)
    solved[rows] += 1
    est = estimate(level, None, safety, difference_factor, rtol)
    best[rows] = est
    accurate[rows] = est <= rtol
    failed_before = ~level.converged
    ever_converged = level.converged.copy()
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
        est = estimate(level, previous, safety, difference_factor, rtol, earlier=earlier)
        # A level that fails after a coarser one converged does not replace it: the design
        # reports its finest converged level (inaccurate, numbers kept) unless a finer one converges.
        update = level.converged | ~ever_converged
        factor[rows[update]] = current
        best[rows[update]] = est[update]
        accurate[rows[update]] = est[update] <= rtol
        # A design that failed at two successive levels and never converged stops unless its
        # failure is a numerical one (NUMERICAL_FAILURES) whose search got further than at the
        # coarser level (_progressing); one that converged at a coarser level
        # goes on to the cap (census: converged LT at 1x, gent_limit at 2x,
        # electromechanical_instability at 4x, LT at 8x).
        stop = (~level.converged) & failed_before & ~ever_converged & ~_progressing(level, previous, current)
        if current >= NUMERICAL_CAP:
            stop = stop | ~level.converged
        pending[rows] = ~accurate[rows] & ~stop
        failed_before = ~level.converged
        ever_converged = ever_converged | level.converged
        earlier = previous
        previous = level
    return Plan(factor=factor, estimate=best, accurate=accurate, solved_levels=solved)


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


#: The work counters of a failure result, summed over the levels a refined design was solved at.
WORK_COUNTERS = ("newton_iterations", "lens_shots", "actuator_shots", "continuation_steps")


def _ramp_batch(designs, valid, blocks, tension_reading, both_modes, settings, out):
    """:func:`delens._core.failure.failure_kernel` (the voltage ramp) on each design, cold (the
    failure batches' arguments; ``blocks`` unused)."""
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
    from delens._core.batch import failure_batch, failure_batch_parallel
    from delens._core.records import FAILURE_DTYPE

    if search not in ("auto", "ramp"):
        raise ValueError(f"search must be 'auto' or 'ramp', got {search!r}")
    kernel = _ramp_batch if search == "ramp" else failure_batch_parallel if parallel else failure_batch
    n = designs.shape[0]
    out = np.empty(n, FAILURE_DTYPE)
    blocks = np.arange(n, dtype=np.int64) if blocks is None else np.ascontiguousarray(blocks, dtype=np.int64)

    def level_of(part):
        return LevelResult(
            converged=np.asarray(part["status"]) == 0,
            mode=np.array(part["mode"]),
            quantities=np.column_stack([part["rest_rho"], part["voltage"], part["rho"]]),
            embedded=np.array(part["embedded_error"]),
            numerical=numerical_failure(part["status"]),
            reach=np.array(part["end_voltage"]),
        )

    if settings.rtol is None:
        kernel(designs, valid, blocks, tension_reading, both_modes, settings.kernel_settings(), out)
        return out, np.ones(n, dtype=np.int64), estimate(level_of(out), None), np.zeros(n, dtype=np.bool_)

    spent = {name: np.zeros(n, dtype=np.int64) for name in WORK_COUNTERS}

    levels = {}

    def solve(factor, rows):
        part = np.empty(len(rows), FAILURE_DTYPE)
        kernel(
            designs[rows],
            np.ascontiguousarray(valid[rows]),
            blocks[rows],
            tension_reading,
            both_modes,
            settings.refined(factor).kernel_settings(),
            part,
        )
        levels[factor] = (rows.copy(), part)
        for name in WORK_COUNTERS:
            spent[name][rows] += part[name]
        return level_of(part)

    plan = refine(solve, n, float(settings.rtol), int(settings.max_refinement))
    for factor, (rows, part) in levels.items():  # each design's record at the level it reports
        take = plan.factor[rows] == factor
        out[rows[take]] = part[take]
    for name in WORK_COUNTERS:  # the work of every level solved, not only of the last one
        out[name] = spent[name]
    return out, plan.factor, plan.estimate, plan.accurate
