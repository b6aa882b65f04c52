"""Every hyperelastic model through the whole solve (issue 21): delens's failure limit against the
scipy baseline (:mod:`delens.reference`, solving the same model with its own integrator and root
finder) on designs drawn over the census domain, and the energy identity dG/dV = P of the
equilibria of each model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import simpson

import delens
from delens._core.material import material_actuator_energy, membrane_energy
from delens.materials import Material
from delens.reference import scipy_baseline as baseline
from delens.studies import census

OTHER_MODELS = ("mooney_rivlin", "arruda_boyce", "ogden")
#: The accuracy target of the default settings (``Settings.rtol``).
TARGET = 1e-6
FINE = delens.Settings(steps=400, actuator_steps=400, rtol=None)

MATERIALS = {
    "mooney_rivlin": Material("mr", "mooney_rivlin", {"c1_pa": 0.4, "c2_pa": 0.1}, relative_permittivity=1.0),
    "arruda_boyce": delens.materials.VHB4910_ARRUDA_BOYCE,
    # Ogden's three-term fit to Treloar's rubber (MPa): 0.63/1.3, 0.0012/5, -0.01/-2.
    "ogden": Material(
        "treloar",
        "ogden",
        {"mu_1_pa": 0.63e6, "alpha_1": 1.3, "mu_2_pa": 0.0012e6, "alpha_2": 5.0, "mu_3_pa": -0.01e6, "alpha_3": -2.0},
        relative_permittivity=1.0,
    ),
}


def _moderate_designs(model: str, count: int = 12):
    """The first ``count`` census draws of ``model`` with v/a^3 < 1 and 1.3 < B/A < 8, where both
    solvers take seconds, not minutes (the first draw, b/B 1.99, v/a^3 0.0024, B/A 1.18, ends in
    the EMI after ~100 s of delens for Ogden and Mooney-Rivlin: a hard design of issue 25)."""
    drawn = census.draw_designs(60, seed=11, model=model)
    return drawn[(drawn.volume < 1.0) & (drawn["size"] > 1.3) & (drawn["size"] < 8.0)].head(count)


@pytest.mark.slow
@pytest.mark.parametrize("model", OTHER_MODELS)
def test_failure_limits_agree_with_the_scipy_baseline_on_twelve_designs(model):
    designs = _moderate_designs(model)
    assert len(designs) == 12
    compared = 0
    for row in designs.itertuples():
        design = census.design_of(row)
        ours = delens.failure_limit(design)
        reference = baseline.failure_limit(design, rtol=1e-10)
        assert ours.status in ("converged", "inaccurate", "no_failure_found", "locking_stretch"), (row.design, ours.status)
        if ours.status != "converged" or reference.status != "converged":
            continue
        compared += 1
        assert ours.mode == reference.mode, row.design
        for name in ("voltage", "rho0_over_a", "rho_min_over_a"):
            mine, theirs = getattr(ours, name), getattr(reference, name)
            assert abs(mine - theirs) <= TARGET * abs(theirs), (row.design, name, mine, theirs)
    assert compared >= 10, compared


def _free_energy(design, voltage):
    """G over (mu H A^2) of the equilibrium at ``voltage``: both lens layers plus the actuator,
    with the model's own strain energy (docs/model.md, "Checks")."""
    state = delens.equilibrium(design, voltage, profiles=True, settings=FINE)
    assert state.solved, state.status
    lens, act = state.lens_profile, state.actuator_profile
    material = design.kernel_material
    w_lens = np.array([membrane_energy(a, b, material) for a, b in zip(lens["l1"], lens["l2"])])
    w_act = np.array([material_actuator_energy(a, b, voltage, material) for a, b in zip(act["l1"], act["l2"])])
    apex = membrane_energy(state.apex_stretch, state.apex_stretch, material) * lens["R"][0] ** 2 / 2
    energy = 2 * math.pi * (apex + simpson(w_lens * lens["R"], x=lens["R"]) + simpson(w_act * act["R"], x=act["R"]))
    return energy, state.pressure


@pytest.mark.parametrize("model", OTHER_MODELS)
@pytest.mark.parametrize("fraction", [0.0, 0.6])
def test_energy_derivative_is_the_pressure_for_every_model(model, fraction):
    """dG/dV = P at fixed phi (V = 2 v / A^3), at rest and at 0.6 of the model's failure voltage."""
    material = MATERIALS[model]
    base = delens.Design(prestretch=3.0, volume=0.16, size=2.76, material=material)
    failure = delens.failure_limit(base)
    assert failure.status == "converged"
    voltage = fraction * failure.voltage
    delta = 1e-3
    up = delens.Design(prestretch=3.0, volume=0.16 * (1 + delta), size=2.76, material=material)
    down = delens.Design(prestretch=3.0, volume=0.16 * (1 - delta), size=2.76, material=material)
    g_up, _ = _free_energy(up, voltage)
    g_down, _ = _free_energy(down, voltage)
    _, pressure = _free_energy(base, voltage)
    dv = 2 * (up.cap_volume - down.cap_volume)
    assert (g_up - g_down) / dv == pytest.approx(pressure, rel=1e-6)


def test_census_draws_share_the_geometry_across_models_and_are_valid():
    gent = census.draw_designs(200)
    for model in OTHER_MODELS:
        drawn = census.draw_designs(200, model=model)
        assert drawn.equals(census.draw_designs(200, model=model))  # reproducible
        for column in ("prestretch", "volume", "size"):
            assert np.array_equal(drawn[column].to_numpy(), gent[column].to_numpy())
        assert (drawn.model == model).all() and np.isinf(drawn.jlim).all()
        for row in drawn.itertuples():
            design = census.design_of(row)  # raises ValueError on an invalid design
            assert design.model == model
    locking = census.draw_designs(200, model="arruda_boyce")
    assert all(lam > census.chain_stretch(p) for p, lam in zip(locking.prestretch, locking.locking_stretch))
    with pytest.raises(ValueError, match="model must be one of"):
        census.draw_designs(5, model="nosuch")
