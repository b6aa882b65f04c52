"""Figure scenes produce their data (expected columns, statuses) and a non-empty PNG.

No pixel comparisons: the figures are checked by eye (issue 5). Curves use fewer points here.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from delens.scenes import scene_path
from delens.studies import figure_data as figure_command
from delens.studies import figures

#: Slow tier (every figure scene run): `pytest -m "not slow"` leaves it out.
pytestmark = pytest.mark.slow

SCENES = Path(scene_path("tables")).parent
PARAMETERS = ["design_id", "prestretch", "volume", "size", "jlim", "breakdown_field"]
TABLE = PARAMETERS + [
    "status",
    "mode",
    "voltage",
    "radius",
    "rho0_over_a",
    "rest_lens_radius_over_a",
    "rho_min_over_a",
    "rho_min_over_rho0",
    "lens_radius_over_a",
    "lt_voltage",
    "lt_radius",
    "eb_voltage",
    "eb_radius",
]
CURVES = PARAMETERS + [
    "point",
    "voltage",
    "rho_over_a",
    "lens_radius_over_a",
    "pressure",
    "apex_stretch",
    "min_hoop_stress",
    "max_field",
    "status",
    "failure_mode",
    "failure_voltage",
    "beyond_failure",
]
LENS = PARAMETERS + ["voltage", "R", "l1", "l2", "theta", "r", "z", "s1", "s2", "status"]
ACTUATOR = PARAMETERS + ["voltage", "R", "l1", "l2", "r", "s1", "s2", "e", "status"]
EXPECTED = {
    "fig2": {"table": TABLE, "curves": CURVES},
    "fig3": {"table": TABLE, "lens_profiles": LENS, "actuator_profiles": ACTUATOR},
    "fig4": {"table": TABLE, "lens_profiles": LENS, "actuator_profiles": ACTUATOR},
    "fig5": {"table": TABLE, "lens_profiles": LENS, "actuator_profiles": ACTUATOR},
    "fig6a": {"curves": CURVES},
    "fig6b": {"curves": CURVES},
    "fig6c": {"curves": CURVES},
    "fig_cap_deviation": {
        "table": TABLE,
        "lens_profiles": LENS,
        "actuator_profiles": ACTUATOR,
        "deviation": ["design_id", "voltage", "relative_deviation"],
    },
}


def assert_statuses(key: str, frame: pd.DataFrame) -> None:
    """The statuses a figure's data must carry. Each figure is of a design the paper solves to
    its failure, so every table row is "converged" with a mode. A state (curve point, profile)
    is solved: "converged" below its design's failure voltage; at or past it the failure's own
    status ("loss_of_tension" at LT, "electrical_breakdown" at EB: solved, beyond the failure).
    """
    status = frame.status.astype(str)
    if key in ("table",):
        assert (status == "converged").all(), status.value_counts().to_dict()
        assert frame["mode"].astype(str).isin(["LT", "EB"]).all()
        return
    assert status.isin(["converged", "loss_of_tension", "electrical_breakdown"]).all(), status.value_counts().to_dict()
    if "failure_voltage" in frame:
        below = frame.voltage < frame.failure_voltage * (1.0 - 1e-9)
        assert (status[below] == "converged").all(), frame[below & (status != "converged")]
        expected = frame.failure_mode.astype(str).map({"LT": "loss_of_tension", "EB": "electrical_breakdown"})
        past = frame.voltage > frame.failure_voltage * (1.0 + 1e-9)
        assert (status[past] == expected[past]).all(), frame[past & (status != expected)]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Every figure scene run once (reduced curve points), keyed by name. Every figure's scene
    is shipped: a missing one fails here (it is never skipped)."""
    out = tmp_path_factory.mktemp("figures")
    missing = [name for name in figure_command.FIGURES if not (SCENES / f"{name}.toml").is_file()]
    assert not missing, f"shipped figure scenes missing from {SCENES}: {missing}"
    return {name: figure_command.make_figure(name, out_dir=out, scene_dir=SCENES, points=12) for name in figure_command.FIGURES}


@pytest.mark.parametrize("name", figure_command.FIGURES)
def test_scene_writes_data_and_png(made, name):
    result = made[name]
    png = Path(result["png"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000  # a drawn figure, not an empty canvas
    written = {Path(p).name for p in result["parquet"]}
    for key, columns in EXPECTED[name].items():
        assert f"{name}_{key}.parquet" in written
        frame = pd.read_parquet(png.parent / f"{name}_{key}.parquet")
        assert len(frame) > 0
        missing = set(columns) - set(frame.columns)
        assert not missing, f"{name}_{key} lacks {missing}"
        if "status" in frame:
            assert_statuses(key, frame)
    assert result["bad_rows"] == 0, f"{name}: rows without a solution"
    assert written == {f"{name}_{k}.parquet" for k in EXPECTED[name]}


def test_failure_profiles_are_added_at_the_computed_failure_voltages(made):
    frames = made["fig5"]["frames"]
    row = frames["table"].iloc[0]
    voltages = frames["actuator_profiles"].voltage.unique()
    for key in ("lt_voltage", "eb_voltage"):
        assert np.isclose(voltages, row[key], rtol=0, atol=1e-12).any(), key
    # at the loss-of-tension voltage the least hoop stress in the actuator is zero (eq 20 root)
    at_lt = frames["actuator_profiles"][np.isclose(frames["actuator_profiles"].voltage, row.lt_voltage, rtol=0, atol=1e-12)]
    assert abs(at_lt.s2.min()) < 1e-6
    # at the breakdown voltage the largest true field is the breakdown strength
    at_eb = frames["actuator_profiles"][np.isclose(frames["actuator_profiles"].voltage, row.eb_voltage, rtol=0, atol=1e-12)]
    assert at_eb.e.max() == pytest.approx(row.breakdown_field, rel=1e-6)


def test_cap_deviation_apex_radius_matches_the_solver(made):
    frames = made["fig_cap_deviation"]["frames"]
    deviation, table = frames["deviation"], frames["table"]
    rest = deviation[deviation.voltage == 0.0].merge(table[["design_id", "rho0_over_a"]], on="design_id")
    # rho from the profile's first node (r / sin theta) against the solver's apex curvature (eq 17)
    np.testing.assert_allclose(rest.apex_rho_over_A / rest.prestretch, rest.rho0_over_a, rtol=1e-5)
    assert (deviation.relative_deviation >= 0).all()


def _sphere_profile(rho: float, edge_angle: float, n: int = 40) -> pd.DataFrame:
    t = np.linspace(1e-3, edge_angle, n)
    return pd.DataFrame(
        dict(
            design_id=0,
            prestretch=4.0,
            volume=0.16,
            size=2.76,
            voltage=0.0,
            R=t / edge_angle,
            theta=t,
            r=rho * np.sin(t),
            z=rho * (np.cos(t) - np.cos(edge_angle)),
            status="converged",
        )
    )


def test_lens_shape_of_an_exact_sphere():
    profile = _sphere_profile(3.0, 0.6)
    shape = figures.lens_shape(profile)
    assert shape["rho"] == pytest.approx(3.0, rel=1e-12)
    assert shape["z0"] == pytest.approx(3.0 * (1 - math.cos(0.6)), rel=1e-12)
    deviation = figures.cap_deviation(profile)
    assert deviation.relative_deviation.iloc[0] < 1e-12
    assert deviation.cap_covers_lens.iloc[0]


def test_cap_deviation_sees_a_non_spherical_profile():
    profile = _sphere_profile(3.0, 0.6)
    height = 3.0 * (1 - math.cos(0.6))
    profile["z"] = profile.z * (1 - 0.05 * (profile.r / profile.r.max()) ** 4)  # flattened towards the edge
    deviation = figures.cap_deviation(profile)
    assert 1e-3 < deviation.relative_deviation.iloc[0] < 0.05
    assert deviation.apex_height_over_A.iloc[0] == pytest.approx(height, rel=1e-5)


def test_fig2_is_drawn_from_the_papers_device():
    """Issue 21: Fig. 2's mm and kV are the paper's Device (B = 5.25 mm read as the outer diameter)."""
    from delens.device import Device

    scale = figures.device_scales("paper", 4.0, 2.76, 0.16)
    assert scale["a_mm"] == Device.paper().lens_radius_mm == pytest.approx(4.0 * 2.625 / 2.76, rel=1e-15)
    assert scale["kv_per_phi"] == pytest.approx(28.4, rel=1e-12) and scale["outer_radius_mm"] == pytest.approx(2.625, rel=1e-15)
    with pytest.raises(ValueError, match="prestretch"):
        figures.device_scales("paper", 3.0, 2.76, 0.16)


def test_unknown_kind_and_missing_columns_are_value_errors():
    with pytest.raises(ValueError, match="plot kind"):
        figures.plot("fig99", {})
    with pytest.raises(ValueError, match="lacks columns"):
        figures.fig6(pd.DataFrame({"voltage": [0.0]}))


def test_unsolved_profile_rows_are_reported_not_dropped_silently():
    profile = _sphere_profile(3.0, 0.6)
    bad = profile.iloc[:1].assign(voltage=0.5, status="no_convergence", r=np.nan, z=np.nan, theta=np.nan)
    frame = pd.concat([profile, bad], ignore_index=True)
    deviation = figures.cap_deviation(frame)
    assert deviation.set_index("voltage").loc[0.5, "status"] == "no_convergence"
    assert math.isnan(deviation.set_index("voltage").loc[0.5, "relative_deviation"])
    figure = figures.fig3(frame)
    assert "no_convergence" in figure.get_supxlabel()
