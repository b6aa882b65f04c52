"""Optics figures: the Fig. 2 device's power and wavefront error against voltage, its MTF over
the tuning range and its PSF at rest and at the failure limit, and maps of the failure-limited
tuning range, wavefront error, Strehl ratio and MTF over the grid scene.

``python -m delens.studies.optics_figures fig2 [out_dir]``, ``... image [out_dir]`` and
``... grid GRID_TABLE [out_dir]`` write ``optics_fig2.png`` / ``.parquet``, ``optics_image.png`` /
``.parquet`` and ``optics_grid.png`` / ``.parquet`` (default ``results/figures``). Every number
is model output (``docs/optics.md``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from delens.design import Design
from delens.optics.image import OTF_MAX_WAVES
from delens.optics.performance import optical_performance
from delens.solver import characteristic_curve, failure_limit

#: The Fig. 2 scene (sweeps/fig2.toml): b/B = 4, v/a^3 = 0.16, B/A = 2.76, J_lim = 120; the
#: paper's B = 5.25 mm read as the outer diameter, H = 1 mm, sqrt(mu/eps) = 2.84e7 V/m.
FIG2_DESIGN = Design(4.0, 0.16, 2.76, 120.0)
OUTER_DIAMETER_MM = 5.25
THICKNESS_MM = 1.0
FIELD_SCALE = 2.84e7
#: a = (b/B) A = (b/B) (B / (B/A)) with B = 5.25/2 mm: 3.804 mm (the paper's a_rest is 3.8 mm).
FIG2_LENS_RADIUS_MM = 4.0 * (OUTER_DIAMETER_MM / 2.0) / 2.76
KV_PER_PHI = FIELD_SCALE * THICKNESS_MM * 1e-3 / 1e3
#: Assumed liquid index: a silicone (PDMS) oil, n_D ~ 1.40 (the paper gives no index).
ASSUMED_INDEX = 1.40


def fig2_data(points: int = 61, apertures=(0.9, 0.5), refractive_index: float = ASSUMED_INDEX) -> pd.DataFrame:
    """Optics along the Fig. 2 design's voltage ramp from 0 to the failure voltage (long format:
    one row per voltage and aperture)."""
    failure = failure_limit(FIG2_DESIGN, both_modes=True)
    voltages = np.linspace(0.0, failure.voltage, points)
    states = characteristic_curve(FIG2_DESIGN, voltages)
    rows = []
    for state in states:
        for aperture in apertures:
            o = optical_performance(
                state,
                lens_radius_mm=FIG2_LENS_RADIUS_MM,
                refractive_index=refractive_index,
                aperture=aperture,
                mtf_frequencies_cpmm=(10.0, 30.0, 50.0),
                max_strehl=True,
            )
            rows.append(
                dict(
                    voltage=state.voltage,
                    voltage_kv=state.voltage * KV_PER_PHI,
                    state_status=state.status,
                    aperture=aperture,
                    status=o.status,
                    power_diopters=o.power_diopters,
                    focal_length_mm=o.focal_length_mm,
                    back_focal_length_mm=o.back_focal_length_mm,
                    f_number=o.f_number,
                    lens_radius_mm=o.lens_radius_mm,
                    aperture_radius_mm=o.aperture_radius_mm,
                    rms_wavefront_waves=o.rms_wavefront_waves,
                    peak_to_valley_waves=o.peak_to_valley_waves,
                    strehl=o.strehl,
                    max_strehl=o.max_strehl,
                    marechal_strehl=o.marechal_strehl,
                    mtf_10_cpmm=o.mtf["10_cpmm"],
                    mtf_30_cpmm=o.mtf["30_cpmm"],
                    mtf_50_cpmm=o.mtf["50_cpmm"],
                    rms_spot_radius_um=o.rms_spot_radius_um,
                    longitudinal_spherical_aberration_mm=o.longitudinal_spherical_aberration_mm,
                    primary_spherical_waves=o.zernike["primary_spherical"],
                    failure_mode=failure.mode,
                    failure_voltage=failure.voltage,
                    eb_voltage=failure.eb_voltage,
                )
            )
    return pd.DataFrame(rows)


def fig2_figure(frame: pd.DataFrame):
    from matplotlib.figure import Figure

    figure = Figure(figsize=(10.0, 4.6), layout="constrained")
    power_ax, wave_ax = figure.subplots(1, 2)
    first = frame[frame.aperture == frame.aperture.max()]
    power_ax.plot(first.voltage_kv, first.power_diopters, "k-", lw=1.8, label="power (thick lens)")
    power_ax.set_xlabel("voltage (kV)")
    power_ax.set_ylabel("power (diopters)")
    focal = power_ax.twinx()
    focal.plot(first.voltage_kv, first.focal_length_mm, color="tab:blue", ls="--", lw=1.2)
    focal.set_ylabel("focal length f' (mm)", color="tab:blue")
    end = first.iloc[-1]
    power_ax.plot(
        [end.voltage_kv], [end.power_diopters], "rv", ms=8, label=f"failure ({end.failure_mode}) at {end.voltage_kv:.2f} kV"
    )
    rest = first.iloc[0]
    power_ax.set_title(
        f"{rest.power_diopters:.1f} D (f' = {rest.focal_length_mm:.1f} mm) at rest to {end.power_diopters:.1f} D "
        f"(f' = {end.focal_length_mm:.1f} mm):\n{end.power_diopters - rest.power_diopters:.1f} D, "
        f"{(rest.focal_length_mm - end.focal_length_mm) / rest.focal_length_mm:.0%} of f'_rest",
        fontsize=10,
    )
    power_ax.legend(loc="center left", fontsize=9)
    for aperture, style in zip(sorted(frame.aperture.unique(), reverse=True), ("k-", "g-", "m-")):
        part = frame[(frame.aperture == aperture) & (frame.status == "converged")]
        wave_ax.semilogy(
            part.voltage_kv, part.rms_wavefront_waves, style, lw=1.6, label=f"clear aperture {aperture:g} of the lens radius"
        )
    wave_ax.axhline(1.0 / 14.0, color="grey", ls=":", label="diffraction limit λ/14")
    wave_ax.set_xlabel("voltage (kV)")
    wave_ax.set_ylabel("RMS wavefront error at best focus (waves, 587.6 nm)")
    wave_ax.legend(fontsize=9, loc="lower right")
    wave_ax.set_title("wavefront error (spherical aberration of the computed shape)", fontsize=10)
    figure.suptitle(
        f"Model output: optics of the paper's device (b/B = 4, v/a³ = 0.16, B/A = 2.76, J_lim = 120; a = {FIG2_LENS_RADIUS_MM:.2f} mm, "
        f"liquid n = {ASSUMED_INDEX:.2f} assumed, in air)",
        fontsize=10,
    )
    return figure


#: Voltages of the MTF curves, as fractions of the failure voltage (1: the failure limit itself).
IMAGE_FRACTIONS = (0.0, 0.4, 0.6, 0.8, 0.9, 1.0)
IMAGE_FREQUENCIES_CPMM = np.linspace(0.0, 120.0, 61)


def image_data(fractions=IMAGE_FRACTIONS, frequencies=IMAGE_FREQUENCIES_CPMM, psf_points: int = 301) -> pd.DataFrame:
    """The Fig. 2 device at clear aperture 0.9 (n = 1.40 assumed): MTF curves at ``fractions``
    of the failure voltage, and the radial PSF at rest and at the failure limit out to twice
    its 80 % radius (long format: ``kind`` "mtf" or "psf", ``state``, ``x`` the frequency in
    cycles/mm or the radius in um, ``y`` the MTF or the PSF over the unaberrated peak)."""
    failure = failure_limit(FIG2_DESIGN, both_modes=True)
    voltages = [f * failure.voltage for f in fractions if f < 1.0]
    states = list(characteristic_curve(FIG2_DESIGN, voltages))
    if 1.0 in fractions:
        states.append(failure)
    rows = []
    for fraction, state in zip([f for f in fractions if f < 1.0] + ([1.0] if 1.0 in fractions else []), states):
        o = optical_performance(
            state, lens_radius_mm=FIG2_LENS_RADIUS_MM, refractive_index=ASSUMED_INDEX, encircled_energy=fraction in (0.0, 1.0)
        )
        label = "rest" if fraction == 0.0 else ("failure limit" if fraction == 1.0 else f"{fraction:g} V_fail")
        common = dict(
            state=label,
            voltage_kv=state.voltage * KV_PER_PHI,
            power_diopters=o.power_diopters,
            strehl=o.strehl,
            ee80_radius_um=o.ee80_radius_um,
            status=o.status,
        )
        for f, m in zip(frequencies, o.mtf_at(frequencies)):
            rows.append(dict(kind="mtf", x=float(f), y=float(m), **common))
        if fraction in (0.0, 1.0):
            radii = np.linspace(0.0, 2.0 * o.ee80_radius_um, psf_points)
            for r, value in zip(radii, o.psf_at(radii)):
                rows.append(dict(kind="psf", x=float(r), y=float(value), **common))
    return pd.DataFrame(rows)


def image_figure(frame: pd.DataFrame):
    from matplotlib import colors
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    figure = Figure(figsize=(13.0, 4.4), layout="constrained")
    mtf_ax, rest_ax, fail_ax = figure.subplots(1, 3)
    mtf = frame[frame.kind == "mtf"]
    for state, part in mtf.groupby("state", sort=False):
        first = part.iloc[0]
        mtf_ax.plot(part.x, part.y, lw=1.5, label=f"{state}: {first.voltage_kv:.2f} kV, {first.power_diopters:.1f} D")
    mtf_ax.set_xlabel("spatial frequency (cycles/mm)")
    mtf_ax.set_ylabel("MTF (least-RMS focus)")
    mtf_ax.set_ylim(0.0, 1.0)
    mtf_ax.legend(fontsize=8)
    mtf_ax.set_title("MTF over the tuning range (aperture 0.9)", fontsize=10)
    psf = frame[frame.kind == "psf"]
    extent = float(psf.x.max())
    grid = np.linspace(-extent, extent, 401)
    xx, yy = np.meshgrid(grid, grid)
    radius = np.hypot(xx, yy)
    for ax, state in ((rest_ax, "rest"), (fail_ax, "failure limit")):
        part = psf[psf.state == state]
        image = np.interp(radius, part.x, part.y, right=np.nan)
        shown = ax.imshow(
            image,
            extent=(-extent, extent, -extent, extent),
            origin="lower",
            cmap="magma",
            norm=colors.LogNorm(vmin=max(np.nanmax(image) * 1e-4, 1e-12), vmax=np.nanmax(image)),
        )
        first = part.iloc[0]
        ax.add_patch(Circle((0, 0), first.ee80_radius_um, fill=False, color="c", lw=1))
        ax.set_xlim(-extent / 2.0, extent / 2.0)
        ax.set_ylim(-extent / 2.0, extent / 2.0)
        ax.set_xlabel("um")
        ax.set_title(f"PSF, {state} (Strehl {first.strehl:.3f}; circle: 80 % energy, {first.ee80_radius_um:.0f} um)", fontsize=9)
        figure.colorbar(shown, ax=ax, shrink=0.85, label="intensity / unaberrated peak")
    figure.suptitle(
        f"Model output: the paper's device (a = {FIG2_LENS_RADIUS_MM:.2f} mm, n = {ASSUMED_INDEX:.2f} assumed, 587.6 nm, in air)",
        fontsize=10,
    )
    return figure


def grid_data(table: pd.DataFrame) -> pd.DataFrame:
    """The optical columns of a grid table with optics (and the design columns)."""
    keep = [
        "design_id",
        "prestretch",
        "volume",
        "size",
        "status",
        "mode",
        "voltage",
        "rest_optics_status",
        "failure_optics_status",
        "rest_power_diopters",
        "failure_power_diopters",
        "tuning_range_diopters",
        "focal_length_change",
        "rest_rms_wavefront_waves",
        "failure_rms_wavefront_waves",
        "rest_strehl",
        "failure_strehl",
        "failure_max_strehl",
        "rest_max_strehl",
        "rest_mtf",
        "failure_mtf",
        "rest_mtf_status",
        "failure_mtf_status",
        "rest_peak_to_valley_waves",
        "failure_peak_to_valley_waves",
        "rest_rms_spot_radius_um",
        "failure_rms_spot_radius_um",
        "rest_rms_wavefront_paraxial_waves",
        "failure_rms_wavefront_paraxial_waves",
    ]
    frame = table[keep].copy()
    for column in ("status", "mode", "rest_optics_status", "failure_optics_status", "rest_mtf_status", "failure_mtf_status"):
        frame[column] = frame[column].astype(str)
    return frame.sort_values("design_id").reset_index(drop=True)


def grid_figure(
    frame: pd.DataFrame,
    sizes=(2.0, 3.0, 5.0),
    lens_radius_mm: float = 3.8,
    refractive_index: float = ASSUMED_INDEX,
    mtf_cpmm: float = 30.0,
):
    from matplotlib import colors
    from matplotlib.figure import Figure

    available = np.unique(frame["size"])
    sizes = [available[np.argmin(np.abs(available - s))] for s in sizes]
    figure = Figure(figsize=(13.0, 14.0), layout="constrained")
    axes = figure.subplots(4, len(sizes), sharex=True, sharey=True)
    prestretch = np.unique(frame.prestretch)
    volume = np.unique(frame.volume)
    ok = (frame.status == "converged") & (frame.failure_optics_status == "converged")
    # The tuning range is paraxial: set wherever both surfaces exist (also under total internal reflection).
    paraxial = (frame.status == "converged") & np.isfinite(frame.tuning_range_diopters)
    tuning_max = np.nanmax(frame.tuning_range_diopters.where(paraxial))
    rms = frame.failure_rms_wavefront_waves.where(ok)
    rms_norm = colors.LogNorm(vmin=max(np.nanmin(rms), 1e-3), vmax=np.nanmax(rms))
    strehl_norm = colors.LogNorm(vmin=1e-3, vmax=1.0)
    for column, size in enumerate(sizes):
        part = frame[frame["size"] == size].set_index(["prestretch", "volume"])
        here = (frame["size"] == size).to_numpy()
        for row, (name, label, norm, good) in enumerate(
            (
                ("tuning_range_diopters", "failure-limited tuning range (D)", colors.Normalize(0.0, tuning_max), paraxial[here]),
                ("failure_rms_wavefront_waves", "RMS wavefront error at failure (waves)", rms_norm, ok[here]),
                ("failure_strehl", "exact Strehl ratio at failure", strehl_norm, ok[here]),
                ("failure_mtf", f"MTF at {mtf_cpmm:g} cycles/mm at failure", colors.Normalize(0.0, 1.0), ok[here]),
            )
        ):
            values = part[name].where(good.to_numpy()).to_numpy().reshape(len(prestretch), len(volume)).T
            if name == "failure_mtf":  # grey: traced, but over the OTF rule's work limit (not computed)
                over = (part.failure_mtf_status == "over_work_limit").to_numpy().reshape(len(prestretch), len(volume)).T
                axes[row, column].pcolormesh(
                    prestretch,
                    volume,
                    np.where(over, 1.0, np.nan),
                    cmap=colors.ListedColormap(["0.6"]),
                    shading="nearest",
                )
            mesh = axes[row, column].pcolormesh(prestretch, volume, values, norm=norm, cmap="viridis", shading="nearest")
            axes[row, column].set_yscale("log")
            if column == len(sizes) - 1:
                figure.colorbar(mesh, ax=axes[row, :], label=label, shrink=0.9)
            axes[row, column].set_title(f"B/A = {size:g}: {label.split(' (')[0]}", fontsize=9)
            axes[row, column].set_xlabel("prestretch b/B")
            if column == 0:
                axes[row, column].set_ylabel("volume v/a³")
    counts = frame.failure_optics_status.where(frame.status == "converged").value_counts().to_dict()
    over = int((frame.failure_mtf_status == "over_work_limit").sum())
    figure.suptitle(
        f"Model output over the grid scene ({len(frame)} designs; {len(sizes)} of its {len(available)} sizes shown): "
        f"a = {lens_radius_mm:g} mm, n = {refractive_index:.2f} assumed, clear aperture 0.9 of the lens radius, 587.6 nm.\n"
        f"White: no failure state (top), or no converged trace at it (below; failure-state optics over the grid: "
        f"{', '.join(f'{k} {v}' for k, v in counts.items())}: total internal reflection at the largest volumes).\n"
        f"Grey (MTF): traced, but the MTF is over the OTF rule's work limit (phase difference over {OTF_MAX_WAVES:g} waves; "
        f"{over} designs): "
        "not computed. Strehl ratio and MTF at the least-RMS focus.",
        fontsize=9,
    )
    return figure


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ("fig2", "image", "grid"):
        print(__doc__)
        return 2
    if argv[0] == "image":
        out = Path(argv[1] if len(argv) > 1 else "results/figures")
        frame = image_data()
        frame.to_parquet(out / "optics_image.parquet", index=False)
        image_figure(frame).savefig(out / "optics_image.png", dpi=120)
        print(f"wrote {out / 'optics_image.png'}")
        return 0
    if argv[0] == "fig2":
        out = Path(argv[1] if len(argv) > 1 else "results/figures")
        frame = fig2_data()
        frame.to_parquet(out / "optics_fig2.parquet", index=False)
        fig2_figure(frame).savefig(out / "optics_fig2.png", dpi=130)
        print(f"wrote {out / 'optics_fig2.png'}")
        return 0
    from delens.sweep import read_output

    table = read_output(argv[1])
    out = Path(argv[2] if len(argv) > 2 else "results/figures")
    frame = grid_data(table)
    frame.to_parquet(out / "optics_grid.parquet", index=False)
    grid_figure(frame).savefig(out / "optics_grid.png", dpi=120)
    print(f"wrote {out / 'optics_grid.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
