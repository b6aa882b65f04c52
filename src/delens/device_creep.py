"""Creep of a device in physical units: seconds, kilovolts, millimetres, diopters.

``device_creep(device, program_kv)`` runs :func:`delens.creep` on the device's design and
material (any model of the core's material kernels) with the material's Maxwell branches
(:data:`BRANCHES_OF`, in Pa and s) and adds physical columns: ``voltage_kv``, apex radius and
lens diameter in mm, and the paraxial power of the thick biconvex lens in diopters
(:func:`delens.optics.paraxial.thick_lens` with the apex curvature and the centre thickness
``2 x`` the cap height). ``device_hold_limits`` gives the safe voltage (kV) for hold times and
the relaxed and instantaneous failure voltages.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from delens.design import Design
from delens.device import Device
from delens.lens_creep import HOLD_TIME_STEPS, creep
from delens.materials import Material
from delens.optics.paraxial import thick_lens
from delens.viscoelastic import WANG_2016_VHB4910, ViscousBranches
from delens.voltage_program import VoltageProgram

#: The Maxwell branches of a shipped material, by the material's name.
BRANCHES_OF = {"vhb4910_arruda_boyce": WANG_2016_VHB4910}


def device_design(device: Device, material: Material | None = None) -> Design:
    """The dimensionless design of the device's geometry in ``material`` (default the device's):
    :meth:`delens.device.Device.design`, whose ``Design.material`` carries a model other than
    Gent to the kernels (the creep's equilibrium network)."""
    return device.design() if material is None else replace(device, material=material).design()


def device_branches(material: Material, branches: ViscousBranches | None = None) -> np.ndarray:
    """The kernels' branch array of ``material``: moduli over its mu, times in s."""
    if branches is None:
        if material.name not in BRANCHES_OF:
            raise ValueError(f"material {material.name!r} has no viscous branches on record; give branches=")
        branches = BRANCHES_OF[material.name]
    return branches.array(material.shear_modulus_pa)


def kv_per_voltage(device: Device, material: Material) -> float:
    """kV of a dimensionless voltage of 1: ``H sqrt(mu/eps)`` of ``material``."""
    return device.thickness_mm * 1e-3 * material.field_scale_v_per_m * 1e-3


def _kilovolt_program(program_kv: VoltageProgram, scale: float) -> VoltageProgram:
    return VoltageProgram(program_kv.times, tuple(v / scale for v in program_kv.voltages))


def device_creep(
    device: Device,
    program_kv: VoltageProgram,
    *,
    material: Material | None = None,
    branches: ViscousBranches | None = None,
    steps: int = 100,
    first_step=None,
):
    """The device (its geometry in ``material``, default its own) over a program in kV and s:
    :func:`delens.creep`'s columns with ``voltage_kv``, ``apex_radius_mm``, ``lens_diameter_mm``
    and ``power_diopters`` (paraxial)."""
    material = device.material if material is None else material
    scale = kv_per_voltage(device, material)
    frame = creep(
        device_design(device, material),
        _kilovolt_program(program_kv, scale),
        device_branches(material, branches),
        steps=steps,
        first_step=first_step,
    )
    a = device.lens_radius_mm
    reference = device.reference_lens_radius_mm
    frame.insert(1, "voltage_kv", frame.voltage * scale)
    frame["apex_radius_mm"] = frame.rho_over_a * a
    frame["lens_diameter_mm"] = 2.0 * frame.lens_radius_over_a * a
    frame["power_diopters"] = [
        thick_lens(1.0 / rho, 2.0 * height * reference, device.refractive_index, device.medium_index)[0] * 1e3
        if math.isfinite(rho)
        else math.nan
        for rho, height in zip(frame.apex_radius_mm, frame.apex_height_over_a * a)
    ]
    return frame


def device_hold_limits(
    device: Device,
    holds,
    *,
    material: Material | None = None,
    branches: ViscousBranches | None = None,
    steps: int = HOLD_TIME_STEPS,
):
    """The relaxed (equilibrium network, :func:`delens.failure_limit`) and the instantaneous
    (every internal variable frozen at rest, :func:`delens.lens_creep.instantaneous_failure`)
    failure voltages and the safe step voltage for each hold time (s; all holds at once,
    :func:`delens.lens_creep.hold_limits` on ``steps`` time steps), in kV, with the apex radius
    (mm) at the failure or at the end of the hold: a dict."""
    from delens.lens_creep import CREEP_SETTINGS, hold_limits, instantaneous_failure
    from delens.solver import failure_limit

    material = device.material if material is None else material
    scale = kv_per_voltage(device, material)
    design = device_design(device, material)
    array = device_branches(material, branches)
    relaxed = failure_limit(design, settings=CREEP_SETTINGS)
    instantaneous, _shots = instantaneous_failure(design, array, relaxed.voltage)
    limits = hold_limits(design, [float(h) for h in holds], array, steps=steps, relaxed_voltage=relaxed.voltage)
    rows = [
        {
            "hold_s": hold,
            "voltage_kv": limits.voltage[k] * scale,
            "mode": limits.mode[k],
            "apex_radius_mm": limits.rho_min_over_a[k] * device.lens_radius_mm,
        }
        for k, hold in enumerate(limits.holds)
    ]
    return {
        "relaxed_kv": relaxed.voltage * scale,
        "relaxed_mode": relaxed.mode,
        "relaxed_apex_radius_mm": relaxed.rho_min_over_a * device.lens_radius_mm,
        "instantaneous_kv": instantaneous.voltage * scale,
        "instantaneous_mode": instantaneous.mode,
        "instantaneous_apex_radius_mm": instantaneous.rho_over_a * device.lens_radius_mm,
        "holds": rows,
        "kv_per_voltage": scale,
    }
