"""The branch's singular end inside the actuator (delens._core.interior_end, issue 25, item 5):
a Gent design with tension loss ignored and no breakdown whose least ds1/dl1 falls to 0 at
1 < R/A < B/A, where d^2 s1/dl1^2 vanishes with it and eq 19's numerator does not. Solved as
one Newton solve in (l0, P, phi, R*); checked against the scipy baseline's stopping voltage and
against the same solve on a 16x finer mesh (the fixed-step shots in R have no converging fold
there: their levels end work_limit, gent_limit, non_finite, no_convergence)."""

from __future__ import annotations

import math

import pytest

import delens
from delens import Settings
from delens._core.material import actuator_stresses

#: (b/B, v/a^3, B/A, J_lim): issue 25, item 5, the design whose end is inside the actuator.
DESIGN = (2.0, 0.16, 2.76, 120.0)


def design_of(prestretch, volume, size, jlim):
    return delens.Design(prestretch, volume, size, jlim=jlim, breakdown_field=math.inf)


def test_the_interior_end_converges_inside_the_actuator():
    """Converged EMI at 1 < R/A < B/A, within 1e-7 of the same solve on a 16x finer mesh."""
    design = design_of(*DESIGN)
    result = delens.failure_limit(design, tension_loss="ignored")
    assert result.status == "converged" and result.mode == "EMI"
    assert 1.0 < result.radius < design.size
    fine = delens.failure_limit(design, tension_loss="ignored", settings=Settings(rtol=None).refined(16))
    assert fine.status == "converged" and fine.mode == "EMI"
    assert result.voltage == pytest.approx(fine.voltage, rel=1e-7)
    assert result.radius == pytest.approx(fine.radius, rel=1e-6)


def test_the_tip_state_is_where_the_stiffness_and_its_slope_vanish():
    """The tip of the interior end (:func:`delens._core.interior_end.tip_state`): ds1/dl1 = 0 and
    d^2 s1/dl1^2 = 0 there by the material law (central differences), eq 19's numerator not."""
    from delens._core.interior_end import tip_state
    from delens.solver import design_parameters

    design = design_of(*DESIGN)
    phi = 0.725
    l1, l2, third = tip_state(2.1, 1.5, phi, design_parameters(design))
    prestretched = actuator_stresses(2.0, 2.0, 0.0, design.inverse_jlim)[2]
    h = 1e-4
    s11 = actuator_stresses(l1, l2, phi, design.inverse_jlim)[2]
    slope = (
        actuator_stresses(l1 + h, l2, phi, design.inverse_jlim)[2] - actuator_stresses(l1 - h, l2, phi, design.inverse_jlim)[2]
    ) / (2 * h)
    assert abs(s11) < 1e-10 * prestretched
    assert abs(slope) < 1e-7 * prestretched
    assert third > 0.0
    s1, s2, _a, s12, _c, _q = actuator_stresses(l1, l2, phi, design.inverse_jlim)
    assert abs(s2 - s1 + s12 * (l2 - l1)) > 0.1


@pytest.mark.slow
def test_the_scipy_baseline_stops_just_below_the_interior_end():
    """The scipy baseline (adaptive steps, rtol 1e-8) finds no failure; its continuation stops
    on the instability within 1e-5 below the interior end (measured 0.725028, end 0.72502903)."""
    from delens.reference.scipy_baseline import failure_limit as baseline

    design = design_of(*DESIGN)
    end = delens.failure_limit(design, tension_loss="ignored")
    independent = baseline(design, tension_loss="ignored", rtol=1e-8)
    assert independent.status == "electromechanical_instability", independent
    stopped = independent.stopped_voltage
    assert end.voltage - 1e-5 < stopped < end.voltage
