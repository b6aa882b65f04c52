"""A scene's ``[material]`` (issue 21): a sweep over a shipped or a user material equals the API's
solve of the same designs with that material, and the section's errors name what is wrong."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

import delens
from delens import materials
from delens.sweep import run_scene
from delens.sweep.scene import parse_scene


def scene(material: dict, grid: dict | None = None) -> dict:
    return {
        "scene": {"name": "with_material"},
        "grid": grid or {"prestretch": [2.5, 3.0], "volume": [0.1, 0.16], "size": [2.76]},
        "solver": {"warm_block": 0},
        "material": material,
    }


@pytest.mark.parametrize(
    "section, material",
    [
        ({"name": "vhb4910_arruda_boyce"}, materials.VHB4910_ARRUDA_BOYCE),
        (
            {"model": "mooney_rivlin", "constants": {"c1_pa": 40e3, "c2_pa": 10e3}, "breakdown_field_v_per_m": 100e6},
            materials.Material("m", "mooney_rivlin", {"c1_pa": 40e3, "c2_pa": 10e3}, 1.0, 100e6),
        ),
    ],
)
def test_a_material_sweep_equals_the_api_with_that_material(tmp_path, section, material):
    paths = run_scene(scene(section), tmp_path / "m.parquet", progress=False)
    frame = pd.read_parquet(paths["table"])
    assert len(frame) == 4
    assert (frame.jlim == math.inf).all()
    assert frame.breakdown_field.tolist() == [material.dimensionless_breakdown_field] * 4
    for row in frame.itertuples():
        design = delens.Design(
            prestretch=row.prestretch, volume=row.volume, size=row.size, breakdown_field=row.breakdown_field, material=material
        )
        expected = delens.failure_limit(design)
        assert row.status == expected.status == "converged"
        assert row.mode == expected.mode
        assert row.voltage == expected.voltage and row.rho_min_over_a == expected.rho_min_over_a
    # Not the Gent answer of the same geometry: the material reached the kernels.
    gent = delens.failure_limit(delens.Design(prestretch=2.5, volume=0.1, size=2.76))
    assert frame.voltage.iloc[0] != gent.voltage


def test_a_gent_material_gives_its_jlim_and_a_material_changes_the_fingerprint():
    with_material = parse_scene(scene({"name": "paper_vhb4905"}))
    assert with_material.axes["jlim"].tolist() == [120.0]
    assert with_material.axes["breakdown_field"].tolist() == [materials.PAPER_VHB.dimensionless_breakdown_field]
    plain = parse_scene({k: v for k, v in scene({}).items() if k != "material"})
    assert with_material.fingerprint() != plain.fingerprint()
    assert "material" not in plain.spec()  # scenes without one keep their fingerprints


def test_no_breakdown_field_known_means_none_is_checked():
    parsed = parse_scene(scene({"name": "sylgard186_gent"}, grid={"prestretch": [2.0], "volume": [0.1], "size": [2.0]}))
    assert parsed.axes["breakdown_field"].tolist() == [math.inf]
    given = parse_scene(
        scene({"name": "sylgard186_gent"}, grid={"prestretch": [2.0], "volume": [0.1], "size": [2.0], "breakdown_field": [5.0]})
    )
    assert given.axes["breakdown_field"].tolist() == [5.0]


@pytest.mark.parametrize(
    "section, grid, message",
    [
        ({"name": "nosuch"}, None, r"\[material\] name: material must be one of"),
        ({"name": "paper_vhb4905"}, {"prestretch": [2.0], "volume": [0.1], "size": [2.0], "jlim": [60]}, r"\[grid\] jlim"),
        ({"model": "ogden"}, None, r"\[material\]: give name"),
        ({"model": "mooney_rivlin", "constants": {"c1_pa": 1e3, "c3_pa": 1.0}}, None, "unknown constant 'c3_pa'"),
        ({"model": "mooney_rivlin", "constants": {"c1_pa": -1e3, "c2_pa": 0.0}}, None, "c1_pa > 0"),
        ({"model": "arruda_boyce", "constants": {"g_eq_pa": 1e3, "locking_stretch": 5.0}, "colour": 1}, None, "colour"),
        ({"model": "nosuch", "constants": {}}, None, "model must be one of"),
    ],
)
def test_material_errors_name_the_key(section, grid, message):
    with pytest.raises(ValueError, match=message):
        parse_scene(scene(section, grid))


def test_a_prestretch_beyond_the_locking_stretch_is_a_bad_input_row(tmp_path):
    """The chain stretch sqrt(I1/3) of b/B = 4.4 is 3.59, beyond lambda_L = 2.5; of b/B = 2, 1.64."""
    locking = {"model": "arruda_boyce", "constants": {"g_eq_pa": 1e4, "locking_stretch": 2.5}}
    grid = {"prestretch": [2.0, 4.4], "volume": [0.05], "size": [2.0]}
    frame = pd.read_parquet(run_scene(scene(locking, grid), tmp_path / "l.parquet", progress=False)["table"])
    assert frame.status.tolist()[1] == "bad_input"
    assert frame.status.tolist()[0] != "bad_input"


def test_explore_takes_a_material_and_refuses_a_jlim_beside_it():
    vhb = materials.VHB4910_ARRUDA_BOYCE
    frame = delens.explore([2.5, 3.0], 0.16, 2.76, material=vhb, workers=1, progress=False)
    assert (frame.jlim == math.inf).all() and len(frame) == 2
    for row in frame.itertuples():
        expected = delens.failure_limit(delens.Design(prestretch=row.prestretch, volume=0.16, size=2.76, material=vhb))
        assert row.status == expected.status == "converged"
        # warm-started along b/B (the default): the second design to the Newton tolerance
        assert row.voltage == pytest.approx(expected.voltage, rel=1e-9)
    with pytest.raises(ValueError, match="jlim is the material's"):
        delens.explore(2.5, 0.16, 2.76, jlim=120, material=vhb)
    plain = delens.explore(2.5, 0.16, 2.76, workers=1, progress=False)
    assert plain.jlim.tolist() == [120.0]  # the default without a material


PAPER_DEVICE = {"lens_radius_mm": 10.5 / 2.76, "layer_thickness_mm": 0.5}


def test_physical_axes_give_the_dimensionless_design_and_the_table_carries_both_forms(tmp_path):
    """[device] with liquid_volume_ul and frame_radius_mm axes: the designs are the paper's
    Device's, and the kV and mm columns are its dimensionless columns on the Device's scales."""
    device = delens.Device.paper()
    a = device.lens_radius_mm
    grid = {"prestretch": [4.0], "liquid_volume_ul": [0.16 * a**3, 0.1 * a**3], "frame_radius_mm": [10.5]}
    data = {**scene({"name": "paper_vhb4905"}, grid), "device": PAPER_DEVICE}
    frame = pd.read_parquet(run_scene(data, tmp_path / "d.parquet", progress=False)["table"])
    assert frame.volume.tolist() == pytest.approx([0.16, 0.1], rel=1e-15) and frame["size"].tolist() == pytest.approx(
        [2.76] * 2, rel=1e-15
    )
    assert frame.liquid_volume_ul.tolist() == pytest.approx(grid["liquid_volume_ul"], rel=1e-15)
    assert frame.frame_radius_mm.tolist() == pytest.approx([10.5, 10.5], rel=1e-15)
    first = frame.iloc[0]
    limit = device.failure_limit()  # the paper's device: LT at 6.82 kV
    assert first.voltage_kv == pytest.approx(limit.voltage_kv, rel=1e-9)
    assert first.voltage_kv == first.voltage * device.kv_per_voltage
    assert first.lens_diameter_mm == 2 * first.lens_radius_over_a * a
    assert first.apex_radius_mm == first.rho_min_over_a * a and first.rest_apex_radius_mm == first.rho0_over_a * a
    assert np.isnan(first.eb_voltage_kv) == np.isnan(first.eb_voltage)
    # Doubling the layers doubles every kV exactly; nothing else moves.
    thick = {**data, "device": {**PAPER_DEVICE, "layer_thickness_mm": 1.0}}
    doubled = pd.read_parquet(run_scene(thick, tmp_path / "t.parquet", progress=False)["table"])
    assert doubled.voltage_kv.tolist() == [2 * v for v in frame.voltage_kv]
    assert doubled.voltage.tolist() == frame.voltage.tolist()


@pytest.mark.parametrize(
    "data, message",
    [
        ({"device": PAPER_DEVICE}, r"\[device\]: needs a \[material\]"),
        (
            {"material": {"name": "paper_vhb4905"}, "device": {"lens_radius_mm": 3.8}},
            r"\[device\] layer_thickness_mm: is required",
        ),
        (
            {"material": {"name": "paper_vhb4905"}, "device": {**PAPER_DEVICE, "lens_radius_mm": -1}},
            r"lens_radius_mm: must be in \(0, inf\)",
        ),
        (
            {"material": {"name": "paper_vhb4905"}, "grid": {"prestretch": [3.0], "size": [2.0], "liquid_volume_ul": [1.0]}},
            "needs a \\[device\\]",
        ),
        (
            {
                "material": {"name": "paper_vhb4905"},
                "device": PAPER_DEVICE,
                "grid": {"prestretch": [3.0], "volume": [0.1], "liquid_volume_ul": [1.0], "size": [2.0]},
            },
            "give one of volume and liquid_volume_ul",
        ),
        (
            {
                "material": {"name": "paper_vhb4905"},
                "device": PAPER_DEVICE,
                "grid": {"prestretch": [3.0], "volume": [0.1], "frame_radius_mm": [3.0]},
            },
            "must exceed \\[device\\] lens_radius_mm",
        ),
    ],
)
def test_device_errors_name_the_key(data, message):
    base = {"scene": {"name": "d"}, "grid": {"prestretch": [3.0], "volume": [0.1], "size": [2.0]}}
    with pytest.raises(ValueError, match=message):
        parse_scene({**base, **data})


def test_a_design_without_a_result_keeps_its_physical_axes_in_an_error_row():
    from delens.sweep.isolate import error_tables

    data = {
        **scene({"name": "paper_vhb4905"}, {"prestretch": [4.0], "liquid_volume_ul": [8.0], "frame_radius_mm": [10.5]}),
        "device": PAPER_DEVICE,
    }
    row = error_tables(parse_scene(data), 0, 0, "test")["table"].to_pandas().iloc[0]
    assert row.liquid_volume_ul == pytest.approx(8.0, rel=1e-15) and row.frame_radius_mm == pytest.approx(10.5, rel=1e-15)
    assert np.isnan(row.voltage_kv)


def test_the_material_physical_and_creep_modules_are_in_the_code_fingerprint():
    """A material's constants, the physical and the creep columns come from these modules: a
    change there must change the results' fingerprint (a resumed sweep must not mix codes)."""
    from pathlib import Path

    from delens.sweep import provenance

    package = Path(provenance.__file__).resolve().parents[1]
    covered = {p for pattern in provenance.RESULT_SOURCES for p in package.glob(pattern)}
    needed = ["materials.py", "sweep/physical.py", "sweep/creep.py", "lens_creep.py", "viscoelastic.py"]
    assert all(package / name in covered for name in needed), [n for n in needed if package / n not in covered]
