"""The sweep's creep output (``[outputs] creep``, delens.sweep.creep): one row per design and
hold time / ramp rate, equal to the API's hold limits and ramp failures of the same design (one
path from the kernel records to the columns), with a status per row."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

import delens
from delens.lens_creep import hold_limits, ramp_failure_voltage
from delens.sweep import run_scene
from delens.sweep.creep import DEFAULT_RAMP_STEPS, RAMP_UPPER
from delens.sweep.scene import parse_scene
from delens.viscoelastic import WANG_2016_VHB4910, WANG_2016_VHB4910_EQUILIBRIUM_PA

BRANCHES = WANG_2016_VHB4910.array(WANG_2016_VHB4910_EQUILIBRIUM_PA)
HOLDS = [1.0, 60.0]
RATES = [0.01]


def scene(**creep):
    return {
        "scene": {"name": "creep_sweep"},
        "grid": {"prestretch": [1.5, 4.0], "volume": [0.16], "size": [2.76], "jlim": [4.5]},
        "solver": {"rtol": "none"},
        "outputs": {"table": True, "creep": {"hold_times": HOLDS, "ramp_rates": RATES, **creep}},
    }


def test_creep_rows_are_the_api_hold_limits_and_ramp_failures(tmp_path):
    """Prestretch 4 with J_lim 4.5 is not a design (bad_input rows); prestretch 1.5 is: its rows
    equal hold_limits and ramp_failure_voltage of the same design at the table's relaxed failure
    voltage, to the bit."""
    paths = run_scene(scene(), out=tmp_path / "creep.parquet", progress=False)
    table = pd.read_parquet(paths["table"])
    rows = pd.read_parquet(paths["creep"])
    assert len(rows) == 2 * (len(HOLDS) + len(RATES))
    bad = rows[rows.prestretch == 4.0]
    assert (bad.status == "bad_input").all() and bad.voltage.isna().all()
    good = rows[rows.prestretch == 1.5].reset_index(drop=True)
    assert (good.status == "converged").all(), good.status
    relaxed = float(table.loc[table.prestretch == 1.5, "voltage"].iloc[0])
    design = delens.Design(prestretch=1.5, volume=0.16, size=2.76, jlim=4.5)
    settings = delens.Settings(steps=10, actuator_steps=16, rtol=None)  # the creep rows' mesh
    limits = hold_limits(design, HOLDS, BRANCHES, settings=settings, relaxed_voltage=relaxed)
    holds = good[good.program == "hold"]
    assert list(holds.hold_time) == HOLDS and holds.ramp_rate.isna().all()
    assert list(holds.voltage) == list(limits.voltage)
    assert list(holds.rho_min_over_a) == list(limits.rho_min_over_a)
    assert list(holds["mode"]) == list(limits.mode)
    assert (good.relaxed_voltage == relaxed).all() and (good.instantaneous_voltage == limits.instantaneous_voltage).all()
    ramp = good[good.program == "ramp"].iloc[0]
    upper = RAMP_UPPER * max(limits.instantaneous_voltage, relaxed)
    failure = ramp_failure_voltage(design, RATES[0], BRANCHES, upper=upper, steps=DEFAULT_RAMP_STEPS, settings=settings)
    assert ramp.voltage == failure.voltage and ramp["mode"] == failure.mode and ramp.failure_time == failure.time
    # the physics: a ramp at 0.01/s fails between the relaxed and the instantaneous voltage
    assert relaxed < ramp.voltage < limits.instantaneous_voltage
    assert holds.voltage.iloc[0] > holds.voltage.iloc[1]


@pytest.mark.parametrize(
    "creep, message",
    [
        ({"hold_times": [], "ramp_rates": []}, "give hold_times"),
        ({"hold_times": [1.0, -2.0]}, "hold_times: values must be finite, > 0"),
        ({"hold_times": [1.0], "colour": 1}, "unknown key 'colour'"),
        ({"hold_times": [1.0], "branches": "vhb4905"}, "branches: must be one of"),
        ({"hold_times": [1.0], "time_steps": 2}, r"time_steps: must be an integer in \[4, 10000\]"),
        ({"hold_times": [1.0], "actuator_steps": 1.5}, r"actuator_steps: must be an integer in \[2, 10000\]"),
    ],
)
def test_bad_creep_specs_are_refused_naming_the_key(creep, message):
    data = scene()
    data["outputs"]["creep"] = creep
    with pytest.raises(ValueError, match=message):
        parse_scene(data)


def test_a_creep_scene_writes_its_own_output_and_fingerprint():
    with_creep = parse_scene(scene())
    without = scene()
    del without["outputs"]["creep"]
    plain = parse_scene(without)
    assert with_creep.outputs == ("table", "creep") and plain.outputs == ("table",)
    assert with_creep.fingerprint() != plain.fingerprint()
    assert "creep" not in plain.spec()["outputs"]  # scenes without creep keep their fingerprints
    assert math.isclose(with_creep.creep.branch_array()[0, 0], 26.06e3 / 15.36e3) and np.isfinite(BRANCHES).all()


def test_a_design_that_raises_gets_error_creep_rows():
    """One design whose solver raises never stops the sweep: its creep rows carry ``error`` and
    the exception (delens.sweep.isolate), with the program columns filled."""
    from delens.sweep.isolate import error_tables

    rows = error_tables(parse_scene(scene()), 0, 1, "ZeroDivisionError: x")["creep"].to_pandas()
    assert list(rows.program) == ["hold", "hold", "ramp"] and list(rows.hold_time[:2]) == HOLDS
    assert (rows.status == "error").all() and (rows.reason == "ZeroDivisionError: x").all() and rows.voltage.isna().all()


@pytest.mark.parametrize(
    "design", [delens.Design(prestretch=4.0, volume=0.16, size=2.76), delens.Design(prestretch=2.2, volume=0.45, size=3.8)]
)
def test_the_creep_mesh_error_is_far_below_the_time_steps(design):
    """The creep rows' mesh (10/16 steps) moves the hold limits by less than 1e-6 relative from
    those on 40/64 (measured: 5e-9 and 9e-8), while 24 time steps are 3e-5 from 1024
    (delens.studies.creep_workprecision): the coarse mesh costs nothing in accuracy."""
    from delens.sweep.creep import DEFAULT_MESH

    holds = (1.0, 10.0, 60.0, 600.0)
    fine = delens.Settings(steps=40, actuator_steps=64, rtol=None)
    relaxed = delens.failure_limit(design, settings=fine).voltage
    reference = hold_limits(design, holds, BRANCHES, relaxed_voltage=relaxed, settings=fine)
    coarse = hold_limits(
        design,
        holds,
        BRANCHES,
        relaxed_voltage=relaxed,
        settings=delens.Settings(steps=DEFAULT_MESH[0], actuator_steps=DEFAULT_MESH[1], rtol=None),
    )
    assert np.allclose(coarse.voltage, reference.voltage, rtol=1e-6, atol=0.0)
    assert np.allclose(coarse.rho_min_over_a, reference.rho_min_over_a, rtol=1e-5, atol=0.0)
