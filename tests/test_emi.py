"""The electromechanical instability (EMI) at the end of the equilibrium branch
(delens._core.branch): the neo-Hookean frame's runaway towards phi = B/b, and folds of the
branch located as the maximum of phi (issue 11, item 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import delens
from delens import Settings
from delens._core.continuation import equilibrium_kernel, make_scan
from delens._core.direct import no_instability_passed
from delens._core.records import EQUILIBRIUM_DTYPE
from delens.solver import design_parameters

FIXED = Settings(rtol=None)  # the default mesh, no refinement: the kernels' own answer


def test_neo_hookean_base_case_tends_to_one_over_prestretch():
    """b/B = 4, v/a^3 = 0.16, B/A = 2.76, J_lim = inf. ds1/dl1 at the frame tends to
    1 - (phi b/B)^2 as l1(B) -> inf: the branch runs away towards phi = B/b = 0.25. Loss of
    tension comes first (phi = 0.2043), so the first failure stays LT; the search that goes on
    past it (both_modes) follows the branch to the runaway and reports its limit."""
    design = delens.Design(4.0, 0.16, 2.76, jlim=math.inf)
    first = delens.failure_limit(design, settings=FIXED)
    both = delens.failure_limit(design, settings=FIXED, both_modes=True)
    assert first.status == "converged" and first.mode == "LT"
    assert both.status == "converged" and both.mode == "LT"
    assert both.voltage == pytest.approx(first.voltage, rel=1e-9)
    assert both.continuation_end == "electromechanical_instability"
    # The EMI reported is the runaway's limit B/b; checked against what the solves show, not
    # against that constant: the branch was followed to within 2 % below it, from below ...
    assert both.continuation_end_voltage < both.emi_voltage < 1.02 * both.continuation_end_voltage
    assert both.emi_voltage == pytest.approx(1.0 / design.prestretch, rel=1e-12)
    # ... and on the branch just below it ds1/dl1 is least at the frame, where it is reported.
    assert both.emi_radius == least_stiffness_radius(design, 0.99 * both.continuation_end_voltage)


@pytest.mark.slow
def test_neo_hookean_base_case_fails_by_emi_where_lt_and_eb_are_off():
    """The same design with loss of tension ignored (a membrane allowed to wrinkle) and no
    breakdown: the first failure is the EMI, the runaway's limit phi = B/b at the frame. With
    breakdown on (the paper's 7.042) EB comes first, just below the limit, where the field
    phi l1 l2 at the frame reaches it."""
    off = delens.Design(4.0, 0.16, 2.76, jlim=math.inf, breakdown_field=math.inf)
    emi = delens.failure_limit(off, tension_loss="ignored", settings=FIXED)
    assert emi.status == "converged" and emi.mode == "EMI"
    # At the branch's limit (the scipy baseline's continuation of the same design stops at
    # phi = 0.249999: test_the_scipy_baseline_runs_away_where_the_emi_is_reported), where
    # ds1/dl1 is least at the frame.
    assert emi.voltage == emi.emi_voltage and emi.continuation_end_voltage < emi.voltage < 1.02 * emi.continuation_end_voltage
    assert emi.radius == least_stiffness_radius(off, 0.99 * emi.continuation_end_voltage)
    assert math.isnan(emi.lt_voltage) and math.isnan(emi.eb_voltage)
    breakdown = delens.Design(4.0, 0.16, 2.76, jlim=math.inf)
    coarse = delens.failure_limit(breakdown, tension_loss="ignored", settings=FIXED)
    # The default mesh follows the runaway only to l1(B) ~ 5.6, short of the breakdown (~7):
    # not claimed as EMI, since the field grows without bound there, but named and refined.
    assert coarse.status == "electromechanical_instability" and coarse.mode == "none"
    eb = delens.failure_limit(breakdown, tension_loss="ignored")
    assert eb.status == "converged" and eb.mode == "EB" and eb.radius == 2.76
    assert 0.245 < eb.voltage < 0.25
    # The scipy baseline (adaptive steps, LT ignored too) finds the same breakdown, and its
    # continuation stops at phi = 0.249999, on the runaway towards B/b.
    from delens.reference.scipy_baseline import failure_limit as baseline

    independent = baseline(breakdown, tension_loss="ignored", rtol=1e-8)
    assert independent.status == "converged" and independent.mode == "EB"
    assert independent.voltage == pytest.approx(eb.voltage, rel=1e-8)
    assert independent.rho_min_over_a == pytest.approx(eb.rho_min_over_a, rel=1e-7)
    lt = delens.failure_limit(off, settings=FIXED)  # loss of tension on: LT first, as above
    assert lt.mode == "LT" and lt.voltage == pytest.approx(0.2043, abs=1e-4)


def least_stiffness_radius(design, voltage):
    """R/A where ds1/dl1 (eq 19's denominator, from the material law) is least over the
    actuator profile of the equilibrium at ``voltage`` (the default mesh, no refinement)."""
    from delens._core.material import actuator_stresses

    state = delens.equilibrium(design, voltage, settings=FIXED, profiles=True)
    profile = state.actuator_profile
    stiffness = [actuator_stresses(l1, l2, voltage, design.inverse_jlim)[2] for l1, l2 in zip(profile["l1"], profile["l2"])]
    return float(profile["R"][int(np.argmin(stiffness))])


@pytest.mark.slow
def test_the_scipy_baseline_runs_away_where_the_emi_is_reported():
    """The independent check of the EMI voltage: the scipy baseline (adaptive steps) on the
    design with LT ignored and no breakdown finds no failure; its continuation stops on the
    runaway within 1e-5 below the EMI delens reports."""
    from delens.reference.scipy_baseline import failure_limit as baseline

    off = delens.Design(4.0, 0.16, 2.76, jlim=math.inf, breakdown_field=math.inf)
    emi = delens.failure_limit(off, tension_loss="ignored", settings=FIXED)
    independent = baseline(off, tension_loss="ignored", rtol=1e-8)
    assert independent.status == "electromechanical_instability", independent
    stopped = independent.stopped_voltage
    assert emi.voltage - 1e-5 < stopped < emi.voltage


def test_first_failure_search_stops_before_the_instability():
    """Without both_modes the search ends at the first failure: no EMI is looked for."""
    design = delens.Design(4.0, 0.16, 2.76, jlim=math.inf)
    first = delens.failure_limit(design, settings=FIXED)
    assert math.isnan(first.emi_voltage)


@pytest.mark.parametrize(
    "prestretch, volume, size, jlim",
    [(1.948, 3.739, 1.201, math.inf), (2.144, 3.387, 1.203, 134.6)],
)
def test_fold_is_the_first_failure_and_is_a_fold(prestretch, volume, size, jlim):
    """Two census designs whose branch folds before LT or EB: mode EMI at the fold of the
    fixed-step mesh (the voltage ramp and branch following, search="ramp"), where the shooting
    Jacobian at fixed phi becomes singular (its determinant falls like the square root of the
    distance to the fold) and past which no equilibrium exists on that mesh. Both folds are the
    mesh's view of the frame's singular end (ds1/dl1 = 0 at R = B): the default search moves
    them to it (delens._core.frame_end), below the mesh fold (tests/test_fold.py)."""
    design = delens.Design(prestretch, volume, size, jlim=jlim)
    fold = delens.failure_limit(design, settings=FIXED, search="ramp")
    end = delens.failure_limit(design, settings=FIXED)
    assert end.status == "converged" and end.mode == "EMI" and end.radius == design.size
    assert fold.voltage * (1.0 - 1e-3) < end.voltage < fold.voltage
    assert fold.status == "converged" and fold.mode == "EMI"
    assert fold.voltage == fold.emi_voltage
    assert math.isnan(fold.lt_voltage) and math.isnan(fold.eb_voltage)
    assert fold.continuation_end == "electromechanical_instability"
    params = design_parameters(design)
    kernel_settings = FIXED.kernel_settings()

    def solve(voltage):
        out = np.zeros(1, EQUILIBRIUM_DTYPE)
        x = np.empty(3)
        equilibrium_kernel(params, voltage, kernel_settings, out[0], x)
        return out[0]

    # Located to 1e-10: an equilibrium 1e-10 below the fold, none 1e-10 above it.
    assert solve(fold.voltage * (1.0 + 1e-10))["status"] != 0
    near = []
    for gap in (1e-6, 1e-8, 1e-10):
        state = solve(fold.voltage * (1.0 - gap))
        assert state["status"] == 0, gap
        near.append(abs(state["determinant"]))
    rest = abs(solve(0.0)["determinant"])
    assert near[0] < 0.05 * rest
    # det ~ sqrt(phi_fold - phi): a hundredfold closer gives a tenfold smaller determinant.
    assert near[1] / near[0] == pytest.approx(0.1, rel=0.2)
    assert near[2] / near[1] == pytest.approx(0.1, rel=0.2)


def test_direct_check_rejects_a_passed_fold():
    """Check (e) of the bordered solve: a sign change of the shooting determinant between rest
    and the failure point (an odd number of folds passed), or ds1/dl1 <= 0, rejects it."""
    scan = make_scan()
    scan["min_stiffness"][0] = 0.5
    J = np.eye(4)
    assert no_instability_passed(J, 2.0, scan)
    assert not no_instability_passed(J, -2.0, scan)
    scan["min_stiffness"][0] = -1e-3
    assert not no_instability_passed(J, 2.0, scan)
