"""The kernels' typed I/O, bounded work and extreme inputs (delens._core.records, failure,
continuation, batch): field names and integer fields, the prange batch against the serial
one, the one classifier of a solved state, the work budget, no exception from compiled code."""

from __future__ import annotations

import math

import numpy as np
import pytest

import delens
from delens._core.batch import curve_batch, failure_batch, failure_batch_parallel, no_starts
from delens._core.codes import STATUS_TEXTS, Mode, Status
from delens._core.continuation import MAX_CONTINUATION_STEPS
from delens._core.newton import NEWTON_BUDGET
from delens._core.records import DESIGN_DTYPE, EQUILIBRIUM_DTYPE, FAILURE_DTYPE, SCAN_FIELDS, nan_records
from delens.solver import classify_states, design_parameters, failure_from_record, failure_record

BASE = delens.Design(prestretch=4.0, volume=0.16, size=2.76)
#: The near-hang of issue 12: equilibrium at phi 0.3719 took 939 542 Newton iterations (66 s).
NEAR_HANG = delens.Design(prestretch=3.0, volume=2.5, size=3.0, jlim=120)
INTEGER_FIELDS = {"status", "mode", "newton_iterations", "lens_shots", "actuator_shots", "continuation_steps"}


def test_status_and_counters_are_integer_fields():
    for dtype in (FAILURE_DTYPE, EQUILIBRIUM_DTYPE):
        for name in dtype.names:
            kind = dtype[name].kind
            assert kind == ("i" if name in INTEGER_FIELDS | {"rest_status", "end_status", "search"} else "f"), (dtype, name)
    assert set(SCAN_FIELDS) <= set(EQUILIBRIUM_DTYPE.names)
    assert "work_limit" in STATUS_TEXTS


def test_failure_record_by_field_name():
    record = failure_record(BASE)
    assert record.dtype == FAILURE_DTYPE
    assert record["status"] == Status.CONVERGED and record["rest_status"] == Status.CONVERGED
    assert record["newton_iterations"] > 0 and record["lens_shots"] > record["newton_iterations"]
    result = failure_from_record(BASE, "anywhere", record)
    assert result.voltage == record["voltage"] and result.newton_iterations == record["newton_iterations"]
    assert result.rho0_over_a == record["rest_rho"] / BASE.prestretch


def _designs(designs):
    records = nan_records(len(designs), DESIGN_DTYPE)
    for i, design in enumerate(designs):
        records[i] = design_parameters(design)
    return records


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return all(np.array_equal(a[name], b[name], equal_nan=a.dtype[name].kind == "f") for name in a.dtype.names)


def test_parallel_batch_is_bit_identical_to_serial_and_to_single_calls():
    designs = [BASE, delens.Design(5.0, 0.07, 2.76), delens.Design(3.0, 0.22, 4.0, jlim=math.inf), BASE]
    records = _designs(designs)
    valid = np.array([True, True, True, False])
    settings = delens.Settings().kernel_settings()
    serial = np.empty(len(designs), FAILURE_DTYPE)
    parallel = np.empty(len(designs), FAILURE_DTYPE)
    failure_batch(records, valid, np.arange(len(designs)), no_starts(len(designs)), 0, False, settings, serial)
    failure_batch_parallel(records, valid, np.arange(len(designs)), no_starts(len(designs)), 0, False, settings, parallel)
    assert _same(serial, parallel)
    for i in range(3):
        assert _same(serial[i : i + 1], failure_record(designs[i])[None])
    bad = serial[3]
    assert bad["status"] == Status.BAD_INPUT and bad["mode"] == Mode.NONE
    assert bad["newton_iterations"] == 0 and bad["end_status"] == Status.NOT_STARTED and math.isnan(bad["voltage"])
    assert failure_from_record(BASE, "anywhere", bad).continuation_end == "not_started"


def test_curve_batch_marks_rows_without_voltages_bad_input():
    records = _designs([BASE, BASE])
    voltages = np.array([[0.0, 0.1], [0.0, math.nan]])
    out = np.empty(voltages.shape, EQUILIBRIUM_DTYPE)
    unknowns = np.empty(voltages.shape + (3,))
    curve_batch(records, np.array([True, True]), voltages, delens.Settings().kernel_settings(), out, unknowns)
    assert list(out["status"][0]) == [Status.CONVERGED] * 2
    assert list(out["status"][1]) == [Status.BAD_INPUT] * 2 and np.all(out["newton_iterations"][1] == 0)
    assert np.all(np.isnan(unknowns[1]))
    curve = delens.characteristic_curve(BASE, [0.0, 0.1])
    assert [s.rho_over_a for s in curve] == list(out["rho"][0] / BASE.prestretch)


def test_one_classifier_honours_the_tension_reading():
    """Between the LT voltage read anywhere and the one read at the frame a state is solved,
    with a negative minimum hoop stress and a positive one at the frame: it is loss_of_tension
    in the "anywhere" reading only (the API used to ignore the reading)."""
    anywhere = delens.failure_limit(BASE).voltage
    outer = delens.failure_limit(BASE, tension_loss="outer_edge").voltage
    assert anywhere < outer
    voltage = 0.5 * (anywhere + outer)
    state = delens.equilibrium(BASE, voltage)
    assert state.status == "loss_of_tension" and state.min_hoop_stress < 0.0 < state.frame_hoop_stress
    at_frame = delens.equilibrium(BASE, voltage, tension_loss="outer_edge")
    assert at_frame.status == "converged" and at_frame.tension_loss == "outer_edge"
    curve = delens.characteristic_curve(BASE, [0.0, voltage], tension_loss="outer_edge")
    assert [s.status for s in curve] == ["converged", "converged"]
    out = np.empty(1, EQUILIBRIUM_DTYPE)
    out["status"], out["min_hoop_stress"], out["frame_hoop_stress"], out["max_field"] = 0, -1.0, 1.0, 0.5
    assert classify_states(out, 7.0, "anywhere") == ["loss_of_tension"]
    assert classify_states(out, 7.0, "outer_edge") == ["converged"]
    assert classify_states(out, 0.5, "outer_edge") == ["electrical_breakdown"]
    for call in (
        lambda: delens.equilibrium(BASE, 0.1, tension_loss="edge"),
        lambda: delens.rest_state(BASE, tension_loss=None),
        lambda: delens.characteristic_curve(BASE, [0.1], tension_loss="frame"),
    ):
        with pytest.raises(ValueError, match="tension_loss must be one of"):
            call()


def test_near_hang_equilibrium_ends_within_the_work_budget():
    """Regression (issue 12): counted work, not wall clock. The continuation creeps towards
    the limit point at phi ~ 0.338; it now stops at MAX_CONTINUATION_STEPS with work_limit.
    Refined to the target, the finer meshes are tried too (a numerical failure) and end with
    the instability the shots meet past the limit point."""
    state = delens.equilibrium(NEAR_HANG, 0.3719, settings=delens.Settings(rtol=None))
    assert state.status == "work_limit"
    assert state.newton_iterations <= NEWTON_BUDGET
    assert math.isnan(state.rho_over_a)
    refined = delens.equilibrium(NEAR_HANG, 0.3719)
    assert refined.status == "electromechanical_instability" and math.isnan(refined.rho_over_a)
    curve = delens.characteristic_curve(NEAR_HANG, np.linspace(0.0, 0.3719 * 1.1, 12))
    assert curve[0].status == "converged" and curve[-1].status not in ("converged", "loss_of_tension", "electrical_breakdown")
    assert all(s.newton_iterations <= NEWTON_BUDGET for s in curve)
    assert MAX_CONTINUATION_STEPS * 2 < NEWTON_BUDGET  # the step cap binds first on a creeping ramp


@pytest.mark.parametrize(
    "size, volume, status",
    [
        (1e20, 0.16, Status.NON_FINITE),
        (1e20, 1e-7, Status.NON_FINITE),
        (1e20, 10.0, Status.GENT_LIMIT),
        (1e50, 1e-6, Status.NON_FINITE),
        (1e60, 1e-7, Status.NON_FINITE),
    ],
)
def test_extreme_designs_end_with_a_named_status(size, volume, status):
    """B/A = 1e20 (any volume) and B/A >= 1e50 with v/a^3 <= 1e-6 raised ZeroDivisionError
    inside the compiled solver (issue 12); a division by zero now gives inf/NaN and a status.
    Such frames are outside a Design (B/A <= 1000: at 1e50 the rest state was "converged" on
    steps of 3e48), so the kernels are called on the raw records here. v/a^3 = 10 at b/B 4
    cannot be held below J_lim = 120 whatever B/A (the hemisphere of the cap volume 640 has a
    mean area stretch of 91, I1 - 3 >= 179): named `gent_limit` before any shot
    (``continuation.locked_at_rest``; it ended `non_finite` in the shots before)."""
    with pytest.raises(ValueError, match=r"size \(B/A\) must be in \(1, 1000\]"):
        delens.Design(prestretch=4.0, volume=volume, size=size)
    designs = np.zeros(1, DESIGN_DTYPE)
    designs[0] = (4.0, volume * 64.0, size, 1.0 / 120.0, 7.042, delens.Design(4.0, 0.16, 2.76).kernel_material)
    out = np.empty(1, FAILURE_DTYPE)
    failure_batch(
        designs,
        np.ones(1, dtype=np.bool_),
        np.zeros(1, dtype=np.int64),
        no_starts(1),
        0,
        False,
        delens.Settings().kernel_settings(),
        out,
    )
    assert out[0]["status"] == status


def test_a_chunk_with_extreme_designs_gives_rows_with_named_statuses():
    """One extreme design no longer stops a chunk: each is a row with its status (curves too)."""
    from delens.sweep.chunk import compute_chunk
    from delens.sweep.scene import parse_scene

    scene = parse_scene(
        {
            "scene": {"name": "extreme"},
            "grid": {"prestretch": [4.0], "volume": [1e-7, 0.16], "size": [2.76, 1e20, 1e60]},
            "outputs": {"table": True, "curves": {"points": 3}},
        }
    )
    tables, counts, _seconds = compute_chunk(scene, 0, 0, 6)
    table = tables["table"].to_pandas()
    assert len(table) == 6 and set(table.status.astype(str)) <= set(STATUS_TEXTS)
    extreme = table[table["size"] > 1e10]
    assert (extreme.status.astype(str) == "bad_input").all()  # outside a Design: B/A <= 1000
    assert (table[table["size"] < 10].status.astype(str) == "converged").all()
    assert sum(counts.values()) == 6
    curves = tables["curves"].to_pandas()
    inside = curves["size"] < 10
    assert (curves.status[~inside].astype(str) == "bad_input").all()
    # The designs inside the domain: solved states, before (converged) or past (the failure's
    # own status) their failure voltage.
    assert curves.status[inside].astype(str).isin(["converged", "loss_of_tension", "electrical_breakdown"]).all()
