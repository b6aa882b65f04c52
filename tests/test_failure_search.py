"""The bordered failure solve (delens._core.direct) against the voltage ramp it replaces.

Issue 11: on the table cells and a sample of the grid the new search gives the same status,
mode and location, and phi_fail, rho0/a, rho_min/a within 1e-9 relative of the ramp at the same
settings; the failure it returns is the FIRST one (checked against the ramp with both modes,
which brackets each crossing on its accepted steps).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import delens
from delens.studies.tables import table_designs

AGREEMENT = 1e-9
QUANTITIES = ("voltage", "rho0_over_a", "rho_min_over_a")


def grid_sample(count: int, seed: int = 11) -> list[delens.Design]:
    """Designs drawn from the axes of the grid scene (40 x 40 x 10)."""
    rng = np.random.default_rng(seed)
    prestretch = np.linspace(1.5, 6.0, 40)
    volume = np.geomspace(0.02, 0.5, 40)
    size = np.linspace(1.5, 6.0, 10)
    return [
        delens.Design(prestretch=prestretch[rng.integers(40)], volume=volume[rng.integers(40)], size=size[rng.integers(10)])
        for _ in range(count)
    ]


def assert_same(new, old):
    assert new.status == old.status
    assert new.mode == old.mode
    if old.status != "converged":
        return
    for q in QUANTITIES:
        a, b = getattr(new, q), getattr(old, q)
        assert abs(a - b) <= AGREEMENT * abs(b), (q, a, b, new.design)
    # The location: R/A of the failure (the junction R = 1, the frame B/A, or interior).
    assert abs(new.radius - old.radius) <= 1e-7 * old.radius, (new.radius, old.radius, new.design)


@pytest.mark.parametrize("tension_loss", ["anywhere", "outer_edge"])
def test_table_cells_and_grid_sample_agree_with_the_ramp(tension_loss):
    designs = table_designs() + grid_sample(40)
    paths = []
    for design in designs:
        new = delens.failure_limit(design, tension_loss=tension_loss)
        old = delens.failure_limit(design, tension_loss=tension_loss, search="ramp")
        assert old.search == "ramp"
        assert_same(new, old)
        paths.append(new.search)
        if new.search == "direct":
            assert new.continuation_steps == 0
    # The point of the redesign: the direct path solves (nearly) every design.
    assert paths.count("direct") >= 0.9 * len(paths), paths


def test_direct_path_is_cheaper_in_counted_work():
    shots_new, shots_old, iterations = [], [], []
    for design in grid_sample(40, seed=5):
        new = delens.failure_limit(design)
        old = delens.failure_limit(design, search="ramp")
        shots_new.append(new.lens_shots)
        shots_old.append(old.lens_shots)
        iterations.append(new.newton_iterations)
    assert np.median(shots_new) <= 30  # issue 11's target; the ramp needs ~90
    assert np.median(shots_new) < 0.5 * np.median(shots_old)
    assert np.median(iterations) <= 12


#: Prestretches around the switch from LT to EB at v/a^3 = 0.16, B/A = 2.76 (the switch lies
#: near b/B = 5.53 when tension may be lost anywhere, near 5.187 at the outer edge only), and b/B = 6.
CLOSE_PRESTRETCHES = {
    "anywhere": (5.45, 5.5, 5.525, 5.53, 5.535, 5.55, 5.6, 6.0),
    "outer_edge": (5.1, 5.18, 5.185, 5.187, 5.19, 5.2, 5.3, 6.0),
}


@pytest.mark.parametrize("tension_loss", ["anywhere", "outer_edge"])
def test_first_failure_where_breakdown_and_tension_loss_are_close(tension_loss):
    """Where EB and LT lie within a fraction of a per cent of each other, the reported failure
    is the first of the two voltages that the ramp finds when it continues past the first
    failure (``both_modes``), on both sides of the switch."""
    gaps = []
    for prestretch in CLOSE_PRESTRETCHES[tension_loss]:
        design = delens.Design(prestretch=prestretch, volume=0.16, size=2.76)
        new = delens.failure_limit(design, tension_loss=tension_loss)
        both = delens.failure_limit(design, tension_loss=tension_loss, both_modes=True)
        assert new.status == "converged" and both.status == "converged"
        assert math.isfinite(both.lt_voltage) and math.isfinite(both.eb_voltage)
        gaps.append((both.lt_voltage - both.eb_voltage) / both.eb_voltage)
        first = "LT" if both.lt_voltage < both.eb_voltage else "EB"
        assert new.mode == first, (prestretch, new.mode, both.lt_voltage, both.eb_voltage)
        assert new.voltage == pytest.approx(min(both.lt_voltage, both.eb_voltage), rel=AGREEMENT)
        if new.mode == "LT":
            assert new.radius == pytest.approx(both.lt_radius, rel=1e-7)
        else:
            assert new.radius == pytest.approx(both.eb_radius, rel=1e-7)
    gaps = np.array(gaps)
    assert (gaps < 0).any() and (gaps > 0).any()  # both sides of the switch
    assert np.abs(gaps).min() < 2e-3  # and a really close case


def test_prestretch_scan_modes_switch_where_the_ramp_says():
    """Across the switch from LT to EB in b/B the direct path reports the first failure on
    both sides (a later crossing would show up as a mode or voltage difference)."""
    for prestretch in np.linspace(4.5, 6.5, 9):
        for tension_loss in ("anywhere", "outer_edge"):
            design = delens.Design(prestretch=float(prestretch), volume=0.16, size=2.76)
            new = delens.failure_limit(design, tension_loss=tension_loss)
            old = delens.failure_limit(design, tension_loss=tension_loss, search="ramp")
            assert_same(new, old)


def test_search_argument_is_checked():
    with pytest.raises(ValueError, match="search"):
        delens.failure_limit(delens.Design(prestretch=4.0, volume=0.16, size=2.76), search="bisection")


def test_stiff_and_extreme_cases_agree_with_the_ramp():
    """The stability table's cases (Gent lock-up, b/B = 6, tiny and deep caps, short and long
    actuators, neo-Hookean): the same failure as the ramp to 1e-9, so their errors against the
    scipy baseline (results/stability.md) are those of the ramp."""
    from delens.studies.stability import stability_cases

    for case in stability_cases():
        for tension_loss in ("anywhere", "outer_edge"):
            new = delens.failure_limit(case.design, tension_loss=tension_loss)
            old = delens.failure_limit(case.design, tension_loss=tension_loss, search="ramp")
            assert_same(new, old)
