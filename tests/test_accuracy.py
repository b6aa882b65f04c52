"""The accuracy contract (issue 10): refinement to ``Settings.rtol`` and what "converged" means.

A design reported "converged" at the target must agree with an independent finer solution
within the target; one that cannot get there says so ("inaccurate" or a named failure).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import delens
from delens import refine
from delens.design import Design


def relative_error(result, reference) -> float:
    pairs = [
        (result.rho0_over_a, reference.rho0_over_a),
        (result.voltage, reference.voltage),
        (result.rho_min_over_a, reference.rho_min_over_a),
    ]
    return max(abs(a - b) / abs(b) for a, b in pairs)


# ----------------------------------------------------------------------------- settings
@pytest.mark.parametrize("rtol", [0.0, -1e-8, 1e-13, 0.5, "1e-8", True, math.nan])
def test_bad_rtol_is_a_clear_error(rtol):
    with pytest.raises(ValueError, match="rtol"):
        delens.Settings(rtol=rtol)


@pytest.mark.parametrize("cap", [0, 3, 128, 2.0, True])
def test_bad_max_refinement_is_a_clear_error(cap):
    with pytest.raises(ValueError, match="max_refinement"):
        delens.Settings(max_refinement=cap)


def test_refined_settings_are_fixed_step_multiples():
    """Level ``f``: f times the lens steps; the actuator steps f times at 2x, f**2 beyond
    (Settings.mesh_at)."""
    s = delens.Settings(steps=24, actuator_steps=40)
    fine = s.refined(4)
    assert (fine.steps, fine.actuator_steps, fine.rtol) == (96, 640, None)
    steps, actuator_steps = s.mesh_at(np.array([1, 2, 8]))
    assert list(steps) == [24, 48, 192] and list(actuator_steps) == [40, 80, 2560]
    assert s.refined(2).actuator_steps == 80
    assert fine.grading == s.grading and fine.tolerance == s.tolerance


# ------------------------------------------------------------------ the refinement rule
def _fake_solver(errors_by_factor, embedded_by_factor, converged_by_factor=None):
    """A synthetic solve: quantity = 1 + error(factor), so level differences are known."""
    calls = []

    def solve(factor, rows):
        calls.append((factor, list(rows)))
        n = len(rows)
        err = np.array([errors_by_factor[r][factor] for r in rows])
        conv = np.ones(n, dtype=bool) if converged_by_factor is None else np.array([converged_by_factor[r][factor] for r in rows])
        return refine.LevelResult(
            converged=conv,
            mode=np.zeros(n),
            quantities=np.column_stack([1.0 + err, 0.5 * (1.0 + err), 2.0 + 0 * err]),
            embedded=np.array([embedded_by_factor[r][factor] for r in rows]),
        )

    return solve, calls


def test_screen_accepts_without_a_second_solve():
    solve, calls = _fake_solver([{1: 1e-10}], [{1: 1e-10}])
    plan = refine.refine(solve, 1, 1e-8, 8, safety=10.0)
    assert plan.factor[0] == 1 and plan.accurate[0] and calls == [(1, [0])]
    assert plan.estimate[0] == pytest.approx(1e-9)


def test_refines_until_the_level_difference_meets_the_target():
    # error 2e-6 at 1x falling 32x per doubling; the screen never accepts (embedded 5e-8 >
    # 1e-8) but is within the gate (10 x target) that lets the level difference count.
    errors = {f: 2e-6 / 32 ** math.log2(f) for f in (1, 2, 4, 8)}
    solve, calls = _fake_solver([errors], [{f: 5e-8 for f in errors}])
    plan = refine.refine(solve, 1, 1e-8, 8, safety=10.0)
    # |q1-q2| ~ 1.9e-6, |q2-q4| ~ 6.1e-8, 4 |q4-q8| ~ 7.6e-9 <= 1e-8: accepted at 8x.
    assert plan.factor[0] == 8 and plan.accurate[0]
    expected = refine.DIFFERENCE_FACTOR * abs(errors[4] - errors[8]) / (1 + errors[8])
    assert plan.estimate[0] == pytest.approx(expected, rel=1e-6)
    assert [c[0] for c in calls] == [1, 2, 4, 8]


def test_a_level_difference_does_not_count_far_above_the_target():
    # Two coarse levels that agree while the embedded estimate is far above the target (the
    # non-monotone long-actuator case): no acceptance on the difference alone.
    errors = {1: 2e-7, 2: 2e-7 + 1e-10, 4: 1e-12}
    solve, _ = _fake_solver([errors], [{1: 4e-5, 2: 1.4e-6, 4: 1e-9}])
    plan = refine.refine(solve, 1, 1e-7, 8, safety=1.0)
    assert plan.factor[0] == 4 and plan.accurate[0]


def test_cap_reached_is_not_accurate_and_keeps_its_estimate():
    errors = {f: 1e-3 / 2 ** math.log2(f) for f in (1, 2, 4)}
    solve, _ = _fake_solver([errors], [{f: 1.0 for f in errors}])
    plan = refine.refine(solve, 1, 1e-8, 4, safety=10.0)
    assert plan.factor[0] == 4 and not plan.accurate[0]
    assert plan.estimate[0] > 1e-8


def test_two_successive_failures_stop_the_ladder():
    errors = {f: 0.0 for f in (1, 2, 4, 8)}
    conv = {1: False, 2: False, 4: True, 8: True}
    solve, calls = _fake_solver([errors], [{f: math.nan for f in errors}], [conv])
    plan = refine.refine(solve, 1, 1e-8, 8, safety=10.0)
    assert not plan.accurate[0] and plan.factor[0] == 2 and [c[0] for c in calls] == [1, 2]


def test_only_pending_designs_are_solved_again():
    errors = [{1: 0.0, 2: 0.0}, {1: 1e-5, 2: 1e-10}]
    embedded = [{1: 1e-12, 2: 1e-12}, {1: 1.0, 2: 1e-12}]
    solve, calls = _fake_solver(errors, embedded)
    plan = refine.refine(solve, 2, 1e-8, 8, safety=10.0)
    assert calls == [(1, [0, 1]), (2, [1])]
    assert list(plan.factor) == [1, 2] and plan.accurate.all()


# --------------------------------------------------------------- the contract, end to end
#: The hard designs and the status each must end with at the default target. "converged": the
#: scipy baseline (adaptive DOP853, the same equations solved independently) converges to the
#: same first mode (test_the_hard_designs_expected_statuses_follow_the_scipy_baseline), so the
#: result must too, and within the target of a 4x finer solve. "inaccurate": the baseline finds
#: no first failure (its continuation ends in an electromechanical instability), so no
#: "converged" may be claimed; the numbers are kept with an estimate above the target.
HARD = [
    (Design(prestretch=2.03, volume=2.87, size=4.68, jlim=30.0), "converged"),  # issue 10: 5.5e-3 off at the defaults
    (Design(prestretch=2.238, volume=2.460, size=3.164, jlim=60.0), "inaccurate"),  # issue 10: false LT at the defaults
    (Design(prestretch=7.947, volume=3.389, size=5.605, jlim=1000.0), "inaccurate"),  # issue 10: false EB at the defaults
    (Design(prestretch=4.0, volume=0.16, size=20.0), "converged"),  # long actuator
    (Design(prestretch=3.0, volume=1.5, size=8.0, jlim=30.0), "converged"),  # deep cap, lock-up, long actuator
    (Design(prestretch=4.0, volume=0.16, size=2.76, jlim=30.45), "converged"),  # Gent lock-up, J_lim = 1.05 I
]
#: The first failure mode where the baseline converges, the baseline's end where it does not.
BASELINE = ["LT", "electromechanical_instability", "electromechanical_instability", "LT", "LT", "EB"]


def _hard_id(case):
    design = case[0]
    return f"bB{design.prestretch}-v{design.volume}-BA{design.size}-J{design.jlim}"


def _check_contract(design, rtol, expected):
    result = delens.failure_limit(design, settings=delens.Settings(rtol=rtol))
    assert result.status == expected, result
    assert result.steps >= 20 and result.actuator_steps >= 32
    fine = delens.failure_limit(
        design, settings=delens.Settings(steps=4 * result.steps, actuator_steps=4 * result.actuator_steps, rtol=None)
    )
    if result.status == "converged":
        assert result.estimated_error <= rtol
        assert fine.status == "converged" and fine.mode == result.mode, (result, fine)
        assert relative_error(result, fine) <= rtol, (relative_error(result, fine), result, fine)
    else:
        assert result.estimated_error > rtol
        assert math.isfinite(result.voltage)  # the numbers are kept, flagged
    return result, fine


@pytest.mark.slow
@pytest.mark.parametrize("case", HARD, ids=_hard_id)
def test_converged_at_the_default_target_is_within_it_of_a_4x_finer_solve(case):
    _check_contract(case[0], delens.Settings().rtol, case[1])


@pytest.mark.slow
@pytest.mark.parametrize("case", HARD[3:5], ids=["BA20", "deep-lockup-BA8"])
def test_converged_at_1e8_is_within_it_of_a_4x_finer_solve(case):
    _check_contract(case[0], 1e-8, "converged")


@pytest.mark.slow
@pytest.mark.parametrize("index", [0, 1, 2, 3, 5], ids=[_hard_id(HARD[i]) for i in (0, 1, 2, 3, 5)])
def test_the_hard_designs_expected_statuses_follow_the_scipy_baseline(index):
    """HARD[4] is left out: the baseline needs half an hour on it (run once: converged, LT at
    0.4569626993, 1.2e-9 from delens at the default target)."""
    from delens.reference.scipy_baseline import failure_limit as baseline

    design, expected = HARD[index]
    independent = baseline(design, rtol=1e-8)
    if expected == "converged":
        assert independent.status == "converged" and independent.mode == BASELINE[index], independent
        result = delens.failure_limit(design)
        assert result.voltage == pytest.approx(independent.voltage, rel=delens.Settings().rtol)
    else:
        assert independent.status == BASELINE[index], independent


def test_fixed_steps_stay_available_and_unrefined():
    design = Design(prestretch=4.0, volume=0.16, size=20.0)
    fixed = delens.failure_limit(design, settings=delens.Settings(rtol=None))
    assert (fixed.steps, fixed.actuator_steps) == (20, 32)
    assert fixed.status == "converged"


def test_the_base_cell_is_not_refined():
    result = delens.failure_limit(Design(prestretch=4.0, volume=0.16, size=2.76))
    fixed = delens.failure_limit(Design(prestretch=4.0, volume=0.16, size=2.76), settings=delens.Settings(rtol=None))
    assert result.status == "converged" and (result.steps, result.actuator_steps) == (20, 32)
    assert result.voltage == fixed.voltage and result.rho_min_over_a == fixed.rho_min_over_a
    assert result.lens_shots == fixed.lens_shots


def test_a_refined_result_counts_the_work_of_every_level():
    """The work of a refined result is that of every level solved, each finer level started
    from the coarser level's failure point (``refine.level_starts``), as the batch kernel solves
    them one after the other here."""
    from delens._core.batch import failure_batch, no_starts
    from delens._core.records import DESIGN_DTYPE, FAILURE_DTYPE
    from delens.solver import design_parameters

    design = Design(prestretch=4.0, volume=0.16, size=20.0)
    refined = delens.failure_limit(design)  # the default target refines this long actuator
    assert refined.steps > 20
    records = np.empty(1, DESIGN_DTYPE)
    records[0] = design_parameters(design)
    levels = []
    for f in (1, 2, 4, 8):
        if 20 * f > refined.steps:
            break
        out = np.empty(1, FAILURE_DTYPE)
        starts = no_starts(1) if not levels else refine.level_starts(levels[-1], records)
        kernel_settings = delens.Settings(rtol=None).refined(f).kernel_settings()
        failure_batch(records, np.ones(1, dtype=np.bool_), np.zeros(1, dtype=np.int64), starts, 0, False, kernel_settings, out)
        assert out[0]["status"] == 0
        levels.append(out)
    assert len(levels) > 1
    assert refined.lens_shots == sum(int(r[0]["lens_shots"]) for r in levels)
    assert refined.newton_iterations == sum(int(r[0]["newton_iterations"]) for r in levels)
    assert refined.voltage == levels[-1][0]["voltage"]


def test_a_finer_level_past_a_reported_fold_raises_its_estimate():
    """A design whose coarse level ends at the branch's end (EMI) and whose finer levels fail
    after reaching past it stays ``inaccurate`` at the coarse level, with an estimate of at
    least DIFFERENCE_FACTOR times the relative gap (census design 1820: EMI 0.1211 at 1x,
    reach 0.1389 at 16x); a finer level that stops short of it leaves the estimate alone."""
    from delens._core.codes import Mode

    def solver(reach_by_factor):
        def solve(factor, rows):
            n = len(rows)
            converged = np.full(n, factor == 1)
            return refine.LevelResult(
                converged=converged,
                mode=np.full(n, Mode.EMI if factor == 1 else Mode.NONE),
                quantities=np.column_stack([np.ones(n), np.full(n, 0.1211 if factor == 1 else np.nan), np.ones(n)]),
                embedded=np.where(converged, 1.27e-2, np.nan),
                numerical=~converged,
                reach=np.full(n, reach_by_factor[factor]),
            )

        return solve

    past = refine.refine(solver({1: 0.1211, 2: 0.1274, 4: 0.1378, 8: 0.1387}), 1, 1e-6, 8)
    assert past.factor[0] == 1 and not past.accurate[0]
    assert past.estimate[0] == pytest.approx(refine.DIFFERENCE_FACTOR * (0.1387 - 0.1211) / 0.1211)
    short = refine.refine(solver({1: 0.1211, 2: 0.12, 4: 0.119, 8: 0.118}), 1, 1e-6, 8)
    assert short.factor[0] == 1 and short.estimate[0] == pytest.approx(1.27e-2)
