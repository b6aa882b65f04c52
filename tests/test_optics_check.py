"""Independent check of delens.optics against an established optics library, optiland
(test-only extra ``optics-check``; skipped when it is not installed).

The Fig. 2 device's failure-limited lens is handed to optiland as two even aspheres fitted to
the computed surface (base sphere of the apex radius plus r^4 .. r^16 terms, a least-squares
fit of the sag; its residual is asserted below): optiland's own paraxial trace, real-ray trace
and wavefront must give the same focal length, back focal length, longitudinal spherical
aberration and wavefront error.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import delens
from delens.optics.performance import state_surface
from delens.optics.surface import evaluate

optiland = pytest.importorskip("optiland")

FIG2_LENS_RADIUS_MM = 4.0 * 2.625 / 2.76
INDEX = 1.40


def even_asphere_fit(r, sag, slope, curvature, terms: int = 7):
    """``(radius, coefficients of r^4 .. r^(2 terms + 2), max residual)`` fitted to the sag."""
    rho = 1.0 / curvature[0]
    x = np.linspace(0.0, r[-1], 400)
    s = np.array([evaluate(r, sag, slope, curvature, v)[0] for v in x])
    base = x**2 / (rho * (1.0 + np.sqrt(1.0 - x**2 / rho**2)))
    powers = np.arange(2, 2 + terms)
    scaled = np.stack([(x / x[-1]) ** (2 * p) for p in powers], 1)
    c, *_ = np.linalg.lstsq(scaled, s - base, rcond=None)
    coefficients = c / x[-1] ** (2 * powers)
    residual = np.abs(base + np.stack([x ** (2 * p) for p in powers], 1) @ coefficients - s).max()
    return rho, coefficients, residual


def optiland_lens(rho, coefficients, thickness, image_distance, pupil_diameter):
    from optiland import optic
    from optiland.materials import IdealMaterial

    lens = optic.Optic()
    lens.surfaces.add(index=0, radius=np.inf, thickness=np.inf)
    lens.surfaces.add(
        index=1,
        radius=rho,
        thickness=thickness,
        is_stop=True,
        material=IdealMaterial(n=INDEX),
        surface_type="even_asphere",
        conic=0.0,
        coefficients=[0.0, *coefficients],
    )
    lens.surfaces.add(
        index=2,
        radius=-rho,
        thickness=image_distance,
        surface_type="even_asphere",
        conic=0.0,
        coefficients=[0.0, *(-coefficients)],
    )
    lens.surfaces.add(index=3)
    lens.set_aperture(aperture_type="EPD", value=pupil_diameter)
    lens.fields.set_type(field_type="angle")
    lens.fields.add(y=0)
    lens.wavelengths.add(value=0.5876, is_primary=True)
    return lens


@pytest.fixture(scope="module")
def failure_lens():
    failure = delens.failure_limit(delens.Design(4.0, 0.16, 2.76))
    result = delens.optical_performance(failure, lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=INDEX, aperture=0.9)
    assert result.status == "converged"
    code, r, sag, slope, curvature = state_surface(failure, FIG2_LENS_RADIUS_MM)
    rho, coefficients, residual = even_asphere_fit(r, sag, slope, curvature)
    assert residual < 1e-9  # mm: the asphere is the computed surface to far below a wavelength
    return result, rho, coefficients, 2.0 * sag[-1]


def test_paraxial_focal_lengths_agree_with_optiland(failure_lens):
    result, rho, coefficients, thickness = failure_lens
    lens = optiland_lens(rho, coefficients, thickness, result.back_focal_length_mm, 2 * result.aperture_radius_mm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert float(lens.paraxial.f2()) == pytest.approx(result.focal_length_mm, rel=1e-12)
        # optiland's back focal point relative to the image surface, placed at delens' BFL.
        assert abs(float(lens.paraxial.F2())) < 1e-10


def test_real_ray_spherical_aberration_agrees_with_optiland(failure_lens):
    result, rho, coefficients, thickness = failure_lens
    lens = optiland_lens(rho, coefficients, thickness, result.back_focal_length_mm, 2 * result.aperture_radius_mm)
    image = thickness + result.back_focal_length_mm
    fan = result.ray_fan
    pupils = np.array([1.0, 0.5, 0.25])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rays = lens.trace_generic(0.0, 0.0, 0.0, pupils, 0.5876)
    y, z, m, n = (np.asarray(getattr(rays, c), dtype=float) for c in ("y", "z", "M", "N"))
    theirs = (z - y * n / m) - image
    ours = np.interp(pupils, fan["pupil"], fan["longitudinal_aberration_mm"])
    assert ours[0] == result.longitudinal_spherical_aberration_mm
    assert np.allclose(theirs, ours, rtol=1e-6, atol=1e-8), (theirs, ours)


def test_wavefront_error_at_best_focus_agrees_with_optiland(failure_lens):
    """Both put the reference sphere through the paraxial exit pupil (stop at the front apex);
    optiland samples the pupil on a square grid (128 across), delens by Gauss quadrature, so
    they agree to optiland's sampling (~0.5 %)."""
    from optiland.wavefront import Wavefront

    result, rho, coefficients, thickness = failure_lens
    lens = optiland_lens(
        rho, coefficients, thickness, result.back_focal_length_mm + result.best_focus_shift_mm, 2 * result.aperture_radius_mm
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = Wavefront(lens, num_rays=128, distribution="uniform").get_data((0.0, 0.0), 0.5876)
    opd = np.asarray(data.opd, dtype=float)[np.asarray(data.intensity, dtype=float) > 0]
    rms = np.sqrt(np.mean((opd - opd.mean()) ** 2))
    pv = opd.max() - opd.min()
    w0 = thickness / 2
    focus = w0 + result.back_focal_length_mm + result.best_focus_shift_mm
    exit_pupil = w0 + 1.0 / ((INDEX - 1.0) / rho - INDEX / thickness)
    assert float(data.radius) == pytest.approx(focus - exit_pupil, rel=1e-9)
    print(f"optiland RMS {rms:.4f} PV {pv:.4f}; delens {result.rms_wavefront_waves:.4f} {result.peak_to_valley_waves:.4f}")
    assert rms == pytest.approx(result.rms_wavefront_waves, rel=0.01)
    assert pv == pytest.approx(result.peak_to_valley_waves, rel=0.01)
