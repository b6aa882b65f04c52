"""The neo-Hookean runaway corner (issue 25, item 4: J_lim = inf, b/B > 5, v/a^3 > 3, B/A > 10),
checked against the scipy baseline (benchmarks/runaway_corner.py draws the corner; docs/model.md,
"The neo-Hookean frame's runaway", has the counts and the diagnosis).

What is pinned here is what holds today, each part against the independent solution: where
delens converges in the corner it agrees with the baseline at rtol 1e-10; where the baseline
finds a failure that delens's ladder does not reach, delens says so (no ``converged``); and the
reason delens stops on the runaway: where ``phi l2(1)`` passes 1 at the junction a radially
compressed inner zone forms (``l1 < 1``, kept stable by the ``3/(l1^4 l2^2)`` term of
``ds1/dl1``), separated from the outer zone (``l1 ~ b/B``) by a thin layer where ``ds1/dl1`` is
small; the fixed actuator mesh, shooting inward from the frame, does not follow it. And the one
change: neo-Hookean designs whose coarse levels fail are refined on to 16x
(``refine.persistent_designs``), where some now converge on the baseline's failure. The failure
points on the runaway of a long actuator are NOT solved (docs/model.md says so)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import delens
from delens import Settings
from delens._core.codes import Mode
from delens._core.material import actuator_stresses
from delens._core.records import DESIGN_DTYPE
from delens.refine import NUMERICAL_CAP, LevelResult, persistent_designs, refine
from delens.solver import design_parameters

FIXED = Settings(rtol=None)  # the default mesh, no refinement: the kernels' own answer
TARGET = Settings().rtol


@pytest.mark.slow
@pytest.mark.parametrize(
    "prestretch, volume, size",
    # benchmarks/runaway_corner.py (seed 20261225): design 0 of its --designs 4 draw, design 7 of
    # the default 24
    [(46.120, 4.230, 14.81), (11.141, 4.052, 31.51)],
)
def test_corner_designs_that_converge_agree_with_the_baseline(prestretch, volume, size):
    """At large prestretch the true field at the frame, about phi (b/B)^2, meets the breakdown
    strength below B/b, before the inner zone forms: EB, converged, within the target of the
    baseline at rtol 1e-10 (same mode, same place)."""
    from delens.reference.scipy_baseline import failure_limit as baseline

    design = delens.Design(prestretch, volume, size, jlim=math.inf)
    result = delens.failure_limit(design)
    independent = baseline(design, rtol=1e-10)
    assert independent.status == "converged" and independent.mode == "EB", independent
    assert result.status == "converged" and result.mode == "EB"
    assert result.voltage == pytest.approx(independent.voltage, rel=TARGET)
    assert result.radius == independent.radius == size
    assert result.voltage < 0.7 / prestretch  # below the runaway: the inner zone has not formed


@pytest.mark.slow
def test_a_breakdown_past_spurious_folds_is_not_claimed_converged():
    """b/B 7.898, v/a^3 10.624, B/A 22.02 (drawn in the corner while measuring it): the
    baseline (rtol 1e-10) finds EB at the frame at 0.892 B/b. The coarse meshes do not resolve
    the layer of the inner zone and see folds (EMI) below it, at 0.47 B/b (4x) and 0.78 B/b (8x);
    the ladder stops at 8x (a fold's next level would pass the design's work budget), so the
    result is `inaccurate`, not a converged EMI. At 16x the same kernels find the baseline's EB
    within the target: the failure point is there, the ladder's fold rule stops short of it."""
    from delens.reference.scipy_baseline import failure_limit as baseline

    design = delens.Design(7.898, 10.624, 22.02, jlim=math.inf)
    independent = baseline(design, rtol=1e-10)
    assert independent.status == "converged" and independent.mode == "EB", independent
    result = delens.failure_limit(design)
    assert result.status != "converged"
    assert result.status == "inaccurate" and result.mode == "EMI"
    assert result.voltage < 0.9 * independent.voltage  # the spurious fold, below the breakdown
    fine = delens.failure_limit(design, settings=FIXED.refined(16))
    assert fine.status == "converged" and fine.mode == "EB"
    assert fine.voltage == pytest.approx(independent.voltage, rel=TARGET)


@pytest.mark.slow
def test_delens_stops_on_the_runaway_where_the_inner_zone_forms():
    """b/B 5.796, v/a^3 3.033, B/A 34.53 (drawn in the corner while measuring it): delens ends `work_limit`
    (every level's ramp stalls near 0.88 B/b), no failure claimed. The baseline (rtol 1e-9) goes
    on to 0.99 B/b with every hoop stress positive (least at the frame), so no failure lies below
    where delens stopped and the failure is LT at the frame above 0.99 B/b. At 0.9 B/b the
    baseline's junction has phi l2(1) > 1 and l1(1) < 1 (the compressed inner zone); at delens's
    end voltage phi l2(1) is within 2 % of 1: delens stops where the zone forms."""
    from delens.reference import scipy_baseline

    design = delens.Design(5.796, 3.033, 34.53, jlim=math.inf)
    result = delens.failure_limit(design)
    assert result.status == "work_limit" and result.mode == "none"
    coarse = delens.failure_limit(design, settings=FIXED)
    assert coarse.status != "converged"
    stop = coarse.continuation_end_voltage
    assert 0.8 < stop * design.prestretch < 0.95
    problem = scipy_baseline._Problem(design, 1e-9)
    rest, status = problem.rest()
    assert status == "converged"
    path = [rest]
    junction = {}
    for fraction in (stop * design.prestretch, 0.9, 0.99):
        status, _step = problem.continue_to(path, fraction / design.prestretch, 0.01 / design.prestretch)
        assert status == "converged", fraction
        solution = path[-1]
        hoop, where = problem.min_hoop(solution)
        assert hoop > 0.0 and where == design.size
        junction[fraction] = solution.actuator(1.0)
    phi = 0.9 / design.prestretch
    l1, l2 = junction[0.9]
    assert phi * l2 > 1.0 and l1 < 1.0
    assert actuator_stresses(l1, l2, phi, 0.0)[2] > 0.0  # stable: the 3/(l1^4 l2^2) term
    assert stop * junction[stop * design.prestretch][1] == pytest.approx(1.0, abs=0.02)


def test_neo_hookean_numerical_failures_are_refined_to_the_numerical_cap():
    """refine's ``persistent`` designs (the neo-Hookean ones: persistent_designs) go on past
    numerical failures that do not progress, up to NUMERICAL_CAP; the others stop as before. Two
    designs that fail numerically with a falling reach at 1x-8x and converge from 16x on."""

    def solve(factor, rows):
        n = len(rows)
        converged = np.full(n, factor >= 16)
        return LevelResult(
            converged=converged,
            mode=np.where(converged, Mode.EB, Mode.NONE),
            quantities=np.ones((n, 3)),
            embedded=np.where(converged, 1e-9, np.nan),
            numerical=~converged,
            reach=np.full(n, 1.0 / factor),  # each level gets less far: no progress
            work=np.zeros(n),
        )

    plan = refine(solve, 2, 1e-6, 64, persistent=np.array([True, False]))
    assert plan.factor.tolist() == [NUMERICAL_CAP, 4]
    assert plan.accurate.tolist() == [True, False]
    assert refine(solve, 2, 1e-6, 64).factor.tolist() == [4, 4]  # no persistent designs: as before
    designs = np.empty(3, dtype=DESIGN_DTYPE)
    designs[0] = design_parameters(delens.Design(6.0, 4.0, 20.0, jlim=math.inf))
    designs[1] = design_parameters(delens.Design(6.0, 4.0, 20.0, jlim=1e6))
    designs[2] = design_parameters(delens.Design(4.0, 0.16, 2.76))
    assert persistent_designs(designs).tolist() == [True, False, False]


@pytest.mark.slow
@pytest.mark.parametrize(
    "prestretch, volume, size, mode, rtol",
    [
        # benchmarks/runaway_corner.py --seed 20261226, design 0: work_limit, work_limit,
        # non_finite, non_finite at 1x-8x (the ladder stopped at 4x), EB from 16x on
        (15.579319355839054, 13.263347123535565, 56.91616140425234, "EB", 1e-10),
        # census design 1386 (B/A 3.34, below the corner's 10): LT at the frame on the runaway,
        # at (1 - 1.4e-5) B/b; the baseline reaches it at rtol 1e-8 (not at 1e-9 or 1e-11)
        (5.017372453150385, 2.8859244780690454, 3.337056653290783, "LT", 1e-8),
        # accuracy-census design 40 (b/B 4.17, B/A 10.2): LT at the frame at (1 - 9e-5) B/b;
        # the baseline reaches it at rtol 1e-8 (not at 1e-10)
        (4.1679675414665915, 3.1575905395039894, 10.22123312224581, "LT", 1e-8),
    ],
)
def test_refined_on_a_neo_hookean_design_converges_on_the_baselines_failure(prestretch, volume, size, mode, rtol):
    """Neo-Hookean designs whose ladder stopped at 4x (non_finite, no_convergence, work_limit)
    now converge, within the target of the scipy baseline, in its mode and place; two of them
    on the runaway, losing tension at the frame just below B/b."""
    from delens.reference.scipy_baseline import failure_limit as baseline

    design = delens.Design(prestretch, volume, size, jlim=math.inf)
    result = delens.failure_limit(design)
    independent = baseline(design, rtol=rtol)
    assert independent.status == "converged" and independent.mode == mode, independent
    assert result.status == "converged" and result.mode == mode
    assert result.voltage == pytest.approx(independent.voltage, rel=TARGET)
    assert result.radius == pytest.approx(independent.radius, rel=1e-9)
    assert result.voltage < 1.0 / prestretch
