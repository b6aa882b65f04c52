"""The sweep driver: Parquet outputs, equality with the Python API, workers, kill and resume."""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import delens
from delens import cli
from delens._core import batch as core_batch
from delens.scenes import scene_path
from delens.sweep import chunk as sweep_chunk
from delens.sweep import driver as sweep_driver
from delens.sweep import execute_scene, read_metadata, read_output, run_scene
from delens.sweep.scene import parse_scene, to_toml

SWEEPS = Path(scene_path("tables")).parent
TABLE_FIELDS = [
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
    "embedded_error",
    "newton_iterations",
    "lens_shots",
    "actuator_shots",
    "continuation_steps",
]
COUNTERS = ("newton_iterations", "lens_shots", "actuator_shots", "continuation_steps")
FLOATS = [
    "prestretch",
    "volume",
    "size",
    "jlim",
    "breakdown_field",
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
    "embedded_error",
]
INTS = [
    "i_prestretch",
    "i_volume",
    "i_size",
    "i_jlim",
    "i_breakdown_field",
    "newton_iterations",
    "lens_shots",
    "actuator_shots",
    "continuation_steps",
]

#: A small grid with varied outcomes: jlim = 20 is below the Gent invariant of b/B = 4 and 6
#: (bad_input rows), b/B = 6 fails by breakdown, both modes on.
MIXED = {
    "scene": {"name": "mixed"},
    "grid": {"prestretch": [2.0, 4.0, 6.0], "volume": [0.05, 0.3], "size": [1.6, 4.0], "jlim": [20.0, 120.0]},
    "failure": {"both_modes": True},
    "outputs": {"table": True},
}


def same(a, b) -> bool:
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def test_tables_scene_cli_equals_failure_limit(tmp_path, capsys):
    out = tmp_path / "X.parquet"
    assert cli.main(["sweep", str(SWEEPS / "tables.toml"), "--out", str(out), "--no-progress"]) == 0
    summary = capsys.readouterr().out
    assert "tables: 15 designs (15 computed)" in summary and "wall time" in summary
    frame = pd.read_parquet(out)
    assert len(frame) == 15 and frame.design_id.tolist() == list(range(15))
    assert frame.design_id.dtype == np.int64
    assert all(frame[c].dtype == np.float64 for c in FLOATS)
    assert all(frame[c].dtype == np.int32 for c in INTS)
    assert isinstance(frame.status.dtype, pd.CategoricalDtype) and isinstance(frame["mode"].dtype, pd.CategoricalDtype)
    assert set(frame.status.cat.categories) == set(delens._core.codes.STATUS_TEXTS)
    # Warm starts (the default) run along v/a^3, the scene's innermost axis: the first design of
    # each block of 3 is solved cold, as failure_limit, to the bit; the others agree with it to
    # the Newton tolerance (same status and mode; their work counts differ).
    for row in frame.itertuples():
        design = delens.Design(prestretch=row.prestretch, volume=row.volume, size=row.size)
        expected = delens.failure_limit(design)
        for name in TABLE_FIELDS:
            got, want = getattr(row, name), getattr(expected, name)
            if row.i_volume == 0 or name in ("status", "mode"):
                assert same(got, want), (row.design_id, name)
            elif isinstance(want, float) and name not in COUNTERS:
                assert same(got, want) or abs(got - want) <= 1e-8 * abs(want), (row.design_id, name)
    meta = read_metadata(out)
    assert meta["delens_version"] == delens.__version__
    assert meta["scene_text"] == (SWEEPS / "tables.toml").read_text()
    assert meta["settings"] == asdict(delens.Settings())  # the scene has no [solver]: the defaults
    assert meta["wall_time_s"] > 0 and meta["machine"]["cpu_count"] == os.cpu_count() and meta["machine"]["platform"]
    assert "lt_voltage" in meta["columns"] and meta["status_counts"] == {"converged": 15}
    field = pq.read_schema(out).field("eb_voltage")
    assert b"both_modes" in field.metadata[b"description"]


def test_rows_have_statuses_and_documented_nans(tmp_path):
    paths = run_scene(MIXED, tmp_path / "mixed.parquet", progress=False)
    frame = read_output(paths["table"])
    assert len(frame) == 24 and frame.status.notna().all() and frame["mode"].notna().all()
    bad = frame[frame.status == "bad_input"]
    assert sorted(bad.prestretch.unique()) == [4.0, 6.0] and (bad.jlim == 20.0).all()
    assert bad.voltage.isna().all() and (bad.newton_iterations == 0).all()
    solved = frame[frame.status == "converged"]
    assert len(solved) > 0
    for column in ("voltage", "radius", "rho0_over_a", "rho_min_over_a", "rho_min_over_rho0", "embedded_error"):
        assert solved[column].notna().all(), column
    # both_modes: each converged row has its first mode's voltage, equal to the failure voltage
    lt = solved[solved["mode"] == "LT"]
    eb = solved[solved["mode"] == "EB"]
    assert (lt.lt_voltage == lt.voltage).all() and (eb.eb_voltage == eb.voltage).all()
    assert set(frame.status.astype(str)) <= set(delens._core.codes.STATUS_TEXTS)


def test_results_do_not_depend_on_workers_or_mechanism(tmp_path):
    reference = read_output(run_scene(MIXED, tmp_path / "one.parquet", workers=1, progress=False)["table"])
    for mechanism in ("process", "thread", "prange"):
        out = tmp_path / f"two_{mechanism}.parquet"
        report = execute_scene(MIXED, out, workers=2, progress=False, mechanism=mechanism)
        assert report.mechanism == mechanism and report.computed == 24
        pd.testing.assert_frame_equal(read_output(out), reference, check_exact=True)
    # a different chunking gives the same rows too
    out = tmp_path / "chunks.parquet"
    run_scene(MIXED, out, progress=False, chunk_size=5, layout="dataset")
    pd.testing.assert_frame_equal(read_output(out), reference, check_exact=True)


def test_dataset_layout(tmp_path):
    out = tmp_path / "grid.parquet"
    report = execute_scene(MIXED, out, progress=False, chunk_size=7, layout="dataset")
    assert out.is_dir() and report.paths["table"] == out
    files = sorted(p.name for p in out.glob("chunk-*.parquet"))
    assert files == [f"chunk-{c:05d}.parquet" for c in range(4)]
    assert json.loads((out / "_sweep.json").read_text())["complete"] is True
    frame = pd.read_parquet(out)
    assert frame.chunk.dtype == np.int32 and frame.chunk.tolist() == sorted(frame.chunk.tolist())
    assert (frame.chunk == frame.design_id // 7).all()
    assert frame.design_id.is_unique and len(frame) == 24
    assert read_metadata(out)["status_counts"] == report.status_counts


def test_curves_and_profiles_equal_the_api(tmp_path):
    scene = {
        "scene": {"name": "cp"},
        "grid": {"prestretch": [3.0, 6.0], "volume": [0.16], "size": [2.76]},
        "outputs": {"curves": {"points": 6, "beyond": 0.1}, "profiles": {"fractions": [0.0, 0.5, 1.1]}},
    }
    paths = run_scene(scene, tmp_path / "cp.parquet", progress=False)
    assert set(paths) == {"curves", "lens_profiles", "actuator_profiles"} and not (tmp_path / "cp.parquet").exists()
    assert paths["curves"] == tmp_path / "cp_curves.parquet"
    curves = read_output(paths["curves"])
    lens = read_output(paths["lens_profiles"])
    actuator = read_output(paths["actuator_profiles"])
    assert len(curves) == 12 and curves.beyond_failure.dtype == bool
    for prestretch in (3.0, 6.0):
        design = delens.Design(prestretch=prestretch, volume=0.16, size=2.76)
        limit = delens.failure_limit(design)
        rows = curves[curves.prestretch == prestretch]
        voltages = np.linspace(0.0, limit.voltage * 1.1, 6)
        assert np.array_equal(rows.voltage.to_numpy(), voltages)
        states = delens.characteristic_curve(design, voltages)
        assert np.array_equal(rows.rho_over_a.to_numpy(), [s.rho_over_a for s in states])
        assert np.array_equal(rows.max_field.to_numpy(), [s.max_field for s in states])
        assert (rows.failure_voltage == limit.voltage).all() and (rows.failure_mode == limit.mode).all()
        assert rows.beyond_failure.tolist() == [False] * 5 + [True]
        assert rows.status.iloc[-1] == {"LT": "loss_of_tension", "EB": "electrical_breakdown"}[limit.mode]
        assert (rows.status.iloc[:-2] == "converged").all()
        profile_states = delens.characteristic_curve(design, np.array([0.0, 0.5, 1.1]) * limit.voltage, profiles=True)
        for point, state in enumerate(profile_states):
            lens_rows = lens[(lens.prestretch == prestretch) & (lens.point == point)]
            actuator_rows = actuator[(actuator.prestretch == prestretch) & (actuator.point == point)]
            assert (lens_rows.status == state.status).all() and (actuator_rows.status == state.status).all()
            for column, values in state.lens_profile.items():
                assert np.array_equal(lens_rows[column].to_numpy(), values), column
            for column, values in state.actuator_profile.items():
                assert np.array_equal(actuator_rows[column].to_numpy(), values), column


def test_curves_and_profiles_are_solved_on_the_failure_rows_mesh(tmp_path):
    """b/B 4, v/a^3 1, B/A 20: the failure search meets the target at 80/512 steps, and the
    design's curve and profiles are solved on that mesh, not on the starting 20/32."""
    scene = {
        "scene": {"name": "fine"},
        "grid": {"prestretch": [4.0], "volume": [1.0], "size": [20.0]},
        "outputs": {"table": True, "curves": {"points": 4}, "profiles": {"fractions": [0.5]}},
    }
    paths = run_scene(scene, tmp_path / "fine.parquet", progress=False)
    table = read_output(paths["table"])
    assert (table.steps.iloc[0], table.actuator_steps.iloc[0]) == (80, 512)
    design = delens.Design(4.0, 1.0, 20.0)
    mesh = delens.Settings(steps=80, actuator_steps=512, rtol=None)
    curves = read_output(paths["curves"])
    states = delens.characteristic_curve(design, curves.voltage.to_numpy(), settings=mesh)
    assert np.array_equal(curves.rho_over_a.to_numpy(), [s.rho_over_a for s in states])
    actuator = read_output(paths["actuator_profiles"])
    assert len(actuator) == 513 and len(read_output(paths["lens_profiles"])) == 80
    state = delens.equilibrium(design, 0.5 * table.voltage.iloc[0], settings=mesh, profiles=True)
    assert np.array_equal(actuator.l1.to_numpy(), state.actuator_profile["l1"])


def test_failed_design_gets_rows_in_every_output(tmp_path):
    scene = {
        "scene": {"name": "bad"},
        "grid": {"prestretch": [4.0], "volume": [0.16], "size": [2.76], "jlim": [10.0, 120.0]},
        "outputs": {"table": True, "curves": {"points": 3}, "profiles": {"fractions": [0.5]}},
    }
    paths = run_scene(scene, tmp_path / "bad.parquet", progress=False)
    for key, path in paths.items():
        frame = read_output(path)
        assert set(frame.design_id) == {0, 1}, key
        rows = frame[frame.design_id == 0]
        assert (rows.status == "bad_input").all(), key
        assert frame.status.notna().all()
    lens = read_output(paths["lens_profiles"])
    assert len(lens[lens.design_id == 0]) == 1 and lens[lens.design_id == 0].R.isna().all()


def test_scene_computes_only_what_it_asks_for(tmp_path, monkeypatch):
    def forbidden(*args):
        raise AssertionError("this kernel must not run")

    monkeypatch.setattr(sweep_chunk, "curve_batch", forbidden)
    monkeypatch.setattr(sweep_chunk, "profile_batch", forbidden)
    paths = run_scene(MIXED, tmp_path / "table.parquet", progress=False)
    assert set(paths) == {"table"}
    monkeypatch.undo()
    # The failure batches are called by delens.refine (the per-design accuracy target).
    monkeypatch.setattr(core_batch, "failure_batch", forbidden)
    monkeypatch.setattr(core_batch, "failure_batch_parallel", forbidden)
    fixed = {
        "scene": {"name": "fixed"},
        "grid": {"prestretch": [4.0], "volume": [0.16], "size": [2.76]},
        "outputs": {"profiles": {"voltages": [0.0, 0.1]}},
    }
    paths = run_scene(fixed, tmp_path / "fixed.parquet", progress=False)
    assert set(paths) == {"lens_profiles", "actuator_profiles"}
    assert (read_output(paths["lens_profiles"]).status == "converged").all()


def test_tables_frame_equals_compute_tables():
    from delens.studies.tables import compute_tables, format_tables, tables_frame

    frame = tables_frame()
    expected = compute_tables()
    # the scene is warm-started along v/a^3 (the default), compute_tables solves each cell cold:
    # the same statuses and modes, the numbers to the Newton tolerance; cold, to the bit
    pd.testing.assert_frame_equal(frame, expected, check_exact=False, rtol=1e-9, atol=0)
    cold = tables_frame(settings=delens.Settings(warm_block=0))
    pd.testing.assert_frame_equal(cold, expected, check_exact=True)
    assert "Table I" in format_tables(frame)


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="workers"):
        run_scene(MIXED, tmp_path / "x.parquet", workers=0)
    with pytest.raises(ValueError, match="mechanism"):
        run_scene(MIXED, tmp_path / "x.parquet", mechanism="gpu")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match="mine exists and was not made by delens"):
        run_scene(MIXED, tmp_path / "mine", layout="dataset", progress=False)
    assert (tmp_path / "mine" / "notes.txt").exists()


def test_resume_refuses_a_different_scene_or_code(tmp_path, monkeypatch):
    out = tmp_path / "r.parquet"
    run_scene(MIXED, out, progress=False, layout="dataset", chunk_size=6)
    other = dict(MIXED, solver={"steps": 16})
    for resume in (True, False):  # a finished output of another scene is never replaced without overwrite
        with pytest.raises(ValueError, match="finished sweep of another scene"):
            run_scene(other, out, progress=False, layout="dataset", chunk_size=6, resume=resume)
    monkeypatch.setattr(sweep_driver, "code_fingerprint", lambda: "edited solver")
    with pytest.raises(ValueError, match="finished sweep of other solver code"):
        run_scene(MIXED, out, progress=False, layout="dataset", chunk_size=6, resume=True)
    monkeypatch.undo()
    report = execute_scene(MIXED, out, progress=False, layout="dataset", chunk_size=6, resume=True)
    assert report.computed == 0 and report.resumed == 24 and report.notes == ["already complete (every chunk verified)"]
    # an unfinished dataset of another chunking or scene: resume refuses, naming what differs
    (out / "_sweep.json").write_text((out / "_sweep.json").read_text().replace('"complete": true', '"complete": false'))
    with pytest.raises(ValueError, match="different sweep .its chunk size differs"):
        run_scene(MIXED, out, progress=False, layout="dataset", chunk_size=4, resume=True)
    with pytest.raises(ValueError, match="different sweep .its scene differs"):
        run_scene(other, out, progress=False, layout="dataset", chunk_size=6, resume=True)
    report = execute_scene(other, out, progress=False, layout="dataset", chunk_size=6, overwrite=True)
    assert report.computed == 24 and read_metadata(out)["scene_fingerprint"] == parse_scene(other).fingerprint()


KILL_SCENE = {
    "scene": {"name": "kill"},
    "grid": {"prestretch": {"linspace": [2.0, 5.0, 10]}, "volume": [0.1, 0.2], "size": {"linspace": [2.0, 4.0, 10]}},
    "outputs": {"table": True},
}


@pytest.mark.parametrize("layout, mechanism", [("dataset", "thread"), ("file", "process")])
def test_kill_and_resume(tmp_path, layout, mechanism, kill_after):
    scene_file = tmp_path / "kill.toml"
    scene_file.write_text(to_toml(KILL_SCENE))
    out = tmp_path / "kill.parquet"
    chunks_dir = out if layout == "dataset" else tmp_path / "kill.partial" / "table"
    command = [
        sys.executable,
        "-m",
        "delens",
        "sweep",
        str(scene_file),
        "--out",
        str(out),
        "--workers",
        "2",
        "--mechanism",
        mechanism,
        "--chunk-size",
        "4",
        "--layout",
        layout,
        "--no-progress",
    ]
    # Kill (SIGKILL, the whole process group: driver and workers) once 3 chunks are on disk.
    finished = kill_after(command, chunks_dir, 3)
    assert 3 <= finished < 50, "the run must have been killed mid-way"
    if layout == "dataset":
        assert not (out / "_common_metadata").exists()
    else:
        assert not out.exists()
    report = execute_scene(scene_file, out, workers=1, resume=True, progress=False, chunk_size=4, layout=layout)
    assert report.resumed >= 12 and report.resumed % 4 == 0 and report.computed == 200 - report.resumed
    assert sum(report.status_counts.values()) == 200
    resumed = read_output(out)
    assert resumed.design_id.is_unique and resumed.design_id.tolist() == list(range(200))
    clean = read_output(run_scene(scene_file, tmp_path / "clean.parquet", progress=False)["table"])
    pd.testing.assert_frame_equal(resumed, clean, check_exact=True)
