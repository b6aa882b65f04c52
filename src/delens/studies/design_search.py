"""Design search: the best lens within the failure limits (``delens design SCENE``).

A design scene names an objective, the bounds of the free design parameters, the fixed ones
and the constraints; :func:`run_design` finds the optimum with
``scipy.optimize.differential_evolution`` (deterministic under the scene's seed, the
population evaluated in parallel threads over the GIL-free kernels) followed by a bounded
Nelder-Mead refinement, and optionally a trade-off front by the epsilon-constraint method.
Every evaluated design is kept in a Parquet store keyed by its exact parameters, so a rerun
with ``resume=True`` reuses them (a search is a sweep).

Scene format (TOML; every section but ``[scene]``, ``[design]`` and ``[design.free]`` optional)::

    [scene]
    name = "design_paper"            # outputs <out_dir>/<name>.parquet, _evaluations.parquet, .png
    description = "..."
    [design]
    objective = "rho0_over_rho_min"  # a key of OBJECTIVES
    seed = 1                         # differential evolution's seed (the run is deterministic)
    popsize = 12                     # population = popsize * (number of free parameters)
    maxiter = 100                    # generations at most
    tol = 1e-7                       # DE stops when std(population) <= tol * |mean|
    refine = "nelder-mead"           # final bounded local refinement, or "none"
    slices = 25                      # points of the 1-D slices through the optimum (0: none)
    [design.free]                    # bounds [low, high] of each free parameter
    prestretch = [2, 6]              #   (names as delens.Design: prestretch, volume, size,
    volume = [0.05, 0.3]             #    jlim, breakdown_field)
    [design.fixed]                   # the others (jlim, breakdown_field default to the paper's)
    size = 3.0
    [design.constraints]
    margin = 0.1                     # operate up to (1 - margin) phi_fail (default 0); the
                                     #   objective is then read at that voltage
    max_voltage = 0.3                # budget: operating voltage phi_op <= this (phi units)
    max_voltage_kv = 7.0             #   or in kV (needs [design.units])
    min_f_number = 2.0               # f-number at phi_op >= this (needs [design.optics])
    [design.optics]                  # for objective "power_range_diopters" (delens.optical_performance)
    lens_radius_mm = 3.8             # a, the prestretched lens radius in mm
    refractive_index = 1.40          # of the liquid (required: the paper gives none)
    aperture = 0.9                   # clear aperture over the lens radius (default 0.9)
    [material]                       # the membrane (optional, as in a sweep scene: name = "...",
    name = "vhb4910_arruda_boyce"    #   or model + constants); jlim is then the material's and
                                     #   breakdown_field defaults to its own
    [design.units]                   # to convert phi to volts: Phi = phi H sqrt(mu/eps)
    thickness_mm = 1.0               # H, undeformed thickness of the membrane (paper: H = 1 mm)
    sqrt_mu_over_eps = 2.84e7        # V/m (paper's fit)
    [design.front]                   # trade-off front by the epsilon-constraint method:
    budgets = [0.2, 0.25, 0.3]       #   one search per budget on the operating voltage
    [design.compare]                 # designs to evaluate beside the optimum (free params)
    paper = { prestretch = 4, volume = 0.16, size = 3 }
    [solver]                         # delens.Settings fields
    [failure]
    tension_loss = "anywhere"        # or "outer_edge"

Penalties (named in every evaluation's ``treatment``): a design is ``feasible``, or
``constraint_penalty`` (it violates a constraint; penalised value = the objective's ceiling +
the relative violation, so every feasible design ranks above it and less violation ranks
higher), or ``failure_penalty`` (its failure limit was not found to the accuracy target: any
status but converged, including inaccurate (solved, but ``Settings.rtol`` not met by
``max_refinement``), bad_input and electromechanical_instability; penalised value = ceiling +
FAILURE_PENALTY). Every evaluation goes through :func:`delens.failure_columns.failure_columns`,
the path of ``delens.failure_limit`` and the sweeps, and with a margin the state at the
operating voltage is refined to the same target (:func:`delens.equilibrium`). The ceiling is the objective's worst possible value in minimised form (for
rho0/rho_min: 1, the lens does not tune at all).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import delens
from delens._core.codes import Mode, Status
from delens.studies.design_evaluate import (  # noqa: F401 (the names of the design-search API)
    _R,
    DEFAULT_FIXED,
    EVALUATION_SLICE,
    FAILURE_PENALTY,
    FRONT_OBJECTIVES,
    MAX_VIOLATION,
    OBJECTIVES,
    OPTICS_COLUMNS,
    PARAMETERS,
    RESULT_COLUMNS,
    STATUS_CODES,
    TREATMENTS,
    Objective,
    evaluate_designs,
    register_objective,
    score,
)
from delens.studies.design_plot import plot_design
from delens.studies.design_scene import DesignProblem, load_design_scene, parse_design_scene  # noqa: F401
from delens.studies.design_store import EvaluationStore, evaluations_frame
from delens.sweep.provenance import code_fingerprint, machine

# ---------------------------------------------------------------------------------------------
# The search.


@dataclass
class Search:
    """One optimisation (the optimum, or one point of a front)."""

    label: str
    max_voltage: float
    x: np.ndarray
    objective: float
    penalised: float
    treatment: str
    row: np.ndarray
    de_x: np.ndarray
    de_penalised: float
    de_message: str
    generations: int
    evaluations: int  # objective calls by this search (stored or computed)
    computed: int  # designs this search computed
    history: list[tuple[int, float]] = field(default_factory=list)  # (evaluation calls, best penalised)


@dataclass
class DesignRun:
    problem: DesignProblem
    optimum: Search
    front: list[Search]
    store: EvaluationStore
    compare: dict[str, np.ndarray]
    wall_time: float
    load_average: tuple[float, float, float]
    workers: int
    slices: dict = field(default_factory=dict)  # (centre, parameter) -> (values, objective values, feasible)
    runs: list = field(default_factory=list)  # cost of each run that built the store (resumed ones first)
    paths: dict[str, Path] = field(default_factory=dict)


def _search(problem: DesignProblem, store: EvaluationStore, evaluate, label: str, max_voltage: float) -> Search:
    from scipy.optimize import differential_evolution, minimize

    lower, upper = problem.lower, problem.upper
    span = upper - lower
    calls = {"n": 0, "computed0": store.computed}
    history: list[tuple[int, float]] = []

    def penalised(points: np.ndarray, phase: str) -> np.ndarray:
        rows = store.lookup(np.array([problem.point(x) for x in points]), phase, evaluate)
        calls["n"] += len(points)
        return np.array([score(problem, r, max_voltage)[2] for r in rows])

    def batch(x: np.ndarray) -> np.ndarray:  # DE's vectorized call: x has shape (S, N)
        values = penalised(x.T, f"{label}:de")
        best = min(values.min(), history[-1][1]) if history else values.min()
        history.append((calls["n"], float(best)))
        return values

    result = differential_evolution(
        batch,
        list(zip(lower, upper)),
        strategy="best1bin",
        maxiter=problem.maxiter,
        popsize=problem.popsize,
        tol=problem.tol,
        rng=np.random.default_rng(problem.seed),
        polish=False,
        init="latinhypercube",
        updating="deferred",
        vectorized=True,
    )
    de_x, de_value = np.asarray(result.x, dtype=float), float(result.fun)
    x = de_x
    if problem.refine == "nelder-mead":
        unit = (de_x - lower) / span
        d = len(unit)
        simplex = np.vstack([unit] + [np.clip(unit + 0.02 * np.eye(d)[i] * (1 if unit[i] < 0.5 else -1), 0, 1) for i in range(d)])

        def local(u):
            value = float(penalised((lower + np.clip(u, 0, 1) * span)[None, :], f"{label}:refine")[0])
            history.append((calls["n"], min(value, history[-1][1])))
            return value

        refined = minimize(
            local,
            unit,
            method="Nelder-Mead",
            bounds=[(0.0, 1.0)] * d,
            options={"initial_simplex": simplex, "xatol": 1e-9, "fatol": 1e-12, "maxfev": 400 * d},
        )
        if refined.fun <= de_value:
            x = lower + np.clip(refined.x, 0, 1) * span
    row = store.lookup(problem.point(x)[None, :], f"{label}:refine", evaluate)[0]
    objective, _violation, pen, treatment = score(problem, row, max_voltage)
    return Search(
        label=label,
        max_voltage=max_voltage,
        x=x,
        objective=objective,
        penalised=pen,
        treatment=treatment,
        row=row,
        de_x=de_x,
        de_penalised=de_value,
        de_message=str(result.message),
        generations=int(result.nit),
        evaluations=calls["n"],
        computed=store.computed - calls["computed0"],
        history=history,
    )


def active_bounds(problem: DesignProblem, x: np.ndarray, tolerance: float = 1e-6) -> list[str]:
    """Free parameters at (within ``tolerance`` of the range of) a bound: "size=upper", ..."""
    active = []
    for name, value, low, high in zip(problem.names, x, problem.lower, problem.upper):
        if value - low <= tolerance * (high - low):
            active.append(f"{name}=lower")
        elif high - value <= tolerance * (high - low):
            active.append(f"{name}=upper")
    return active


def run_design(
    problem, out_dir="delens-results", resume: bool = False, workers: int | None = None, plot: bool = True, progress=False
) -> DesignRun:
    """Run a design scene: the optimum, the front (if asked), slices, compare points; write the
    outputs ``<out_dir>/<name>.parquet`` (optimum, front, compare rows with the run's metadata),
    ``<name>_evaluations.parquet`` (every evaluation) and ``<name>.png``. ``progress`` (True,
    False or "auto"): a bar of the designs computed, after 2 s of work."""
    from delens.progress import bar

    began = time.perf_counter()
    if not isinstance(problem, DesignProblem):
        problem = load_design_scene(problem)
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if not (1 <= workers <= 256):
        raise ValueError(f"workers must be in [1, 256], got {workers}")
    out_dir = Path(out_dir)
    history = []  # the cost of the earlier runs this one resumes (from their result file)
    previous = out_dir / f"{problem.name}.parquet"
    if resume and previous.is_file():
        try:
            history = json.loads(pq.read_schema(previous).metadata[b"delens"]).get("runs", [])
        except (KeyError, ValueError, OSError, pa.ArrowInvalid):
            history = []
    store = EvaluationStore(out_dir / f"{problem.name}_evaluations.parquet", problem.store_key(), resume)
    counter = bar(None, problem.name, progress)
    evaluate = lambda points: evaluate_designs(  # noqa: E731
        points, problem.settings, problem.tension_loss, problem.margin, workers, problem.optics, counter.update, problem.material
    )

    optimum = _search(problem, store, evaluate, "optimum", problem.max_voltage)
    front = [_search(problem, store, evaluate, f"front:{b:g}", min(b, problem.max_voltage)) for b in problem.front_budgets]
    compare = {
        label: store.lookup(problem.point([v[k] for k in problem.names])[None, :], f"compare:{label}", evaluate)[0]
        for label, v in problem.compare.items()
    }
    slices: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
    if problem.slices:  # 1-D slices along each free parameter through the optimum and each compare point
        centres = {
            "optimum": optimum.x,
            **{label: np.array([v[k] for k in problem.names]) for label, v in problem.compare.items()},
        }
        for centre, x in centres.items():
            for i, name in enumerate(problem.names):
                points = np.repeat(x[None, :], problem.slices, axis=0)
                points[:, i] = np.linspace(problem.lower[i], problem.upper[i], problem.slices)
                tag = f"slice:{name}" if centre == "optimum" else f"slice:{centre}:{name}"
                rows = store.lookup(np.array([problem.point(p) for p in points]), tag, evaluate)
                scores = [score(problem, r) for r in rows]
                feasible = np.array([t == "feasible" for *_, t in scores])
                slices[(centre, name)] = (points[:, i].copy(), np.array([v for v, *_ in scores]), feasible)
    counter.close()
    run = DesignRun(problem, optimum, front, store, compare, 0.0, (0.0, 0.0, 0.0), workers, slices=slices)
    run.wall_time = time.perf_counter() - began
    run.load_average = os.getloadavg()
    run.runs = [
        *history,
        {
            "computed": store.computed,
            "loaded": store.loaded,
            "wall_time_s": run.wall_time,
            "load_average": list(run.load_average),
            "workers": workers,
        },
    ]
    run.paths = write_outputs(run, out_dir, plot=plot)
    return run


# ---------------------------------------------------------------------------------------------
# Outputs.


def _row_record(problem: DesignProblem, role: str, label: str, x, row: np.ndarray, max_voltage: float) -> dict:
    objective, violation, pen, treatment = score(problem, row, max_voltage)
    point = problem.point(x)
    record = {"role": role, "label": label}
    record.update({p: float(v) for p, v in zip(PARAMETERS, point)})
    record.update(
        objective=problem.objective.name,
        objective_value=objective,
        penalised=pen,
        treatment=treatment,
        violation=violation,
        max_voltage=max_voltage,
        status=Status.text_of(row[_R["status_code"]]),
        mode=Mode.text_of(row[_R["mode_code"]]) if math.isfinite(row[_R["mode_code"]]) else "none",
        failure_voltage=row[_R["voltage"]],
        operating_voltage=row[_R["operating_voltage"]],
        operating_voltage_kv=problem.kilovolts(row[_R["operating_voltage"]]),
        rho0_over_a=row[_R["rho0_over_a"]],
        rho_min_over_a=row[_R["rho_min_over_a"]],
        rho_min_over_rho0=row[_R["rho_min_over_rho0"]],
        rho_op_over_rho0=row[_R["rho_op_over_rho0"]],
        lt_voltage=row[_R["lt_voltage"]],
        eb_voltage=row[_R["eb_voltage"]],
        active_bounds=",".join(active_bounds(problem, np.asarray(x, dtype=float))) if role != "compare" else "",
    )
    return record


def result_frame(run: DesignRun):
    """The optimum, the front and the compare points as a DataFrame (one row each)."""
    import pandas as pd

    problem = run.problem
    records = [_row_record(problem, "optimum", "optimum", run.optimum.x, run.optimum.row, run.optimum.max_voltage)]
    records += [_row_record(problem, "front", s.label, s.x, s.row, s.max_voltage) for s in run.front]
    for label, row in run.compare.items():
        x = [problem.compare[label][k] for k in problem.names]
        records.append(_row_record(problem, "compare", label, x, row, problem.max_voltage))
    frame = pd.DataFrame.from_records(records)
    best = run.optimum.objective
    frame["gap_to_optimum"] = (
        frame["objective_value"] - best if problem.objective.sense == "minimise" else best - frame["objective_value"]
    )
    return frame


def run_metadata(run: DesignRun) -> dict:
    problem = run.problem
    searches = [run.optimum, *run.front]
    frame = evaluations_frame(run)
    return {
        "delens_version": delens.__version__,
        "scene_name": problem.name,
        "scene_text": problem.text,
        "problem": problem.spec(),
        "seed": problem.seed,
        "settings": asdict(problem.settings),
        "code_fingerprint": code_fingerprint(),
        "machine": machine(),
        "optimizer": "scipy.optimize.differential_evolution (best1bin, latinhypercube init, updating=deferred, vectorized over threads, polish=False) + bounded Nelder-Mead refinement",
        "front_method": "epsilon-constraint: one search per operating-voltage budget" if problem.front_budgets else None,
        "penalties": {
            "ceiling": problem.objective.ceiling,
            "constraint_penalty": "ceiling + min(relative violation, 100)",
            "failure_penalty": f"ceiling + {FAILURE_PENALTY:g} (failure limit not found to the accuracy target: any status but converged, inaccurate included)",
        },
        "searches": [
            {
                "label": s.label,
                "max_voltage": s.max_voltage,
                "generations": s.generations,
                "de_message": s.de_message,
                "objective_calls": s.evaluations,
                "computed": s.computed,
                "de_x": s.de_x.tolist(),
                "de_penalised": s.de_penalised,
                "refined_penalised": s.penalised,
            }
            for s in searches
        ],
        "designs_evaluated": len(run.store.rows),
        "designs_computed_this_run": run.store.computed,
        "designs_loaded_from_store": run.store.loaded,
        "status_counts": frame["status"].value_counts().to_dict(),
        "treatment_counts": frame["treatment"].value_counts().to_dict(),
        "wall_time_s": run.wall_time,
        "load_average": list(run.load_average),
        "workers": run.workers,
        "runs": run.runs,
    }


def write_outputs(run: DesignRun, out_dir: Path, plot: bool = True) -> dict[str, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = run_metadata(run)
    paths = {"result": out_dir / f"{run.problem.name}.parquet", "evaluations": run.store.path}
    table = pa.Table.from_pandas(result_frame(run), preserve_index=False)
    table = table.replace_schema_metadata({b"delens": json.dumps(meta, default=str).encode()})
    temporary = paths["result"].with_name(f".{paths['result'].name}.{os.getpid()}.tmp")
    pq.write_table(table, temporary)
    os.replace(temporary, paths["result"])
    run.store.finish(meta)
    if plot:
        paths["plot"] = out_dir / f"{run.problem.name}.png"
        plot_design(run).savefig(paths["plot"])
    return paths
