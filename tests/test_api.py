"""The public API: names, statuses, bad input."""

import math

import numpy as np
import pytest

import delens
from delens._core.codes import STATUS_TEXTS
from delens.cli import main
from delens.design import prestretch_invariant

BASE = delens.Design(prestretch=4.0, volume=0.16, size=2.76)


@pytest.mark.parametrize(
    "kwargs, parameter",
    [
        (dict(prestretch=1.0, volume=0.16, size=2.76), "prestretch"),
        (dict(prestretch=0.5, volume=0.16, size=2.76), "prestretch"),
        (dict(prestretch=4.0, volume=0.0, size=2.76), "volume"),
        (dict(prestretch=4.0, volume=-0.1, size=2.76), "volume"),
        (dict(prestretch=4.0, volume=0.16, size=1.0), "size"),
        (dict(prestretch=4.0, volume=0.16, size=2.76, jlim=29.0), "jlim"),
        (dict(prestretch=4.0, volume=0.16, size=2.76, breakdown_field=0.0), "breakdown_field"),
        (dict(prestretch=math.nan, volume=0.16, size=2.76), "prestretch"),
        (dict(prestretch=4.0, volume=math.inf, size=2.76), "volume"),
        (dict(prestretch="four", volume=0.16, size=2.76), "prestretch"),
    ],
)
def test_bad_design_names_the_parameter_and_range(kwargs, parameter):
    with pytest.raises(ValueError, match=parameter) as error:
        delens.Design(**kwargs)
    assert "(" in str(error.value) or "number" in str(error.value)


def test_jlim_message_gives_the_invariant_of_the_prestretch():
    with pytest.raises(ValueError, match=f"{prestretch_invariant(4.0):.6g}"):
        delens.Design(prestretch=4.0, volume=0.16, size=2.76, jlim=20.0)


@pytest.mark.parametrize("voltage", [-0.1, math.nan, math.inf])
def test_bad_voltage(voltage):
    with pytest.raises(ValueError, match="voltage"):
        delens.equilibrium(BASE, voltage)


def test_bad_settings_and_readings():
    with pytest.raises(ValueError, match="steps"):
        delens.Settings(steps=2)
    with pytest.raises(ValueError, match="grading"):
        delens.Settings(grading=0.5)
    with pytest.raises(ValueError, match="tension_loss"):
        delens.failure_limit(BASE, tension_loss="inner_edge")
    with pytest.raises(ValueError, match="design"):
        delens.rest_state((4.0, 0.16, 2.76))


def test_results_carry_the_documented_fields():
    rest = delens.rest_state(BASE)
    for name in ("rho_over_a", "lens_radius_over_a", "pressure", "apex_stretch", "status"):
        assert hasattr(rest, name)
    assert rest.status == "converged" and rest.embedded_error > 0.0
    state = delens.equilibrium(BASE, 0.2, profiles=True)
    assert state.status == "converged"
    assert set(state.lens_profile) == {"R", "l1", "l2", "theta", "r", "z", "s1", "s2"}
    assert set(state.actuator_profile) == {"R", "l1", "l2", "r", "s1", "s2", "e"}
    failure = delens.failure_limit(BASE)
    for name in ("mode", "voltage", "radius", "rho0_over_a", "rho_min_over_a", "rho_min_over_rho0", "status"):
        assert hasattr(failure, name)
    assert failure.rho_min_over_rho0 == pytest.approx(failure.rho_min_over_a / failure.rho0_over_a)
    assert failure.rho0_over_a == pytest.approx(rest.rho_over_a, rel=1e-12)


def test_state_beyond_loss_of_tension_is_solved_but_flagged():
    state = delens.equilibrium(BASE, 0.3)
    assert state.status == "loss_of_tension" and state.solved
    assert state.min_hoop_stress < 0.0 and math.isfinite(state.rho_over_a)


def test_characteristic_curve_equals_single_equilibria():
    voltages = [0.0, 0.1, 0.2]
    curve = delens.characteristic_curve(BASE, voltages)
    for state, voltage in zip(curve, voltages):
        single = delens.equilibrium(BASE, voltage)
        assert state.rho_over_a == pytest.approx(single.rho_over_a, rel=1e-10)
    with pytest.raises(ValueError, match="non-decreasing"):
        delens.characteristic_curve(BASE, [0.2, 0.1])


#: Extreme designs, each with the status and first failure mode its search (both modes) must
#: end with. The converged ones are those the scipy baseline (adaptive DOP853, an independent
#: solution of the same equations) solves, with the same first mode, and
#: test_extreme_designs_agree_with_the_scipy_baseline checks the voltages against it. The cap
#: past a hemisphere (v/a^3 = 3 > 2 pi / 3): the baseline finds no LT or EB, its branch ends in
#: an electromechanical instability at phi = 0.2415, so no "converged" failure may be claimed;
#: delens keeps its numbers flagged "inaccurate" (an estimate far above the target).
EXTREMES = {
    "gent-lockup": (
        delens.Design(prestretch=4.0, volume=0.16, size=2.76, jlim=1.05 * prestretch_invariant(4.0)),
        "converged",
        "EB",
    ),
    "tiny-volume": (delens.Design(prestretch=4.0, volume=0.005, size=2.76), "converged", "LT"),
    # the branch ends inside the actuator (ds1/dl1 and d2s1/dl1^2 vanishing: _core/interior_end.py)
    # at phi 0.2415104, where the scipy baseline's continuation stops (0.24151); it was reported
    # `inaccurate` LT, past that end, before the interior end was solved
    "over-hemisphere": (delens.Design(prestretch=4.0, volume=3.0, size=2.76), "converged", "EMI"),
    "narrow-actuator": (delens.Design(prestretch=4.0, volume=0.16, size=1.2), "converged", "LT"),
    "wide-actuator": (delens.Design(prestretch=4.0, volume=0.16, size=10.0), "converged", "LT"),
    "neo-hookean": (delens.Design(prestretch=4.0, volume=0.16, size=2.76, jlim=math.inf), "converged", "LT"),
}


@pytest.mark.parametrize("name", EXTREMES)
def test_extreme_designs_end_with_their_expected_status_and_no_silent_nan(name):
    design, status, mode = EXTREMES[name]
    failure = delens.failure_limit(design, both_modes=True)
    assert (failure.status, failure.mode) == (status, mode), failure
    assert failure.continuation_end in STATUS_TEXTS
    # Solved (converged or inaccurate): the numbers are kept, none of them NaN.
    for value in (failure.voltage, failure.rho0_over_a, failure.rho_min_over_a, failure.radius):
        assert np.isfinite(value)
    if status == "converged":
        assert failure.estimated_error <= delens.Settings().rtol
        # A missing voltage of the other mode is explained by how the ramp ended.
        if not np.isfinite(failure.eb_voltage) or not np.isfinite(failure.lt_voltage):
            assert failure.continuation_end != "converged"
    else:
        assert failure.estimated_error > delens.Settings().rtol


@pytest.mark.slow
@pytest.mark.parametrize("name", [name for name in EXTREMES if name != "neo-hookean"])
def test_extreme_designs_agree_with_the_scipy_baseline(name):
    """The independent reason for the expected statuses: the scipy baseline solves the same
    design to the same first mode, and both thresholds agree within the default target (the
    neo-Hookean base case is checked so in test_emi.py); where delens ends at the branch's
    end (EMI), the baseline's continuation stops there (its printed phi, 5 digits); where it
    finds no failure otherwise, delens claims none converged."""
    from delens.reference.scipy_baseline import failure_limit as baseline

    design, status, mode = EXTREMES[name]
    failure = delens.failure_limit(design, both_modes=True)
    independent = baseline(design, rtol=1e-8, find_both=True)
    if status != "converged":
        assert independent.status == "electromechanical_instability", independent
    elif mode == "EMI":
        # the baseline follows the branch to its end and stops there on the instability
        assert independent.status == "electromechanical_instability", independent
        stopped = independent.stopped_voltage
        assert failure.voltage - 1e-5 < stopped < failure.voltage + 1e-5
    else:
        assert independent.status == "converged" and independent.mode == mode, independent
        rtol = delens.Settings().rtol
        assert failure.voltage == pytest.approx(independent.voltage, rel=rtol)
        for ours, theirs in ((failure.lt_voltage, independent.lt_voltage), (failure.eb_voltage, independent.eb_voltage)):
            if np.isfinite(theirs):
                assert ours == pytest.approx(theirs, rel=rtol)


def test_cli_tables_prints_both_tables(capsys):
    assert main(["tables", "--tension-loss", "outer_edge"]) == 0
    out = capsys.readouterr().out
    assert "Table I" in out and "Table II" in out and "all 15 cells converged" in out


def test_cli_reports_bad_input_without_traceback(capsys):
    assert main(["tables", "--steps", "1"]) == 2
    assert "steps must be in" in capsys.readouterr().err


def _scaled_residual(design, apex_stretch, pressure, frame_stretch, voltage, settings=delens.Settings()):
    from delens._core.material import gent_stresses
    from delens._core.newton import _residual, actuator_part, lens_part, make_workspace
    from delens.solver import design_parameters

    parameters = design_parameters(design)
    kernel_settings = settings.kernel_settings()
    work = make_workspace(settings.actuator_steps)
    code, lens_radius, lens_force, volume, _error = lens_part(apex_stretch, pressure, parameters, kernel_settings, work)
    assert code == 0
    code, actuator_radius, actuator_force, _error = actuator_part(
        frame_stretch, voltage, parameters, kernel_settings, work, work.no_nodes
    )
    assert code == 0
    prestress = gent_stresses(design.prestretch, design.prestretch, design.inverse_jlim)[0]
    residual = np.empty(3)
    return _residual(lens_radius, lens_force, volume, actuator_radius, actuator_force, parameters, prestress, residual)


def test_a_failed_line_search_is_not_reported_as_converged():
    """Regression (review): Newton used to return 'converged' when every backtracking trial
    shot fine but none lowered the residual; this design then had a 'converged' rest state
    with residual 2478."""
    design = delens.Design(prestretch=5.603027500867423, volume=2.1509170240444027, size=2.7200118262691735)
    # Why no rest state exists: the spherical cap of this volume over the prestretched radius
    # (height w from v = pi w (3 a^2 + w^2) / 6) already stretches the apex past the Gent limit
    # (I/J_lim = 1.04); the membrane cannot hold this volume, so the answer is gent_limit.
    a, volume = design.prestretch, design.volume * design.prestretch**3
    w = a
    for _ in range(50):
        w -= (math.pi * w * (3.0 * a * a + w * w) / 6.0 - volume) / (0.5 * math.pi * (a * a + w * w))
    apex = a * math.sqrt(1.0 + (w / a) ** 2)
    assert (2.0 * apex**2 + apex**-4 - 3.0) / design.jlim > 1.0
    rest = delens.rest_state(design)
    assert rest.status == "gent_limit" and math.isnan(rest.rho_over_a)


def test_converged_failure_states_satisfy_the_equations():
    for design in (BASE, delens.Design(prestretch=2.096717663465707, volume=2.665749802669284, size=5.071099937674241, jlim=60)):
        # At the fixed default mesh (the residual is that mesh's); the second design is one the
        # accuracy target refines, where the 2x mesh ends in an electromechanical instability.
        failure = delens.failure_limit(design, settings=delens.Settings(rtol=None))
        assert failure.status == "converged"
        residual = _scaled_residual(design, failure.apex_stretch, failure.pressure, failure.frame_stretch, failure.voltage)
        assert residual <= 1e-9


def test_to_series_keeps_numbers_numeric_and_to_frame_keeps_dtypes():
    import pandas as pd

    results = [delens.failure_limit(delens.Design(p, 0.16, 2.76)) for p in (3.0, 4.0)]
    series = results[0].to_series()
    assert isinstance(series["voltage"], float) and isinstance(series["newton_iterations"], int)
    assert isinstance(series["success"], bool) and isinstance(series["status"], str)
    frame = pd.concat([r.to_frame() for r in results], ignore_index=True)
    assert frame["voltage"].dtype == np.float64 and frame["newton_iterations"].dtype == np.int64
    assert frame["success"].dtype == bool
    table = pd.DataFrame([r.to_series() for r in results])
    assert table["voltage"].dtype == np.float64 and table["newton_iterations"].dtype == np.int64
    state = delens.rest_state(delens.Design(4.0, 0.16, 2.76))
    assert state.to_frame()["rho_over_a"].dtype == np.float64 and state.to_frame().shape[0] == 1


def test_one_name_for_the_error_estimate_in_results_and_columns():
    """Issue 20, item 13: the accuracy estimate is ``estimated_error`` everywhere; the raw embedded
    RK estimate is ``embedded_error``; ``error_estimate`` (the old second name) is nowhere."""
    import dataclasses

    from delens.optics.result import OpticalPerformance
    from delens.solver import FailureLimit, State
    from delens.sweep.schema import schema

    names = [f.name for cls in (State, FailureLimit, OpticalPerformance) for f in dataclasses.fields(cls)]
    for output in ("table", "curves", "lens_profiles", "actuator_profiles"):
        names += schema(output, optics=True).names
    assert "error_estimate" not in names
    assert {"estimated_error", "embedded_error"} <= set(names)
    for cls in (State, FailureLimit):
        fields = {f.name for f in dataclasses.fields(cls)}
        assert {"estimated_error", "embedded_error"} <= fields, cls.__name__
