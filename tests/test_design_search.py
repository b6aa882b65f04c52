"""Design search (issue 15): the optimizer against brute force, determinism, resume, penalties."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import minimize

import delens.studies.design_search as ds
from delens.solver import Settings
from delens.studies.design_search import (
    evaluate_designs,
    load_design_scene,
    parse_design_scene,
    result_frame,
    run_design,
    score,
)

#: Coarse solver settings: these tests check the optimizer, not the solver's accuracy.
SOLVER = {"steps": 12, "actuator_steps": 16}


def scene(**design):
    base = {
        "objective": "rho0_over_rho_min",
        "seed": 7,
        "popsize": 5,
        "maxiter": 15,
        "tol": 1e-6,
        "slices": 0,
        "free": {"prestretch": [2.0, 4.0], "size": [2.0, 4.0]},
        "fixed": {"volume": 0.1},
    }
    base.update(design)
    return {"scene": {"name": "t"}, "design": base, "solver": dict(SOLVER)}


def test_optimizer_agrees_with_refined_brute_force_grid(tmp_path):
    problem = parse_design_scene(scene())
    settings = Settings(**SOLVER)
    lower, upper = problem.lower, problem.upper
    count = {"n": 0}

    def penalised(x):
        count["n"] += 1
        row = evaluate_designs(problem.point(x)[None, :], settings, "anywhere", 0.0, 1)[0]
        return score(problem, row)[2]

    # Brute force: a dense 9 x 9 grid, its best cell refined locally (bounded Nelder-Mead).
    axes = [np.linspace(lo, hi, 9) for lo, hi in zip(lower, upper)]
    spacing = (upper - lower) / 8
    grid = np.array([[b, s] for b in axes[0] for s in axes[1]])
    rows = evaluate_designs(np.array([problem.point(x) for x in grid]), settings, "anywhere", 0.0, 2)
    values = np.array([score(problem, r)[2] for r in rows])
    best_cell = grid[np.argmin(values)]
    refined = minimize(
        penalised,
        best_cell,
        method="Nelder-Mead",
        bounds=list(zip(lower, upper)),
        options={"xatol": 1e-9, "fatol": 1e-12, "maxfev": 150},
    )
    brute_evaluations = len(grid) + count["n"]

    run = run_design(problem, out_dir=tmp_path, workers=2, plot=False)
    optimum = run.optimum
    assert optimum.treatment == "feasible"
    assert run.store.computed + brute_evaluations < 700  # the test's cost, counted
    assert np.all(np.abs(optimum.x - refined.x) <= spacing), (optimum.x, refined.x, spacing)
    assert abs(optimum.penalised - refined.fun) <= 1e-6, (optimum.penalised, refined.fun)
    assert optimum.penalised <= values.min() + 1e-12  # never worse than the grid's best cell
    assert optimum.objective == pytest.approx(-optimum.penalised, rel=0, abs=0)


def test_deterministic_under_seed_and_workers(tmp_path):
    data = scene(maxiter=4, popsize=4, refine="none")
    one = run_design(parse_design_scene(data), out_dir=tmp_path / "one", workers=1, plot=False)
    two = run_design(parse_design_scene(data), out_dir=tmp_path / "two", workers=2, plot=False)
    assert np.array_equal(one.optimum.x, two.optimum.x)
    assert one.optimum.penalised == two.optimum.penalised
    pd.testing.assert_frame_equal(one.store.frame(), two.store.frame())
    other = run_design(
        parse_design_scene(scene(maxiter=4, popsize=4, refine="none", seed=8)), out_dir=tmp_path / "o", workers=2, plot=False
    )
    assert not np.array_equal(one.optimum.de_x, other.optimum.de_x)


def test_resume_reuses_stored_evaluations(tmp_path):
    short = run_design(parse_design_scene(scene(maxiter=3, refine="none")), out_dir=tmp_path / "r", workers=2, plot=False)
    first = len(short.store.rows)
    assert short.store.computed == first > 0
    resumed = run_design(
        parse_design_scene(scene(maxiter=6, refine="none")), out_dir=tmp_path / "r", workers=2, resume=True, plot=False
    )
    fresh = run_design(parse_design_scene(scene(maxiter=6, refine="none")), out_dir=tmp_path / "f", workers=2, plot=False)
    assert resumed.store.loaded == first
    assert resumed.store.computed == len(fresh.store.rows) - first  # only the new generations were computed
    assert np.array_equal(resumed.optimum.x, fresh.optimum.x)
    again = run_design(
        parse_design_scene(scene(maxiter=6, refine="none")), out_dir=tmp_path / "r", workers=2, resume=True, plot=False
    )
    assert again.store.computed == 0 and np.array_equal(again.optimum.x, fresh.optimum.x)
    assert [r["computed"] for r in again.runs] == [first, resumed.store.computed, 0]  # the cost of every run is kept
    stored = pd.read_parquet(tmp_path / "r" / "t_evaluations.parquet")
    assert len(stored) == len(fresh.store.rows)
    assert not stored.duplicated(subset=list(ds.PARAMETERS)).any()
    # other solver settings: the store is not reused
    with pytest.raises(ValueError, match="resume"):
        run_design(parse_design_scene({**scene(), "solver": {"steps": 14}}), out_dir=tmp_path / "r", resume=True, plot=False)


def test_killed_search_resumes_from_its_partial_store(tmp_path, monkeypatch):
    data = scene(maxiter=5, refine="none")
    calls = {"n": 0}
    real = ds.evaluate_designs

    def dying(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(ds, "evaluate_designs", dying)
    with pytest.raises(KeyboardInterrupt):
        run_design(parse_design_scene(data), out_dir=tmp_path / "k", workers=2, plot=False)
    monkeypatch.setattr(ds, "evaluate_designs", real)
    batches = sorted((tmp_path / "k" / "t_evaluations.partial").glob("batch-*.parquet"))
    assert len(batches) == 2
    kept = sum(len(pd.read_parquet(b)) for b in batches)
    resumed = run_design(parse_design_scene(data), out_dir=tmp_path / "k", workers=2, resume=True, plot=False)
    fresh = run_design(parse_design_scene(data), out_dir=tmp_path / "f", workers=2, plot=False)
    assert resumed.store.loaded == kept
    assert resumed.store.computed == len(fresh.store.rows) - kept
    assert np.array_equal(resumed.optimum.x, fresh.optimum.x)
    assert not (tmp_path / "k" / "t_evaluations.partial").exists()


def test_penalties_are_named_and_ordered():
    problem = parse_design_scene(scene(constraints={"max_voltage": 0.05}, fixed={"volume": 0.1, "jlim": 30.0}))
    settings = Settings(**SOLVER)
    points = np.array([problem.point([2.0, 3.0]), problem.point([4.0, 3.0])])
    points[1, 3] = 20.0  # J_lim below the Gent invariant of b/B = 4: the model rejects it
    rows = evaluate_designs(points, settings, "anywhere", 0.0, 1)
    constrained, failed = score(problem, rows[0]), score(problem, rows[1])
    assert constrained[3] == "constraint_penalty" and constrained[1] > 0
    assert constrained[2] == pytest.approx(problem.objective.ceiling + constrained[1])
    assert failed[3] == "failure_penalty" and math.isnan(failed[0])
    assert failed[2] > constrained[2] > problem.objective.ceiling
    unconstrained = parse_design_scene(scene(fixed={"volume": 0.1, "jlim": 30.0}))
    feasible = score(unconstrained, rows[0])
    assert feasible[3] == "feasible" and feasible[2] == -feasible[0] < unconstrained.objective.ceiling


def test_margin_reads_the_objective_below_the_failure_voltage():
    settings = Settings(**SOLVER)
    point = np.array([[4.0, 0.16, 3.0, 120.0, 7.042253521126761]])
    full = evaluate_designs(point, settings, "anywhere", 0.0, 1)[0]
    held = evaluate_designs(point, settings, "anywhere", 0.2, 1)[0]
    r = ds._R
    assert held[r["operating_voltage"]] == pytest.approx(0.8 * full[r["voltage"]], rel=1e-15)
    assert full[r["rho_op_over_rho0"]] < held[r["rho_op_over_rho0"]] < 1.0


@pytest.mark.parametrize(
    "change, message",
    [
        ({"free": {"prestretch": [4.0, 2.0]}}, "low < high"),
        ({"free": {"prestretch": [0.5, 2.0]}}, r"prestretch must be in \(1"),
        ({"free": {"prestretch": [2.0, 200.0]}}, r"prestretch must be in \(1, 100\]"),
        ({"free": {"size": [2.0, 2000.0]}}, r"size must be in \(1, 1000\]"),
        ({"free": {"jlim": [100.0, math.inf]}}, r"jlim must be in \(0, inf\)"),
        ({"objective": "wavefront"}, "objective"),
        ({"constraints": {"max_voltage_kv": 5.0}}, "needs \\[design.units\\]"),
        ({"constraints": {"margin": 1.0}}, "margin"),
        ({"popsize": 0}, "popsize"),
        ({"free": {"prestretch": [2.0, 4.0]}, "fixed": {}}, "volume is neither free"),
        ({"colour": 1}, "unknown key 'colour'"),
    ],
)
def test_scene_errors_name_the_problem(change, message):
    with pytest.raises(ValueError, match=message):
        parse_design_scene(scene(**change))


def test_voltage_budget_in_kilovolts():
    problem = parse_design_scene(
        scene(constraints={"max_voltage_kv": 5.68}, units={"thickness_mm": 1.0, "sqrt_mu_over_eps": 2.84e7})
    )
    assert problem.max_voltage == pytest.approx(0.2, rel=1e-12)
    assert problem.kilovolts(0.2) == pytest.approx(5.68, rel=1e-12)


def test_shipped_paper_scene_asks_the_papers_question(tmp_path):
    problem = load_design_scene("design_paper")
    assert problem.free == {"prestretch": (2.0, 6.0), "volume": (0.05, 0.3), "size": (1.5, 6.0)}
    assert problem.objective.name == "rho0_over_rho_min" and problem.objective.sense == "maximise"
    assert problem.compare["paper"] == {"prestretch": 4.0, "volume": 0.16, "size": 3.0}
    assert math.isinf(problem.max_voltage)


def test_result_frame_reports_active_bounds_and_metadata(tmp_path):
    import json

    import pyarrow.parquet as pq

    data = scene(maxiter=3, refine="none", compare={"mid": {"prestretch": 3.0, "size": 3.0}}, slices=3)
    run = run_design(parse_design_scene(data), out_dir=tmp_path, workers=2, plot=True)
    frame = result_frame(run)
    assert list(frame["role"]) == ["optimum", "compare"]
    assert frame.loc[1, "gap_to_optimum"] >= 0
    meta = json.loads(pq.read_schema(run.paths["result"]).metadata[b"delens"])
    for key in (
        "scene_text",
        "seed",
        "settings",
        "code_fingerprint",
        "machine",
        "designs_evaluated",
        "wall_time_s",
        "load_average",
        "treatment_counts",
    ):
        assert key in meta
    assert meta["designs_evaluated"] == len(pd.read_parquet(run.paths["evaluations"]))
    assert run.paths["plot"].stat().st_size > 10_000
    assert ds.active_bounds(run.problem, np.array([2.0, 3.0])) == ["prestretch=lower"]


def test_cli_design_and_resume(tmp_path, capsys):
    from delens.cli import main
    from delens.sweep.scene import to_toml

    data = scene(maxiter=2, refine="none")
    path = tmp_path / "t.toml"
    path.write_text(
        to_toml(
            {
                "scene": data["scene"],
                "design": {k: v for k, v in data["design"].items() if not isinstance(v, dict)},
                "solver": SOLVER,
            }
        )
        + "[design.free]\nprestretch = [2.0, 4.0]\nsize = [2.0, 4.0]\n[design.fixed]\nvolume = 0.1\n"
    )
    assert main(["design", str(path), "--out-dir", str(tmp_path), "--no-plot", "--workers", "2"]) == 0
    first = capsys.readouterr().out
    assert "optimum:" in first and "loaded from the store 0" in first
    assert main(["design", str(path), "--out-dir", str(tmp_path), "--no-plot", "--resume"]) == 0
    assert "computed by this run 0" in capsys.readouterr().out
    path.write_text(path.read_text().replace("popsize = 5", "popsize = 0"))
    assert main(["design", str(path), "--out-dir", str(tmp_path)]) == 2
    assert "popsize" in capsys.readouterr().err


def test_power_range_objective_reads_the_optics_of_rest_and_failure():
    import delens
    from delens.design import Design

    optics = {"lens_radius_mm": 3.8, "refractive_index": 1.4, "aperture": 0.9}
    problem = parse_design_scene(scene(objective="power_range_diopters", optics=optics))
    settings = Settings(**SOLVER)
    point = problem.point([4.0, 3.0])
    row = evaluate_designs(point[None, :], settings, "anywhere", 0.0, 1, problem.optics)[0]
    design = Design(*point)
    rest = delens.optical_performance(delens.rest_state(design, settings=settings), settings=settings, **optics)
    failure = delens.optical_performance(delens.failure_limit(design, settings=settings), settings=settings, **optics)
    value, violation, penalised, treatment = score(problem, row)
    assert treatment == "feasible" and violation == 0.0
    assert value == pytest.approx(failure.power_diopters - rest.power_diopters, rel=1e-12) and value > 0
    assert penalised == -value < problem.objective.ceiling
    demanding = parse_design_scene(scene(objective="power_range_diopters", optics=optics, constraints={"min_f_number": 100.0}))
    assert score(demanding, row)[3] == "constraint_penalty"  # f-number at failure far below 100
    with pytest.raises(ValueError, match=r"needs \[design.optics\]"):
        parse_design_scene(scene(objective="power_range_diopters"))
    with pytest.raises(ValueError, match="min_f_number"):
        parse_design_scene(scene(constraints={"min_f_number": 2.0}))


#: At 12/16 steps with no refinement (max_refinement 1) these designs' error estimates straddle
#: 4e-7 (measured 1.9e-7 to 9.9e-7): some meet the target, the others end "inaccurate".
STRADDLING = Settings(steps=12, actuator_steps=16, rtol=4e-7, max_refinement=1)


def test_a_failure_limit_that_missed_the_accuracy_target_is_not_found_in_the_design_search():
    from delens import Design, equilibrium, failure_limit
    from delens._core.codes import Status

    problem = parse_design_scene(scene(free={"prestretch": [2.0, 4.0], "size": [2.0, 4.0]}))
    points = np.array([problem.point([p, s]) for p in (2.0, 3.0, 4.0) for s in (2.0, 4.0)])
    r = ds._R
    for margin in (0.0, 0.2):
        rows = evaluate_designs(points, STRADDLING, "anywhere", margin, 2)
        statuses = [Status.text_of(c) for c in rows[:, r["status_code"]]]
        limits = [failure_limit(Design(*p), settings=STRADDLING) for p in points]
        assert statuses == [limit.status for limit in limits]  # the one path: as delens.failure_limit
        assert {"converged", "inaccurate"} <= set(statuses)
        for row, limit, point in zip(rows, limits, points):
            treatment = score(problem, row)[3]
            assert row[r["voltage"]] == limit.voltage and row[r["rho_min_over_rho0"]] == limit.rho_min_over_rho0
            if limit.status == "inaccurate":
                assert treatment == "failure_penalty"
                assert math.isnan(row[r["operating_voltage"]]) and math.isnan(row[r["rho_op_over_rho0"]])
            else:
                assert treatment == "feasible"
                if margin:  # the operating state refined to the target, as delens.equilibrium
                    state = equilibrium(Design(*point), (1 - margin) * limit.voltage, settings=STRADDLING)
                    assert row[r["operating_status_code"]] == ds.STATUS_CODES[state.status]
                    if state.status == "converged":
                        assert row[r["rho_op_over_rho0"]] == state.rho_over_a / limit.rho0_over_a


def test_a_design_search_in_a_material_solves_that_material(tmp_path):
    """[material] in a design scene (issue 21): the search's optimum is the Arruda-Boyce
    material's failure limit there (not the Gent one), and J_lim is the material's."""
    import delens
    from delens import materials

    data = {**scene(maxiter=4, refine="none"), "material": {"name": "vhb4910_arruda_boyce"}}
    problem = parse_design_scene(data)
    assert problem.fixed["jlim"] == math.inf and problem.material == materials.VHB4910_ARRUDA_BOYCE
    assert problem.fixed["breakdown_field"] == materials.VHB4910_ARRUDA_BOYCE.dimensionless_breakdown_field
    run = run_design(problem, out_dir=tmp_path, workers=2, plot=False)
    point = dict(zip(("prestretch", "volume", "size", "jlim", "breakdown_field"), problem.point(run.optimum.x)))
    design = delens.Design(**point, material=materials.VHB4910_ARRUDA_BOYCE)
    limit = delens.failure_limit(design, settings=Settings(**SOLVER))
    assert limit.status == "converged"
    assert run.optimum.objective == pytest.approx(limit.rho0_over_a / limit.rho_min_over_a, rel=1e-9)
    gent = delens.failure_limit(delens.Design(**{**point, "jlim": 120.0}), settings=Settings(**SOLVER))
    assert gent.voltage != limit.voltage
    with pytest.raises(ValueError, match="jlim.*is the material's"):
        parse_design_scene({**data, "design": {**data["design"], "fixed": {"volume": 0.1, "jlim": 60.0}}})
    other = parse_design_scene({k: v for k, v in data.items() if k != "material"})
    assert other.store_key() != problem.store_key()  # a store of one material is never reused for another
