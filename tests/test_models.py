"""The hyperelastic models beyond Gent (Mooney-Rivlin, Arruda-Boyce, Ogden): stresses against
the complex-step derivative of independently written strain energies, stress derivatives against
8th-order central differences, the neo-Hookean limits, locking, the inverse Langevin function
against 60-digit decimal arithmetic, and the material library."""

from __future__ import annotations

import cmath
import math
from decimal import Decimal, getcontext

import numpy as np
import pytest

from delens import materials
from delens._core import material as m
from delens._core.codes import Model
from delens._core.langevin import inverse_langevin, inverse_langevin_and_slope, langevin, langevin_slope, log_sinhc

STRETCHES = [(1.0, 1.0), (1.3, 0.9), (2.0, 3.0), (4.0, 4.0), (0.7, 1.9), (3.2, 1.1), (5.5, 4.5)]


def kernel(model, values):
    p = np.zeros(m.MATERIAL_PARAMETERS)
    p[: len(values)] = values
    return m.MaterialParameters(model, p)


NEO = kernel(Model.GENT, [0.0])
MATERIALS = {
    "gent": kernel(Model.GENT, [1.0 / 120.0]),
    "mooney_rivlin": kernel(Model.MOONEY_RIVLIN, [0.4, 0.1]),
    "arruda_boyce": materials.VHB4910_ARRUDA_BOYCE.kernel_parameters(),
    "ogden_1": kernel(Model.OGDEN, [1, 1.0, 2.0]),
    # Ogden's fit to Treloar's rubber (mu_p in MPa: 0.63, 0.0012, -0.01; alpha 1.3, 5, -2), over its mu = 0.4225 MPa
    "ogden_3": kernel(Model.OGDEN, [3, 0.63 / 0.4225, 1.3, 0.0012 / 0.4225, 5.0, -0.01 / 0.4225, -2.0]),
}


# --- independent energies (complex arithmetic, written from the textbook forms) ---------------


def _inverse_langevin_complex(x):
    b = x * (3 - x * x) / (1 - x * x)  # Cohen's start, then Newton in complex arithmetic
    for _ in range(60):
        f = 1 / cmath.tanh(b) - 1 / b - x
        slope = 1 / (b * b) - 1 / cmath.sinh(b) ** 2
        b = b - f / slope
    return b


def energy(name, l1, l2):
    p = MATERIALS[name].parameters
    i1 = l1 * l1 + l2 * l2 + 1 / (l1 * l1 * l2 * l2)
    if name == "gent":
        return -0.5 * 120.0 * cmath.log(1 - (i1 - 3) / 120.0)
    if name == "mooney_rivlin":
        i2 = 1 / (l1 * l1) + 1 / (l2 * l2) + l1 * l1 * l2 * l2
        return p[0] * (i1 - 3) + p[1] * (i2 - 3)
    if name == "arruda_boyce":
        locking, g = p[0], p[1]
        x = cmath.sqrt(i1 / 3) / locking
        b = _inverse_langevin_complex(x)
        return g * locking**2 * (x * b + cmath.log(b / cmath.sinh(b)))
    total = 0
    for k in range(int(p[0])):
        mu, a = p[1 + 2 * k], p[2 + 2 * k]
        total += mu / a * (cmath.exp(a * cmath.log(l1)) + cmath.exp(a * cmath.log(l2)) + cmath.exp(-a * cmath.log(l1 * l2)) - 3)
    return total


def complex_step(f, x, h=1e-30):
    return f(complex(x, h)).imag / h


def fd8(f, x, h=1e-3):
    """8th-order central difference."""
    w = (4 / 5, -1 / 5, 4 / 105, -1 / 280)
    return sum(c * (f(x + (k + 1) * h) - f(x - (k + 1) * h)) for k, c in enumerate(w)) / h


@pytest.mark.parametrize("name", sorted(MATERIALS))
@pytest.mark.parametrize("l1,l2", STRETCHES)
def test_stresses_are_the_derivatives_of_the_energy(name, l1, l2):
    material = MATERIALS[name]
    s1, s2, s11, s12, s22, q = m.membrane_stresses(l1, l2, material)
    assert q > 0.0
    scale = 1.0 + abs(s1) + abs(s2)
    assert abs(s1 - complex_step(lambda x: energy(name, x, l2), l1)) <= 1e-13 * scale
    assert abs(s2 - complex_step(lambda x: energy(name, l1, x), l2)) <= 1e-13 * scale
    # the kernel's own energy agrees with the independent one
    assert m.membrane_energy(l1, l2, material) == pytest.approx(
        energy(name, l1, l2).real - energy(name, 1.0, 1.0).real, abs=1e-12 * scale
    )
    d_scale = 1.0 + abs(s11) + abs(s12) + abs(s22)
    assert abs(s11 - fd8(lambda x: m.membrane_stresses(x, l2, material)[0], l1)) <= 1e-9 * d_scale
    assert abs(s12 - fd8(lambda x: m.membrane_stresses(l1, x, material)[0], l2)) <= 1e-9 * d_scale
    assert abs(s12 - fd8(lambda x: m.membrane_stresses(x, l2, material)[1], l1)) <= 1e-9 * d_scale
    assert abs(s22 - fd8(lambda x: m.membrane_stresses(l1, x, material)[1], l2)) <= 1e-9 * d_scale


@pytest.mark.parametrize("name", sorted(MATERIALS))
def test_small_strain_shear_modulus_is_one(name):
    # uniaxial-free check: the equibiaxial stress s1(l, l) ~ 6 mu (l - 1) for every model over its mu
    h = 1e-6
    slope = (m.membrane_stresses(1 + h, 1 + h, MATERIALS[name])[0] - m.membrane_stresses(1 - h, 1 - h, MATERIALS[name])[0]) / (
        2 * h
    )
    assert slope == pytest.approx(6.0, rel=1e-7)


def test_gent_through_the_dispatch_is_bit_identical():
    for l1, l2 in STRETCHES:
        for inverse_jlim in (0.0, 1.0 / 120.0, 1.0 / 30.0):
            assert m.membrane_stresses(l1, l2, kernel(Model.GENT, [inverse_jlim])) == m.gent_stresses(l1, l2, inverse_jlim)


@pytest.mark.parametrize(
    "material",
    [
        kernel(Model.MOONEY_RIVLIN, [0.5 - 1e-12, 1e-12]),
        kernel(Model.MOONEY_RIVLIN, [0.5, 0.0]),
        kernel(Model.ARRUDA_BOYCE, [1e6, 1.0 / float(m.arruda_boyce_modulus_factor(1e6))]),
        kernel(Model.OGDEN, [1, 1.0, 2.0]),
        kernel(Model.OGDEN, [2, 0.5, 2.0, 0.5, 2.0]),
    ],
)
def test_limits_are_neo_hookean(material):
    for l1, l2 in STRETCHES:
        got = np.array(m.membrane_stresses(l1, l2, material)[:5])
        neo = np.array(m.gent_stresses(l1, l2, 0.0)[:5])
        np.testing.assert_allclose(got, neo, rtol=1e-10, atol=1e-10)
        assert m.membrane_energy(l1, l2, material) == pytest.approx(m.gent_energy(l1, l2, 0.0), rel=1e-10, abs=1e-10)


def test_arruda_boyce_locks_at_the_locking_stretch():
    material = kernel(Model.ARRUDA_BOYCE, [3.0, 1.0])
    # equibiaxial l: lambda_bar^2 = (2 l^2 + l^-4)/3 reaches 9 near l = 3.674
    below = m.membrane_stresses(3.6, 3.6, material)
    beyond = m.membrane_stresses(3.7, 3.7, material)
    assert below[5] > 0.0 and math.isfinite(below[0])
    assert -math.inf < beyond[5] <= 0.0  # a finite q <= 0: the locking status, not non_finite
    assert m.membrane_energy(3.7, 3.7, material) == math.inf
    assert math.isnan(m.membrane_stresses(math.nan, 2.0, material)[5])  # NaN stretch: non_finite
    # the stress stiffens without bound towards locking
    assert m.membrane_stresses(3.673, 3.673, material)[0] > 20 * m.membrane_stresses(3.0, 3.0, material)[0]


def test_models_without_locking_report_non_finite_states():
    for name in ("mooney_rivlin", "ogden_3"):
        assert math.isnan(m.membrane_stresses(math.nan, 2.0, MATERIALS[name])[5])
        assert m.membrane_stresses(2.0, 3.0, MATERIALS[name])[5] == 1.0


# --- the inverse Langevin function -------------------------------------------------------------

getcontext().prec = 60


def _langevin_decimal(b):
    b = Decimal(b)
    e = (2 * b).exp()
    return (e + 1) / (e - 1) - 1 / b


def _inverse_decimal(x):
    x = Decimal(x)
    b = 3 * x / (1 - x * x) if x < Decimal("0.5") else 1 / (1 - x)
    for _ in range(200):
        e = (2 * b).exp()
        f = (e + 1) / (e - 1) - 1 / b - x
        sinh2 = ((e - 1) / 2) ** 2 / e
        step = f / (1 / (b * b) - 1 / sinh2)
        b -= step
        if abs(step) < Decimal("1e-45") * b:
            break
    return b


def test_inverse_langevin_to_machine_precision():
    """Against 60-digit values at the double x: within 12 ulp where ``coth b - 1/b`` cancels
    (b near 1/2, x near 0.17), and within 2 ulp from x = 0.95 on, where ``1/(1 - x)`` is the
    inverse to an ulp (the Halley loop before it had 1.7e-13 at 0.9999)."""
    xs = [1e-12, 1e-6, 1e-3, 0.01, 0.1, 0.165, 0.17, 0.3, 0.45, 0.5, 0.7, 0.9 - 1e-12, 0.9, 0.93, 0.95 - 1e-12, 0.95]
    xs += [0.97, 0.99, 0.999, 0.9999, 0.99999]
    for x in xs:
        exact = _inverse_decimal(x)
        error = abs(float((Decimal(inverse_langevin(x)) - exact) / exact))
        assert error <= (4.5e-16 if x >= 0.95 else 3e-15), (x, error)
    assert inverse_langevin(0.0) == 0.0 and inverse_langevin(1.0) == math.inf and math.isnan(inverse_langevin(math.nan))
    assert inverse_langevin(1e-300) == 3e-300


def test_inverse_langevin_slope_is_the_slope_at_the_root():
    for x in (1e-6, 0.1, 0.17, 0.5, 0.89, 0.9, 0.94, 0.95, 0.999):
        b, slope = inverse_langevin_and_slope(x)
        assert slope == pytest.approx(langevin_slope(b), rel=1e-14), x


def test_langevin_pieces_against_decimal():
    for b in (1e-8, 0.1, 0.49, 0.51, 1.0, 3.0, 30.0, 300.0):
        assert langevin(b) == pytest.approx(float(_langevin_decimal(b)), rel=5e-15)
        h = Decimal("1e-25")
        slope = (_langevin_decimal(Decimal(b) + h) - _langevin_decimal(Decimal(b) - h)) / (2 * h)
        assert langevin_slope(b) == pytest.approx(float(slope), rel=5e-14)
        d = Decimal(b)
        exact = (((d.exp() - (-d).exp()) / 2) / d).ln()
        assert log_sinhc(b) == pytest.approx(float(exact), rel=1e-14)


def test_stewart_anand_modulus_factor():
    # the small-strain modulus of the Stewart-Anand form is 1.017 G_eq at lambda_L = 5.99
    assert float(m.arruda_boyce_modulus_factor(5.99)) == pytest.approx(1.0172, abs=5e-5)
    assert materials.VHB4910_ARRUDA_BOYCE.shear_modulus_pa == pytest.approx(15.36e3 * 1.01717487, rel=1e-8)


# --- the library -------------------------------------------------------------------------------


def test_library_records_cite_every_number():
    for material in materials.LIBRARY.values():
        for key in material.constants:
            assert key in material.sources or "constants" in material.sources, (material.name, key)
        assert "relative_permittivity" in material.sources
        if material.breakdown_field_v_per_m is not None:
            assert "breakdown_field_v_per_m" in material.sources
        assert material.describe().startswith(material.name)


def test_the_paper_material_has_the_papers_field_scale():
    vhb = materials.PAPER_VHB
    assert vhb.field_scale_v_per_m == pytest.approx(2.84e7, rel=1e-15)
    assert vhb.shear_modulus_pa == pytest.approx(32e3, rel=0.005)  # the paper's rounded 32 kPa
    assert vhb.permittivity_f_per_m == pytest.approx(3.98e-11, rel=1e-15)
    assert vhb.dimensionless_breakdown_field == pytest.approx(200e6 / 2.84e7, rel=1e-15)
    assert vhb.jlim == 120.0


def test_a_user_material_is_one_call():
    film = materials.Material("film", "mooney_rivlin", {"c1_pa": 120e3, "c2_pa": 10e3}, relative_permittivity=2.8)
    assert film.shear_modulus_pa == 260e3 and film.breakdown_field_v_per_m is None
    assert film.dimensionless_breakdown_field == math.inf
    code, p = film.kernel_parameters()
    assert code == Model.MOONEY_RIVLIN and p[0] + p[1] == pytest.approx(0.5)
    ogden = materials.Material(
        "o", "ogden", {"mu_1_pa": 1e5, "alpha_1": 2.0, "mu_2_pa": 1e3, "alpha_2": -2.0}, relative_permittivity=3
    )
    assert ogden.shear_modulus_pa == pytest.approx(0.5 * (2e5 - 2e3))
    with pytest.raises(ValueError, match="model must be one of"):
        materials.Material("x", "yeoh", {}, relative_permittivity=3)
    with pytest.raises(ValueError, match="needs the constant locking_stretch"):
        materials.Material("x", "arruda_boyce", {"g_eq_pa": 1e4}, relative_permittivity=3)
    with pytest.raises(ValueError, match="relative_permittivity"):
        materials.Material("x", "neo_hookean", {"shear_modulus_pa": 1e4}, relative_permittivity=0.5)
    with pytest.raises(ValueError, match="takes the constants"):
        materials.Material("x", "gent", {"shear_modulus_pa": 1e4, "jm": 3}, relative_permittivity=3)
    with pytest.raises(ValueError, match="material must be one of"):
        materials.get("nope")


def test_a_material_and_a_design_with_it_pickle_for_worker_processes():
    import pickle

    import delens

    for material in materials.LIBRARY.values():
        again = pickle.loads(pickle.dumps(material))
        assert again == material and hash(again) == hash(material) and again.sources == material.sources
    design = delens.Design(prestretch=3.0, volume=0.1, size=2.0, material=materials.VHB4910_ARRUDA_BOYCE)
    assert pickle.loads(pickle.dumps(design)) == design
