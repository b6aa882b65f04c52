"""A lens device in physical units: millimetres, microlitres, kilovolts, diopters.

``Device`` holds what a designer measures: the material (:mod:`delens.materials`), the thickness
of each of the two membrane layers before prestretch (``H/2``), the equibiaxial prestretch
``b/B``, the radii of the mounted lens ``a`` and of the rigid frame ``b`` (both prestretched,
before the liquid), the liquid volume of one cap and the liquid's refractive index. It maps to
the dimensionless :class:`delens.Design` (:meth:`Device.design`, :meth:`Device.from_design`)
and puts physical columns beside the dimensionless ones (``docs/model.md``, Physical units):

    Phi [kV]   = phi H sqrt(mu/eps),          H = 2 x layer thickness
    lengths    = (x / a) x a [mm],            a = (b/B) A
    E [MV/m]   = e sqrt(mu/eps)
    s [kPa]    = s mu (nominal stresses)
    power [D]  = from the computed lens surface (:func:`delens.optical_performance`)
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np

from delens import materials as materials_module
from delens.design import Design
from delens.materials import Material
from delens.optics import optical_performance
from delens.solver import FailureLimit, Settings, characteristic_curve, failure_limit, rest_state


def _positive(name: str, value, low: float = 0.0) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not (math.isfinite(value) and value > low):
        raise ValueError(f"{name} must be a finite number > {low:g}, got {value!r}")
    return value


@dataclass(frozen=True)
class Device:
    """One deformable lens in physical units (see the module docstring).

    ``layer_thickness_mm``: each of the two layers before prestretch (the paper's ``H/2``);
    ``prestretch``: ``b/B``; ``lens_radius_mm``: the mounted lens radius ``a`` (prestretched,
    before the liquid); ``frame_radius_mm``: the frame ``b`` (> ``a``); ``liquid_volume_ul``: the
    liquid of ONE cap (1 uL = 1 mm^3); ``refractive_index``: of the liquid (> ``medium_index``).
    """

    material: Material
    layer_thickness_mm: float
    prestretch: float
    lens_radius_mm: float
    frame_radius_mm: float
    liquid_volume_ul: float
    refractive_index: float
    medium_index: float = 1.0
    name: str = "device"

    def __post_init__(self) -> None:
        if not isinstance(self.material, Material):
            raise ValueError(f"material must be a delens.materials.Material, got {type(self.material).__name__}")
        for name in ("layer_thickness_mm", "lens_radius_mm", "frame_radius_mm", "liquid_volume_ul"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        object.__setattr__(self, "prestretch", _positive("prestretch", self.prestretch, 1.0))
        object.__setattr__(self, "medium_index", _positive("medium_index", self.medium_index))
        object.__setattr__(self, "refractive_index", _positive("refractive_index", self.refractive_index, self.medium_index))
        if not (self.frame_radius_mm > self.lens_radius_mm):
            raise ValueError(f"frame_radius_mm must exceed lens_radius_mm ({self.lens_radius_mm}), got {self.frame_radius_mm}")
        self.design()  # the dimensionless design must be valid too (ValueError naming its parameter)

    # --- the mapping to the dimensionless model ------------------------------------------------

    def design(self) -> Design:
        """The dimensionless design: ``b/B``, ``v/a^3``, ``B/A = b/a``, the material (a Gent
        material as ``jlim``, the paper's form; any other model as ``Design.material``) and its
        breakdown field over ``sqrt(mu/eps)`` (``inf`` where the material has none)."""
        material = self.material
        gent = material.model in ("gent", "neo_hookean")
        return Design(
            prestretch=self.prestretch,
            volume=self.liquid_volume_ul / self.lens_radius_mm**3,
            size=self.frame_radius_mm / self.lens_radius_mm,
            jlim=material.jlim if gent else math.inf,
            breakdown_field=material.dimensionless_breakdown_field,
            material=None if gent else material,
        )

    @classmethod
    def from_design(
        cls,
        design: Design,
        material: Material,
        *,
        lens_radius_mm: float,
        layer_thickness_mm: float,
        refractive_index: float,
        medium_index: float = 1.0,
        name: str = "device",
    ) -> Device:
        """The device of a dimensionless ``design`` at a lens radius ``a`` (mm) in ``material``.

        The design's ``jlim`` and ``breakdown_field`` must be the material's (a ValueError says
        which differs): a device's material fixes them."""
        a = _positive("lens_radius_mm", lens_radius_mm)
        device = cls(
            material=material,
            layer_thickness_mm=layer_thickness_mm,
            prestretch=design.prestretch,
            lens_radius_mm=a,
            frame_radius_mm=design.size * a,
            liquid_volume_ul=design.volume * a**3,
            refractive_index=refractive_index,
            medium_index=medium_index,
            name=name,
        )
        mapped = device.design()
        for key in ("jlim", "breakdown_field"):
            if not math.isclose(getattr(mapped, key), getattr(design, key), rel_tol=1e-12):
                raise ValueError(f"design.{key} = {getattr(design, key)} is not the material's {getattr(mapped, key)}")
        return device

    @classmethod
    def paper(cls) -> Device:
        """The paper's experiment (Sec. V): VHB 4905 layers of H/2 = 0.5 mm, b/B = 4, B/A = 2.76,
        v/a^3 = 0.16 and the paper's fit (:data:`delens.materials.PAPER_VHB`). The paper's outer
        "B = 5.25 mm" is read as the undeformed frame DIAMETER (``docs/model.md``), so the frame
        radius is b = 4 x 2.625 = 10.5 mm and a = 10.5/2.76 = 3.80 mm; the liquid is the
        v/a^3 = 0.16 of the paper's calculations, 8.81 uL (the paper states 8.5 mm^3, which is
        v/a^3 = 0.154). The liquid index 1.40 is an assumption (the paper gives none; a PDMS oil,
        ``docs/optics.md``)."""
        frame = 4.0 * 5.25 / 2.0
        lens = frame / 2.76
        return cls(
            material=materials_module.PAPER_VHB,
            layer_thickness_mm=0.5,
            prestretch=4.0,
            lens_radius_mm=lens,
            frame_radius_mm=frame,
            liquid_volume_ul=0.16 * lens**3,
            refractive_index=1.40,
            name="paper",
        )

    # --- scales -------------------------------------------------------------------------------

    @property
    def thickness_mm(self) -> float:
        """``H``: the actuator (both layers) before prestretch."""
        return 2.0 * self.layer_thickness_mm

    @property
    def kv_per_voltage(self) -> float:
        """kV of a dimensionless voltage of 1: ``H sqrt(mu/eps)``."""
        return self.material.kilovolts_per_voltage(self.layer_thickness_mm)

    @property
    def reference_lens_radius_mm(self) -> float:
        """``A``, the lens radius before prestretch."""
        return self.lens_radius_mm / self.prestretch

    def kilovolts(self, voltage):
        """Dimensionless ``phi`` to kV."""
        return np.asarray(voltage, dtype=float) * self.kv_per_voltage

    def voltage(self, kilovolts):
        """kV to the dimensionless ``phi``."""
        return np.asarray(kilovolts, dtype=float) / self.kv_per_voltage

    def _power(self, state) -> tuple[float, float]:
        """``(power in D, focal length in mm)`` of a solved state (NaN if not solved)."""
        optics = optical_performance(
            state, lens_radius_mm=self.lens_radius_mm, refractive_index=self.refractive_index, medium_index=self.medium_index
        )
        return float(optics.power_diopters), float(optics.focal_length_mm)

    # --- results ------------------------------------------------------------------------------

    def failure_limit(self, *, tension_loss: str = "anywhere", settings: Settings | None = None) -> DeviceFailure:
        """The failure-limited state in physical units: the first failure's voltage (kV), mode
        and place, both LT and EB voltages (``both_modes``), the lens at rest and at failure
        (diameter, apex radius, power) and the tuning range in diopters."""
        design = self.design()
        limit = failure_limit(design, tension_loss=tension_loss, both_modes=True, settings=settings)
        rest = rest_state(design, settings=settings)
        rest_power, rest_focal = self._power(rest) if rest.solved else (math.nan, math.nan)
        fail_power, fail_focal = self._power(limit) if limit.status == "converged" else (math.nan, math.nan)
        a = self.lens_radius_mm
        return DeviceFailure(
            device=self,
            limit=limit,
            status=limit.status,
            mode=limit.mode,
            voltage=limit.voltage,
            voltage_kv=float(self.kilovolts(limit.voltage)),
            where=_where(limit.radius, design.size),
            lt_voltage_kv=float(self.kilovolts(limit.lt_voltage)),
            eb_voltage_kv=float(self.kilovolts(limit.eb_voltage)),
            rest_lens_diameter_mm=2.0 * rest.lens_radius_over_a * a,
            rest_apex_radius_mm=rest.rho_over_a * a,
            rest_power_diopters=rest_power,
            rest_focal_length_mm=rest_focal,
            lens_diameter_mm=2.0 * limit.lens_radius_over_a * a,
            apex_radius_mm=limit.rho_min_over_a * a,
            power_diopters=fail_power,
            focal_length_mm=fail_focal,
            tuning_range_diopters=fail_power - rest_power,
        )

    def tuning_curve(
        self,
        voltages_kv=None,
        *,
        points: int = 41,
        tension_loss: str = "anywhere",
        settings: Settings | None = None,
        failure: DeviceFailure | None = None,
    ):
        """Equilibria at increasing ``voltages_kv`` (default: ``points`` from 0 to 1.15 x the
        largest of the LT and EB voltages) as a DataFrame: kV and phi, status, power (D), focal
        length, lens diameter and apex radius (mm, and over ``a``), the largest true field
        (MV/m, and over sqrt(mu/eps)), the least hoop stress (nominal, kPa, and over mu), the
        margins to LT and EB in kV (negative: beyond) and ``safe`` (below the first failure)."""
        import pandas as pd

        failure = failure if failure is not None else self.failure_limit(tension_loss=tension_loss, settings=settings)
        if voltages_kv is None:
            top = np.nanmax([failure.lt_voltage_kv, failure.eb_voltage_kv, failure.voltage_kv, 0.0])
            if not (top > 0.0):
                raise ValueError("no failure voltage was found: give voltages_kv")
            voltages_kv = np.linspace(0.0, 1.15 * top, int(points))
        kv = np.asarray(voltages_kv, dtype=float)
        if kv.ndim != 1 or len(kv) == 0 or np.any(kv < 0.0) or np.any(np.diff(kv) < 0.0) or not np.all(np.isfinite(kv)):
            raise ValueError("voltages_kv must be a non-empty, non-decreasing sequence of finite numbers >= 0")
        curve = characteristic_curve(self.design(), self.voltage(kv), settings=settings, tension_loss=tension_loss)
        a = self.lens_radius_mm
        rows = []
        for volts, state in zip(kv, curve):
            power, focal = self._power(state) if state.solved else (math.nan, math.nan)
            rows.append(
                {
                    "voltage_kv": float(volts),
                    "voltage": state.voltage,
                    "status": state.status,
                    "power_diopters": power,
                    "focal_length_mm": focal,
                    "lens_diameter_mm": 2.0 * state.lens_radius_over_a * a,
                    "lens_radius_over_a": state.lens_radius_over_a,
                    "apex_radius_mm": state.rho_over_a * a,
                    "rho_over_a": state.rho_over_a,
                    "max_field_mv_per_m": state.max_field * self.material.field_scale_v_per_m / 1e6,
                    "max_field": state.max_field,
                    "min_hoop_stress_kpa": state.min_hoop_stress * self.material.shear_modulus_pa / 1e3,
                    "min_hoop_stress": state.min_hoop_stress,
                    "lt_margin_kv": failure.lt_voltage_kv - float(volts),
                    "eb_margin_kv": failure.eb_voltage_kv - float(volts),
                    "safe": bool(float(volts) < failure.voltage_kv) if failure.status == "converged" else False,
                }
            )
        return pd.DataFrame(rows)


def _where(radius: float, size: float) -> str:
    if not math.isfinite(radius):
        return "-"
    if radius == size:
        return "at the frame"
    if radius == 1.0:
        return "at the lens edge"
    return f"in the actuator at R/A = {radius:.4g}"


@dataclass(frozen=True)
class DeviceFailure:
    """:meth:`Device.failure_limit`: the first failure (``mode``, ``voltage_kv``, ``where``;
    ``voltage`` is the dimensionless phi), both conditions' voltages, the lens at rest and at
    failure, and the tuning range. ``limit`` is the dimensionless :class:`delens.FailureLimit`."""

    device: Device
    limit: FailureLimit = field(repr=False)
    status: str
    mode: str
    voltage: float
    voltage_kv: float
    where: str
    lt_voltage_kv: float
    eb_voltage_kv: float
    rest_lens_diameter_mm: float
    rest_apex_radius_mm: float
    rest_power_diopters: float
    rest_focal_length_mm: float
    lens_diameter_mm: float
    apex_radius_mm: float
    power_diopters: float
    focal_length_mm: float
    tuning_range_diopters: float

    def summary(self) -> str:
        """A one-screen summary."""
        d = self.device
        design = d.design()
        m = d.material
        breakdown = (
            "none known (not checked)" if m.breakdown_field_v_per_m is None else f"{m.breakdown_field_v_per_m / 1e6:.4g} MV/m"
        )
        lines = [
            f"device {d.name}: {m.name} ({m.model}), mu = {m.shear_modulus_pa / 1e3:.4g} kPa, eps_r = {m.relative_permittivity:.4g}, "
            f"breakdown {breakdown}",
            f"  layers 2 x {d.layer_thickness_mm:g} mm, prestretch {d.prestretch:g}, lens a = {d.lens_radius_mm:.4g} mm, "
            f"frame b = {d.frame_radius_mm:.4g} mm, liquid {d.liquid_volume_ul:.4g} uL per cap, n = {d.refractive_index:g}",
            f"  dimensionless: b/B {design.prestretch:g}, v/a^3 {design.volume:.6g}, B/A {design.size:.6g}, J_lim {design.jlim:g}, "
            f"E_EB/sqrt(mu/eps) {design.breakdown_field:.6g}; 1 phi = {d.kv_per_voltage:.5g} kV",
            f"  failure: {self.status}, {self.mode} at {self.voltage_kv:.4g} kV (phi {self.voltage:.6g}) {self.where}",
            f"  loss of tension at {self.lt_voltage_kv:.4g} kV, electrical breakdown at {self.eb_voltage_kv:.4g} kV",
            f"  rest:    lens diameter {self.rest_lens_diameter_mm:.4g} mm, apex radius {self.rest_apex_radius_mm:.4g} mm, "
            f"power {self.rest_power_diopters:.4g} D",
            f"  failure: lens diameter {self.lens_diameter_mm:.4g} mm, apex radius {self.apex_radius_mm:.4g} mm, "
            f"power {self.power_diopters:.4g} D",
            f"  tuning range {self.tuning_range_diopters:.4g} D (safe: 0 to {self.voltage_kv:.4g} kV)",
        ]
        return "\n".join(lines)


def plot_tuning(curve, failure: DeviceFailure, path: Path) -> Path:
    """Power (D) against voltage (kV): the safe range shaded, LT (dot) and EB (cross) marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    kv, power = np.asarray(curve["voltage_kv"]), np.asarray(curve["power_diopters"])
    valid = kv <= failure.voltage_kv if math.isfinite(failure.voltage_kv) else np.ones(len(kv), bool)
    ax.plot(kv[valid], power[valid], "k-", lw=1.5, label="power (model)")
    if not valid.all():  # past the first failure the flat-membrane model is no prediction (paper, Sec. V)
        beyond = np.flatnonzero(~valid)
        start = max(beyond[0] - 1, 0)
        ax.plot(kv[start:], power[start:], "k--", lw=1.0, label="beyond the first failure")
    if math.isfinite(failure.voltage_kv):
        ax.axvspan(0.0, failure.voltage_kv, color="tab:green", alpha=0.12, label=f"safe: below {failure.mode}")
    for kv, marker, label in (
        (failure.lt_voltage_kv, "o", "loss of tension"),
        (failure.eb_voltage_kv, "x", "electrical breakdown"),
    ):
        if math.isfinite(kv):
            power = np.interp(kv, curve["voltage_kv"], curve["power_diopters"])
            ax.plot([kv], [power], marker, color="tab:red", ms=8, mew=2, label=f"{label} {kv:.3g} kV")
    ax.set_xlabel("voltage (kV)")
    ax.set_ylabel("power (D)")
    ax.set_title(f"{failure.device.name}: {failure.device.material.name}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# --- device files -------------------------------------------------------------------------------

DEVICE_KEYS = (
    "name",
    "material",
    "layer_thickness_mm",
    "prestretch",
    "lens_radius_mm",
    "frame_radius_mm",
    "frame_to_lens_ratio",
    "liquid_volume_ul",
    "volume_ratio",
    "refractive_index",
    "medium_index",
)


def shipped_device_path(name: str) -> Path:
    """The shipped device file ``name`` (``data/device_NAME.toml``)."""
    resource = resources.files("delens") / "data" / f"device_{name}.toml"
    if not resource.is_file():
        raise ValueError(f"no shipped device named {name!r} (shipped: paper)")
    return Path(str(resource))


def load_device(source: str | Path) -> tuple[Device, dict]:
    """A device from a TOML file (or a shipped device's name): ``(device, [tuning] table)``.

    ``[device]`` takes the fields of :class:`Device` (``material`` a library name or a
    ``[material]`` table with the fields of :class:`delens.materials.Material`), with
    ``frame_to_lens_ratio`` (b/a) instead of ``lens_radius_mm`` and ``volume_ratio`` (v/a^3)
    instead of ``liquid_volume_ul`` where wanted. ``[tuning]`` may give ``voltages_kv`` or
    ``points``.
    """
    path = Path(source)
    if not path.suffix and not path.exists():
        path = shipped_device_path(str(source))
    if not path.is_file():
        raise ValueError(f"no device file {str(path)!r} (a TOML file, or a shipped device: paper)")
    with open(path, "rb") as handle:
        data = tomllib.load(handle)
    table = dict(data.get("device", {}))
    unknown = sorted(set(table) - set(DEVICE_KEYS))
    if unknown:
        raise ValueError(f"{path}: [device] has unknown keys {unknown} (known: {', '.join(DEVICE_KEYS)})")
    if "material" in data:
        material = Material(**data["material"])
    elif isinstance(table.get("material"), str):
        material = materials_module.get(table["material"])
    else:
        raise ValueError(
            f"{path}: give [device] material = NAME (one of {sorted(materials_module.LIBRARY)}) or a [material] table"
        )
    table.pop("material", None)
    frame = table.get("frame_radius_mm")
    if "frame_to_lens_ratio" in table:
        if "lens_radius_mm" in table:
            raise ValueError(f"{path}: give lens_radius_mm or frame_to_lens_ratio, not both")
        table["lens_radius_mm"] = _positive("frame_radius_mm", frame) / _positive(
            "frame_to_lens_ratio", table.pop("frame_to_lens_ratio")
        )
    if "volume_ratio" in table:
        if "liquid_volume_ul" in table:
            raise ValueError(f"{path}: give liquid_volume_ul or volume_ratio, not both")
        table["liquid_volume_ul"] = (
            _positive("volume_ratio", table.pop("volume_ratio")) * _positive("lens_radius_mm", table["lens_radius_mm"]) ** 3
        )
    missing = [
        k
        for k in ("layer_thickness_mm", "prestretch", "lens_radius_mm", "frame_radius_mm", "liquid_volume_ul", "refractive_index")
        if k not in table
    ]
    if missing:
        raise ValueError(f"{path}: [device] needs {', '.join(missing)}")
    table.setdefault("name", path.stem.removeprefix("device_"))
    return Device(material=material, **table), dict(data.get("tuning", {}))


def with_material(device: Device, material: Material) -> Device:
    """The same device in another material."""
    return replace(device, material=material)
