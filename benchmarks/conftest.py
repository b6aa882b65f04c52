"""Shared fixtures of the benchmarks and the closing summary: speed ratios against the scipy
baseline at matched error, measured in this run, with a verdict."""

from __future__ import annotations

import math
import os

import pytest

import delens
from delens.cli.converge import machine_line
from delens.studies import workprecision as wp

#: Matched relative error of the baseline comparisons.
TARGET = 1e-6
GOAL = 500.0
BASELINE_LADDER = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
FIXED_LADDER = (4, 6, 8, 12, 16, 24, 32, 48, 64)
BASE = delens.Design(prestretch=4.0, volume=0.16, size=2.76)

_RESULTS: dict[str, float] = {}


def record(name: str, seconds: float) -> None:
    _RESULTS[name] = seconds


def richardson_reference(design) -> dict:
    """Richardson extrapolation (order 5) of the fixed-step solver at N = 128/256."""
    coarse = delens.failure_limit(design, settings=delens.Settings(steps=128, actuator_steps=128, rtol=None))
    fine = delens.failure_limit(design, settings=delens.Settings(steps=256, actuator_steps=256, rtol=None))
    if coarse.status != "converged" or fine.status != "converged":
        pytest.fail(f"no reference for {wp.cell_label(design)}: {fine.status}")
    return {q: getattr(fine, q) + (getattr(fine, q) - getattr(coarse, q)) / 31.0 for q in wp.QUANTITIES}


def worst_error(result, reference) -> float:
    if result.status != "converged":
        return math.inf
    return max(abs(getattr(result, q) - reference[q]) / abs(reference[q]) for q in wp.QUANTITIES)


def matched_rtol(design, reference) -> float:
    """The loosest baseline rtol of the ladder whose worst error is <= TARGET on this cell."""
    from delens.reference import scipy_baseline as baseline

    for rtol in BASELINE_LADDER:
        if worst_error(baseline.failure_limit(design, rtol=rtol), reference) <= TARGET:
            return rtol
    pytest.fail(f"the baseline does not reach {TARGET:.0e} on {wp.cell_label(design)}")


def matched_settings(design, reference) -> delens.Settings:
    """The cheapest fixed-step settings of the ladder whose worst error is <= TARGET on this cell."""
    for n in FIXED_LADDER:
        settings = delens.Settings(steps=n, actuator_steps=n, rtol=None)
        if worst_error(delens.failure_limit(design, settings=settings), reference) <= TARGET:
            return settings
    pytest.fail(f"the fixed-step solver does not reach {TARGET:.0e} on {wp.cell_label(design)}")


@pytest.fixture(scope="session")
def table_matched_settings(table_cells):
    return [matched_settings(d, richardson_reference(d)) for d in table_cells]


@pytest.fixture(scope="session")
def base_cell():
    return BASE


@pytest.fixture(scope="session")
def table_cells():
    return wp.table_designs()


@pytest.fixture(scope="session")
def matched_rtols(table_cells):
    """Per table cell, the baseline rtol matched to TARGET (found once per session)."""
    return [matched_rtol(d, richardson_reference(d)) for d in table_cells]


@pytest.fixture(scope="session", autouse=True)
def compiled():
    delens.failure_limit(BASE)
    delens.rest_state(BASE)


def pytest_terminal_summary(terminalreporter):
    if not _RESULTS:
        return
    write = terminalreporter.write_line
    write("")
    write(machine_line())
    for name, seconds in sorted(_RESULTS.items()):
        write(f"  {name:34s} {1e3 * seconds:12.3f} ms (fastest round)")
    for label, fast, slow in (
        ("one cell, both matched", "failure_cell_matched", "baseline_cell"),
        ("15-cell table, both matched", "table_matched", "baseline_table"),
        ("one cell, fixed-step at its defaults", "failure_cell", "baseline_cell"),
        ("15-cell table, fixed-step at its defaults", "table", "baseline_table"),
    ):
        if fast in _RESULTS and slow in _RESULTS:
            ratio = _RESULTS[slow] / _RESULTS[fast]
            verdict = (
                (f"goal >= {GOAL:.0f}x " + ("MET" if ratio >= GOAL else "NOT MET"))
                if "matched" in label
                else "(defaults: more accurate than the target)"
            )
            write(
                f"speed ratio scipy/fixed-step, scipy at matched {TARGET:.0e} ({label}): {ratio:.0f}x {verdict} "
                f"(load {os.getloadavg()[0]:.2f})"
            )
