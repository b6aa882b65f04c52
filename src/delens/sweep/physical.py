"""The physical columns of a sweep table: a scene's ``[device]`` section (issue 21).

A scene with a ``[material]`` may fix the device's two lengths the dimensionless model leaves
free, and then give grid axes in physical units::

    [material]
    name = "paper_vhb4905"
    [device]
    lens_radius_mm = 3.804        # a: the prestretched lens radius (the length scale of v/a^3, B/A)
    layer_thickness_mm = 0.5      # H/2: each of the two layers before prestretch (kV = phi H sqrt(mu/eps))
    [grid]
    prestretch = [3, 4]
    liquid_volume_ul = [4, 8.81]  # instead of volume: v/a^3 = liquid_volume_ul / a^3
    frame_radius_mm = [10.5]      # instead of size: B/A = b/a

The table then carries both forms: the dimensionless axes and columns as always, and
:data:`FIELDS` beside them (voltages in kV, lengths in mm, the liquid in uL), each computed from
its dimensionless column with the device's scales (``Material.kilovolts_per_voltage``, the
rule of :class:`delens.Device`), so a physical
column is NaN exactly where its dimensionless one is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

#: Grid axes in physical units -> the dimensionless axis each replaces.
PHYSICAL_AXES = {"liquid_volume_ul": "volume", "frame_radius_mm": "size"}
#: The keys of a ``[device]`` section.
DEVICE_KEYS = ("lens_radius_mm", "layer_thickness_mm")

_NAN = "; NaN as its dimensionless column"
FIELDS = [
    ("liquid_volume_ul", pa.float64(), "liquid of one cap in uL (mm^3): volume x a^3"),
    ("frame_radius_mm", pa.float64(), "frame radius b in mm: size x a"),
    ("voltage_kv", pa.float64(), "failure voltage in kV: voltage x H sqrt(mu/eps)" + _NAN),
    ("lt_voltage_kv", pa.float64(), "loss-of-tension voltage in kV" + _NAN),
    ("eb_voltage_kv", pa.float64(), "electrical-breakdown voltage in kV" + _NAN),
    ("emi_voltage_kv", pa.float64(), "electromechanical-instability voltage in kV" + _NAN),
    ("rest_apex_radius_mm", pa.float64(), "apex radius of curvature at rest in mm: rho0_over_a x a" + _NAN),
    ("apex_radius_mm", pa.float64(), "apex radius of curvature at the failure voltage in mm: rho_min_over_a x a" + _NAN),
    ("rest_lens_diameter_mm", pa.float64(), "lens diameter at rest in mm: 2 rest_lens_radius_over_a x a" + _NAN),
    ("lens_diameter_mm", pa.float64(), "lens diameter at the failure voltage in mm: 2 lens_radius_over_a x a" + _NAN),
]
#: kV columns: the dimensionless voltage column each scales.
_KILOVOLTS = {
    "voltage_kv": "voltage",
    "lt_voltage_kv": "lt_voltage",
    "eb_voltage_kv": "eb_voltage",
    "emi_voltage_kv": "emi_voltage",
}
#: mm columns: (the dimensionless column, its factor over a).
_LENGTHS = {
    "rest_apex_radius_mm": ("rho0_over_a", 1.0),
    "apex_radius_mm": ("rho_min_over_a", 1.0),
    "rest_lens_diameter_mm": ("rest_lens_radius_over_a", 2.0),
    "lens_diameter_mm": ("lens_radius_over_a", 2.0),
}


@dataclass(frozen=True)
class DeviceSpec:
    """The device's lengths (mm) and its voltage scale (kV of a dimensionless 1)."""

    lens_radius_mm: float
    layer_thickness_mm: float
    kv_per_voltage: float

    def spec(self) -> dict:
        return {"lens_radius_mm": self.lens_radius_mm, "layer_thickness_mm": self.layer_thickness_mm}


def parse_device(section, material, fail, number) -> DeviceSpec:
    """The :class:`DeviceSpec` of a ``[device]`` table (``fail(where, message)`` raises the
    scene's one-line error, ``number(where, value)`` checks a number)."""
    if material is None:
        fail("[device]", "needs a [material] (its modulus and permittivity set the kV scale)")
    values = {}
    for key in DEVICE_KEYS:
        if key not in section:
            fail(f"[device] {key}", "is required (mm)")
        value = number(f"[device] {key}", section[key])
        if not (0.0 < value < math.inf):
            fail(f"[device] {key}", f"must be in (0, inf) mm, got {value}")
        values[key] = value
    return DeviceSpec(kv_per_voltage=material.kilovolts_per_voltage(values["layer_thickness_mm"]), **values)


def dimensionless_axis(name: str, values: np.ndarray, device: DeviceSpec) -> np.ndarray:
    """The dimensionless axis of a physical one (:data:`PHYSICAL_AXES`)."""
    a = device.lens_radius_mm
    return np.asarray(values, dtype=np.float64) / (a**3 if name == "liquid_volume_ul" else a)


def parameter_columns(device: DeviceSpec, parameters: dict) -> dict:
    """The physical forms of the design's own axes: ``liquid_volume_ul``, ``frame_radius_mm``."""
    a = device.lens_radius_mm
    return {
        "liquid_volume_ul": np.asarray(parameters["volume"], dtype=np.float64) * a**3,
        "frame_radius_mm": np.asarray(parameters["size"], dtype=np.float64) * a,
    }


def columns(device: DeviceSpec, table: dict) -> dict:
    """The :data:`FIELDS` of a table chunk's dimensionless ``table`` columns."""
    a = device.lens_radius_mm
    out = parameter_columns(device, table)
    for name, (column, factor) in _LENGTHS.items():
        if name not in out:
            out[name] = np.asarray(table[column], dtype=np.float64) * (factor * a)
    for name, column in _KILOVOLTS.items():
        out[name] = np.asarray(table[column], dtype=np.float64) * device.kv_per_voltage
    return {name: out[name] for name, _, _ in FIELDS}
