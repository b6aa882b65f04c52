"""delens.optics: exact limits (sphere, flat membrane, paraxial focus), statuses, the API."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import delens
from delens._core.codes import Ray
from delens.optics import kernel
from delens.optics.paraxial import seidel_spherical
from delens.optics.performance import surface_performance
from delens.optics.raytrace import axis_crossing, trace_ray

FIG2 = delens.Design(4.0, 0.16, 2.76)
#: The Fig. 2 scene's reading: outer diameter 5.25 mm, B/A = 2.76, b/B = 4: a = 4 x 2.625 / 2.76 mm.
FIG2_LENS_RADIUS_MM = 4.0 * 2.625 / 2.76


def sphere_cap(rho: float, edge: float, nodes: int = 200):
    """A spherical cap of radius ``rho`` over ``0 <= r <= edge``: ``(r, sag, slope, curvature)``,
    exact at nodes graded towards the apex."""
    r = edge * np.linspace(0.0, 1.0, nodes) ** 1.5
    root = np.sqrt(rho**2 - r**2)
    return r, r**2 / (rho + root), r / root, rho**2 / root**3


def thick_lens_power(rho, thickness, n, n_m=1.0):
    """The thick-lens formula written out independently: 1/f = (n - n_m)/n_m (2/rho - (n - n_m) d/(n rho^2))."""
    return (n - n_m) * (2.0 / rho - (n - n_m) * thickness / (n * rho**2))


@pytest.mark.parametrize("rho, edge, n", [(20.0, 3.8, 1.40), (6.0, 4.0, 1.52), (4.0, 3.9, 1.33)])
def test_sphere_cap_power_is_the_thick_lens_formula(rho, edge, n):
    r, z, slope, curvature = sphere_cap(rho, edge)
    o = surface_performance(r, z, slope, curvature, refractive_index=n, aperture_radius_mm=0.5 * edge)
    thickness = 2.0 * edge**2 / (rho + math.sqrt(rho**2 - edge**2))
    expected = 1000.0 * thick_lens_power(rho, thickness, n)
    assert o.status == "converged"
    assert abs(o.power_diopters / expected - 1.0) < 1e-10
    assert abs(o.center_thickness_mm / thickness - 1.0) < 1e-12
    # The ray-traced power n_m sin(u')/h at h -> 0 (Richardson on h, h/2; error O(h^4)) is the same.
    traced = []
    for h in (1e-3 * edge, 0.5e-3 * edge):
        code, _y, _t, dy, _dt, _path = trace_ray(r, z, slope, curvature, h, n, 1.0)
        assert code == Ray.OK
        traced.append(-dy / h * 1000.0)
    limit = (4.0 * traced[1] - traced[0]) / 3.0
    assert abs(limit / expected - 1.0) < 1e-10


def test_paraxial_focus_of_traced_rays_converges_to_the_formula_at_second_order():
    rho, edge, n = 10.0, 3.8, 1.40
    r, z, slope, curvature = sphere_cap(rho, edge)
    o = surface_performance(r, z, slope, curvature, refractive_index=n, aperture_radius_mm=edge * 0.9)
    focus = z[-1] + o.back_focal_length_mm
    heights = edge * 0.04 / 2.0 ** np.arange(6)
    errors = []
    for h in heights:
        code, y, t, dy, dt, _path = trace_ray(r, z, slope, curvature, h, n, 1.0)
        assert code == Ray.OK
        errors.append(abs(axis_crossing(y, t, dy, dt) - focus))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 2.0) < 0.05), orders
    assert errors[-1] / o.back_focal_length_mm < 5e-7


def test_small_aperture_spherical_aberration_is_seidels():
    """W040 from the traced wavefront (its Z11 term: W040 rho^4 has Z11 = W040/(6 sqrt 5))
    tends to Welford's S_I/8 as the aperture shrinks; the relative gap falls like h^2.
    Sign: W here is the ray's optical path minus the chief ray's, so an under-corrected lens
    has W040 < 0, while Welford's S_I > 0."""
    rho, edge, n = 10.0, 3.8, 1.40
    r, z, slope, curvature = sphere_cap(rho, edge, nodes=400)
    gaps = []
    for h in (0.4, 0.2, 0.1):
        o = surface_performance(r, z, slope, curvature, refractive_index=n, aperture_radius_mm=h, wavelength_nm=500.0)
        seidel = seidel_spherical(1.0 / rho, 2.0 * z[-1], n, 1.0, h) / 8.0 / 500e-6
        assert seidel > 0.0
        assert math.isclose(o.seidel_w040_waves, seidel, rel_tol=1e-12)
        traced_w040 = o.zernike["primary_spherical"] * 6.0 * math.sqrt(5.0)
        gaps.append(abs(-traced_w040 / seidel - 1.0))
    assert gaps[-1] < 2e-3, gaps
    orders = np.log2(np.array(gaps[:-1]) / np.array(gaps[1:]))
    assert np.all(np.abs(orders - 2.0) < 0.1), orders


def test_flat_membrane_has_zero_power_and_no_aberration():
    r = np.linspace(0.0, 3.8, 50)
    zero = np.zeros_like(r)
    o = surface_performance(r, zero, zero, zero, refractive_index=1.4, aperture_radius_mm=3.0, max_strehl=True)
    assert o.status == "converged"
    assert o.power_diopters == 0.0
    assert math.isinf(o.focal_length_mm) and math.isinf(o.back_focal_length_mm)
    assert o.rms_wavefront_waves == 0.0 and o.peak_to_valley_waves == 0.0 and o.strehl == 1.0
    assert o.max_strehl == 1.0 and o.strehl_error == 0.0
    assert o.diffraction_limited


def test_total_internal_reflection_is_a_status_with_paraxials_kept():
    r, z, slope, curvature = sphere_cap(4.0, 3.96)
    o = surface_performance(r, z, slope, curvature, refractive_index=1.6, aperture_radius_mm=3.9)
    assert o.status == "total_internal_reflection"
    assert math.isfinite(o.power_diopters) and o.power_diopters > 0
    assert math.isnan(o.rms_wavefront_waves) and not o.diffraction_limited and o.ray_fan is None


def test_rest_state_with_and_without_profile_agree_and_match_the_formula():
    plain = delens.rest_state(FIG2)
    profiled = delens.rest_state(FIG2, profiles=True)
    kwargs = dict(lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.40)
    a = delens.optical_performance(plain, **kwargs)
    b = delens.optical_performance(profiled, **kwargs)
    assert a.status == b.status == "converged"
    # The profile's z has z(A) = 0: its sag near the apex carries a rounding of ~1e-16 w0.
    for name in ("power_diopters", "back_focal_length_mm", "rms_wavefront_waves", "peak_to_valley_waves"):
        assert math.isclose(getattr(a, name), getattr(b, name), rel_tol=1e-11), name
    mm = FIG2_LENS_RADIUS_MM  # per a
    rho = plain.rho_over_a * mm
    assert math.isclose(a.apex_radius_of_curvature_mm, rho, rel_tol=1e-12)
    assert math.isclose(a.lens_radius_mm, plain.lens_radius_over_a * mm, rel_tol=1e-12)
    assert math.isclose(a.power_diopters, 1000.0 * thick_lens_power(rho, a.center_thickness_mm, 1.40), rel_tol=1e-12)
    assert math.isclose(a.aperture_radius_mm, 0.9 * a.lens_radius_mm, rel_tol=1e-14)
    # The centre thickness is twice the apex height of the profile: w0 = z(0) - z(A).
    w0_over_a = (profiled.lens_profile["z"][0] + 0.5 * profiled.lens_profile["r"][0] ** 2 / (plain.rho_over_a * 4.0)) / 4.0
    assert math.isclose(a.center_thickness_mm, 2 * w0_over_a * mm, rel_tol=1e-9)
    assert a.f_number == pytest.approx(a.focal_length_mm / (2 * a.aperture_radius_mm), rel=1e-14)
    assert a.marechal_strehl == pytest.approx(math.exp(-((2 * math.pi * a.rms_wavefront_waves) ** 2)), rel=1e-12)


def test_a_refined_state_is_traced_on_the_mesh_it_was_solved_at():
    """b/B 1.5, v/a^3 4, B/A 100 is refined to 160/2048 at rest: without settings the optics
    re-integrate its lens on those 160 steps (as its profile does), not on the default 20."""
    state = delens.rest_state(delens.Design(1.5, 4.0, 100.0))
    assert state.status == "converged" and state.steps == 160
    kwargs = dict(lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.40)
    own = delens.optical_performance(state, **kwargs)
    same = delens.optical_performance(state, settings=delens.Settings(steps=160), **kwargs)
    coarse = delens.optical_performance(state, settings=delens.Settings(), **kwargs)
    assert own.power_diopters == same.power_diopters and own.center_thickness_mm == same.center_thickness_mm
    assert own.center_thickness_mm != coarse.center_thickness_mm


def test_actuation_raises_the_power_up_to_failure():
    rest = delens.optical_performance(delens.rest_state(FIG2), lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.4)
    failure = delens.failure_limit(FIG2)
    at_failure = delens.optical_performance(failure, lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.4)
    assert at_failure.status == "converged" and at_failure.voltage == failure.voltage
    assert at_failure.power_diopters > rest.power_diopters > 0
    assert at_failure.rms_wavefront_waves > rest.rms_wavefront_waves
    # The failure limit's own apex radius: the same lens as the API's failure state.
    assert math.isclose(at_failure.apex_radius_of_curvature_mm, failure.rho_min_over_a * FIG2_LENS_RADIUS_MM, rel_tol=1e-12)


def test_statuses_never_a_silent_nan():
    state = delens.rest_state(FIG2)
    unsolved = dataclasses.replace(state, status="no_convergence", apex_stretch=math.nan, pressure=math.nan)
    o = delens.optical_performance(unsolved, lens_radius_mm=3.8, refractive_index=1.4)
    assert o.status == "no_profile" and o.state_status == "no_convergence" and math.isnan(o.power_diopters)
    big = delens.optical_performance(state, lens_radius_mm=3.8, refractive_index=1.4, aperture_mm=10.0)
    assert big.status == "aperture_outside_lens" and math.isfinite(big.power_diopters) and math.isnan(big.rms_wavefront_waves)
    for result in (o, big):
        for f in dataclasses.fields(result):
            value = getattr(result, f.name)
            if isinstance(value, float) and math.isnan(value):
                assert result.status != "converged"


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(lens_radius_mm=0.0, refractive_index=1.4), "lens_radius_mm"),
        (dict(lens_radius_mm=3.8, refractive_index=0.9), "refractive_index"),
        (dict(lens_radius_mm=3.8, refractive_index=1.4, aperture=1.2), "aperture"),
        (dict(lens_radius_mm=3.8, refractive_index=1.4, wavelength_nm=-1), "wavelength_nm"),
        (dict(lens_radius_mm=3.8, refractive_index=1.4, aperture_mm=math.inf), "aperture_mm"),
        (dict(lens_radius_mm=3.8, refractive_index=1.4, pupil_rays=2), "pupil_rays"),
    ],
)
def test_bad_input_is_a_value_error_naming_the_parameter(kwargs, message):
    with pytest.raises(ValueError, match=message):
        delens.optical_performance(delens.rest_state(FIG2), **kwargs)


def test_refractive_index_is_required():
    with pytest.raises(TypeError):
        delens.optical_performance(delens.rest_state(FIG2), lens_radius_mm=3.8)


def test_kernel_layout_matches_the_result():
    assert kernel.OPTICS_FIELDS == kernel.O_CHROMATIC_ABERRATION_MM + 1
    assert set(delens.optics.STATUS_NAMES) == set(range(9))


def test_fast_lens_where_rays_miss_some_reference_spheres_still_finds_its_best_focus():
    """Regression: this grid design's lens (144.6 D at failure) has foci in the search bracket
    where a marginal ray misses the reference sphere; that once raised ZeroDivisionError inside
    a sweep. Now the bracket scan skips them."""
    design = delens.Design(1.5, 0.35941115, 4.5)
    for state in (delens.rest_state(design), delens.failure_limit(design)):
        o = delens.optical_performance(state, lens_radius_mm=3.8, refractive_index=1.4)
        assert o.status == "converged" and math.isfinite(o.rms_wavefront_waves) and o.rms_wavefront_waves > 1.0


def test_membrane_shells_reduce_to_the_thick_lens_in_their_limits():
    """The paraxial trace through shell, liquid, shell against Gullstrand's thick lens: shells of
    the liquid's index make one lens of radius rho + h/2 and thickness 2 w0 + h; shells of the
    medium's index leave the liquid lens of radius rho - h/2 and thickness 2 w0 - h; no shell
    is the lens as computed."""
    from delens.optics.membrane import shell_lens
    from delens.optics.paraxial import thick_lens

    rho, w0, h, n = 19.4, 0.8, 0.03, 1.40
    for shell_index, radius, thickness, vertex in (
        (n, rho + h / 2, 2 * w0 + h, w0 + h / 2),
        (1.0, rho - h / 2, 2 * w0 - h, w0 - h / 2),
    ):
        power, focus = shell_lens(rho, w0, h, n, shell_index, 1.0)
        expected, _f, back = thick_lens(1.0 / radius, thickness, n, 1.0)
        assert power == pytest.approx(expected, rel=1e-13) and focus == pytest.approx(vertex + back, rel=1e-13)
    power, focus = shell_lens(rho, w0, 0.0, n, 1.47, 1.0)
    expected, _f, back = thick_lens(1.0 / rho, 2 * w0, n, 1.0)
    assert power == pytest.approx(expected, rel=1e-14) and focus == pytest.approx(w0 + back, rel=1e-14)
    with pytest.raises(ValueError, match="shell thickness"):
        shell_lens(rho, w0, 2 * w0, n, 1.47, 1.0)


def test_membrane_fields_of_the_paper_device():
    """With the device's layers (0.5 mm before stretching) the apex shell is 0.5 / l0^2 thick,
    and the power with the shells stays within 1 % of the membrane as a surface."""
    state = delens.rest_state(FIG2)
    o = delens.optical_performance(
        state, lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.4, membrane_thickness_mm=0.5, membrane_index=1.47
    )
    assert o.membrane_shell_thickness_mm == pytest.approx(0.5 / state.apex_stretch**2, rel=1e-15)
    assert 0.0 < abs(o.membrane_power_diopters / o.power_diopters - 1.0) < 0.01
    plain = delens.optical_performance(state, lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=1.4)
    assert math.isnan(plain.membrane_power_diopters) and plain.power_diopters == o.power_diopters
    with pytest.raises(ValueError, match="together"):
        delens.optical_performance(state, lens_radius_mm=3.8, refractive_index=1.4, membrane_index=1.47)


@pytest.mark.slow  # a fresh process: compiles the optics where the cache is cold
def test_a_default_call_compiles_no_opt_in_kernel():
    """``opt_in=None`` removes the opt-in branch before typing: in a fresh process a default call
    neither compiles nor loads the kernel of the largest Strehl ratio and the MTF; asking for the
    largest Strehl ratio does."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(
        """
        import numpy as np
        from delens.optics import kernel, pupil
        from delens.optics.performance import surface_performance
        r = 3.8 * np.linspace(0.0, 1.0, 200) ** 1.5
        root = np.sqrt(400.0 - r**2)
        arrays = (r, r**2 / (20.0 + root), r / root, 400.0 / root**3)
        default = surface_performance(*arrays, refractive_index=1.4, aperture_radius_mm=1.9)
        counts = [len(kernel.opt_in_fields.signatures), len(pupil.max_strehl.signatures)]
        scanned = surface_performance(*arrays, refractive_index=1.4, aperture_radius_mm=1.9, max_strehl=True)
        counts.append(len(kernel.opt_in_fields.signatures))
        print(default.status, scanned.status, default.strehl == scanned.strehl, *counts)
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    status, scanned, same, *counts = done.stdout.split()
    assert (status, scanned, same) == ("converged", "converged", "True")
    assert [int(c) for c in counts] == [0, 0, 1]
