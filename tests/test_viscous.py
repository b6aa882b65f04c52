"""The viscoelastic constitutive kernels (docs/model.md, "Viscoelastic creep"), checked against
independent reasons: the elastic limit, finite differences of the branch energy, the exact
solution of the relaxation ODE, the scipy solution of the membrane point (solve_ivp Radau,
rtol 1e-10) through a loss of tension, the observed order in time, the energy balance and the
dissipation, the relaxed and the instantaneous limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from delens._core.material import actuator_stresses, gent_energy
from delens._core.viscous import (
    SERIES_BELOW,
    branch_energy,
    branch_stresses,
    complete_state,
    dissipation_rate,
    history_state,
    relaxation_weights,
    relaxed_state,
    viscous_stresses,
)
from delens.reference.viscous_point import nominal_stresses, point_history
from delens.viscoelastic import (
    WANG_2016_VHB4910,
    WANG_2016_VHB4910_EQUILIBRIUM_PA,
    ViscousBranches,
    membrane_point_creep,
    point_material,
)
from delens.voltage_program import VoltageProgram

BRANCHES = WANG_2016_VHB4910.array(WANG_2016_VHB4910_EQUILIBRIUM_PA)  # moduli over G_eq, times in s
JLIM = 120.0
PRESTRETCH = 3.0
GENT = point_material(jlim=JLIM)


def some_state(seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.05, 2.0, size=(3, 3))


def elastic_point_stretch(voltage, jlim=JLIM, prestretch=PRESTRETCH, moduli=None, frozen=None):
    """The equibiaxial point's stretch at ``voltage`` by brentq on the 3-D form (reference module):
    equilibrium network only, or with branches frozen at the state ``frozen``."""
    moduli = np.zeros(0) if moduli is None else moduli
    a = np.zeros((0, 3)) if frozen is None else frozen
    load = nominal_stresses(prestretch, prestretch, 0.0, jlim, np.zeros((0, 3)), np.zeros(0))[0]

    def residual(l1):
        return nominal_stresses(l1, l1, voltage, jlim, a, moduli)[0] - load

    return brentq(residual, prestretch * 0.5, prestretch * 1.9, xtol=1e-15, rtol=1e-15)


# -- the constitutive kernels ----------------------------------------------------------------


def test_zero_branch_moduli_give_the_elastic_stresses_exactly():
    zero = BRANCHES.copy()
    zero[:, 0] = 0.0
    state = some_state()
    for l1, l2, phi in [(3.0, 3.0, 0.0), (3.4, 2.9, 0.2), (1.2, 5.0, 0.05)]:
        assert branch_stresses(l1, l2, state, zero) == (0.0, 0.0, 0.0, 0.0, 0.0)
        assert viscous_stresses(l1, l2, phi, GENT, state, zero) == actuator_stresses(l1, l2, phi, 1.0 / JLIM)


@pytest.mark.parametrize("l1, l2", [(3.0, 3.0), (3.7, 2.2), (1.1, 4.5)])
def test_branch_stresses_are_the_energy_derivatives(l1, l2):
    state = some_state(1)
    s1, s2, s11, s12, s22 = branch_stresses(l1, l2, state, BRANCHES)
    h = 1e-5

    def fd(f, i):
        dl = np.array([h, 0.0]) if i == 0 else np.array([0.0, h])
        return (f(l1 + dl[0], l2 + dl[1]) - f(l1 - dl[0], l2 - dl[1])) / (2 * h)

    energy = lambda x, y: branch_energy(x, y, state, BRANCHES)  # noqa: E731
    assert fd(energy, 0) == pytest.approx(s1, rel=1e-8, abs=1e-8)
    assert fd(energy, 1) == pytest.approx(s2, rel=1e-8, abs=1e-8)
    assert fd(lambda x, y: branch_stresses(x, y, state, BRANCHES)[0], 0) == pytest.approx(s11, rel=1e-8, abs=1e-8)
    assert fd(lambda x, y: branch_stresses(x, y, state, BRANCHES)[0], 1) == pytest.approx(s12, rel=1e-8, abs=1e-8)
    assert fd(lambda x, y: branch_stresses(x, y, state, BRANCHES)[1], 0) == pytest.approx(s12, rel=1e-8, abs=1e-8)
    assert fd(lambda x, y: branch_stresses(x, y, state, BRANCHES)[1], 1) == pytest.approx(s22, rel=1e-8, abs=1e-8)
    # and the 3-D Cauchy form of the reference module gives the same membrane stresses
    total = viscous_stresses(l1, l2, 0.13, GENT, state, BRANCHES)
    assert nominal_stresses(l1, l2, 0.13, JLIM, state, BRANCHES[:, 0]) == pytest.approx(total[:2], rel=1e-13)


def test_relaxation_weights_limits_and_continuity():
    assert relaxation_weights(0.0, 0.6) == (1.0, 0.0, 0.0)
    assert relaxation_weights(5.0, math.inf) == (1.0, 0.0, 0.0)
    assert relaxation_weights(math.inf, 0.6) == (0.0, 0.0, 1.0)
    for x in (1e-12, 1e-6, 0.3, 7.0, 800.0):
        decay, w_start, w_end = relaxation_weights(x, 1.0)
        assert w_start >= 0.0 and w_end >= 0.0 and decay >= 0.0
        assert decay + w_start + w_end == pytest.approx(1.0, abs=2e-16)
    below = relaxation_weights(SERIES_BELOW * (1 - 1e-9), 1.0)
    above = relaxation_weights(SERIES_BELOW * (1 + 1e-9), 1.0)
    assert np.allclose(below, above, rtol=1e-8, atol=1e-15)


def test_update_is_exact_for_a_forcing_linear_in_time():
    """da/dt = (f - a)/tau with f linear in t has a closed form; the update reproduces it."""
    tau, dt, a0, f0, f1 = 0.7, 2.3, 0.4, 0.1, 0.25
    slope = (f1 - f0) / dt
    # a(t) = f(t) - tau slope + (a0 - f0 + tau slope) e^{-t/tau}
    exact = f1 - tau * slope + (a0 - f0 + tau * slope) * math.exp(-dt / tau)
    decay, w_start, w_end = relaxation_weights(dt, tau)
    assert decay * a0 + w_start * f0 + w_end * f1 == pytest.approx(exact, rel=1e-14)


def test_the_stress_free_part_of_the_update():
    """The stresses after the update equal those at the history state (the end forcing carries
    no stress), and a relaxed state carries none."""
    state = some_state(2)
    history = np.empty_like(state)
    done = np.empty_like(state)
    history_state(state, 3.0, 3.1, 0.8, BRANCHES, history)
    complete_state(history, 3.3, 2.9, 0.8, BRANCHES, done)
    assert np.allclose(
        branch_stresses(3.3, 2.9, done, BRANCHES)[:2], branch_stresses(3.3, 2.9, history, BRANCHES)[:2], rtol=1e-13, atol=1e-13
    )

    # so the stress after the step, as a function of the step's end stretch, has the derivatives
    # taken at the history state (the tangent of the quasi-static solve)
    def stress_after(l1, l2):
        complete_state(history, l1, l2, 0.8, BRANCHES, done)
        return np.array(branch_stresses(l1, l2, done, BRANCHES)[:2])

    h = 1e-6
    d1 = (stress_after(3.3 + h, 2.9) - stress_after(3.3 - h, 2.9)) / (2 * h)
    d2 = (stress_after(3.3, 2.9 + h) - stress_after(3.3, 2.9 - h)) / (2 * h)
    _, _, s11, s12, s22 = branch_stresses(3.3, 2.9, history, BRANCHES)
    assert np.allclose([d1[0], d1[1], d2[1]], [s11, s12, s22], rtol=1e-7)
    relaxed = np.empty_like(state)
    relaxed_state(3.3, 2.9, BRANCHES, relaxed)
    assert np.allclose(branch_stresses(3.3, 2.9, relaxed, BRANCHES)[:2], 0.0, atol=1e-14)
    assert branch_energy(3.3, 2.9, relaxed, BRANCHES) == pytest.approx(0.0, abs=1e-14)
    assert dissipation_rate(3.3, 2.9, relaxed, BRANCHES) == pytest.approx(0.0, abs=1e-14)


# -- the membrane point against scipy ---------------------------------------------------------


def compare_with_scipy(program, hoop, steps, first_step):
    t, v = program.grid(steps=steps, first_step=first_step)
    ours = membrane_point_creep(t, v, BRANCHES, PRESTRETCH, hoop_stretch=hoop, jlim=JLIM)
    assert (ours.status == "converged").all()
    last_at_its_time = np.r_[np.diff(t) > 0.0, True]  # at a jump's time, the node after it
    keep = np.flatnonzero(last_at_its_time & (np.arange(len(t)) > 0))
    l1, s2 = point_history(program.times, program.voltages, PRESTRETCH, hoop, JLIM, BRANCHES[:, 0], BRANCHES[:, 1], t[keep])
    return ours.iloc[keep], l1, s2


def test_equibiaxial_point_step_and_hold_agrees_with_scipy():
    ours, l1, _ = compare_with_scipy(VoltageProgram.step(0.12, 200.0), None, 2000, 1e-4)
    error = np.abs(ours.l1.to_numpy() - l1)
    assert error.max() < 1e-6, error.max()
    assert ours.l1.iloc[-1] > ours.l1.iloc[0] + 0.1  # it creeps: the test is not of a still point


def test_equibiaxial_point_ramp_and_hold_agrees_with_scipy():
    program = VoltageProgram.table((0.0, 10.0, 10.0, 60.0), (0.0, 0.15, 0.1, 0.1))  # ramp, a drop, a hold
    ours, l1, _ = compare_with_scipy(program, None, 2000, 1e-3)
    error = np.abs(ours.l1.to_numpy() - l1)
    assert error.max() < 1e-6, error.max()


def test_hoop_fixed_point_agrees_with_scipy_through_loss_of_tension():
    ours, l1, s2 = compare_with_scipy(VoltageProgram.step(0.25, 100.0), PRESTRETCH, 2000, 1e-4)
    assert np.abs(ours.l1.to_numpy() - l1).max() < 1e-6
    assert np.abs(ours.s2.to_numpy() - s2).max() < 1e-6
    # the hoop stress starts positive and crosses zero during the hold, at the same time in both
    assert ours.s2.iloc[0] > 1.0 and ours.s2.iloc[-1] < 0.0
    t = ours.t.to_numpy()

    def crossing(s):
        i = int(np.flatnonzero(s < 0.0)[0])
        return t[i - 1] - s[i - 1] * (t[i] - t[i - 1]) / (s[i] - s[i - 1])

    # (s2 falls slowly there, ~0.01 per s: a 1e-6 difference in s2 moves the crossing by ~1e-4 s)
    assert crossing(ours.s2.to_numpy()) == pytest.approx(crossing(s2), rel=1e-5)


def test_observed_order_in_time_is_two():
    program = VoltageProgram.step(0.12, 100.0)
    exact = point_history(
        program.times, program.voltages, PRESTRETCH, None, JLIM, BRANCHES[:, 0], BRANCHES[:, 1], [1.0, 10.0, 100.0]
    )[0]
    errors = []
    for steps in (400, 800, 1600):
        t, v = program.grid(steps=steps)  # uniform: dt = 0.25, 0.125, 0.0625 s (tau_1 = 0.61 s)
        ours = membrane_point_creep(t, v, BRANCHES, PRESTRETCH, jlim=JLIM)
        at = [int(np.argmin(np.abs(t - target))) for target in (1.0, 10.0, 100.0)]
        assert np.allclose(t[at], [1.0, 10.0, 100.0], rtol=1e-12)
        errors.append(np.abs(ours.l1.to_numpy()[at] - exact).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 1.8) & (orders < 2.3)), (errors, orders)


def test_time_steps_far_above_the_shortest_relaxation_time_are_stable():
    program = VoltageProgram.step(0.12, 3000.0)
    t, v = program.grid(steps=50)  # dt = 60 s = 100 tau_1
    ours = membrane_point_creep(t, v, BRANCHES, PRESTRETCH, jlim=JLIM)
    creep = ours.l1.to_numpy()[1:]
    assert (ours.status == "converged").all()
    assert np.all(np.diff(creep) >= -1e-15)  # monotone: no oscillation
    assert creep[-1] == pytest.approx(elastic_point_stretch(0.12), rel=1e-10)


def test_energy_balance_and_non_negative_dissipation():
    """Work in = stored + dissipated over every step of a hold, and over the whole history the
    dissipated energy equals the integral of the dissipation rate; the rate is >= 0 at every
    step (the update keeps every internal variable positive)."""
    program = VoltageProgram.step(0.12, 200.0)
    t, v = program.grid(steps=4000, first_step=1e-4)
    ours = membrane_point_creep(t, v, BRANCHES, PRESTRETCH, jlim=JLIM)
    state_columns = [c for c in ours.columns if c.startswith("a")]
    assert (ours[state_columns].to_numpy() > 0.0).all()
    assert (ours.dissipation_rate >= 0.0).all() and ours.dissipation_rate.iloc[1] > 0.0
    hold = ours.iloc[1:]  # after the jump: constant voltage
    stretch = hold.l1.to_numpy()
    phi = hold.voltage.to_numpy()
    load = ours.attrs["load"]
    elastic = np.array([gent_energy(x, x, 1.0 / JLIM) for x in stretch])
    stored = elastic + hold.branch_energy.to_numpy()
    dl = np.diff(stretch)
    # dead load on both axes, and the battery's work less the field energy: 2 phi^2 l^3 dl
    work = 2.0 * load * dl + 2.0 * phi[1:] ** 2 * 0.5 * (stretch[1:] ** 3 + stretch[:-1] ** 3) * dl
    dissipated = work - np.diff(stored)
    rate = hold.dissipation_rate.to_numpy()
    integral = 0.5 * (rate[1:] + rate[:-1]) * np.diff(hold.t.to_numpy())
    assert dissipated.sum() == pytest.approx(integral.sum(), rel=1e-4)
    assert np.all(dissipated > -1e-6 * np.abs(integral).max())
    assert np.all(dissipated[:1000] > 0.0)


def test_long_hold_converges_to_the_equilibrium_network():
    for phi in (0.08, 0.12, 0.16):
        t, v = VoltageProgram.step(phi, 3000.0).grid(steps=200, first_step=1e-3)
        ours = membrane_point_creep(t, v, BRANCHES, PRESTRETCH, jlim=JLIM)
        assert ours.l1.iloc[-1] == pytest.approx(elastic_point_stretch(phi), rel=1e-10)


def test_a_step_over_a_vanishing_time_is_the_instantaneous_response():
    frozen = np.tile([1 / PRESTRETCH**2, 1 / PRESTRETCH**2, PRESTRETCH**4], (3, 1))
    for phi in (0.08, 0.16):
        instantaneous = elastic_point_stretch(phi, moduli=BRANCHES[:, 0], frozen=frozen)
        ours = membrane_point_creep(np.array([0.0, 0.0]), np.array([0.0, phi]), BRANCHES, PRESTRETCH, jlim=JLIM)
        assert ours.l1.iloc[1] == pytest.approx(instantaneous, rel=1e-13)
        # and a step over a short but finite time tends to it
        short = membrane_point_creep(np.array([0.0, 1e-9]), np.array([0.0, phi]), BRANCHES, PRESTRETCH, jlim=JLIM)
        assert short.l1.iloc[1] == pytest.approx(instantaneous, rel=1e-8)
        assert short.l1.iloc[1] != ours.l1.iloc[1]


def test_zero_branch_moduli_point_is_the_elastic_point():
    elastic = WANG_2016_VHB4910.scaled(0.0).array(WANG_2016_VHB4910_EQUILIBRIUM_PA)
    t, v = VoltageProgram.table((0.0, 5.0, 5.0, 10.0), (0.0, 0.16, 0.05, 0.05)).grid(steps=10)
    ours = membrane_point_creep(t, v, elastic, PRESTRETCH, jlim=JLIM)
    reference = [elastic_point_stretch(phi) for phi in v]
    assert np.allclose(ours.l1.to_numpy(), reference, rtol=1e-12, atol=0.0)


@pytest.mark.parametrize("model", ["gent", "mooney_rivlin", "arruda_boyce", "ogden"])
def test_zero_branch_moduli_point_is_the_elastic_point_of_each_model(model):
    """The point's equilibrium network is the material record's (the elastic solver's dispatch):
    with the branch moduli 0 its history is, at each voltage, the root of the elastic balance
    ``s1(l, l) - phi^2 l^3 = s1(prestretch)`` of the model (brentq on the material's own stresses)."""
    from delens import materials
    from delens._core.material import material_actuator_stresses, membrane_stresses

    material = {
        "gent": materials.PAPER_VHB,
        "mooney_rivlin": materials.Material("mr", "mooney_rivlin", {"c1_pa": 12e3, "c2_pa": 4e3}, 4.8),
        "arruda_boyce": materials.VHB4910_ARRUDA_BOYCE,
        "ogden": materials.Material("og", "ogden", {"mu_1_pa": 20e3, "alpha_1": 1.6, "mu_2_pa": -0.2e3, "alpha_2": -2.0}, 4.8),
    }[model]
    record = material.kernel_parameters()
    elastic = WANG_2016_VHB4910.scaled(0.0).array(WANG_2016_VHB4910_EQUILIBRIUM_PA)
    t, v = VoltageProgram.table((0.0, 5.0, 5.0, 10.0), (0.0, 0.12, 0.05, 0.05)).grid(steps=6)
    ours = membrane_point_creep(t, v, elastic, PRESTRETCH, material=material)
    load = membrane_stresses.py_func(PRESTRETCH, PRESTRETCH, record)[0]

    def balance(x, phi):
        return material_actuator_stresses.py_func(x, x, phi, record)[0] - load

    reference = [brentq(balance, 2.5, 4.5, args=(phi,), xtol=1e-15, rtol=1e-15) for phi in v]
    assert (ours.status == "converged").all()
    assert np.allclose(ours.l1.to_numpy(), reference, rtol=1e-12, atol=0.0)
    assert ours.l1.iloc[-1] > PRESTRETCH * 1.001  # the voltage moved it


def test_an_unstable_point_snaps_and_says_so():
    """Past the equibiaxial point's fold (neo-Hookean, no strain stiffening) there is no
    quasi-static state: the history ends electromechanical_instability."""
    t, v = VoltageProgram.ramp(0.01, 0.5).grid(steps=100)
    ours = membrane_point_creep(t, v, BRANCHES, PRESTRETCH, jlim=math.inf)
    assert ours.status.iloc[0] == "converged"
    assert ours.status.iloc[-1] == "electromechanical_instability"
    assert ours.l1.isna().iloc[-1]


# -- inputs -------------------------------------------------------------------------------------


def test_programs_and_branches_refuse_bad_input():
    with pytest.raises(ValueError, match="non-decreasing"):
        VoltageProgram.table((0.0, 2.0, 1.0), (0.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="rate"):
        VoltageProgram.ramp(-1.0, 2.0)
    with pytest.raises(ValueError, match="hold"):
        VoltageProgram.step(1.0, 0.0)
    with pytest.raises(ValueError, match="moduli_pa"):
        ViscousBranches((-1.0,), (1.0,))
    with pytest.raises(ValueError, match="relaxation_times_s"):
        ViscousBranches((1.0,), (0.0,))


def test_program_grid_has_every_breakpoint_and_jump():
    program = VoltageProgram.table((0.0, 0.0, 10.0, 10.0, 30.0), (0.0, 1.0, 1.0, 2.0, 2.0))
    t, v = program.grid(steps=5, first_step=0.01)
    assert t[0] == t[1] == 0.0 and list(v[:2]) == [0.0, 1.0]
    jump = np.flatnonzero(t == 10.0)
    assert len(jump) == 2 and list(v[jump]) == [1.0, 2.0]
    assert t[2] == pytest.approx(0.01) and t[-1] == 30.0 and np.all(np.diff(t) >= 0.0)
    assert program.voltage_at(10.0) == 2.0 and program.voltage_at(5.0) == 1.0
