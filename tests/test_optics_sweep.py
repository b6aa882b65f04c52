"""[outputs] optics in a scene: the table's optical columns (delens.optics.columns)."""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

import delens
from delens.optics.columns import FIELD_NAMES
from delens.sweep import read_output, run_scene
from delens.sweep.scene import parse_scene

OPTICS = {"lens_radius_mm": 3.8, "refractive_index": 1.40, "wavelength_nm": 587.6, "aperture": 0.9}
#: With the opt-in columns: the MTF at 30 cycles/mm and the largest Strehl ratio over the focus.
FULL = {**OPTICS, "mtf_cpmm": 30.0, "max_strehl": True}


def scene(outputs, name="optics_small"):
    return {
        "scene": {"name": name},
        "grid": {"prestretch": [1.5, 4.0], "volume": [0.05, 0.16], "size": [2.76], "jlim": [2.0, 120.0]},
        "outputs": outputs,
    }


def test_optics_columns_match_the_api(tmp_path):
    paths = run_scene(scene({"table": True, "optics": FULL}), tmp_path / "optics.parquet", progress=False)
    table = read_output(paths["table"])
    assert set(FIELD_NAMES) <= set(table.columns)
    meta = json.loads(pq.read_schema(paths["table"]).metadata[b"delens"])
    assert all(name in meta["columns"] for name in FIELD_NAMES)
    # prestretch 1.5 with J_lim = 2 is below the Gent invariant: bad_input, so no optics either.
    bad = table[table.status == "bad_input"]
    assert len(bad) == 2 and (bad.rest_optics_status == "no_profile").all() and bad.rest_power_diopters.isna().all()
    checked = 0
    for row in table[table.status == "converged"].itertuples():
        design = delens.Design(row.prestretch, row.volume, row.size, row.jlim)
        rest = delens.optical_performance(delens.rest_state(design), **OPTICS)
        failure = delens.optical_performance(delens.failure_limit(design), max_strehl=True, **OPTICS)
        assert row.rest_optics_status == rest.status and row.failure_optics_status == failure.status
        assert math.isclose(row.rest_power_diopters, rest.power_diopters, rel_tol=1e-10)
        # the failure kernel's own unknowns; the sweep warm-starts along the grid (on by default), so
        # its failure point is the API's cold one within the Newton tolerance, not to the bit
        assert math.isclose(row.failure_power_diopters, failure.power_diopters, rel_tol=1e-10)
        assert math.isclose(row.failure_rms_wavefront_waves, failure.rms_wavefront_waves, rel_tol=1e-9)
        assert math.isclose(row.rest_rms_wavefront_waves, rest.rms_wavefront_waves, rel_tol=1e-8)
        assert row.tuning_range_diopters == pytest.approx(failure.power_diopters - rest.power_diopters, rel=1e-9)
        f0, f1 = rest.focal_length_mm, failure.focal_length_mm
        assert row.focal_length_change == pytest.approx((f0 - f1) / f0, rel=1e-9)
        assert row.tuning_range_diopters > 0 and 0 < row.focal_length_change < 1
        # Image quality (issue 23): the same numbers as the API (the failure state exactly).
        assert math.isclose(row.failure_strehl, failure.strehl, rel_tol=1e-9)
        assert math.isclose(row.failure_max_strehl, failure.max_strehl, rel_tol=1e-9)
        assert math.isclose(row.failure_peak_to_valley_waves, failure.peak_to_valley_waves, rel_tol=1e-9)
        assert row.failure_mtf == pytest.approx(failure.mtf_at([30.0])[0], rel=1e-9)
        assert row.failure_mtf_status == "computed"
        assert math.isclose(row.failure_rms_wavefront_paraxial_waves, failure.rms_wavefront_paraxial_waves, rel_tol=1e-9)
        assert math.isclose(row.failure_rms_spot_radius_um, failure.rms_spot_radius_um, rel_tol=1e-9)
        assert math.isclose(row.rest_strehl, rest.strehl, rel_tol=1e-7)
        assert math.isnan(row.rest_chromatic_power_diopters)  # no liquid or abbe_number in the scene
        checked += 1
    assert checked >= 2
    # NaN only where a status says why.
    for state in ("rest", "failure"):
        ok = table[f"{state}_optics_status"] == "converged"
        assert np.isfinite(table.loc[ok, f"{state}_rms_wavefront_waves"]).all()
        assert np.isfinite(table.loc[ok, f"{state}_power_diopters"]).all()


def test_the_costly_columns_are_opt_in(tmp_path):
    """Without max_strehl and mtf_cpmm those columns are NaN, the MTF status says not_requested,
    and every other optical column is the same as with them."""
    plain = read_output(run_scene(scene({"table": True, "optics": OPTICS}), tmp_path / "plain.parquet", progress=False)["table"])
    full = read_output(run_scene(scene({"table": True, "optics": FULL}), tmp_path / "full.parquet", progress=False)["table"])
    ok = plain.failure_optics_status == "converged"
    assert ok.sum() >= 2
    for state in ("rest", "failure"):
        assert plain[f"{state}_max_strehl"].isna().all() and plain[f"{state}_mtf"].isna().all()
        assert (plain[f"{state}_mtf_status"] == "not_requested").all()
        converged = full[f"{state}_optics_status"] == "converged"
        assert (full.loc[converged, f"{state}_mtf_status"] == "computed").all()
        assert (full.loc[~converged, f"{state}_mtf_status"] == "not_traced").all()
        assert np.isfinite(full.loc[converged, f"{state}_max_strehl"]).all()
    for name in FIELD_NAMES:
        if "max_strehl" in name or "_mtf" in name:
            continue
        assert plain[name].astype(str).equals(full[name].astype(str)), name
    assert np.isfinite(plain.loc[ok, "failure_strehl"]).all()


def test_a_scene_without_optics_computes_none(tmp_path):
    plain = parse_scene(scene({"table": True}))
    assert plain.optics is None and "optics" not in plain.spec()["outputs"]
    with_optics = parse_scene(scene({"table": True, "optics": OPTICS}))
    assert with_optics.fingerprint() != plain.fingerprint()
    table = read_output(run_scene(scene({"table": True}), tmp_path / "plain.parquet", progress=False)["table"])
    assert not set(FIELD_NAMES) & set(table.columns)


@pytest.mark.parametrize(
    "optics, message",
    [
        ({"refractive_index": 1.4}, "lens_radius_mm is required"),
        ({"lens_radius_mm": 3.8}, "refractive_index is required"),
        ({**OPTICS, "focus": 1.0}, "unknown key 'focus'"),
        ({**OPTICS, "aperture": 1.5}, "aperture must be in"),
        ({**OPTICS, "refractive_index": "glass"}, "must be a number"),
        ({**OPTICS, "max_strehl": 1}, "max_strehl: must be true or false"),
        ({**OPTICS, "mtf_cpmm": -1.0}, "mtf_cpmm must be a non-negative number"),
        ({**OPTICS, "refractive_index": 0.5}, "refractive_index must be in"),
        (3.8, "must be a table"),
    ],
)
def test_bad_optics_spec_is_a_value_error(optics, message):
    with pytest.raises(ValueError, match=r"\[outputs\] optics.*" + message):
        parse_scene(scene({"table": True, "optics": optics}))


def test_optics_needs_the_table():
    with pytest.raises(ValueError, match=r"\[outputs\] optics.*table = true"):
        parse_scene(scene({"curves": {"points": 3}, "optics": OPTICS}))


def test_optics_columns_with_a_liquid_and_a_frequency(tmp_path):
    """liquid = "water" sets the index and the dispersion; mtf_cpmm the MTF column's frequency."""
    spec = {"lens_radius_mm": 3.8, "liquid": "water", "mtf_cpmm": 20.0}
    paths = run_scene(scene({"table": True, "optics": spec}), tmp_path / "water.parquet", progress=False)
    table = read_output(paths["table"])
    row = table[table.status == "converged"].iloc[0]
    design = delens.Design(row["prestretch"], row["volume"], row["size"], row["jlim"])
    water = delens.optics.liquid("water")
    failure = delens.optical_performance(
        delens.failure_limit(design), lens_radius_mm=3.8, refractive_index=water.index_d, dispersion="water"
    )
    assert row.failure_power_diopters == failure.power_diopters
    assert row.failure_chromatic_power_diopters == failure.power_f_diopters - failure.power_c_diopters > 0
    assert row.failure_chromatic_aberration_mm == failure.longitudinal_chromatic_aberration_mm > 0
    assert row.failure_mtf == pytest.approx(failure.mtf_at([20.0])[0], rel=1e-12)
    with pytest.raises(ValueError, match="liquid"):
        parse_scene(scene({"table": True, "optics": {"lens_radius_mm": 3.8, "liquid": "honey"}}))


def test_the_optics_modules_are_in_the_code_fingerprint():
    """The table's optical columns come from delens.optics: a change there must change the
    fingerprint of the results (a resumed sweep must not mix optics of two codes)."""
    from pathlib import Path

    from delens.sweep import provenance

    package = Path(provenance.__file__).resolve().parents[1]
    covered = {p for pattern in provenance.RESULT_SOURCES for p in package.glob(pattern)}
    optics = sorted((package / "optics").glob("*.py"))
    assert optics and all(p in covered for p in optics), [p.name for p in optics if p not in covered]
