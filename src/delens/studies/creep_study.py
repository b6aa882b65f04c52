"""The creep study (issue 22): creep curves after voltage steps, the safe voltage against the hold
time, and the membrane point's dissipation: ``python -m delens.studies.creep_study [--output DIR]``.

Writes to ``DIR`` (default ``./delens-results/creep``):

- ``creep_curves.png`` / ``.parquet``: the paraxial power (D) and rho/a against time (log axis)
  after steps to several voltages, with the relaxed (equilibrium network) values dashed;
- ``safe_voltage.png`` / ``.parquet``: the largest step voltage surviving a hold against the hold
  time (log axis; :func:`delens.lens_creep.hold_limits`), with the relaxed and the instantaneous
  failure voltages as asymptotes;
- ``dissipation.txt``: the homogeneous point's least dissipation rate over its history, the
  numbers of both figures, failure and safe voltages in kV, power and tuning range in D.

The device is the paper's geometry (b/B 4, B/A 2.76, v/a^3 0.16, H = 1 mm, a = 3.804 mm, liquid
index 1.40) in VHB 4910: Wang et al.'s Arruda-Boyce equilibrium network
(:data:`delens.materials.VHB4910_ARRUDA_BOYCE`) with their three Maxwell branches over its mu
(docs/model.md, "Viscoelastic creep"). Time in seconds, voltage in kV (and the dimensionless phi).
"""

from __future__ import annotations

import argparse
import functools
import os
import time
from pathlib import Path

import pandas as pd

from delens import materials
from delens.device import Device
from delens.device_creep import device_branches, device_creep, device_design, kv_per_voltage
from delens.lens_creep import CREEP_SETTINGS, hold_limits
from delens.solver import failure_limit
from delens.viscoelastic import WANG_2016_VHB4910, membrane_point_creep
from delens.voltage_program import VoltageProgram

DEVICE = Device.paper()
MATERIAL = materials.VHB4910_ARRUDA_BOYCE
STEP_KV = (2.0, 3.0, 4.0, 4.4)
HOLDS = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 60.0, 100.0, 300.0, 600.0, 1000.0)
#: Time steps of the hold curves (:func:`delens.lens_creep.hold_limits`; the sweep's default is 24).
HOLD_STEPS = 64


@functools.cache
def device_setup():
    """``(design, branches, kV per unit phi)`` of the study's device (on first use: the material's
    modulus is a kernel's, and importing the study compiles nothing)."""
    return device_design(DEVICE, MATERIAL), device_branches(MATERIAL), kv_per_voltage(DEVICE, MATERIAL)


def creep_curves() -> pd.DataFrame:
    frames = []
    zero = WANG_2016_VHB4910.scaled(0.0)
    for voltage_kv in STEP_KV:
        program = VoltageProgram.step(voltage_kv, 600.0)
        frame = device_creep(DEVICE, program, material=MATERIAL, steps=120, first_step=1e-3)
        frame = frame.iloc[1:].copy()  # after the jump
        relaxed = device_creep(DEVICE, program, material=MATERIAL, branches=zero, steps=1).iloc[-1]
        frame["step_kv"] = voltage_kv
        frame["relaxed_rho_over_a"] = relaxed.rho_over_a
        frame["relaxed_power_diopters"] = relaxed.power_diopters
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def safe_voltages() -> tuple[pd.DataFrame, float, float]:
    design, branches, kv = device_setup()
    relaxed = failure_limit(design, settings=CREEP_SETTINGS).voltage
    limits = hold_limits(design, HOLDS, branches, steps=HOLD_STEPS, relaxed_voltage=relaxed)
    rows = [
        {
            "hold": hold,
            "voltage": limits.voltage[k],
            "voltage_kv": limits.voltage[k] * kv,
            "rho_min_over_a": limits.rho_min_over_a[k],
            "mode": limits.mode[k],
            "status": limits.status[k],
        }
        for k, hold in enumerate(HOLDS)
    ]
    return pd.DataFrame(rows), relaxed, limits.instantaneous_voltage


def dissipation_report() -> str:
    t, v = VoltageProgram.step(0.12, 200.0).grid(steps=4000, first_step=1e-4)
    point = membrane_point_creep(t, v, device_setup()[1], 3.0, material=MATERIAL)
    return (
        f"homogeneous equibiaxial point ({MATERIAL.name}, prestretch 3, step to phi 0.12 held 200 s, 4000 steps):\n"
        f"  least dissipation rate over the history: {point.dissipation_rate.min():.3e} (>= 0), "
        f"largest {point.dissipation_rate.max():.3e}\n"
        f"  least internal variable: {point[[c for c in point.columns if c.startswith('a')]].to_numpy().min():.4e} (> 0)\n"
    )


def plot(curves: pd.DataFrame, safe: pd.DataFrame, relaxed: float, instantaneous: float, output: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for voltage, group in curves.groupby("step_kv"):
        line = ax.semilogx(group.t.clip(lower=1e-3), group.power_diopters, label=f"{voltage:g} kV")[0]
        ax.axhline(group.relaxed_power_diopters.iloc[0], ls="--", lw=0.8, color=line.get_color())
    ax.set_xlabel("time after the step (s)")
    ax.set_ylabel("paraxial power (D)")
    ax.set_title("Paper's device in VHB 4910 after voltage steps (dashed: relaxed)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(output / "creep_curves.png", dpi=120)
    plt.close(fig)

    kv = device_setup()[2]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.semilogx(safe.hold, safe.voltage_kv, "o-", label="safe step voltage for the hold")
    ax.axhline(instantaneous * kv, ls="--", color="C1", label=f"instantaneous failure ({instantaneous * kv:.4f} kV)")
    ax.axhline(relaxed * kv, ls="--", color="C2", label=f"relaxed failure ({relaxed * kv:.4f} kV)")
    ax.set_xlabel("hold time (s)")
    ax.set_ylabel("kV")
    ax.set_title("Largest step voltage without LT/EB during the hold")
    ax.legend()
    fig.tight_layout()
    fig.savefig(output / "safe_voltage.png", dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=Path("delens-results") / "creep")
    args = parser.parse_args(argv)
    args.output.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    curves = creep_curves()
    safe, relaxed, instantaneous = safe_voltages()
    report = dissipation_report() + vhb4910_paper_device(safe, relaxed, instantaneous)
    curves.to_parquet(args.output / "creep_curves.parquet")
    safe.to_parquet(args.output / "safe_voltage.parquet")
    plot(curves, safe, relaxed, instantaneous, args.output)
    kv = device_setup()[2]
    summary = (
        report
        + f"relaxed failure phi {relaxed:.9f} ({relaxed * kv:.4f} kV), instantaneous (frozen) {instantaneous:.9f} ({instantaneous * kv:.4f} kV)\n"
        + safe.to_string(index=False)
        + f"\nwall time {time.perf_counter() - start:.1f} s, load average {os.getloadavg()[0]:.2f}\n"
    )
    (args.output / "dissipation.txt").write_text(summary)
    print(summary)


def vhb4910_paper_device(safe: pd.DataFrame, relaxed: float, instantaneous: float) -> str:
    """The safe voltages in kV and the power each reaches (paraxial, D) against the rest power:
    the tuning range, for the relaxed and the instantaneous failure and for the holds."""
    zero = WANG_2016_VHB4910.scaled(0.0)
    kv = device_setup()[2]

    def power_at(voltage_kv, hold, branches=None, at_once=False):
        frame = device_creep(
            DEVICE, VoltageProgram.step(voltage_kv, hold), material=MATERIAL, branches=branches, steps=60, first_step=1e-3 * hold
        )
        return frame.power_diopters.iloc[0], frame.power_diopters.iloc[1 if at_once else -1]

    rest, relaxed_power = power_at(relaxed * kv, 1.0, branches=zero)
    _, instantaneous_power = power_at(instantaneous * kv, 1.0, at_once=True)
    lines = [
        f"paper device geometry (b/B 4, B/A 2.76, v/a^3 0.16, H = 1 mm, a = {DEVICE.lens_radius_mm:.3f} mm, n = {DEVICE.refractive_index}) in {MATERIAL.name}",
        f"  kV per unit phi {kv:.4f}; rest power {rest:.3f} D",
        f"  relaxed (equilibrium network) failure: {relaxed * kv:.4f} kV, power {relaxed_power:.3f} D, tuning range {relaxed_power - rest:.3f} D",
        f"  instantaneous failure (frozen at rest): {instantaneous * kv:.4f} kV, power {instantaneous_power:.3f} D, tuning range {instantaneous_power - rest:.3f} D",
    ]
    for row in safe.itertuples():
        if row.hold in (1.0, 10.0, 60.0, 600.0):
            _, power = power_at(row.voltage_kv, row.hold)
            lines.append(
                f"  safe for a {row.hold:g} s hold: {row.voltage_kv:.4f} kV ({row.mode} just above), power at the end {power:.3f} D, tuning range {power - rest:.3f} D"
            )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
