"""Gent stresses (eq 16) and the ideal-dielectric Maxwell terms (eq 11) against finite differences."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from delens._core.material import actuator_energy, actuator_stresses, gent_energy, gent_stresses

stretch = st.floats(0.5, 5.0)


def _central(f, x, h=1e-6):
    return (f(x + h) - f(x - h)) / (2 * h)


@settings(max_examples=60, deadline=None)
@given(l1=stretch, l2=stretch, phi=st.floats(0.0, 0.5))
def test_stresses_are_energy_derivatives(l1, l2, phi):
    inverse_jlim = 1.0 / 120.0
    assume(gent_stresses(l1, l2, inverse_jlim)[5] >= 0.2)  # stay clear of the lock-up
    s1, s2, s11, s12, s22, _ = actuator_stresses(l1, l2, phi, inverse_jlim)
    scale = 1.0 + abs(s1) + abs(s2)
    assert s1 == pytest.approx(_central(lambda x: actuator_energy(x, l2, phi, inverse_jlim), l1), abs=1e-6 * scale)
    assert s2 == pytest.approx(_central(lambda x: actuator_energy(l1, x, phi, inverse_jlim), l2), abs=1e-6 * scale)
    d_scale = 1.0 + abs(s11) + abs(s12) + abs(s22)
    assert s11 == pytest.approx(_central(lambda x: actuator_stresses(x, l2, phi, inverse_jlim)[0], l1), abs=1e-6 * d_scale)
    assert s12 == pytest.approx(_central(lambda x: actuator_stresses(l1, x, phi, inverse_jlim)[0], l2), abs=1e-6 * d_scale)
    assert s12 == pytest.approx(_central(lambda x: actuator_stresses(x, l2, phi, inverse_jlim)[1], l1), abs=1e-6 * d_scale)
    assert s22 == pytest.approx(_central(lambda x: actuator_stresses(l1, x, phi, inverse_jlim)[1], l2), abs=1e-6 * d_scale)


def test_large_jlim_agrees_with_neo_hookean():
    for l1, l2 in ((1.0, 1.0), (2.0, 3.0), (4.0, 4.0), (0.7, 1.9)):
        gent = np.array(gent_stresses(l1, l2, 1e-12)[:5])
        neo = np.array(gent_stresses(l1, l2, 0.0)[:5])
        np.testing.assert_allclose(gent, neo, rtol=1e-9, atol=1e-10)
        invariant = l1**2 + l2**2 + 1 / (l1 * l2) ** 2 - 3
        assert gent_energy(l1, l2, 0.0) == pytest.approx(0.5 * invariant, rel=1e-15)
        assert gent_energy(l1, l2, 1e-12) == pytest.approx(0.5 * invariant, rel=1e-9)


def test_neo_hookean_closed_form():
    s1, s2, *_ = gent_stresses(2.0, 3.0, 0.0)
    assert s1 == pytest.approx(2.0 - 1.0 / (8.0 * 9.0))
    assert s2 == pytest.approx(3.0 - 1.0 / (4.0 * 27.0))


def test_true_stress_is_gent_minus_field_squared():
    """eq 11 with eq 14: true stress l1 s1 = l1 dW/dl1 - (phi l1 l2)^2."""
    l1, l2, phi = 3.0, 4.0, 0.3
    gent = gent_stresses(l1, l2, 1 / 120)[0]
    actuated = actuator_stresses(l1, l2, phi, 1 / 120)[0]
    assert l1 * actuated == pytest.approx(l1 * gent - (phi * l1 * l2) ** 2, rel=1e-14)


def test_gent_limit_is_flagged():
    assert gent_stresses(8.0, 8.0, 1 / 120)[5] < 0.0
    assert math.isinf(gent_energy(8.0, 8.0, 1 / 120))


def test_kernel_material_is_a_tuple_of_floats():
    """The kernels take the material as a value (a tuple), not a reference-counted array: every
    RHS evaluation passes it on (issue 21's Gent-path regression was the array's reference count)."""
    import delens
    from delens import materials
    from delens._core.material import MATERIAL_PARAMETERS

    for material in (delens.Design(4.0, 0.16, 2.76).kernel_material, materials.VHB4910_ARRUDA_BOYCE.kernel_parameters()):
        assert isinstance(material.parameters, tuple) and len(material.parameters) == MATERIAL_PARAMETERS
        assert all(type(p) is float for p in material.parameters)
    assert delens.Design(4.0, 0.16, 2.76).kernel_material.parameters[0] == 1.0 / 120.0


def test_material_parameters_pads_and_rejects_too_many():
    from delens._core.codes import Model
    from delens._core.material import MATERIAL_PARAMETERS, material_parameters

    record = material_parameters(Model.MOONEY_RIVLIN, np.array([0.4, 0.1]))
    assert record.model == int(Model.MOONEY_RIVLIN) and record.parameters == (0.4, 0.1) + (0.0,) * (MATERIAL_PARAMETERS - 2)
    with pytest.raises(ValueError, match="at most 8 parameters, got 9"):
        material_parameters(Model.OGDEN, [1.0] * 9)


def test_record_material_reads_a_material_record():
    """A MATERIAL_DTYPE record inside a kernel gives the record Python builds, and the same
    stresses for every model."""
    import numba

    from delens import materials
    from delens._core.material import membrane_stresses, record_material
    from delens._core.records import MATERIAL_DTYPE

    @numba.njit
    def through_record(records, i, l1, l2):
        material = record_material(records[i])
        return material, membrane_stresses(l1, l2, material)

    user = (
        materials.Material("mr", "mooney_rivlin", {"c1_pa": 120e3, "c2_pa": 10e3}, relative_permittivity=2.8),
        materials.Material(
            "o", "ogden", {"mu_1_pa": 1e5, "alpha_1": 2.0, "mu_2_pa": 1e3, "alpha_2": -2.0}, relative_permittivity=3
        ),
    )
    kernel_materials = [m.kernel_parameters() for m in (*materials.LIBRARY.values(), *user)]
    records = np.zeros(len(kernel_materials), MATERIAL_DTYPE)
    for i, material in enumerate(kernel_materials):
        records[i] = material
    for i, material in enumerate(kernel_materials):
        again, stresses = through_record(records, i, 1.7, 1.3)
        assert tuple(again) == tuple(material)
        assert stresses == membrane_stresses(1.7, 1.3, material)
