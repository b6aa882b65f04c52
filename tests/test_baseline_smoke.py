"""Fast real checks of the independent scipy baseline (delens.reference.scipy_baseline)."""

from __future__ import annotations

import math

import pytest

from delens._core.material import gent_stresses
from delens.design import Design
from delens.reference import scipy_baseline as baseline

BASE = Design(prestretch=4.0, volume=0.16, size=2.76)


def spherical_cap_rho_over_a(volume: float) -> float:
    """rho/a of a spherical cap of base radius a and volume v (v/a^3 = volume)."""
    lo, hi = 0.0, 2.0 + volume
    for _ in range(200):  # bisection on pi h (3 + h^2)/6 = volume (h = height/a)
        h = 0.5 * (lo + hi)
        if math.pi * h * (3.0 + h * h) / 6.0 < volume:
            lo = h
        else:
            hi = h
    return (1.0 + h * h) / (2.0 * h)


def test_near_zero_volume_is_the_homogeneous_prestretch():
    design = Design(prestretch=4.0, volume=1e-6, size=2.76)
    state = baseline.rest_state(design)
    assert state.status == "converged"
    assert state.apex_stretch == pytest.approx(4.0, rel=1e-9)
    assert state.actuator_stretch == pytest.approx(4.0, rel=1e-9)
    assert state.lens_radius_over_a == pytest.approx(1.0, rel=1e-9)
    # P -> 0 with the volume; a shallow cap obeys Laplace's law, rho/a -> spherical-cap value
    assert 0.0 < state.pressure < 1e-5
    assert state.rho_over_a == pytest.approx(spherical_cap_rho_over_a(1e-6), rel=1e-4)
    # the actuator is homogeneous: hoop stress is the equibiaxial prestress
    s_pre = gent_stresses(4.0, 4.0, design.inverse_jlim)[1]
    assert state.min_hoop_stress == pytest.approx(s_pre, rel=1e-8)


def test_base_case_rest_state_is_nearly_a_spherical_cap():
    state = baseline.rest_state(BASE)
    assert state.status == "converged"
    cap = spherical_cap_rho_over_a(BASE.volume)  # about 4.98
    assert state.rho_over_a == pytest.approx(cap, rel=0.03)
    assert state.lens_radius_over_a == pytest.approx(1.0, abs=0.01)
    assert state.residual < 1e-9
    assert state.nfev > 0 and state.wall_time > 0.0


def test_tolerances_agree_and_voltage_flattens_less():
    loose = baseline.rest_state(BASE, rtol=1e-10)
    tight = baseline.rest_state(BASE, rtol=1e-12)
    assert loose.rho_over_a == pytest.approx(tight.rho_over_a, rel=1e-8)
    assert loose.pressure == pytest.approx(tight.pressure, rel=1e-8)
    actuated = baseline.equilibrium(BASE, 0.15)
    assert actuated.status == "converged"
    # the actuator expands, squeezing the lens: smaller radius, stronger curvature
    assert actuated.rho_over_a < tight.rho_over_a
    assert actuated.lens_radius_over_a < tight.lens_radius_over_a
    assert actuated.max_field == pytest.approx(
        0.15 * actuated.actuator_stretch * BASE.prestretch, rel=1e-9
    )  # the field is largest at the frame, e = phi l1(B) b/B


def test_energy_derivative_is_the_pressure():
    """dG/dV = P at fixed phi: stresses, Maxwell terms, coupling and volume at once."""
    dg_dv, pressure = baseline.energy_check(BASE, 0.2, dv=1e-4)
    assert dg_dv == pytest.approx(pressure, rel=1e-7)


def test_base_case_failure_is_loss_of_tension_near_paper_voltage():
    f = baseline.failure_limit(BASE, find_both=True)
    assert f.status == "converged"
    assert f.mode == "LT"
    assert 0.22 < f.voltage < 0.26  # paper: about 0.237
    assert 1.0 <= f.radius <= BASE.size
    assert f.eb_voltage > f.lt_voltage
    assert f.rho_min_over_rho0 == pytest.approx(f.rho_min_over_a / f.rho0_over_a)
    with pytest.raises(ValueError):
        baseline.failure_limit(BASE, tension_loss="inner_edge")
