"""Three defects of the last closing note, each pinned by a test that failed before its fix:

1. a NaN (or -inf) Gent factor ``q = 1 - I/J_lim`` was reported as ``gent_limit``; it is
   ``non_finite`` now, and only a real ``q <= 0`` (``I >= J_lim``) is ``gent_limit``;
2. v/a^3 between 1e10 and 2e229 was accepted by :class:`delens.Design` and ended ``non_finite``;
3. at B/A >= 1e50 with a tiny volume the rest state said "converged" on an unresolved mesh.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import delens
from delens._core.actuator import actuator_rhs
from delens._core.codes import Status
from delens._core.lens import lens_rhs
from delens._core.newton import actuator_part, lens_part, make_workspace
from delens._core.records import DesignParameters
from delens._core.rk45 import MAX_STATE, STAGES
from delens._core.shots import actuator_shot, lens_shot
from delens.design import MAX_PRESTRETCH, MAX_SIZE, MAX_VOLUME
from delens.solver import DEFAULT_SETTINGS

NEO_HOOKEAN = 0.0
GENT_120 = 1.0 / 120.0


def gent(inverse_jlim):
    """The kernels' Gent material of ``1/J_lim``."""
    return delens.Design(4.0, 0.16, 2.76, jlim=math.inf if inverse_jlim == 0.0 else 1.0 / inverse_jlim).kernel_material


# ---------------------------------------------------------------------------------------------
# 1. A NaN Gent term is non_finite, a real one beyond the limit gent_limit.


def lens_status(l1, r, inverse_jlim, radius=0.5):
    y = np.array([l1, r, 0.1, 0.0, 0.0])
    return lens_rhs(radius, y, 0.5, gent(inverse_jlim), np.zeros(MAX_STATE))


def actuator_status(l1, l2, inverse_jlim, radius=2.0):
    return actuator_rhs(radius, np.array([l1, l2]), 0.1, gent(inverse_jlim), np.zeros(MAX_STATE))


@pytest.mark.parametrize("inverse_jlim", [NEO_HOOKEAN, GENT_120])
@pytest.mark.parametrize(
    "l1, l2",
    [
        (math.nan, 4.0),  # a NaN stretch: q is NaN
        (4.0, math.nan),
        (math.inf, 4.0),  # an infinite stretch: I = inf, q = NaN (neo-Hookean, inf * 0) or -inf
        (1e200, 4.0),  # a finite stretch whose invariant overflows: the same
    ],
)
def test_a_non_finite_gent_term_is_non_finite_in_the_right_hand_sides(l1, l2, inverse_jlim):
    assert lens_status(l1, l2 * 0.5, inverse_jlim) == Status.NON_FINITE
    assert actuator_status(l1, l2, inverse_jlim) == Status.NON_FINITE


def test_a_real_gent_limit_stays_gent_limit():
    # l1 = 12, l2 = 4: I = 144 + 16 + 1/2304 - 3 = 157 > 120, q = -0.31 (finite, <= 0)
    assert lens_status(12.0, 2.0, GENT_120) == Status.GENT_LIMIT
    assert actuator_status(12.0, 4.0, GENT_120) == Status.GENT_LIMIT
    # just inside the limit (2 l^2 + l^-4 - 3 = 120 at l = 7.842): I(7.8, 7.8) = 118.7
    stretch = 7.8
    assert lens_status(stretch, stretch * 0.5, GENT_120) == Status.CONVERGED
    assert actuator_status(stretch, stretch, GENT_120) == Status.CONVERGED
    # and the neo-Hookean material has no limit at all
    assert lens_status(12.0, 2.0, NEO_HOOKEAN) == Status.CONVERGED
    assert actuator_status(12.0, 4.0, NEO_HOOKEAN) == Status.CONVERGED


def shot_arrays():
    return np.zeros((STAGES, MAX_STATE)), np.zeros(MAX_STATE), np.zeros(MAX_STATE), np.zeros((0, MAX_STATE + 1))


@pytest.mark.parametrize("inverse_jlim", [NEO_HOOKEAN, GENT_120])
@pytest.mark.parametrize("apex_stretch", [math.nan, math.inf, 1e200])
def test_a_lens_shot_from_a_non_finite_apex_is_non_finite(apex_stretch, inverse_jlim):
    k, y_stage, y, nodes = shot_arrays()
    code, error = lens_shot(apex_stretch, 0.5, gent(inverse_jlim), 20, 3.0, k, y_stage, y, nodes)
    assert code == Status.NON_FINITE and error == math.inf


def test_a_lens_shot_beyond_the_gent_limit_is_gent_limit():
    k, y_stage, y, nodes = shot_arrays()
    code, _ = lens_shot(8.0, 0.5, gent(GENT_120), 20, 3.0, k, y_stage, y, nodes)  # I(8, 8) = 125 > 120
    assert code == Status.GENT_LIMIT
    code, _ = lens_shot(4.0, 0.5, gent(GENT_120), 20, 3.0, k, y_stage, y, nodes)
    assert code == Status.CONVERGED


@pytest.mark.parametrize("inverse_jlim", [NEO_HOOKEAN, GENT_120])
@pytest.mark.parametrize("frame_stretch", [math.inf, 1e200])
def test_an_actuator_shot_from_a_non_finite_frame_is_non_finite(frame_stretch, inverse_jlim):
    k, y_stage, y, nodes = shot_arrays()
    code, _ = actuator_shot(frame_stretch, 4.0, 2.76, 0.1, gent(inverse_jlim), 32, k, y_stage, y, nodes)
    assert code == Status.NON_FINITE


@pytest.mark.parametrize("inverse_jlim", [NEO_HOOKEAN, GENT_120])
def test_the_newton_parts_pass_non_finite_through(inverse_jlim):
    design = DesignParameters(4.0, 0.16 * 64.0, 2.76, inverse_jlim, 7.0, gent(inverse_jlim))
    settings = DEFAULT_SETTINGS.kernel_settings()
    work = make_workspace(settings.actuator_steps)
    assert lens_part(math.nan, 0.5, design, settings, work)[0] == Status.NON_FINITE
    assert lens_part(1e200, 0.5, design, settings, work)[0] == Status.NON_FINITE
    assert actuator_part(math.inf, 0.1, design, settings, work, work.no_nodes)[0] == Status.NON_FINITE
    assert lens_part(4.0, 0.5, design, settings, work)[0] == Status.CONVERGED
    if inverse_jlim:
        assert lens_part(8.0, 0.5, design, settings, work)[0] == Status.GENT_LIMIT


# ---------------------------------------------------------------------------------------------
# 2. The domain of a design: every parameter has a documented range, beyond it a ValueError.


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("volume", 1e10, r"volume \(v/a\^3\) must be in \(0, 100\]"),  # accepted before, then non_finite
        ("volume", 2e229, r"volume \(v/a\^3\) must be in \(0, 100\]"),
        ("volume", 100.5, r"volume \(v/a\^3\) must be in \(0, 100\]"),
        ("prestretch", 1e15, r"prestretch \(b/B\) must be in \(1, 100\]"),  # rest state non_finite before
        ("prestretch", 100.5, r"prestretch \(b/B\) must be in \(1, 100\]"),
        ("size", 1e50, r"size \(B/A\) must be in \(1, 1000\]"),  # rest state "converged" on steps of 3e48 before
        ("size", 1e4, r"size \(B/A\) must be in \(1, 1000\]"),
    ],
)
def test_design_refuses_values_outside_its_domain(field, value, message):
    arguments = {"prestretch": 4.0, "volume": 0.16, "size": 2.76, "jlim": math.inf, field: value}
    with pytest.raises(ValueError, match=message):
        delens.Design(**arguments)


def test_the_bounds_themselves_are_designs():
    for arguments in (
        {"prestretch": MAX_PRESTRETCH, "volume": 0.16, "size": 2.76, "jlim": math.inf},
        {"prestretch": 1.1, "volume": MAX_VOLUME, "size": 2.76, "jlim": math.inf},
        {"prestretch": 4.0, "volume": 0.16, "size": MAX_SIZE},
    ):
        # Two neo-Hookean membranes (no lock-up to stop them) and a shallow cap on the widest
        # frame: each has a rest state.
        design = delens.Design(**arguments)
        assert delens.rest_state(design).status == "converged"
    # The ranges the user reads in docs/model.md are the ones Design enforces.
    table = (Path(__file__).resolve().parents[1] / "docs" / "model.md").read_text()
    for name, bound, symbol in (
        ("prestretch", MAX_PRESTRETCH, "(1, "),
        ("volume", MAX_VOLUME, "(0, "),
        ("size", MAX_SIZE, "(1, "),
    ):
        row = next(line for line in table.splitlines() if line.startswith(f"| `{name}` |"))
        assert f"{symbol}{bound:g}]" in row, (name, bound, row)


def test_a_volume_just_inside_the_bound_has_a_finite_neo_hookean_rest_state():
    """The bound is below where the solve stops producing numbers: v/a^3 = 100 at b/B 1.1-2 is a
    converged rest state (apex stretch 22-26); the measured first non_finite rest state is at
    v/a^3 = 1e8 (docs/model.md, Domain)."""
    for prestretch in (1.1, 2.0):
        state = delens.rest_state(delens.Design(prestretch, 100.0, 2.76, jlim=math.inf), settings=delens.Settings(rtol=None))
        assert state.status == "converged" and 20.0 < state.apex_stretch < 30.0


def test_out_of_range_designs_are_bad_input_rows_of_a_sweep(tmp_path):
    """One bad design never stops a sweep: with the new bounds, the designs outside them are rows
    of status bad_input whose reason names the parameter and its range; the design beside them
    in the same chunk is what the API gives."""
    from delens.sweep import execute_scene, read_output

    scene = {
        "scene": {"name": "domain"},
        "grid": {"prestretch": [4.0, 150.0], "volume": [0.16, 1e10], "size": [2.76, 1e50]},
        "outputs": {"table": True},
    }
    report = execute_scene(scene, tmp_path / "domain.parquet", progress=False, chunk_size=8)
    frame = read_output(report.paths["table"])
    assert len(frame) == 8
    good = (frame.prestretch == 4.0) & (frame.volume == 0.16) & (frame["size"] == 2.76)
    assert (frame.status[~good].astype(str) == "bad_input").all()
    reasons = frame.reason[~good]
    assert reasons[frame.prestretch[~good] == 150.0].str.startswith("prestretch (b/B) must be in (1, 100]").all()
    rest = ~good & (frame.prestretch == 4.0)
    assert reasons[rest & (frame.volume == 1e10)].str.startswith("volume (v/a^3) must be in (0, 100]").all()
    assert reasons[rest & (frame.volume == 0.16)].str.startswith("size (B/A) must be in (1, 1000]").all()
    limit = delens.failure_limit(delens.Design(4.0, 0.16, 2.76))
    row = frame[good].iloc[0]
    assert str(row.status) == limit.status == "converged" and row.voltage == limit.voltage


def test_out_of_range_designs_are_bad_input_in_the_design_search():
    from delens.studies.design_search import _R, evaluate_designs

    points = np.array([[4.0, 0.16, 2.76, 120.0, 7.042], [4.0, 1e10, 2.76, math.inf, 7.042], [4.0, 0.16, 1e50, 120.0, 7.042]])
    rows = evaluate_designs(points, delens.Settings(), "anywhere", 0.0, 1)
    codes = rows[:, _R["status_code"]]
    assert codes[0] == Status.CONVERGED
    assert (codes[1:] == Status.BAD_INPUT).all()


# ---------------------------------------------------------------------------------------------
# 3. No "converged" state on an unresolved mesh.

#: b/B 1.5, v/a^3 4, B/A 100: the rest state at the default mesh (32 actuator steps of 3.1) was
#: "converged" though it is 6.7e-3 off rho/a (against 320/6400 steps); its estimate is 5.3e-3.
UNRESOLVED = delens.Design(1.5, 4.0, 100.0)
#: b/B 4, v/a^3 1, B/A 1000: at 20/32 steps "converged" with an estimate of 0.13; at the top of
#: the ladder (160/2048) still 2e-5.
OUT_OF_REACH = delens.Design(4.0, 1.0, 1000.0)


def test_a_state_is_refined_to_the_target_never_falsely_converged():
    fine = delens.rest_state(UNRESOLVED, settings=delens.Settings(steps=320, actuator_steps=6400))
    assert fine.status == "converged" and fine.embedded_error < 1e-9
    # fixed steps (rtol=None, and every state before): "converged", but 6.7e-3 off
    fixed = delens.rest_state(UNRESOLVED, settings=delens.Settings(rtol=None))
    assert fixed.status == "converged" and fixed.steps == 20 and fixed.actuator_steps == 32
    assert abs(fixed.rho_over_a / fine.rho_over_a - 1.0) > 1e-3
    # to the target: refined up the ladder until the estimate meets 1e-6, and then within it
    state = delens.rest_state(UNRESOLVED)
    assert state.status == "converged" and state.actuator_steps > 32
    assert state.estimated_error <= delens.Settings().rtol
    assert abs(state.rho_over_a / fine.rho_over_a - 1.0) <= delens.Settings().rtol


@pytest.mark.slow
def test_a_state_out_of_reach_of_the_ladder_is_inaccurate():
    fixed = delens.rest_state(OUT_OF_REACH, settings=delens.Settings(rtol=None))
    assert fixed.status == "converged" and fixed.embedded_error > 0.1  # the old false "converged"
    capped = delens.Settings(max_refinement=8)
    state = delens.rest_state(OUT_OF_REACH, settings=capped)
    # 8x (160/2048) converges short of the target: with the cap there, inaccurate, numbers kept.
    assert (state.steps, state.actuator_steps) == delens.Settings().mesh_at(8)
    assert state.status == "inaccurate" and state.solved and math.isfinite(state.rho_over_a)  # numbers kept
    assert state.estimated_error > delens.Settings().rtol
    # the default ladder goes on: converged at 16x (320/8192), within 1e-6 of half its actuator steps
    default = delens.rest_state(OUT_OF_REACH)
    assert default.status == "converged" and (default.steps, default.actuator_steps) == (320, 8192)
    half_rest = delens.rest_state(OUT_OF_REACH, settings=delens.Settings(steps=320, actuator_steps=4096, rtol=None))
    assert default.rho_over_a == pytest.approx(half_rest.rho_over_a, rel=1e-6)
    # the equilibrium is refined too: not converged up to 8x; at 16x (320/8192) it converges,
    # within 1e-6 of the solve at half the actuator steps (measured 4.6e-8)
    assert delens.equilibrium(OUT_OF_REACH, 0.05, settings=capped).status != "converged"
    equilibrium = delens.equilibrium(OUT_OF_REACH, 0.05)
    assert equilibrium.status == "converged" and (equilibrium.steps, equilibrium.actuator_steps) == (320, 8192)
    half = delens.equilibrium(OUT_OF_REACH, 0.05, settings=delens.Settings(steps=320, actuator_steps=4096, rtol=None))
    assert equilibrium.rho_over_a == pytest.approx(half.rho_over_a, rel=1e-6)
    assert "converged" not in {s.status for s in delens.characteristic_curve(OUT_OF_REACH, [0.0, 0.05], settings=capped)}


@pytest.mark.slow
@pytest.mark.parametrize("volume, expected_steps", [(0.16, 40), (1.0, 80)])
def test_a_long_actuator_is_refined_until_it_meets_the_target(volume, expected_steps):
    """B/A = 20 at 20/32 steps: estimate 1.7e-6 (v 0.16) and 3.8e-5 (v 1), true error 1e-8 and
    8.6e-7. Refined to 40/64 and 80/512 (the ladder, Settings.mesh_at) the states meet 1e-6 (checked against 320/1280 steps)."""
    design = delens.Design(4.0, volume, 20.0)
    state = delens.rest_state(design)
    fine = delens.rest_state(design, settings=delens.Settings(steps=320, actuator_steps=1280, rtol=None))
    assert state.status == "converged" and state.steps == expected_steps
    once = delens.rest_state(design, settings=delens.Settings(rtol=None))
    assert state.newton_iterations > once.newton_iterations  # the work of every level is counted
    assert state.estimated_error <= 1e-6
    assert abs(state.rho_over_a / fine.rho_over_a - 1.0) <= 1e-6


def test_a_resolved_state_is_solved_once_and_unchanged():
    """The base case meets the target at the starting mesh: one solve, the fixed-step numbers
    to the bit (the committed results rest on this)."""
    design = delens.Design(4.0, 0.16, 2.76)
    for refined, fixed in (
        (delens.rest_state(design), delens.rest_state(design, settings=delens.Settings(rtol=None))),
        (delens.equilibrium(design, 0.2), delens.equilibrium(design, 0.2, settings=delens.Settings(rtol=None))),
    ):
        assert refined.status == fixed.status == "converged" and refined.steps == 20
        assert refined.rho_over_a == fixed.rho_over_a and refined.newton_iterations == fixed.newton_iterations


@pytest.mark.slow
def test_the_failure_search_on_long_actuators_never_claims_converged_above_the_target():
    """B/A = 500: with the cap at 8x (160/2048 steps) the search cannot meet 1e-6 and says
    "inaccurate" with its estimate; the default ladder converges at 16x (320/8192), within 1e-6
    of a solve with 4x the actuator steps (measured 1.5e-10)."""
    design = delens.Design(4.0, 0.16, 500.0)
    capped = delens.failure_limit(design, settings=delens.Settings(max_refinement=8))
    assert capped.status == "inaccurate" and capped.estimated_error > 1e-6
    assert (capped.steps, capped.actuator_steps) == delens.Settings().mesh_at(8)
    result = delens.failure_limit(design)
    assert result.status == "converged" and (result.steps, result.actuator_steps) == delens.Settings().mesh_at(16)
    fine = delens.failure_limit(design, settings=delens.Settings(steps=640, actuator_steps=32768, rtol=None))
    for name in ("voltage", "rho0_over_a", "rho_min_over_a"):
        assert getattr(result, name) == pytest.approx(getattr(fine, name), rel=1e-6)


def test_a_state_that_fails_on_the_coarse_meshes_is_retried_on_finer_ones():
    """Census design 476 (b/B 3.238, v/a^3 4.400, B/A 7.604, neo-Hookean) at phi = 0.3: the
    continuation ends work_limit at 20/32 and no_convergence at 40/64, and converges at 80/512.
    A state whose failure is a numerical one is refined like a failure search (not taken as
    the model's answer at the starting mesh), and then to the target."""
    from delens.studies.census import design_of, draw_designs

    designs = draw_designs()
    design = design_of(next(designs[designs.design == 476].itertuples()))
    fixed = delens.equilibrium(design, 0.3, settings=delens.Settings(rtol=None))
    assert fixed.status == "work_limit"
    state = delens.equilibrium(design, 0.3)
    assert state.status == "converged" and state.actuator_steps > 512
    assert state.estimated_error <= delens.Settings().rtol


def test_an_infinite_breakdown_field_means_no_breakdown():
    """``breakdown_field=inf`` is accepted (no electrical breakdown); NaN, 0 and -inf are not."""
    for bad in (math.nan, 0.0, -math.inf):
        with pytest.raises(ValueError, match="breakdown_field"):
            delens.Design(4.0, 0.16, 2.76, breakdown_field=bad)
    base = delens.failure_limit(delens.Design(4.0, 0.16, 2.76))
    none = delens.failure_limit(delens.Design(4.0, 0.16, 2.76, breakdown_field=math.inf))
    assert base.mode == none.mode == "LT" and none.voltage == base.voltage  # LT comes first anyway
    assert math.isnan(none.eb_voltage)


def test_a_scene_can_ignore_loss_of_tension(tmp_path):
    """tension_loss = "ignored" in a scene's [failure] table: the rows equal the API's."""
    from delens.sweep import read_output, run_scene

    scene = {
        "scene": {"name": "wrinkle"},
        "grid": {"prestretch": [4.0], "volume": [0.16], "size": [2.76], "jlim": [math.inf]},
        "failure": {"tension_loss": "ignored"},
        "outputs": {"table": True},
    }
    table = read_output(run_scene(scene, tmp_path / "wrinkle.parquet", progress=False)["table"])
    expected = delens.failure_limit(delens.Design(4.0, 0.16, 2.76, jlim=math.inf), tension_loss="ignored")
    assert table["mode"].iloc[0] == expected.mode == "EB"
    assert table.voltage.iloc[0] == expected.voltage
