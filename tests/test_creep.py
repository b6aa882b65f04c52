"""The lens over time (docs/model.md, "Viscoelastic creep"): the full lens-actuator creep solve
against the elastic solver in its limits, its order in time and in the mesh, and the failure
during a hold located within its time step."""

from __future__ import annotations

import math

import numpy as np
import pytest

import delens
from delens import materials
from delens.lens_creep import CREEP_SETTINGS, creep, creep_history, hold_limited_voltage, ramp_failure_voltage
from delens.solver import Settings
from delens.viscoelastic import WANG_2016_VHB4910, WANG_2016_VHB4910_EQUILIBRIUM_PA
from delens.voltage_program import VoltageProgram

DESIGN = delens.Design(prestretch=4.0, volume=0.16, size=2.76)
BRANCHES = WANG_2016_VHB4910.array(WANG_2016_VHB4910_EQUILIBRIUM_PA)
ELASTIC = WANG_2016_VHB4910.scaled(0.0).array(WANG_2016_VHB4910_EQUILIBRIUM_PA)


def elastic_state(voltage, settings=CREEP_SETTINGS):
    return delens.equilibrium(DESIGN, voltage, settings=settings)


#: One material of each model of the core's dispatch (``delens._core.material.membrane_stresses``).
MODEL_MATERIALS = {
    "gent": None,  # the paper's Gent network (J_lim 120) through the design's jlim
    "mooney_rivlin": materials.Material("mr", "mooney_rivlin", {"c1_pa": 12e3, "c2_pa": 4e3}, 4.8),
    "arruda_boyce": materials.VHB4910_ARRUDA_BOYCE,
    "ogden": materials.Material("og", "ogden", {"mu_1_pa": 20e3, "alpha_1": 1.3, "mu_2_pa": 0.05e3, "alpha_2": 5.0}, 4.8),
}


def model_design(model):
    material = MODEL_MATERIALS[model]
    return DESIGN if material is None else delens.Design(prestretch=4.0, volume=0.16, size=2.76, material=material)


@pytest.mark.parametrize("model", sorted(MODEL_MATERIALS))
def test_zero_branch_moduli_equal_the_elastic_solve(model):
    """With every branch modulus 0 the creep solve is the elastic solve of the design's material
    (any model: the equilibrium network goes through the elastic solver's dispatch) at each
    voltage, to 1e-12."""
    design = model_design(model)
    failure = delens.failure_limit(design, settings=CREEP_SETTINGS).voltage  # stay below it
    program = VoltageProgram.table((0.0, 0.0, 5.0, 5.0, 10.0), tuple(failure * f for f in (0.0, 0.5, 0.85, 0.4, 0.4)))
    frame = creep(design, program, ELASTIC, steps=4)
    assert (frame.status == "converged").all()
    prestress = _prestress(design)
    for row in frame.itertuples():
        state = delens.equilibrium(design, row.voltage, settings=CREEP_SETTINGS)
        assert state.status == "converged"
        assert row.rho_over_a == pytest.approx(state.rho_over_a, rel=1e-12)
        assert row.lens_radius_over_a == pytest.approx(state.lens_radius_over_a, rel=1e-12)
        assert row.apex_stretch == pytest.approx(state.apex_stretch, rel=1e-12)
        assert row.frame_stretch == pytest.approx(state.frame_stretch, rel=1e-12)
        assert row.lt_margin * prestress == pytest.approx(state.min_hoop_stress, rel=1e-9, abs=1e-9)
    # the models differ: the test is not of one network four times
    if model != "gent":
        gent = creep(DESIGN, program, ELASTIC, steps=4)
        assert abs(frame.rho_over_a.iloc[6] / gent.rho_over_a.iloc[6] - 1.0) > 1e-3


def _prestress(design=DESIGN):
    from delens._core.material import membrane_stresses

    return membrane_stresses(design.prestretch, design.prestretch, design.kernel_material)[0]


@pytest.mark.parametrize("voltage", [0.1, 0.2])
def test_a_long_hold_ends_at_the_equilibrium_network(voltage):
    frame = creep(DESIGN, VoltageProgram.step(voltage, 3000.0), BRANCHES, steps=80, first_step=1e-3)
    state = elastic_state(voltage)
    last = frame.iloc[-1]
    assert last.status == "converged"
    assert last.rho_over_a == pytest.approx(state.rho_over_a, rel=1e-9)
    assert last.lens_radius_over_a == pytest.approx(state.lens_radius_over_a, rel=1e-9)
    # and it did creep: the instantaneous response is far from it
    assert abs(frame.rho_over_a.iloc[1] / state.rho_over_a - 1.0) > 0.05


def test_a_step_over_a_vanishing_time_is_the_frozen_material():
    """The jump (dt = 0) is the solve with every internal variable at its rest value: the same
    as a finite step with branches that never relax (tau = inf), and the limit of short steps
    (the difference falls like dt)."""
    jump, _ = creep_history(DESIGN, [0.0, 0.0], [0.0, 0.2], BRANCHES)
    frozen = BRANCHES.copy()
    frozen[:, 1] = math.inf
    held, _ = creep_history(DESIGN, [0.0, 1.0], [0.0, 0.2], frozen)
    assert held["rho"][1] == pytest.approx(jump["rho"][1], rel=1e-13)
    differences = []
    for dt in (1e-4, 1e-5, 1e-6):
        short, _ = creep_history(DESIGN, [0.0, dt], [0.0, 0.2], BRANCHES)
        differences.append(abs(short["rho"][1] / jump["rho"][1] - 1.0))
    assert differences[0] > 0.0
    assert differences[1] == pytest.approx(differences[0] / 10, rel=0.05)
    assert differences[2] == pytest.approx(differences[1] / 10, rel=0.05)
    # the instantaneous material is stiffer than the relaxed one: less actuation at once
    assert jump["rho"][1] > elastic_state(0.2).rho_over_a * DESIGN.prestretch


def test_observed_order_in_time_on_a_creep_curve():
    program = VoltageProgram.step(0.2, 20.0)
    values = []
    for steps in (40, 80, 160, 320):
        frame = creep(DESIGN, program, BRANCHES, steps=steps)  # uniform steps
        values.append(frame.rho_over_a.iloc[-1])
    errors = np.abs(np.diff(values))
    orders = np.log2(errors[:-1] / errors[1:])
    assert np.all((orders > 1.8) & (orders < 2.3)), (values, orders)


def test_mesh_refinement_changes_the_creep_curve_little():
    program = VoltageProgram.step(0.2, 60.0)
    coarse = creep(DESIGN, program, BRANCHES, steps=30, first_step=1e-2)
    fine = creep(DESIGN, program, BRANCHES, steps=30, first_step=1e-2, settings=Settings(steps=40, actuator_steps=64, rtol=None))
    change = np.abs(coarse.rho_over_a.to_numpy() / fine.rho_over_a.to_numpy() - 1.0)
    assert change.max() < 1e-6, change.max()


def test_a_failure_during_the_hold_is_located_and_labelled():
    """Between the relaxed (equilibrium network) and the instantaneous failure voltage, a held
    step loses tension as the membrane creeps; the failure time does not depend on the time
    grid beyond its accuracy, and the rows past it are labelled."""
    relaxed = delens.failure_limit(DESIGN, settings=CREEP_SETTINGS)
    assert relaxed.mode == "LT"
    voltage = 1.005 * relaxed.voltage  # the instantaneous material fails at 0.2445
    times = []
    for steps in (60, 120):
        frame = creep(DESIGN, VoltageProgram.step(voltage, 600.0), BRANCHES, steps=steps, first_step=1e-2)
        failure = frame.attrs["failure"]
        assert failure.mode == "LT"
        assert frame.status.iloc[1] == "converged" and frame.status.iloc[-1] == "loss_of_tension"
        times.append(failure.time)
    assert 0.0 < times[0] < 600.0
    assert times[0] == pytest.approx(times[1], rel=2e-3)


def test_hold_limited_voltage_between_relaxed_and_instantaneous_failure():
    """A 1 s hold allows more than the relaxed material's failure voltage, less than the
    instantaneous one (a ramp 1000x faster than the fastest branch); a 600 s hold allows about
    the relaxed one. (It allows slightly less, 0.240234 against 0.240272: the hoop stress at the
    junction dips below its relaxed value during the hold, around 150 s, and recovers.)"""
    relaxed = delens.failure_limit(DESIGN, settings=CREEP_SETTINGS).voltage
    instantaneous = ramp_failure_voltage(DESIGN, 1e3, BRANCHES, upper=0.6, steps=400)
    assert instantaneous.mode == "LT"
    short = hold_limited_voltage(DESIGN, 1.0, BRANCHES, upper=0.5, xtol=1e-6, steps=30)
    long = hold_limited_voltage(DESIGN, 600.0, BRANCHES, upper=0.5, xtol=1e-6, steps=30)
    assert relaxed < short.voltage < instantaneous.voltage
    assert long.voltage < short.voltage
    assert long.voltage == pytest.approx(relaxed, rel=1e-3)
    assert long.mode == "LT" and short.mode == "LT"


def test_hold_limited_grid_rows_and_a_bad_design():
    from delens.lens_creep import hold_limited_grid, hold_limits

    designs = [DESIGN, delens.Design(prestretch=3.0, volume=0.2, size=2.0)]
    grid = hold_limited_grid(designs, [1.0, 60.0], BRANCHES, workers=2)
    assert len(grid) == 4 and (grid.status == "converged").all()
    single = hold_limits(DESIGN, [1.0, 60.0], BRANCHES)
    assert list(grid.voltage.iloc[:2]) == list(single.voltage)
    assert (grid.voltage.iloc[0] > grid.voltage.iloc[1]) and (grid.voltage.iloc[2] > grid.voltage.iloc[3])
    # a design without an answer is a row with its reason (here its rest state gets one Newton iteration)
    stuck = hold_limited_grid([DESIGN], [1.0], BRANCHES, settings=Settings(rtol=None, max_iterations=1))
    assert "rest state" in stuck.status.iloc[0] and math.isnan(stuck.voltage.iloc[0])


def test_an_arruda_boyce_device_creeps_to_its_equilibrium_network():
    """The material record reaches the creep kernels: VHB 4910's Arruda-Boyce network with
    Wang et al.'s branches, on the paper's geometry; a long hold ends where the same solve with
    the branches' moduli 0 is, and the network is not the Gent one."""
    from delens.device import Device
    from delens.device_creep import device_branches, device_design

    material = materials.VHB4910_ARRUDA_BOYCE
    design = device_design(Device.paper(), material)
    assert design.material is material and design.model == "arruda_boyce"
    branches = device_branches(material)
    viscous = creep(design, VoltageProgram.step(0.15, 3000.0), branches, steps=60, first_step=1e-3)
    elastic = delens.equilibrium(design, 0.15, settings=CREEP_SETTINGS)
    assert viscous.rho_over_a.iloc[-1] == pytest.approx(elastic.rho_over_a, rel=1e-9)
    assert abs(viscous.rho_over_a.iloc[1] / elastic.rho_over_a - 1.0) > 0.05
    gent = delens.equilibrium(device_design(Device.paper()), 0.15, settings=CREEP_SETTINGS)
    assert abs(gent.rho_over_a / elastic.rho_over_a - 1.0) > 1e-3


@pytest.mark.parametrize("design", [DESIGN, delens.Design(prestretch=3.0, volume=0.3, size=2.0)], ids=["base", "b3"])
def test_hold_limits_from_three_curves_agree_with_bisection(design):
    """Every hold's limit from the three shared curves (a parabola in voltage of each margin at
    each node) agrees with the bisection of hold_limited_voltage on the same time nodes (Illinois
    to 1e-12, about ten curves per hold) within 2e-5 relative, with the same failure mode; the
    short hold allows more than the long one, and every limit lies between a little below the
    relaxed failure and the instantaneous one."""
    from delens.lens_creep import hold_grid, hold_limits

    holds = (1.0, 10.0, 60.0, 600.0)
    limits = hold_limits(design, holds, BRANCHES)
    assert limits.curves == 3 and all(s == "converged" for s in limits.status)
    times = hold_grid(holds)
    relaxed = delens.failure_limit(design, settings=CREEP_SETTINGS).voltage
    assert limits.relaxed_voltage == relaxed
    for k, hold in enumerate(holds):
        single = hold_limited_voltage(design, hold, BRANCHES, upper=1.2 * limits.instantaneous_voltage, times=times, xtol=1e-12)
        assert single.curves >= 8
        assert limits.voltage[k] == pytest.approx(single.voltage, rel=2e-5)
        assert limits.rho_min_over_a[k] == pytest.approx(single.rho_min_over_a, rel=2e-5)
        assert limits.mode[k] == single.mode == "LT"
        assert 0.99 * relaxed < limits.voltage[k] <= limits.instantaneous_voltage
    assert np.all(np.diff(limits.voltage) < 0.0)


def test_instantaneous_failure_is_a_jump_to_the_frozen_material():
    """The instantaneous failure voltage (a ramp over a vanishing time, located within its
    voltage increment) is where a jump's margin vanishes: just below it the jump survives, just
    above it fails at t = 0 (and the failure inside the jump is located at that voltage)."""
    from delens.lens_creep import instantaneous_failure

    relaxed = delens.failure_limit(DESIGN, settings=CREEP_SETTINGS).voltage
    failure, _shots = instantaneous_failure(DESIGN, BRANCHES, relaxed)
    assert failure.mode == "LT" and failure.time == 0.0 and failure.voltage > relaxed
    for factor, survives in ((1.0 - 1e-6, True), (1.0 + 1e-6, False)):
        frame = creep(DESIGN, VoltageProgram.step(factor * failure.voltage, 1.0), BRANCHES, steps=2)
        assert (frame.lt_margin.iloc[1] > 0.0) == survives
    above = creep(DESIGN, VoltageProgram.step(1.01 * failure.voltage, 1.0), BRANCHES, steps=2).attrs["failure"]
    assert above.time == 0.0 and above.voltage == pytest.approx(failure.voltage, rel=1e-8)


def test_a_jump_equals_the_independent_instantaneous_reference():
    """A voltage step over a vanishing time (dt = 0) is the elastic solve with every internal
    variable frozen at the relaxed rest state: against that problem solved independently
    (delens/reference/frozen_lens.py: scipy DOP853 and root, the rest state integrated beside
    the loaded one, no creep kernel shared) the unknowns agree to 1e-8 on the creep mesh and to
    1e-9 on the doubled mesh (the difference is the mesh's: it falls as the mesh is refined)."""
    from delens.reference.frozen_lens import FrozenProblem

    reference = FrozenProblem(DESIGN, BRANCHES[:, 0].sum())
    for voltage in (0.1, 0.24):
        x, residual = reference.solve(voltage)
        assert residual < 1e-12
        differences = []
        for settings, bound in ((CREEP_SETTINGS, 1e-8), (Settings(steps=40, actuator_steps=64, rtol=None), 1e-9)):
            out, _ = creep_history(DESIGN, [0.0, 0.0], [0.0, voltage], BRANCHES, settings=settings)
            ours = np.array([out["apex_stretch"][1], out["pressure"][1], out["frame_stretch"][1]])
            differences.append(np.abs(ours / x - 1.0).max())
            assert differences[-1] < bound
            assert out["rho"][1] / DESIGN.prestretch == pytest.approx(reference.rho_over_a(x), rel=10 * bound)
        assert differences[1] < differences[0] / 4
        # and the frozen material is not the relaxed one: the reference is not the elastic solve
        assert abs(reference.rho_over_a(x) / elastic_state(voltage).rho_over_a - 1.0) > 1e-3


def test_time_step_work_precision_on_the_hold_grid():
    """The work-precision entry of the time stepping (delens.studies.creep_workprecision): on the
    hold grids (geometric steps, the hold times as nodes) the error of rho/a at 1, 10, 60 and
    600 s and of the four hold-limited voltages falls with the steps at the update's order 2
    (fitted over the ladder; bounds 1.6-2.5), each finer run costing more lens shots."""
    from delens.studies.creep_workprecision import fitted_order, ladder

    frame = ladder(ladder=(16, 32, 64, 128), reference_steps=512)
    for quantity in ("rho_over_a", "hold_voltage"):
        part = frame[frame.quantity == quantity]
        assert np.all(np.diff(part.error) < 0.0) and np.all(np.diff(part.lens_shots) > 0)
        assert 1.6 < fitted_order(frame, quantity) < 2.5, part
    assert frame[(frame.quantity == "hold_voltage") & (frame.steps == 32)].error.iloc[0] < 1e-4


def test_device_hold_limits_in_kilovolts_lie_between_the_asymptotes():
    """The paper's device in VHB 4910 (Arruda-Boyce network and branches): the relaxed failure
    is the elastic failure search's (to the bit, in kV), the instantaneous one the frozen
    material's, and the safe voltage falls with the hold from near the instantaneous one to
    about the relaxed one (within 1e-3 below it: the hoop-stress overshoot)."""
    from delens.device import Device
    from delens.device_creep import device_design, device_hold_limits, kv_per_voltage

    device = Device.paper()
    material = materials.VHB4910_ARRUDA_BOYCE
    limits = device_hold_limits(device, (1.0, 600.0), material=material)
    scale = kv_per_voltage(device, material)
    relaxed = delens.failure_limit(device_design(device, material), settings=CREEP_SETTINGS)
    assert limits["relaxed_kv"] == relaxed.voltage * scale and limits["relaxed_mode"] == relaxed.mode == "LT"
    short, long = (row["voltage_kv"] for row in limits["holds"])
    assert limits["relaxed_kv"] < short < limits["instantaneous_kv"]
    assert long < short and long == pytest.approx(limits["relaxed_kv"], rel=1e-3)
