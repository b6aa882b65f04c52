"""Core benchmarks (pytest-benchmark), run on demand with ``pytest benchmarks``.

The fixed-step solver at its default settings: a rest state, one failure-limited cell, the
15-cell table, a 1000-design grid (the failure kernel in a loop); both solvers on the same
cell and table at matched error (per cell, the cheapest step count / loosest rtol whose worst
relative error over rho0/a, phi_fail, rho_min/a is <= 1e-6 against the Richardson reference). The summary at
the end prints the speed ratios and a verdict (no asserts on times).
"""

from __future__ import annotations

import delens
from conftest import TARGET, matched_rtol, matched_settings, record, richardson_reference, worst_error
from delens.solver import DEFAULT_SETTINGS, design_parameters
from delens.studies.bench import grid_designs, run_grid


def _best(benchmark) -> float:
    """The fastest round: the least disturbed by other processes on a shared machine."""
    return float(benchmark.stats.stats.min)


def bench_rest_state(benchmark, base_cell):
    state = benchmark(delens.rest_state, base_cell)
    assert state.status == "converged"
    record("rest_state", _best(benchmark))


def bench_failure_cell(benchmark, base_cell):
    result = benchmark(delens.failure_limit, base_cell)
    assert worst_error(result, richardson_reference(base_cell)) <= TARGET
    record("failure_cell", _best(benchmark))


def bench_failure_cell_matched(benchmark, base_cell):
    reference = richardson_reference(base_cell)
    settings = matched_settings(base_cell, reference)
    result = benchmark(delens.failure_limit, base_cell, settings=settings)
    assert worst_error(result, reference) <= TARGET
    benchmark.extra_info["steps"] = settings.steps
    record("failure_cell_matched", _best(benchmark))


def bench_table_matched(benchmark, table_cells, table_matched_settings):
    results = benchmark(lambda: [delens.failure_limit(d, settings=s) for d, s in zip(table_cells, table_matched_settings)])
    assert all(r.status == "converged" for r in results)
    benchmark.extra_info["steps"] = [s.steps for s in table_matched_settings]
    record("table_matched", _best(benchmark))


def bench_table(benchmark, table_cells):
    results = benchmark(lambda: [delens.failure_limit(d) for d in table_cells])
    assert all(r.status == "converged" for r in results)
    record("table", _best(benchmark))


def bench_grid_1000(benchmark):
    vectors = [design_parameters(d) for d in grid_designs(1000)]
    converged = benchmark.pedantic(run_grid, args=(vectors, DEFAULT_SETTINGS), rounds=3, iterations=1)
    assert converged > 0
    record("grid_1000", _best(benchmark))


def bench_baseline_cell(benchmark, base_cell):
    from delens.reference import scipy_baseline as baseline

    rtol = matched_rtol(base_cell, richardson_reference(base_cell))
    result = benchmark.pedantic(baseline.failure_limit, args=(base_cell,), kwargs=dict(rtol=rtol), rounds=3, iterations=1)
    assert result.status == "converged"
    benchmark.extra_info["rtol"] = rtol
    record("baseline_cell", _best(benchmark))


def bench_baseline_table(benchmark, table_cells, matched_rtols):
    from delens.reference import scipy_baseline as baseline

    results = benchmark.pedantic(
        lambda: [baseline.failure_limit(d, rtol=r) for d, r in zip(table_cells, matched_rtols)], rounds=1, iterations=1
    )
    assert all(r.status == "converged" for r in results)
    benchmark.extra_info["rtols"] = [float(r) for r in matched_rtols]
    record("baseline_table", _best(benchmark))
