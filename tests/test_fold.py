"""The frame's singular end (delens._core.frame_end, issue 25, item 5): Gent designs with tension
loss ignored and no breakdown whose branch ends where ds1/dl1 vanishes at the frame. Solved as
one Newton solve, converged to the accuracy target at the starting mesh or the next; checked
against the scipy baseline's stopping voltage and against the folds that fixed-step shots in R
see there (first order in the actuator step, extrapolated)."""

from __future__ import annotations

import math

import pytest

import delens
from delens import Settings
from delens._core.material import actuator_stresses

#: (b/B, v/a^3, B/A, J_lim): issue 25, item 5.
DESIGNS = [(1.5, 0.16, 2.76, 120.0), (1.3, 0.1, 3.0, 120.0)]


def design_of(prestretch, volume, size, jlim):
    return delens.Design(prestretch, volume, size, jlim=jlim, breakdown_field=math.inf)


@pytest.mark.parametrize("parameters", DESIGNS)
def test_the_frame_end_converges_to_the_target_at_a_coarse_mesh(parameters):
    """Converged EMI at the frame (R/A = B/A), where ds1/dl1 vanishes (to 1e-9 of its
    prestretched value, from the material law), at the starting mesh or the next, and within
    the target of the same solve on a 16x finer mesh."""
    design = design_of(*parameters)
    result = delens.failure_limit(design, tension_loss="ignored")
    assert result.status == "converged" and result.mode == "EMI"
    assert result.radius == design.size and result.emi_voltage == result.voltage
    assert result.steps <= 2 * Settings().steps
    fine = delens.failure_limit(design, tension_loss="ignored", settings=Settings(rtol=None).refined(16))
    assert fine.status == "converged" and fine.mode == "EMI"
    for name in ("voltage", "rho0_over_a", "rho_min_over_a"):
        assert getattr(result, name) == pytest.approx(getattr(fine, name), rel=1e-6), name
    # ds1/dl1 at the frame of the fine solve's state: l2 = b/B there (eq 12).
    state = delens.equilibrium(design, fine.voltage * (1.0 - 1e-7), settings=Settings(rtol=None).refined(16), profiles=True)
    profile = state.actuator_profile
    frame = int(profile["R"].argmax())
    stiffness = actuator_stresses(profile["l1"][frame], profile["l2"][frame], fine.voltage, design.inverse_jlim)[2]
    prestretched = actuator_stresses(design.prestretch, design.prestretch, 0.0, design.inverse_jlim)[2]
    assert 0.0 < stiffness < 1e-2 * prestretched


@pytest.mark.slow
@pytest.mark.parametrize("parameters", DESIGNS)
def test_the_mesh_folds_extrapolate_to_the_frame_end(parameters):
    """The fold of the ordinary fixed-step shots (the voltage ramp and branch following alone,
    search="ramp": no frame-end solve) lies above the frame end by a gap that converges at first
    order in the actuator step (x4 per level at 4x, 8x, 16x): the gaps fall by 3-5x per level,
    the last by 4 within 0.3 (measured 3.94 and 3.91). An end off by 10 % of the finest gap
    (2e-7 in phi) would put the last ratio outside that band."""
    design = design_of(*parameters)
    end = delens.failure_limit(design, tension_loss="ignored").voltage
    gaps = []
    for factor in (4, 8, 16):
        fold = delens.failure_limit(design, tension_loss="ignored", settings=Settings(rtol=None).refined(factor), search="ramp")
        assert fold.status == "converged" and fold.mode == "EMI"
        gaps.append(fold.voltage - end)
    assert all(gap > 0.0 for gap in gaps)
    assert 3.0 < gaps[0] / gaps[1] < 5.0
    assert abs(gaps[1] / gaps[2] - 4.0) < 0.3


@pytest.mark.slow
@pytest.mark.parametrize("parameters", DESIGNS)
def test_the_scipy_baseline_stops_just_below_the_frame_end(parameters):
    """The scipy baseline (adaptive steps, rtol 1e-8, the same design) finds no failure; its
    continuation stops on the instability within 1e-5 below the frame end."""
    from delens.reference.scipy_baseline import failure_limit as baseline

    design = design_of(*parameters)
    end = delens.failure_limit(design, tension_loss="ignored")
    independent = baseline(design, tension_loss="ignored", rtol=1e-8)
    assert independent.status == "electromechanical_instability", independent
    stopped = independent.stopped_voltage
    assert end.voltage - 1e-5 < stopped < end.voltage
