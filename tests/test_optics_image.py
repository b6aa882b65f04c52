"""Image quality of the computed lens (issue 23): the exact Strehl ratio, the continuous-pupil
peak-to-valley, and the result object, each against an independent reason."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import integrate

import delens
from delens.optics import pupil
from delens.optics.wavefront import gauss_pupil

FIG2 = delens.Design(4.0, 0.16, 2.76)
FIG2_LENS_RADIUS_MM = 4.0 * 2.625 / 2.76


def series_of(function, count=16):
    """The pupil's Legendre series of ``W(u)`` (waves) from its values at the Gauss pupil rays."""
    rho, weights = gauss_pupil(count)
    coefficients = np.empty(count)
    pupil.legendre_series(function(rho**2), rho, weights, coefficients)
    return coefficients


def quadrature_strehl(function):
    """``|int_0^1 exp(2 pi i W(u)) du|^2`` by adaptive quadrature (scipy), the independent reference."""
    options = dict(limit=2000, epsabs=1e-13, epsrel=1e-12)
    real = integrate.quad(lambda u: math.cos(2 * math.pi * function(u)), 0.0, 1.0, **options)[0]
    imaginary = integrate.quad(lambda u: math.sin(2 * math.pi * function(u)), 0.0, 1.0, **options)[0]
    return real * real + imaginary * imaginary


def test_unaberrated_pupil_has_strehl_one():
    assert pupil.strehl_ratio(series_of(lambda u: 0.0 * u)) == 1.0
    # A constant (piston) changes nothing.
    assert pupil.strehl_ratio(series_of(lambda u: 0.3 + 0.0 * u)) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("w20", [0.05, 0.25, 0.5, 0.99, 1.5, 3.3, 10.0, 40.0])
def test_pure_defocus_strehl_is_sinc_squared(w20):
    """W = W20 rho^2: S = (sin(pi W20) / (pi W20))^2, i.e. numpy's normalised sinc(W20)^2
    (sinc^2(pi W20) with the unnormalised sinc(x) = sin(x)/x)."""
    s = pupil.strehl_ratio(series_of(lambda u: w20 * u))
    assert abs(s - np.sinc(w20) ** 2) < 1e-8


@pytest.mark.parametrize("w40", [0.1, 0.5, 1.0, 2.5, 6.0])
def test_balanced_primary_spherical_against_adaptive_quadrature(w40):
    """W = W40 (rho^4 - rho^2), primary spherical at its least-RMS (balanced) focus."""
    s = pupil.strehl_ratio(series_of(lambda u: w40 * (u * u - u)))
    assert abs(s - quadrature_strehl(lambda u: w40 * (u * u - u))) < 1e-10
    if w40 == 0.1:  # small aberration: the Marechal form exp(-(2 pi sigma)^2), sigma = W40 / sqrt(180)
        assert s == pytest.approx(math.exp(-((2 * math.pi * w40) ** 2 / 180.0)), rel=2e-4)


def test_high_order_wavefront_against_adaptive_quadrature():
    """Several waves of a sixth-order wavefront (what a fast lens has), 16 and 32 pupil rays."""
    function = lambda u: 4.0 * u**3 - 7.5 * u**2 + 3.2 * u  # noqa: E731
    reference = quadrature_strehl(function)
    for count in (16, 32):
        assert abs(pupil.strehl_ratio(series_of(function, count)) - reference) < 1e-10


def test_the_panel_rule_is_at_rounding():
    """More panels than the rule chooses change nothing beyond rounding (the quadrature error)."""
    c = series_of(lambda u: 12.0 * u**3 - 20.0 * u**2 + 9.0 * u)
    panels = pupil.panel_count(c)
    a = pupil.pupil_mean(c, panels)
    b = pupil.pupil_mean(c, 4 * panels)
    assert abs(a[0] - b[0]) < 1e-13 and abs(a[1] - b[1]) < 1e-13


def test_max_strehl_finds_the_centre_of_a_perfect_spherical_wave():
    """Exit rays aimed at the point t = F with equal optical paths to it: the wave is a sphere
    about F, so the Strehl ratio is 1 there and below 1 elsewhere; the search finds F."""
    focus, vertex, n_m, wavelength = 25.0, 2.0, 1.0, 587.6e-6
    rho, weights = gauss_pupil(16)
    heights = 2.5 * rho
    rays = np.empty((16, 5))
    for i, y in enumerate(heights):
        distance = math.hypot(y, focus - vertex)
        rays[i] = (y, vertex, -y / distance, (focus - vertex) / distance, 100.0 - n_m * distance)
    chief_path = 100.0 - n_m * (focus - vertex)
    s, at, _evaluations = pupil.max_strehl(
        rays, chief_path, focus - 0.7, focus + 0.4, 50.0, vertex, n_m, wavelength, rho, weights, focus - 0.7, math.nan
    )
    assert s == pytest.approx(1.0, abs=1e-12)
    assert abs(at - focus) < 1e-6
    scratch = np.empty(16), np.empty(16)
    off = pupil.strehl_at_focus(rays, chief_path, focus + 0.01, vertex, n_m, wavelength, rho, weights, *scratch)
    assert off < 0.99


@pytest.fixture(scope="module")
def fig2_states():
    return delens.rest_state(FIG2), delens.failure_limit(FIG2)


def test_continuous_peak_to_valley_against_a_dense_fan(fig2_states):
    """The root-found extremes against a 100 000-ray fan (its sampled extreme is within
    ~|W''| (h/2)^2 / 2 ~ 1e-9 waves of the true one), at rest and at the failure limit."""
    kwargs = dict(lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.40)
    for state in fig2_states:
        o = delens.optical_performance(state, **kwargs)
        dense = delens.optical_performance(state, fan_rays=100_000, **kwargs)
        w = dense.ray_fan["opd_waves"]
        sampled = w.max() - w.min()
        assert o.status == "converged"
        assert abs(o.peak_to_valley_waves - sampled) < 1e-8
        assert o.peak_to_valley_waves >= sampled - 1e-12
        # The 33-ray fan alone misses part of it: the continuous value is larger.
        fan = o.ray_fan["opd_waves"]
        assert o.peak_to_valley_waves > fan.max() - fan.min() + 1e-6


def test_exact_strehl_of_the_paper_device_and_its_error_estimate(fig2_states):
    """The exact Strehl ratio with 16 pupil rays against 64 (within the stated error estimate),
    far above the Marechal value, and the largest Strehl over the focus not below it."""
    kwargs = dict(lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.40)
    for state in fig2_states:
        o = delens.optical_performance(state, max_strehl=True, **kwargs)
        fine = delens.optical_performance(state, pupil_rays=64, max_strehl=True, **kwargs)
        assert abs(o.strehl - fine.strehl) <= o.strehl_error
        assert o.strehl_error < 1e-6
        assert 0.005 < o.strehl < 0.1 and o.marechal_strehl < 1e-8
        assert o.max_strehl >= o.strehl and abs(o.max_strehl - fine.max_strehl) < 1e-6


def test_optical_performance_result_object(fig2_states):
    o = delens.optical_performance(fig2_states[0], lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.40)
    assert o.success and o.message.startswith("converged")
    d = o.to_dict()
    assert d["zernike_primary_spherical"] == o.zernike["primary_spherical"] and "ray_fan" not in d
    assert d["success"] is True and d["strehl"] == o.strehl
    series = o.to_series()
    assert isinstance(series["power_diopters"], float) and isinstance(series["rays_traced"], int)
    frame = pd.DataFrame([o.to_dict(), o.to_dict()])
    assert frame["power_diopters"].dtype == np.float64 and frame["rays_traced"].dtype == np.int64
    assert frame["success"].dtype == np.bool_
    big = delens.optical_performance(fig2_states[0], lens_radius_mm=3.8, refractive_index=1.4, aperture_mm=10.0)
    assert not big.success and "larger than the lens" in big.message
    assert "OpticalPerformance(status=" in repr(o)


def test_every_wavefront_field_names_its_convention(fig2_states):
    """Each focus-dependent field of the result has a named convention (least-RMS focus unless
    said otherwise), and the two usual RMS conventions differ at this aperture."""
    from dataclasses import fields

    from delens.optics.result import CONVENTION_TEXT, CONVENTIONS, OpticalPerformance

    names = {f.name for f in fields(OpticalPerformance)}
    assert set(CONVENTIONS) <= names and set(CONVENTIONS.values()) <= set(CONVENTION_TEXT)
    assert OpticalPerformance.convention("strehl").startswith("least_rms_focus: reference sphere through")
    assert OpticalPerformance.convention("rms_wavefront_paraxial_waves").startswith("paraxial_focus")
    with pytest.raises(ValueError, match="power_diopters"):
        OpticalPerformance.convention("power_diopters")
    o = delens.optical_performance(fig2_states[1], lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.40)
    assert 0.9 < o.rms_wavefront_paraxial_waves / o.rms_wavefront_waves < 0.97  # 3.49 vs 3.76 waves


def test_what_is_not_computed_says_why(fig2_states):
    """Opt-in fields are NaN without their option, and an MTF beyond the OTF rule's work limit
    is NaN with that reason, not a number of uncontrolled error."""
    from delens.optics.image import OTF_MAX_WAVES, derivative_maxima

    o = delens.optical_performance(
        fig2_states[1], lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.40, mtf_frequencies_cpmm=(30.0, 100.0)
    )
    assert math.isnan(o.max_strehl) and o.not_computed["max_strehl"].startswith("not requested")
    assert math.isnan(o.ee80_radius_um) and "encircled_energy=True" in o.not_computed["ee80_radius_um"]
    assert 0.0 < o.mtf["30_cpmm"] < 0.1 and "mtf_30_cpmm" not in o.not_computed
    # the rule's own bound: the phase difference at 100 cycles/mm changes by more than the limit
    nu = 100.0 * 587.6e-6 / (2.0 * o.numerical_aperture)
    assert 2.0 * nu * derivative_maxima(o.pupil_wavefront)[1] > OTF_MAX_WAVES
    assert math.isnan(o.mtf["100_cpmm"]) and "phase difference" in o.not_computed["mtf_100_cpmm"]
    with pytest.raises(ValueError, match="max_strehl must be True or False"):
        delens.optical_performance(fig2_states[0], lens_radius_mm=3.8, refractive_index=1.4, max_strehl="yes")


def test_max_strehl_is_never_below_the_strehl_at_the_least_rms_focus():
    """A lens of 0.4 waves RMS from the grid scene whose Strehl ratio over the focus has its
    peak between the scan's points: the least-RMS focus is a candidate of the search, so the
    largest Strehl ratio is at least the one there (the scan alone gave 0.130068 < 0.130235)."""
    volume = np.geomspace(0.02, 0.5, 40)
    design = delens.Design(
        prestretch=np.linspace(1.5, 6.0, 40)[2], volume=float(volume[np.argmin(abs(volume - 0.133492))]), size=3.0
    )
    o = delens.optical_performance(delens.rest_state(design), lens_radius_mm=3.8, refractive_index=1.40, max_strehl=True)
    assert o.status == "converged" and 0.1 < o.strehl < 0.2
    assert o.max_strehl >= o.strehl
