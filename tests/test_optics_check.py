"""Independent check of delens.optics against an established optics library, optiland
(test-only extra ``optics-check``; skipped when it is not installed).

The Fig. 2 device's failure-limited lens is handed to optiland as two even aspheres fitted to
the computed surface (base sphere of the apex radius plus r^4 .. r^16 terms, a least-squares
fit of the sag; its residual is asserted below): optiland's own paraxial trace, real-ray trace
and wavefront must give the same focal length, back focal length, longitudinal spherical
aberration and wavefront error; optiland's FFT point-spread function the same exact Strehl ratio
and diffraction MTF (at its own frequency nodes), to its pupil sampling.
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


def fitted_lens(state):
    result = delens.optical_performance(state, lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=INDEX, aperture=0.9)
    assert result.status == "converged"
    code, r, sag, slope, curvature = state_surface(state, FIG2_LENS_RADIUS_MM)
    rho, coefficients, residual = even_asphere_fit(r, sag, slope, curvature)
    assert residual < 1e-9  # mm: the asphere is the computed surface to far below a wavelength
    return result, rho, coefficients, 2.0 * sag[-1]


@pytest.fixture(scope="module")
def failure_lens():
    return fitted_lens(delens.failure_limit(delens.Design(4.0, 0.16, 2.76)))


@pytest.fixture(scope="module")
def rest_lens():
    return fitted_lens(delens.rest_state(delens.Design(4.0, 0.16, 2.76)))


def lens_at_best_focus(fitted):
    """optiland's lens with its image plane at delens' least-RMS focus."""
    result, rho, coefficients, thickness = fitted
    return optiland_lens(
        rho, coefficients, thickness, result.back_focal_length_mm + result.best_focus_shift_mm, 2 * result.aperture_radius_mm
    )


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


@pytest.mark.parametrize("which", ["rest_lens", "failure_lens"])
def test_exact_strehl_agrees_with_optiland_fft_psf(which, request):
    """optiland's Strehl ratio is its FFT PSF's peak over the unaberrated one's, on a square grid
    of 1024 pupil samples across (padded to 4096): the exact |<exp(2 pi i W)>|^2 of delens at the
    same focus (0.069 at rest, 0.0098 at failure: 0.7 and 3.8 waves RMS) to its sampling; at 512
    samples the failure lens differs by 0.26 %, at 1024 by 0.06 %."""
    from optiland.psf import FFTPSF

    fitted = request.getfixturevalue(which)
    result = fitted[0]
    lens = lens_at_best_focus(fitted)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theirs = float(FFTPSF(lens, (0.0, 0.0), 0.5876, num_rays=1024, grid_size=4096).strehl_ratio())
    print(f"{which}: optiland Strehl {theirs:.6g}, delens {result.strehl:.6g}")
    assert theirs == pytest.approx(result.strehl, rel=2e-3)


def test_mtf_agrees_with_optiland_fft_mtf(failure_lens):
    """optiland's MTF (the FFT of its FFT PSF, on frequency nodes one pupil lag apart) against
    delens' at the same nodes, those nearest 10, 30 and 50 cycles/mm, for the failure lens at its
    least-RMS focus: the difference falls as optiland's pupil sampling is refined (512 -> 1024
    samples across), and at 1024 it is below 1e-4 (MTF(0) = 1)."""
    from optiland.mtf import FFTMTF

    lens = lens_at_best_focus(failure_lens)
    differences = []
    for rays in (512, 1024):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mtf = FFTMTF(lens, fields=[(0.0, 0.0)], wavelength=0.5876, num_rays=rays, grid_size=4 * rays)
        frequencies = np.asarray(mtf.freq_tang[0], dtype=float)
        tangential = np.asarray(mtf.mtf[0][0], dtype=float)
        sagittal = np.asarray(mtf.mtf[0][1], dtype=float)
        nodes = [round(f / frequencies[1]) for f in (10.0, 30.0, 50.0)]
        ours = delens.optical_performance(
            delens.failure_limit(delens.Design(4.0, 0.16, 2.76)),
            lens_radius_mm=FIG2_LENS_RADIUS_MM,
            refractive_index=INDEX,
            aperture=0.9,
            mtf_frequencies_cpmm=frequencies[nodes],
        )
        assert ours.status == "converged"
        values = np.array(list(ours.mtf.values()))
        assert np.allclose(tangential[nodes], sagittal[nodes], rtol=1e-12, atol=0)
        differences.append(np.abs(tangential[nodes] - values).max())
        print(f"{rays} samples: frequencies {frequencies[nodes]}, optiland {tangential[nodes]}, delens {values}")
    assert differences[1] < differences[0]
    assert differences[1] < 1e-4
