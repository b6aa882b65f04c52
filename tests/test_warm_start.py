"""Warm starts within a batch (issue 11, item 5; delens._core.batch).

A batch solves its designs in blocks (runs of equal labels; a sweep's are defined on its grid:
``delens.sweep.chunk.warm_blocks``), each from the nearest earlier solved design of its block. It must give the cold search's answer (same status and
mode; phi_fail, rho0/a, rho_min/a within 1e-9 relative) with less work, the same bits on any
number of threads or sweep workers, and the cold path must stay available (``warm_block = 0``,
single-design calls).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace

import numba
import numpy as np
import pytest

import delens
from delens._core.batch import failure_batch, failure_batch_parallel, nearest_solved, no_starts
from delens._core.codes import Condition, Mode
from delens._core.direct import clear_warm_start, failure_search, failure_search_from
from delens._core.newton import make_workspace
from delens._core.records import DESIGN_DTYPE, FAILURE_DTYPE, WARM_START_DTYPE, nan_records
from delens.explore import compute_scene
from delens.refine import failure_batch_to_target
from delens.scenes import scene_path
from delens.solver import design_parameters
from delens.studies.tables import table_designs
from delens.sweep.chunk import compute_chunk, warm_blocks
from delens.sweep.scene import AXES, load_scene, parse_scene, to_toml

#: Slow tier (cold and warm batches of 160 grid designs): `pytest -m "not slow"` leaves it out.
pytestmark = pytest.mark.slow

AGREEMENT = 1e-9
QUANTITIES = ("voltage", "rest_rho", "rho")
VALUES = ("status", "mode", "voltage", "radius", "rest_rho", "rho", "apex_stretch", "pressure", "frame_stretch", "search")


@pytest.fixture(scope="module")
def sub_grid():
    """Every 13th b/B and v/a^3 of the grid scene (1.5..6, 0.02..0.5) x all 10 B/A: 160 designs."""
    scene = load_scene(scene_path("grid"))
    axes = dict(scene.axes, prestretch=scene.axes["prestretch"][::13], volume=scene.axes["volume"][::13])
    return replace(scene, axes=axes)


def records(designs: list[delens.Design]) -> np.ndarray:
    out = nan_records(len(designs), DESIGN_DTYPE)
    for i, design in enumerate(designs):
        out[i] = design_parameters(design)
    return out


def scene_designs(scene) -> list[delens.Design]:
    grids = np.meshgrid(*(scene.axes[a] for a in AXES), indexing="ij")
    flat = [g.reshape(-1) for g in grids]
    return [delens.Design(**{a: float(v[i]) for a, v in zip(AXES, flat)}) for i in range(scene.size)]


def solve(designs: np.ndarray, settings: delens.Settings, tension_reading: int = 0, parallel: bool = False):
    """The batch in consecutive blocks of ``settings.warm_block`` rows."""
    valid = np.ones(designs.shape[0], dtype=np.bool_)
    blocks = np.arange(designs.shape[0]) // max(1, settings.warm_block)
    return failure_batch_to_target(designs, valid, tension_reading, False, settings, parallel, blocks=blocks)


def assert_agree(cold: np.ndarray, warm: np.ndarray) -> None:
    assert np.array_equal(cold["status"], warm["status"])
    solved = cold["status"] == 0
    assert solved.sum() >= 0.9 * len(cold)
    assert np.array_equal(cold["mode"], warm["mode"])
    for name in QUANTITIES:
        a, b = cold[name][solved], warm[name][solved]
        assert np.all(np.abs(a - b) <= AGREEMENT * np.abs(a)), (name, np.max(np.abs(a - b) / np.abs(a)))
    assert np.all(np.abs(cold["radius"][solved] - warm["radius"][solved]) <= 1e-7 * cold["radius"][solved])


def assert_bits(a: np.ndarray, b: np.ndarray) -> None:
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name], equal_nan=True), name


@pytest.mark.parametrize("tension_reading", [0, 1])
def test_warm_batch_agrees_with_cold_and_cuts_the_work(sub_grid, tension_reading):
    designs = records(scene_designs(sub_grid) + table_designs())
    settings = delens.Settings(warm_block=64)  # rtol 1e-6 (refined levels run cold)
    cold, cold_factor, _, _ = solve(designs, replace(settings, warm_block=0), tension_reading)
    warm, warm_factor, _, _ = solve(designs, settings, tension_reading)
    assert_agree(cold, warm)
    assert np.array_equal(cold_factor, warm_factor)
    assert {Mode.text_of(m) for m in cold["mode"]} == {"LT", "EB"}  # both modes in the sample
    # The rest state is solved cold either way: rho0/a to the bit.
    assert np.array_equal(cold["rest_rho"], warm["rest_rho"])
    # The point of it: less work (counted; measured on the whole grid in benchmarks/warm_start.py).
    assert np.median(warm["lens_shots"]) <= 0.8 * np.median(cold["lens_shots"])
    assert np.sum(warm["newton_iterations"]) < np.sum(cold["newton_iterations"])


def test_refined_designs_agree(sub_grid):
    """A tight target refines most designs (those levels run cold): the same mesh and answer."""
    designs = records(table_designs() + scene_designs(sub_grid)[::4])
    settings = delens.Settings(rtol=1e-9, warm_block=64)
    cold, cold_factor, _, cold_accurate = solve(designs, replace(settings, warm_block=0))
    warm, warm_factor, _, warm_accurate = solve(designs, settings)
    assert np.mean(cold_factor > 1) > 0.5
    assert np.array_equal(cold_factor, warm_factor)
    assert np.array_equal(cold_accurate, warm_accurate)
    assert_agree(cold, warm)


def test_same_bits_on_any_number_of_threads(sub_grid):
    designs = records(scene_designs(sub_grid))
    valid = np.ones(len(designs), dtype=np.bool_)
    settings = replace(delens.Settings(rtol=None), warm_block=16).kernel_settings()
    blocks = np.arange(len(designs)) // 16  # 10 blocks
    serial = np.empty(len(designs), FAILURE_DTYPE)
    failure_batch(designs, valid, blocks, no_starts(len(designs)), 0, False, settings, serial)
    threads = numba.get_num_threads()
    try:
        for count in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(count)
            parallel = np.empty(len(designs), FAILURE_DTYPE)
            failure_batch_parallel(designs, valid, blocks, no_starts(len(designs)), 0, False, settings, parallel)
            assert_bits(serial, parallel)
    finally:
        numba.set_num_threads(threads)
    # Warm starts ran (fewer shots than cold), and the blocks matter only in the last digits.
    cold = np.empty(len(designs), FAILURE_DTYPE)
    failure_batch(designs, valid, blocks, no_starts(len(designs)), 0, False, settings._replace(warm_block=0), cold)
    assert serial["lens_shots"].sum() < 0.8 * cold["lens_shots"].sum()
    assert_agree(cold, serial)


def test_same_table_on_any_number_of_sweep_workers(sub_grid):
    scene = replace(sub_grid, settings=replace(sub_grid.settings, warm_block=16))
    one = compute_scene(scene, workers=1, chunk_size=48)["table"]
    assert_tables_identical(one, compute_scene(scene, workers=2, chunk_size=48)["table"])
    assert set(one["search"].to_pylist()) == {"direct"}
    # One chunk on numba's threads (the prange mechanism: blocks under prange) against serial.
    serial, _, _ = compute_chunk(scene, 0, 0, scene.size)
    parallel, _, _ = compute_chunk(scene, 0, 0, scene.size, parallel=True)
    assert_tables_identical(serial["table"], parallel["table"])


def test_grid_blocks_cut_lines_at_multiples_of_the_block():
    # grid 2 x 1 x 5 (B/A innermost), blocks of 2: per line ids [0 1][2 3][4], [5 6][7 8][9]
    labels, first = warm_blocks((2, 1, 5, 1, 1), np.arange(10), 2)
    assert labels.tolist() == [0, 0, 1, 1, 2, 3, 3, 4, 4, 5]
    assert first.tolist() == [0, 0, 2, 2, 4, 5, 5, 7, 7, 9]
    # the innermost axis with more than one value decides (v/a^3 here), as for the tables scene
    labels, first = warm_blocks((5, 3, 1, 1, 1), np.arange(6), 64)
    assert labels.tolist() == [0, 0, 0, 1, 1, 1] and first.tolist() == [0, 0, 0, 3, 3, 3]


def test_same_bits_for_any_chunk_size_and_worker_count(sub_grid):
    """Warm starts on, blocks of 4 along B/A (lines of 10 cut 4 + 4 + 2): chunks of 1, 7 and 48
    designs (chunks begin inside blocks) on 1 and 2 workers give the one-chunk table to the bit."""
    scene = replace(sub_grid, settings=replace(sub_grid.settings, warm_block=4))
    reference = compute_scene(scene, workers=1, chunk_size=scene.size)["table"]
    for chunk_size in (1, 7, 48):
        for workers in (1, 2):
            assert_tables_identical(reference, compute_scene(scene, workers=workers, chunk_size=chunk_size)["table"])
    # the warm starts ran: fewer lens shots than cold, the same answers to the Newton tolerance
    cold = compute_scene(replace(scene, settings=replace(scene.settings, warm_block=0)), workers=2)["table"]
    assert np.sum(reference["lens_shots"].to_numpy()) < 0.9 * np.sum(cold["lens_shots"].to_numpy())
    assert reference["status"].to_pylist() == cold["status"].to_pylist()
    a, b = (np.asarray(t["voltage"].to_numpy(), dtype=float) for t in (cold, reference))
    solved = np.isfinite(a)
    assert np.all(np.abs(a[solved] - b[solved]) <= AGREEMENT * np.abs(a[solved]))


def assert_tables_identical(first, second) -> None:
    one, two = first.to_pandas(), second.to_pandas()
    assert list(one.columns) == list(two.columns)
    for column in one.columns:
        a, b = one[column].to_numpy(), two[column].to_numpy()
        if a.dtype.kind == "f":
            assert np.array_equal(a, b, equal_nan=True), column
        else:
            assert [str(v) for v in a] == [str(v) for v in b], column


def test_cold_path_unchanged():
    """``warm_block = 0`` is the cold search of each design, and a single-design call is cold."""
    cells = table_designs()
    designs = records(cells)
    valid = np.ones(len(cells), dtype=np.bool_)
    settings = delens.Settings(rtol=None, warm_block=64)
    batch = np.empty(len(cells), FAILURE_DTYPE)
    failure_batch(
        designs,
        valid,
        np.arange(len(designs)),
        no_starts(len(designs)),
        0,
        False,
        replace(settings, warm_block=0).kernel_settings(),
        batch,
    )
    single = np.empty(len(cells), FAILURE_DTYPE)
    for i in range(len(cells)):
        failure_search(design_parameters(cells[i]), 0, False, settings.kernel_settings(), single[i])
        limit = delens.failure_limit(cells[i], settings=settings)  # warm_block 64: still cold
        assert limit.voltage == batch[i]["voltage"] and limit.lens_shots == batch[i]["lens_shots"]
    assert_bits(batch, single)


def test_a_wrong_start_falls_back_to_the_cold_answer(sub_grid):
    """A start of the other condition, or from a far design, must not change the answer: the
    warm solve is checked like a cold one and falls back on the cold path."""
    cells = scene_designs(sub_grid)
    settings = delens.Settings(rtol=None).kernel_settings()
    cold = np.empty(len(cells), FAILURE_DTYPE)
    solutions = np.empty(len(cells), WARM_START_DTYPE)
    no_start = np.empty(1, WARM_START_DTYPE)
    clear_warm_start(no_start[0])
    work = make_workspace(settings.actuator_steps)  # one workspace for every solve, as a batch block
    for i, design in enumerate(cells):
        failure_search_from(design_parameters(design), 0, False, settings, work, cold[i], no_start[0], solutions[i])
    assert np.all((solutions["condition"] != Condition.NONE) == (cold["search"] == 1))
    eb = [i for i in range(len(cells)) if Mode.text_of(cold[i]["mode"]) == "EB"]
    lt = [i for i in range(len(cells)) if Mode.text_of(cold[i]["mode"]) == "LT"]
    assert eb and lt
    far = lt[0]  # b/B = 1.5, the smallest volume and size
    rejected = 0
    for i in eb + lt[::5]:
        for row in (i, far):
            start = solutions[row : row + 1].copy()
            if start[0]["condition"] != Condition.NONE:
                start[0]["condition"] = 1 - start[0]["condition"]  # the other condition
            for name in ("predicted_apex_stretch", "predicted_pressure", "predicted_frame_stretch", "predicted_voltage"):
                start[0][name] = math.nan  # no prediction: the neighbour's failure point itself
            out = np.empty(1, FAILURE_DTYPE)
            failure_search_from(
                design_parameters(cells[i]), 0, False, settings, work, out[0], start[0], np.empty(1, WARM_START_DTYPE)[0]
            )
            for name in ("status", "mode"):
                assert out[0][name] == cold[i][name], (name, cells[i])
            for name in QUANTITIES:
                assert abs(out[0][name] - cold[i][name]) <= AGREEMENT * abs(cold[i][name]), (name, cells[i])
            if out[0]["voltage"] == cold[i]["voltage"]:
                rejected += 1  # the cold path's own answer, to the bit
    assert rejected >= len(eb)  # a start of the wrong condition is never accepted for its own design


def test_nearest_solved_neighbour():
    keys = np.array([[0.0, 0.0], [1.0, 0.0], [0.2, 0.1], [0.9, 0.1]])
    solutions = np.empty(4, WARM_START_DTYPE)
    for row in solutions:
        clear_warm_start(row)
    assert nearest_solved(keys, solutions, 3) == -1
    solutions[0]["predicted_voltage"] = 0.0
    solutions[2]["predicted_voltage"] = 1.0
    assert nearest_solved(keys, solutions, 3) == 2  # row 1 is nearer but has no solution
    solutions[1]["predicted_voltage"] = 0.0
    assert nearest_solved(keys, solutions, 3) == 1
    assert nearest_solved(keys, solutions, 0) == -1  # only earlier rows


def test_warm_block_setting():
    assert delens.Settings().warm_block == 64  # on by default: the blocks are the grid's (docs/sweeps.md)
    assert delens.Settings(warm_block=64).refined(1).warm_block == 64
    assert delens.Settings(warm_block=64).refined(2).warm_block == 0
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="warm_block"):
            delens.Settings(warm_block=bad)


def test_a_scene_switches_warm_starts_off():
    data = {"scene": {"name": "warm"}, "grid": {"prestretch": [2.0, 3.0], "volume": [0.1], "size": [2.0]}}
    assert parse_scene(data).settings.warm_block == 64
    cold = parse_scene(tomllib.loads(to_toml(dict(data, solver={"warm_block": 0}))))
    assert cold.settings.warm_block == 0 and cold.settings.kernel_settings().warm_block == 0
