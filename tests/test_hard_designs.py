"""The census's hard designs end in bounded work with a named status (issue 25, items 4, 5):
rest states that cannot hold their volume are named before any shot, designs that fail at
coarse meshes search there on a small budget, finer levels start from the coarser level's
solution, and the electromechanical instability of designs without LT and EB ends `inaccurate`
(its located fold, the estimate saying how far) in bounded work. Work is counted (integrator
steps: shots times their mesh), never timed (benchmarks/hard_designs.py times it)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

import delens
from delens import Settings
from delens._core.continuation import locked_at_rest
from delens.solver import design_parameters
from delens.studies.census import census_path, design_of, draw_designs


def census_design(index: int, model: str = "gent", count: int = 2000) -> delens.Design:
    frame = draw_designs(count, model=model)
    return design_of(next(frame[frame.design == index].itertuples()))


def traced(design: delens.Design, tension_loss: str = "anywhere", monkeypatch=None):
    """``failure_limit(design)`` and the integrator steps its refinement spent (each level's
    shots times that level's mesh, summed over the levels solved), counted by wrapping the
    batch kernel the refinement calls."""
    from delens._core import batch as core_batch

    kernel = core_batch.failure_batch
    settings = Settings()
    spent = []

    def counting(*args):
        kernel(*args)
        kernel_settings, part = args[-2], args[-1]
        spent.append(
            int(part["lens_shots"].sum()) * kernel_settings.steps
            + int(part["actuator_shots"].sum()) * kernel_settings.actuator_steps
        )

    monkeypatch.setattr(core_batch, "failure_batch", counting)
    result = delens.failure_limit(design, tension_loss=tension_loss, settings=settings)
    return result, sum(spent)


def test_a_rest_state_that_locks_is_named_before_any_shot():
    """Arruda-Boyce census design 16 (b/B 5.38, v/a^3 1.57, lambda_L 4.65): the hemisphere of its
    volume has a mean area stretch of 47.7, an equibiaxial chain stretch of 5.6 beyond the
    locking stretch, so no rest state holds the liquid. Named `locking_stretch` at once (it took
    2262 Newton iterations and 16 238 lens shots, 9.4 s, through the volume continuation at
    1x, 2x and 4x); the scipy baseline says the same (`rest state not found`)."""
    design = census_design(16, "arruda_boyce", 150)
    result = delens.failure_limit(design)
    assert result.status == "locking_stretch"
    assert result.lens_shots == 0 and result.actuator_shots == 0 and result.newton_iterations == 0


@pytest.mark.parametrize("model", ["gent", "arruda_boyce", "ogden", "mooney_rivlin"])
def test_the_rest_bound_never_names_a_design_that_has_a_rest_state(model):
    """The bound is a proof, not a screen: no census design whose rest state delens or the scipy
    baseline found (every status but the rest-state failures) is named by it."""
    frame = pd.read_parquet(census_path(model))
    drawn = draw_designs(len(frame), model=model).merge(frame[["design", "delens_status", "baseline_status"]], on="design")
    named = [bool(locked_at_rest(design_parameters(design_of(row))) != 0) for row in drawn.itertuples()]
    drawn["named"] = named
    has_rest = (drawn.delens_status == "converged") | (drawn.baseline_status == "converged")
    assert not (drawn.named & has_rest).any()
    if model == "arruda_boyce":
        assert drawn.named.sum() >= 5  # 5 of the 6 rest states that lock (16, 60, 78, 110, 146)


@pytest.mark.slow
def test_a_design_that_fails_at_coarse_meshes_converges_in_bounded_work(monkeypatch):
    """Gent census design 1521 (b/B 6.55, v/a^3 3.66, B/A 1.20, neo-Hookean): no level below 16x
    converges (no_convergence, non_finite, then work_limit at 4x and 8x after 10 020 and 3 717
    Newton iterations, 38 M integrator steps), 16x and 32x converge on LT. The failing levels
    now search on ``refine.LEVEL_ITERATIONS`` (500 at 4x and 8x) and 32x starts from 16x's LT
    point: the same LT (1 778 Newton iterations, 6.9 M steps; 51 M steps before)."""
    result, steps = traced(census_design(1521), monkeypatch=monkeypatch)
    assert result.status == "converged" and result.mode == "LT"
    assert result.voltage == pytest.approx(0.15257038, rel=1e-7)
    assert result.steps == 640
    assert result.newton_iterations < 2500
    assert steps < 15_000_000


@pytest.mark.slow
def test_the_instability_without_lt_and_eb_ends_in_bounded_work(monkeypatch):
    """Issue 25, item 5: b/B 1.5, v/a^3 0.16, B/A 2.76, J_lim 120, tension loss ignored, no
    breakdown. The branch ends where ds1/dl1 at the frame vanishes (eq 19 is singular there),
    which each fixed-step mesh sees as a fold converging at first order in the actuator step
    (0.7277127, 0.7276112, 0.7275877, 0.7275812, 0.7275795 at 1x, 4x-32x). The mesh fold is
    taken for that end and the end solved as such (delens._core.frame_end): converged at the
    starting mesh at 0.72757898 (tests/test_fold.py checks it against the extrapolated mesh
    folds and the scipy baseline), in the 1x search's work (before: `inaccurate` at 32x after
    478 Newton iterations and 5.4 M integrator steps; on main 847 and 75 M)."""
    design = delens.Design(1.5, 0.16, 2.76, jlim=120.0, breakdown_field=math.inf)
    result, steps = traced(design, "ignored", monkeypatch)
    assert result.status == "converged" and result.mode == "EMI"
    assert result.voltage == pytest.approx(0.72757898, rel=1e-8)
    assert result.estimated_error <= 1e-6
    assert result.newton_iterations < 200
    assert steps < 100_000


@pytest.mark.slow
def test_the_fold_solved_from_a_coarser_level_is_the_ramps_fold():
    """The frame end solved from the 2x level's (delens._core.direct.direct_failure's level start)
    is the one the 4x voltage ramp and branch following reach cold (their fold moved to the
    frame end, delens._core.frame_end), within 1e-9, in a fraction of the work."""
    from delens._core.batch import failure_batch, no_starts
    from delens._core.codes import Search, Tension
    from delens._core.records import DESIGN_DTYPE, FAILURE_DTYPE
    from delens.refine import level_starts

    design = delens.Design(1.5, 0.16, 2.76, jlim=120.0, breakdown_field=math.inf)
    records = np.empty(1, DESIGN_DTYPE)
    records[0] = design_parameters(design)
    valid = np.ones(1, dtype=np.bool_)
    blocks = np.zeros(1, dtype=np.int64)
    coarse, cold, warm = (np.empty(1, FAILURE_DTYPE) for _ in range(3))
    fine = Settings(warm_block=0).refined(4).kernel_settings()
    failure_batch(
        records, valid, blocks, no_starts(1), Tension.IGNORED, False, Settings(warm_block=0).refined(2).kernel_settings(), coarse
    )
    failure_batch(records, valid, blocks, no_starts(1), Tension.IGNORED, False, fine, cold)
    failure_batch(records, valid, blocks, level_starts(coarse, records), Tension.IGNORED, False, fine, warm)
    assert cold[0]["search"] == Search.RAMP and warm[0]["search"] == Search.DIRECT
    assert warm[0]["mode"] == cold[0]["mode"] == delens._core.codes.Mode.EMI
    assert warm[0]["voltage"] == pytest.approx(cold[0]["voltage"], rel=1e-9)
    assert warm[0]["rho"] == pytest.approx(cold[0]["rho"], rel=1e-6)
    assert warm[0]["actuator_shots"] < cold[0]["actuator_shots"] / 3
