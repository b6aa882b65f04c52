"""The image columns' quadrature rules (order following the phase's change) and the focus search
against their reference paths (16-point panels of 2 waves; the scan and golden-section search) and
independent quadrature, on lenses of 0.02 to over 15 waves RMS."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy import integrate

import delens
from delens._core.codes import FocusScan
from delens.optics import kernel as k
from delens.optics import pupil
from delens.optics.image import derivative_maxima, otf, otf_reference
from delens.optics.performance import DEFAULT_FAN_RAYS, DEFAULT_PUPIL_RAYS, _trace, light_vector, state_surface
from delens.optics.wavefront import gauss_pupil

LENS_RADIUS_MM = 3.8
#: Lenses from the grid scene's range with 0.02 to over 15 waves RMS at aperture 0.9, at rest or
#: at the failure limit ((prestretch, volume, size), state).
LENSES = [
    ((4.0, 0.05, 2.76), "rest"),  # 0.023 waves RMS
    ((2.0, 0.07, 2.76), "failure"),  # 0.39
    ((4.0, 0.16, 2.76), "rest"),  # 0.71 (the paper's device)
    ((4.0, 0.16, 2.76), "failure"),  # 3.75
    ((3.0, 0.22, 2.76), "failure"),  # 9.3
    ((6.0, 0.3, 6.0), "failure"),  # 11.9 (42 waves P-V)
    ((4.0, 0.3, 6.0), "failure"),  # 21.9 (81 waves P-V)
]


@functools.cache
def _gauss(order):
    return np.polynomial.legendre.leggauss(order)


def _mean(phase, order, panels):
    """``int_0^1 exp(2 pi i phase(u)) du`` by ``panels`` equal panels of Gauss-Legendre ``order``."""
    x, w = _gauss(int(order))
    return sum(np.sum(0.5 * w / panels * np.exp(2j * math.pi * phase((p + 0.5 * (x + 1.0)) / panels))) for p in range(panels))


def test_each_rule_integrates_its_capacity():
    """Each rule up to its capacity in waves: a linear phase (the change all in the slope) to
    1e-13, and phases of random polynomials of degree up to 15 with decaying Legendre
    coefficients (the shape of a lens wavefront), scaled to that slope bound, within 3x the
    reference rule's (16-point panels of 2 waves) largest error on them or 3e-13 (both are at
    rounding from 48 points up; at the low orders both reach 1e-9 on the worst of these)."""
    rng = np.random.default_rng(7)
    grid = np.linspace(0.0, 1.0, 4001)
    phases = []
    for _ in range(100):
        degree = int(rng.integers(2, 16))
        c = rng.normal(size=degree + 1) * np.exp(-(0.5 + 2.5 * rng.random()) * np.arange(degree + 1))
        p = np.polynomial.Legendre(c, domain=[0.0, 1.0])
        phases.append(lambda u, p=p, s=np.max(np.abs(p.deriv()(grid))): p(u) / s)
    for capacity in pupil.RULE_WAVES:
        for waves in (0.5 * capacity, 0.8 * capacity, capacity, 1.7 * capacity):
            rule, panels = pupil.rule_for(waves)
            order = pupil.RULE_ORDERS[rule]
            assert pupil.RULE_WAVES[rule] * panels >= waves
            exact = np.sinc(waves) * np.exp(1j * math.pi * waves)
            assert abs(_mean(lambda u, waves=waves: waves * u, order, panels) - exact) < 1e-13
            rule_error = reference_error = 0.0
            for phase in phases:
                f = lambda u, waves=waves, phase=phase: waves * phase(u)  # noqa: E731
                value = _mean(f, 600, 1)
                rule_error = max(rule_error, abs(_mean(f, order, panels) - value))
                reference_error = max(reference_error, abs(_mean(f, 16, max(math.ceil(waves / 2.0), 1)) - value))
            assert rule_error <= max(3e-13, 3.0 * reference_error)


def test_the_rule_never_takes_more_nodes_than_the_reference():
    for waves in np.concatenate((np.linspace(0.0, 100.0, 401), np.geomspace(100.0, pupil.MAX_WAVES, 50))):
        rule, panels = pupil.rule_for(waves)
        reference = 16 * max(math.ceil(waves / pupil.PANEL_WAVES), 1)
        assert pupil.RULE_ORDERS[rule] * panels <= reference
        assert pupil.RULE_WAVES[rule] * panels >= waves


@pytest.fixture(scope="module")
def lenses():
    """``(rms, out, coefficients, arrays, radius)`` of each lens, traced with the reference search."""
    light = light_vector(1.40, 1.0, 587.6, (math.nan, math.nan))
    found = []
    for (prestretch, volume, size), which in LENSES:
        design = delens.Design(prestretch, volume, size)
        state = delens.rest_state(design) if which == "rest" else delens.failure_limit(design)
        code, *arrays = state_surface(state, LENS_RADIUS_MM)
        assert code == 0
        radius = 0.9 * arrays[0][-1]
        traced = {}
        for mode in (FocusScan.SEARCH, FocusScan.REFERENCE):
            traced[mode] = _trace(arrays, light, radius, DEFAULT_PUPIL_RAYS, DEFAULT_FAN_RAYS, np.array([]), False, mode)
        out = traced[FocusScan.SEARCH][0]
        assert int(out[k.O_STATUS]) == 0
        found.append((out[k.O_RMS_WAVES], out, traced[FocusScan.REFERENCE][0], traced[FocusScan.SEARCH][2]["coefficients"]))
    rms = [f[0] for f in found]
    assert min(rms) < 0.05 and max(rms) > 15.0  # the range the rules are checked on
    return found


def test_strehl_rule_against_the_reference_rule_and_adaptive_quadrature(lenses):
    """The exact Strehl ratio by the rule within 1e-13 of the reference rule and of scipy's
    adaptive quadrature of the same series, far inside its stated error estimate."""
    for _rms, out, _reference, c in lenses:
        s = pupil.strehl_ratio(c)
        assert abs(s - pupil.strehl_ratio_reference(c)) < 1e-13
        w = lambda u, c=c: pupil.series_value(c, u)  # noqa: E731
        options = dict(limit=5000, epsabs=1e-14, epsrel=1e-13)
        real = integrate.quad(lambda u, w=w: math.cos(2 * math.pi * w(u)), 0.0, 1.0, **options)[0]
        imaginary = integrate.quad(lambda u, w=w: math.sin(2 * math.pi * w(u)), 0.0, 1.0, **options)[0]
        assert abs(s - (real * real + imaginary * imaginary)) < 1e-12
        assert abs(s - out[k.O_STREHL]) == 0.0
        assert 1e-12 < 1e-2 * out[k.O_STREHL_ERROR]


def _aberrated_sphere(waves):
    """Exit rays aimed at t = 25 mm with ``waves`` of ``rho^4 - rho^2/2`` added to optical paths of
    ~100 mm (the kernel's magnitudes), and the arguments of the searches."""
    focus, vertex, n_m, wavelength = 25.0, 2.0, 1.0, 587.6e-6
    rho, weights = gauss_pupil(16)
    rays = np.empty((16, 5))
    for i, y in enumerate(2.5 * rho):
        distance = math.hypot(y, focus - vertex)
        extra = waves * wavelength * (rho[i] ** 4 - 0.5 * rho[i] ** 2)
        rays[i] = (y, vertex, -y / distance, (focus - vertex) / distance, 100.0 - n_m * distance + extra)
    chief_path = 100.0 - n_m * (focus - vertex)
    return rays, chief_path, focus, vertex, n_m, wavelength, rho, weights


def test_the_strehl_ratio_over_the_focus_carries_rounding_noise():
    """``S(focus)`` near its maximum scatters about a quadratic fit by ~5e-13 (the wavefront from
    optical paths of ~100 mm, ulp ~2e-11 waves): the floor of any two searches' agreement."""
    rays, chief_path, focus, vertex, n_m, wavelength, rho, weights = _aberrated_sphere(0.05)
    scratch = np.empty(16), np.empty(16)
    s, at, _evaluations = pupil.max_strehl(
        rays, chief_path, focus - 0.7, focus + 0.4, 50.0, vertex, n_m, wavelength, rho, weights, focus - 0.7, math.nan
    )
    shifts = np.linspace(-1e-7, 1e-7, 201)
    values = np.array(
        [pupil.strehl_at_focus(rays, chief_path, at + d, vertex, n_m, wavelength, rho, weights, *scratch) for d in shifts]
    )
    scatter = np.abs(values - np.polyval(np.polyfit(shifts, values, 2), shifts)).max()
    assert 1e-14 < scatter < MAX_STREHL_AGREEMENT / 2.0
    assert values.max() <= s + scatter


#: The agreement of two searches of ``S(focus)`` for the largest Strehl ratio: each returns the
#: best of its own evaluations of a function that scatters by up to ~2e-12 at ``S ~ 1`` (test
#: above; the scatter goes as ``sqrt(S)`` times the wavefront's rounding), within ~1e-6 waves of
#: edge defocus of the peak where ``S`` is flat to that, so they differ by up to about twice the
#: scatter: observed up to 4.3e-12 (lenses here, Fig. 2's ramp; the search always slightly
#: below the reference, the best of its ~50 golden-section samples at the peak; from a focus
#: tolerance of 1e-7 to 1e-8 waves the gap went from 2.8e-12 to 2.1e-12, at the floor). On the
#: 343 states of ``benchmarks/optics_rules.py`` the gap reaches 1.5e-11, either sign, on weak
#: lenses of long focus (the paths' rounding grows with them).
MAX_STREHL_AGREEMENT = 1e-11


def test_max_strehl_search_against_the_reference_path(lenses):
    """The search (golden-section steps as the reference's to a bracket of 0.1 waves of edge
    defocus, then Brent's) finds the reference path's maximum (golden-section search to 1e-13
    relative, every pupil integral by the reference rule) within ``MAX_STREHL_AGREEMENT``, on
    every lens (a coarse scan's bracket can hold several peaks: Brent's search from the
    bracket's best point alone found 0.006376 against 0.006560 on the lens of 9.3 waves RMS)."""
    worst = 0.0
    for _rms, out, reference, _c in lenses:
        assert out[k.O_MAX_STREHL] >= out[k.O_STREHL]
        worst = max(worst, abs(out[k.O_MAX_STREHL] - reference[k.O_MAX_STREHL]))
    assert worst < MAX_STREHL_AGREEMENT


def test_max_strehl_search_takes_fewer_integrals_than_the_reference():
    """On the aberrated sphere: the same maximum within the agreement, in fewer pupil integrals."""
    args = _aberrated_sphere(0.05)
    rays, chief_path, focus, vertex, n_m, wavelength, rho, weights = args
    call = (rays, chief_path, focus - 0.7, focus + 0.4, 50.0, vertex, n_m, wavelength, rho, weights, focus - 0.7, math.nan)
    s, _at, evaluations = pupil.max_strehl(*call)
    s_reference, _at, evaluations_reference = pupil.max_strehl_reference(*call)
    assert abs(s - s_reference) < MAX_STREHL_AGREEMENT
    assert evaluations < evaluations_reference - 20


@pytest.mark.parametrize("frequency_cpmm", [10.0, 30.0, 50.0, 120.0])
def test_otf_rule_against_the_reference_rule(lenses, frequency_cpmm):
    """The MTF by the rule within 1e-11 of the reference rule (16-point panels of 2 waves, at
    rounding), and NaN (over the work limit) exactly where the reference is."""
    for _rms, out, _reference, c in lenses:
        hessian = derivative_maxima(c)[1]
        nu = frequency_cpmm * 587.6e-6 / (2.0 * out[k.O_NUMERICAL_APERTURE])
        value, reference = otf(c, nu, hessian), otf_reference(c, nu, hessian)
        assert math.isnan(value) == math.isnan(reference)
        if not math.isnan(value):
            assert abs(value - reference) < 1e-11
