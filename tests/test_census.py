"""The census: reproducible draws over the wide domain, and one small run end to end."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from delens.design import prestretch_invariant
from delens.studies import census

#: Slow tier (a census run end to end): `pytest -m "not slow"` leaves it out.
pytestmark = pytest.mark.slow


def test_draws_are_reproducible_valid_and_cover_the_domain():
    a = census.draw_designs(500, seed=7)
    b = census.draw_designs(500, seed=7)
    assert a.equals(b)
    assert not a.equals(census.draw_designs(500, seed=8))
    assert a.prestretch.between(*census.PRESTRETCH_RANGE).all()
    assert a.volume.between(*census.VOLUME_RANGE).all()
    assert a["size"].between(*census.SIZE_RANGE).all()
    finite = a.jlim[np.isfinite(a.jlim.to_numpy())]
    assert (finite >= 30.0).all()
    # Every drawn J_lim is a valid design: above the Gent invariant of its prestretch.
    assert all(j > prestretch_invariant(p) for p, j in zip(a.prestretch, a.jlim))
    neo = np.isinf(a.jlim.to_numpy()).mean()
    assert 0.1 < neo < 0.3
    for design in a.itertuples():
        census.design_of(design)  # raises ValueError on an invalid design


def test_small_census_runs_and_reuses_its_baseline(tmp_path):
    out = tmp_path / "census.parquet"
    frame = census.run_census(6, seed=3, baseline_sample=2, baseline_rtol=1e-8, baseline_timeout=None, workers=1, out=out)
    assert len(frame) == 6 and out.exists()
    checked = frame[frame.baseline_status.notna()]
    assert len(checked) >= 2
    both = checked[(checked.delens_status == "converged") & (checked.baseline_status == "converged")]
    for row in both.itertuples():
        assert row.delens_mode == row.baseline_mode
        assert row.difference_voltage < 1e-5
    table = census.census_tables(frame)
    assert "Statuses of delens by region" in table
    loaded = census.load_census(out)
    assert len(loaded) == 6
    again = census.run_census(6, seed=3, baseline_sample=2, baseline_rtol=1e-8, baseline_timeout=None, workers=1, out=out)
    pairs = zip(again.baseline_seconds.fillna(-1.0), frame.baseline_seconds.fillna(-1.0))
    assert all(math.isclose(x, y) for x, y in pairs)  # reused, not re-run


def test_delens_rows_do_not_depend_on_the_number_of_threads():
    designs = census.draw_designs(40, seed=5)
    designs = designs[designs.volume < 0.5].head(8)
    one = census.solve_delens(designs, workers=1).drop(columns="delens_seconds")
    two = census.solve_delens(designs, workers=2, bar=True).drop(columns="delens_seconds")
    pd.testing.assert_frame_equal(one, two)


def test_an_emi_is_checked_against_the_baselines_stopping_voltage():
    """A delens EMI agrees with a baseline that stopped on the instability when the stopping
    voltage (6 digits in the detail) lies within EMI_GAP below it, its rounding allowed for;
    a stop above the EMI (a baseline solution beyond the claimed maximum of phi) does not."""
    assert census.baseline_stopped_voltage("continuation stopped at phi = 0.350049 (electromechanical_instability)") == 0.350049
    assert math.isnan(census.baseline_stopped_voltage("no failure up to phi = 1"))
    assert math.isnan(census.baseline_stopped_voltage(None))
    rows = pd.DataFrame(
        dict(
            design=[1, 2, 3, 4],
            delens_status="converged",
            delens_mode=["EMI", "EMI", "EMI", "LT"],
            delens_voltage=[0.183957889, 0.35004814, 0.5, 0.5],
            baseline_status="electromechanical_instability",
            baseline_detail=[
                "continuation stopped at phi = 0.183958 (electromechanical_instability)",  # rounds up past the EMI
                "continuation stopped at phi = 0.350049 (electromechanical_instability)",  # above it by >= 3.6e-7
                "continuation stopped at phi = 0.49 (electromechanical_instability)",  # 2e-2 below
                "continuation stopped at phi = 0.5 (electromechanical_instability)",  # not an EMI of delens
            ],
        )
    )
    emi = census.emi_checks(rows)
    assert list(emi.design) == [1, 2, 3]
    assert list(emi.agree) == [True, False, False]
    assert census.emi_checks(rows[rows.delens_mode == "LT"]).empty  # none to check (the Mooney-Rivlin census)
    # Below a power of ten: a stop printed "0.1" may be 0.09999995, just below an EMI of 0.09999996.
    edge = rows.iloc[:1].assign(delens_voltage=0.09999996, baseline_detail="continuation stopped at phi = 0.1 (x)")
    assert bool(census.emi_checks(edge).agree.iloc[0])
    assert not bool(census.emi_checks(edge.assign(delens_voltage=0.0999999)).agree.iloc[0])
    # A disagreeing EMI stays in the one-sided list of the census tables; an agreeing one leaves it.
    assert list(census.one_sided_designs(rows, emi).design) == [2, 3, 4]
