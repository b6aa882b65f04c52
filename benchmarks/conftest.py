"""Shared fixtures of the benchmarks and the closing summary: speed ratios against the scipy
baseline at matched error, measured in this run, with a verdict."""

from __future__ import annotations

import os

import pytest

import delens
from delens.studies import workprecision as wp
from delens.studies.bench import BASELINE_LADDER, FIXED_LADDER, GOAL
from delens.studies.tables import table_designs
from delens.sweep.provenance import machine_line

#: Matched relative error of the baseline comparisons.
TARGET = 1e-6
BASE = delens.Design(prestretch=4.0, volume=0.16, size=2.76)

_RESULTS: dict[str, float] = {}


def record(name: str, seconds: float) -> None:
    _RESULTS[name] = seconds


def richardson_reference(design) -> dict:
    """Richardson extrapolation (order 5) of the fixed-step solver at N = 128/256."""
    try:
        return wp.richardson_reference(design)
    except wp.NoReference as missing:
        pytest.fail(str(missing))


worst_error = wp.worst_error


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
    return table_designs()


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
