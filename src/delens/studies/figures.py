"""Figures 2-6 of the paper (and the spherical-cap deviation) drawn from sweep DataFrames.

Each plot function takes the DataFrames a scene writes (columns of ``delens.sweep``: ``table``,
``curves``, ``lens_profiles``, ``actuator_profiles``) and returns a matplotlib
:class:`~matplotlib.figure.Figure` (no pyplot, so no display backend: PNGs are written by Agg).
Units: voltages ``phi = Phi / (H sqrt(mu/eps))``; lengths over ``A`` (profiles) or ``a = (b/B) A``
(curves, tables); stresses nominal over ``mu`` (eqs 16, 19-20); fields over ``sqrt(mu/eps)``.
"""

from __future__ import annotations

import math
import textwrap

import matplotlib

matplotlib.use("Agg")  # noqa: E402  (headless: figures are only ever written to files)

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

#: Parameter columns of a design and their axis labels.
PARAMETERS = {
    "prestretch": "b/B",
    "volume": "v/a³",
    "size": "B/A",
    "jlim": "J_lim",
    "breakdown_field": "E_EB/√(μ/ε)",
}
PHI = "φ = Φ / (H √(μ/ε))"
#: Marker of each failure mode at the end of a curve.
MODE_MARKERS = {"LT": "o", "EB": "x", "EMI": "s", "none": "^"}
MODE_NAMES = {
    "LT": "loss of tension",
    "EB": "electrical breakdown",
    "EMI": "electromechanical instability",
    "none": "no failure found",
}
SOLVED = ("converged", "loss_of_tension", "electrical_breakdown")
PAGE_WIDTH = 7.0  # inches
#: The Okabe-Ito palette (Okabe & Ito, "Color Universal Design", 2002): distinguishable with
#: every common colour-vision deficiency. Series colours in this order; ``MARK`` for limits.
OKABE_ITO = {
    "black": "#000000",
    "blue": "#0072B2",
    "sky_blue": "#56B4E9",
    "bluish_green": "#009E73",
    "orange": "#E69F00",
    "vermillion": "#D55E00",
    "reddish_purple": "#CC79A7",
    "yellow": "#F0E442",
}
SERIES = tuple(OKABE_ITO[k] for k in ("black", "blue", "sky_blue", "bluish_green", "orange", "vermillion"))
#: Limits (zero hoop stress, breakdown strength) and failure markers: a colour no series takes.
MARK = OKABE_ITO["reddish_purple"]


def series_colors(n: int) -> list:
    """``n`` distinguishable, colour-blind-safe colours in a fixed order (Okabe-Ito up to 6, then
    the cividis colormap, ordered dark to light)."""
    if n <= len(SERIES):
        return list(SERIES[:n])
    cmap = matplotlib.colormaps["cividis"]
    return [cmap(0.9 * i / (n - 1)) for i in range(n)]


def _figure(width: float = PAGE_WIDTH, height: float = 4.5) -> Figure:
    figure = Figure(figsize=(width, height), dpi=150, layout="constrained")
    figure.set_layout_engine("constrained", h_pad=0.04, w_pad=0.04)
    return figure


def _caption(figure: Figure, text: str, width: int = 125) -> None:
    """A caption under the axes (constrained layout keeps it inside the canvas)."""
    figure.supxlabel("\n".join(textwrap.wrap(text, width)), fontsize=7.5, x=0.0, ha="left", linespacing=1.25)


def _sci(value: float) -> str:
    exponent = int(math.floor(math.log10(abs(value))))
    return f"{value / 10**exponent:.3g}×10{str(exponent).translate(str.maketrans('-0123456789', '⁻⁰¹²³⁴⁵⁶⁷⁸⁹'))}"


def _one(frame: pd.DataFrame, name: str) -> pd.Series:
    if frame is None or len(frame) == 0:
        raise ValueError(f"{name} must be a non-empty DataFrame")
    return frame.iloc[0]


def _require(frame: pd.DataFrame, name: str, columns) -> pd.DataFrame:
    if frame is None:
        raise ValueError(f"{name} is required")
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(f"{name} lacks columns {missing}")
    if len(frame) == 0:
        raise ValueError(f"{name} is empty")
    return frame


def _single_design(frame: pd.DataFrame, name: str) -> pd.DataFrame:
    if "design_id" in frame and frame["design_id"].nunique() > 1:
        raise ValueError(f"{name} holds {frame['design_id'].nunique()} designs; this figure shows one")
    return frame


def _states(frame: pd.DataFrame):
    """``(voltage, status, rows)`` of each profile state by increasing voltage; states without a
    voltage (a fraction of a phi_fail not found) come last with voltage NaN."""
    known = frame[np.isfinite(frame.voltage)]
    for voltage, group in known.groupby("voltage", sort=True):
        yield float(voltage), str(group.status.iloc[0]), group.sort_values("R")
    unknown = frame[~np.isfinite(frame.voltage)]
    if len(unknown):
        by = "point" if "point" in unknown else "status"
        for _, group in unknown.groupby(by, sort=True):
            yield math.nan, str(group.status.iloc[0]), group


def _voltage_colors(voltages, table_row: pd.Series | None = None):
    """A colour per state: the LT state bluish green and the EB state vermillion in every figure,
    the others in palette order by voltage (so figs. 3-5 colour the same states alike)."""
    fixed = {"LT": OKABE_ITO["bluish_green"], "EB": OKABE_ITO["vermillion"]}
    tags = {v: _failure_tag(v, table_row) for v in voltages} if table_row is not None else {}
    if not any(tag in fixed for tag in tags.values()):
        return dict(zip(voltages, series_colors(len(voltages))))
    others = iter(c for c in SERIES if c not in fixed.values())
    colors = {}
    for v in voltages:
        tag = tags.get(v, "")
        colors[v] = fixed.get(tag.split("+")[0]) if tag else None
        if colors[v] is None:
            colors[v] = next(others, "0.5")
    return colors


def _failure_tag(voltage: float, table_row: pd.Series | None, tol: float = 1e-9) -> str:
    """'LT'/'EB' when ``voltage`` is the design's loss-of-tension/breakdown voltage (within tol)."""
    if table_row is None:
        return ""
    tags = []
    for key, tag in (("lt_voltage", "LT"), ("eb_voltage", "EB")):
        value = table_row.get(key, math.nan)
        if value is not None and math.isfinite(value) and abs(voltage - value) <= tol:
            tags.append(tag)
    return "+".join(tags)


def _curve_value(curve: pd.DataFrame, column: str, voltage: float) -> float:
    """``column`` at ``voltage`` on a solved curve, by a cubic interpolant of its points."""
    from scipy.interpolate import CubicSpline

    solved = curve[curve.status.isin(SOLVED)].sort_values("voltage").drop_duplicates("voltage")
    v = solved.voltage.to_numpy()
    if not (math.isfinite(voltage) and len(v) >= 4 and v[0] <= voltage <= v[-1]):
        return math.nan
    return float(CubicSpline(v, solved[column].to_numpy())(voltage))


# ----------------------------------------------------------------------------------------------
# Fig. 2: lens diameter (mm) vs voltage (kV)
# ----------------------------------------------------------------------------------------------


def device_scales(device: str, prestretch: float, size: float, volume: float) -> dict:
    """Lengths and voltage of Fig. 2 from a device (a shipped name such as ``"paper"`` or a device
    file; :class:`delens.device.Device`): ``a`` is its mounted lens radius, ``Phi = phi H
    sqrt(mu/eps)``. The table's design must be the device's (ValueError otherwise)."""
    from delens.device import load_device

    chosen, _ = load_device(device)
    design = chosen.design()
    for name, ours, theirs in (
        ("prestretch", prestretch, design.prestretch),
        ("size", size, design.size),
        ("volume", volume, design.volume),
    ):
        if not math.isclose(ours, theirs, rel_tol=1e-12):
            raise ValueError(
                f"[plot] device {device!r} has {name} {theirs:.12g}, the table's design {ours:.12g}: they must be the same design"
            )
    return dict(
        device=chosen,
        outer_radius_mm=chosen.frame_radius_mm / chosen.prestretch,
        reference_lens_radius_mm=chosen.reference_lens_radius_mm,
        a_mm=chosen.lens_radius_mm,
        kv_per_phi=chosen.kv_per_voltage,
    )


def fig2(
    table: pd.DataFrame,
    curves: pd.DataFrame,
    *,
    device: str = "paper",
    tension_loss: str = "anywhere",
    **_options,
) -> Figure:
    """Fig. 2: lens diameter against voltage in physical units (from ``device``, by default the
    paper's :meth:`delens.device.Device.paper`), LT (dot) and EB (cross) marked; beyond the first
    failure (flat membrane in compression, not valid) dashed grey."""
    _require(
        table, "table", ("prestretch", "size", "volume", "mode", "voltage", "lens_radius_over_a", "lt_voltage", "eb_voltage")
    )
    _require(curves, "curves", ("voltage", "lens_radius_over_a", "status"))
    row = _one(_single_design(table, "table"), "table")
    curve = _single_design(curves, "curves").sort_values("voltage")
    scale = device_scales(device, row.prestretch, row["size"], row.volume)
    a_mm, kv = scale["a_mm"], scale["kv_per_phi"]
    thickness_mm, field_scale = scale["device"].thickness_mm, scale["device"].material.field_scale_v_per_m
    outer_diameter_mm = 2.0 * scale["outer_radius_mm"]
    solved = curve[curve.status.isin(SOLVED)]
    fail = row.voltage if row.status == "converged" else math.inf
    valid = solved[solved.voltage <= fail]
    beyond = solved[solved.voltage >= fail]

    figure = _figure(PAGE_WIDTH, 4.6)
    ax = figure.add_subplot()
    ax.plot(valid.voltage * kv, 2 * valid.lens_radius_over_a * a_mm, "k-", lw=1.6, label="computed (membrane in tension)")
    if len(beyond):
        first = _curve_value(curve, "lens_radius_over_a", fail)
        v = np.r_[fail, beyond.voltage.to_numpy()]
        d = np.r_[first, beyond.lens_radius_over_a.to_numpy()]
        ax.plot(
            v * kv,
            2 * d * a_mm,
            "--",
            color="0.55",
            lw=1.3,
            label="beyond first failure (flat membrane in compression: not valid)",
        )
    for key, radius_key, marker, name in (
        ("lt_voltage", "LT", "o", "loss of tension"),
        ("eb_voltage", "EB", "x", "electrical breakdown"),
    ):
        voltage = row[key]
        if not math.isfinite(voltage):
            continue
        if row.mode == radius_key and math.isclose(voltage, row.voltage):
            radius = row.lens_radius_over_a
        else:
            radius = _curve_value(curve, "lens_radius_over_a", voltage)
        if math.isfinite(radius):
            ax.plot(
                voltage * kv,
                2 * radius * a_mm,
                marker,
                color=MARK,
                ms=8,
                mew=2,
                ls="none",
                label=f"{name} ({radius_key}): Φ = {voltage * kv:.2f} kV, φ = {voltage:.4f}",
            )
    ax.set_xlabel("voltage Φ (kV)")
    ax.set_ylabel("lens diameter (mm)")
    top = ax.secondary_xaxis("top", functions=(lambda x: x / kv, lambda p: p * kv))
    top.set_xlabel(PHI)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    rest = 2 * row.rest_lens_radius_over_a * a_mm if "rest_lens_radius_over_a" in row else math.nan
    _caption(
        figure,
        (
            f"Fig. 2 (regenerated). b/B = {row.prestretch:g}, B/A = {row['size']:g}, v/a³ = {row.volume:g}, "
            f"J_lim = {row.get('jlim', 120):g}, H = {thickness_mm:g} mm ({thickness_mm / 2:g} mm per layer), "
            f"√(μ/ε) = {_sci(field_scale)} V/m, so Φ = {kv:.1f} kV × φ. The paper's B = {outer_diameter_mm:g} mm is read as the "
            f"outer DIAMETER: outer radius B = {scale['outer_radius_mm']:.4g} mm, A = B/(B/A) = "
            f"{scale['reference_lens_radius_mm']:.3f} mm, a = (b/B) A = {a_mm:.2f} mm, v = (v/a³) a³ = {row.volume * a_mm**3:.1f} mm³, "
            f"computed rest diameter {rest:.2f} mm. Read as a radius it would give a = {2 * a_mm:.1f} mm, contradicting the paper's "
            f"a_rest = 3.8 mm and v = 8.5 mm³ (v/a³ = 0.16 needs a ≈ 3.8 mm). Loss of tension read '{tension_loss}'. "
            f"The experimental points of the paper's Fig. 2 (from its Ref. 1) are not available to us and are not shown."
        ),
    )
    return figure


# ----------------------------------------------------------------------------------------------
# Lens shape and the spherical cap of the same apex radius (Fig. 3, cap deviation)
# ----------------------------------------------------------------------------------------------


def lens_shape(profile: pd.DataFrame) -> dict:
    """Shape of one lens profile (lengths over A, one cap): apex height ``z0`` above the edge
    (``z(A) = 0``), apex radius of curvature ``rho`` and the nodes ``r, z`` with the apex added.

    ``rho = r / sin(theta)`` at the first node next to the apex (exact for a sphere; the
    profile is a sphere to second order there, eq 17 at R -> 0); ``z0`` extends the first node to
    r = 0 along that sphere.
    """
    p = profile.sort_values("R")
    r = p.r.to_numpy(float)
    z = p.z.to_numpy(float)
    theta = p.theta.to_numpy(float)
    if len(r) < 2 or not np.all(np.isfinite(r)) or not np.all(np.isfinite(z)):
        return dict(rho=math.nan, z0=math.nan, r=r, z=z)
    rho = r[0] / math.sin(theta[0]) if theta[0] > 0 else math.inf
    z0 = z[0] + (rho - math.sqrt(rho * rho - r[0] ** 2) if math.isfinite(rho) else 0.0)
    return dict(rho=rho, z0=z0, r=np.r_[0.0, r], z=np.r_[z0, z])


def spherical_cap(r: np.ndarray, rho: float, z0: float) -> np.ndarray:
    """Height of the sphere of radius ``rho`` through the apex (0, z0), NaN where r > rho."""
    r = np.asarray(r, float)
    with np.errstate(invalid="ignore"):
        return z0 - rho + np.sqrt(rho * rho - r * r)


def cap_deviation(lens_profiles: pd.DataFrame) -> pd.DataFrame:
    """Per (design, voltage): the largest |z - z_cap| over the lens relative to the apex height
    ``z0``, where z_cap is the spherical cap of the same apex radius through the apex, and where
    it occurs (``deviation_r_over_r_edge``). Rows whose profile is not solved keep their status
    with NaN numbers."""
    _require(lens_profiles, "lens_profiles", ("design_id", "voltage", "R", "r", "z", "theta", "status"))
    keys = [c for c in ("design_id", *PARAMETERS, "voltage") if c in lens_profiles.columns]
    rows = []
    for key, group in lens_profiles.groupby(keys, sort=True, dropna=False):
        record = dict(zip(keys, key))
        status = group.status.iloc[0]
        shape = lens_shape(group) if status in SOLVED else dict(rho=math.nan, z0=math.nan, r=None, z=None)
        if math.isfinite(shape["rho"]) and shape["z0"] > 0:
            r, z = shape["r"], shape["z"]
            cap = spherical_cap(r, shape["rho"], shape["z0"])
            inside = np.isfinite(cap)
            deviation = np.abs(z - cap)[inside]
            j = int(np.argmax(deviation))
            record.update(
                status=status,
                apex_height_over_A=shape["z0"],
                apex_rho_over_A=shape["rho"],
                edge_r_over_A=r[-1],
                max_deviation_over_A=deviation[j],
                relative_deviation=deviation[j] / shape["z0"],
                deviation_r_over_r_edge=r[inside][j] / r[-1],
                edge_deviation_over_z0=(z[-1] - cap[-1]) / shape["z0"] if inside[-1] else math.nan,
                cap_covers_lens=bool(inside.all()),
            )
        else:
            record.update(
                status=status if status not in SOLVED else "non_finite",
                apex_height_over_A=math.nan,
                apex_rho_over_A=math.nan,
                edge_r_over_A=math.nan,
                max_deviation_over_A=math.nan,
                relative_deviation=math.nan,
                deviation_r_over_r_edge=math.nan,
                edge_deviation_over_z0=math.nan,
                cap_covers_lens=False,
            )
        rows.append(record)
    return pd.DataFrame(rows)


def _beyond(voltage: float, status: str, table_row: pd.Series | None) -> bool:
    """Whether a state lies beyond the design's first failure (the failure state itself does not)."""
    if table_row is not None and table_row.get("status") == "converged" and math.isfinite(table_row.get("voltage", math.nan)):
        return voltage > table_row.voltage + 1e-9
    return status != "converged"


def _voltage_label(voltage: float, tag: str, status: str, table_row: pd.Series | None = None) -> str:
    label = f"φ = {voltage:.4f} ({tag})" if tag else f"φ = {voltage:.3g}"
    if _beyond(voltage, status, table_row):
        mode = (
            table_row["mode"]
            if table_row is not None and table_row.get("status") == "converged"
            else {"loss_of_tension": "LT", "electrical_breakdown": "EB"}.get(status, "failure")
        )
        label += f", beyond {mode}"
    return label


def fig3(lens_profiles: pd.DataFrame, table: pd.DataFrame | None = None, **_options) -> Figure:
    """Fig. 3: lens shapes z(r) of one cap (over a) at several voltages, each with the spherical
    cap of the same apex radius of curvature (dashed); LT and EB states labelled. A lower panel
    magnifies the difference z - z_cap (relative to the apex height)."""
    _require(lens_profiles, "lens_profiles", ("voltage", "R", "r", "z", "theta", "status", "prestretch"))
    profiles = _single_design(lens_profiles, "lens_profiles")
    row = None if table is None or len(table) == 0 else _one(_single_design(table, "table"), "table")
    a = float(profiles.prestretch.iloc[0])
    states = list(_states(profiles))
    colors = _voltage_colors([v for v, _s, _g in states], row)
    figure = _figure(PAGE_WIDTH, 6.2)
    ax, low = figure.subplots(2, 1, sharex=True, height_ratios=(2.2, 1.0))
    unsolved = []
    for voltage, status, group in states:
        if status not in SOLVED:
            unsolved.append(f"φ = {voltage:.3g}: {status}")
            continue
        shape = lens_shape(group)
        tag = _failure_tag(voltage, row)
        color = colors[voltage]
        style = "--" if _beyond(voltage, status, row) else "-"
        label = _voltage_label(voltage, tag, status, row)
        ax.plot(shape["r"] / a, shape["z"] / a, style, color=color, lw=2.0, label=label, alpha=0.85)
        r_cap = np.linspace(0.0, min(shape["r"][-1], shape["rho"]) if math.isfinite(shape["rho"]) else shape["r"][-1], 200)
        ax.plot(r_cap / a, spherical_cap(r_cap, shape["rho"], shape["z0"]) / a, ":", color="k", lw=1.0)
        cap = spherical_cap(shape["r"], shape["rho"], shape["z0"])
        low.plot(shape["r"] / a, 100 * (shape["z"] - cap) / shape["z0"], style, color=color, lw=1.5)
        if tag:
            ax.annotate(
                tag,
                (0.0, shape["z0"] / a),
                xytext=(-4, 0),
                textcoords="offset points",
                fontsize=9,
                color=color,
                va="center",
                ha="right",
                fontweight="bold",
            )
    ax.set_ylabel("z / a  (height above the lens edge)")
    ax.set_xlim(-0.08, None)
    ax.set_ylim(0.0, None)
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], color="k", ls=":", lw=1.0))
    labels.append("spherical cap, same apex radius of curvature")
    ax.legend(handles, labels, fontsize=8, loc="upper right")
    ax.set_title("(a) lens shape", fontsize=9, loc="left")
    low.set_title("(b) computed shape minus the spherical cap", fontsize=9, loc="left")
    low.axhline(0.0, color="k", lw=0.6)
    low.set_xlabel("r / a")
    low.set_ylabel("(z − z_cap) / z₀  (%)")
    low.grid(alpha=0.3)
    design = profiles.iloc[0]
    text = (
        f"Fig. 3 (regenerated). One cap of the lens, b/B = {design.prestretch:g}, v/a³ = {design.volume:g}, "
        f"B/A = {design['size']:g}; lengths over the prestretched lens radius a, z₀ the apex height. Dotted: the sphere "
        f"of the computed apex radius of curvature through the apex, indistinguishable from the computed shape at this "
        f"scale; panel (b) shows the difference. LT: loss of tension, EB: electrical breakdown; states beyond LT "
        f"(dashed) assume a flat membrane in compression and are not valid."
    )
    if unsolved:
        text += " Not solved: " + "; ".join(unsolved) + "."
    _caption(figure, text)
    return figure


def fig_cap_deviation(
    lens_profiles: pd.DataFrame, table: pd.DataFrame | None = None, deviation: pd.DataFrame | None = None, **_options
) -> Figure:
    """Beyond the paper: max |z - z_cap| over the lens over the apex height, against voltage,
    per design (legend by the varied parameter); each curve's LT/EB point marked."""
    deviation = cap_deviation(lens_profiles) if deviation is None else deviation
    varied = _varied(deviation)
    figure = _figure(PAGE_WIDTH, 4.2)
    ax = figure.add_subplot()
    designs = sorted(deviation.design_id.unique())
    palette = series_colors(len(designs))
    for i, design_id in enumerate(designs):
        rows = deviation[deviation.design_id == design_id].sort_values("voltage")
        good = rows[rows.status.isin(SOLVED)]
        color = palette[i]
        label = _design_label(rows.iloc[0], varied)
        ax.plot(good.voltage, 100 * good.relative_deviation, "-", color=color, lw=1.5, marker=".", ms=4, label=label)
        if table is not None and len(table):
            match = table[table.design_id == design_id]
            if len(match) and match.iloc[0].status == "converged":
                fail = match.iloc[0]
                at = good[np.isclose(good.voltage, fail.voltage, atol=1e-9)]
                if len(at):
                    ax.plot(
                        at.voltage, 100 * at.relative_deviation, MODE_MARKERS.get(fail["mode"], "^"), color=color, ms=8, mew=2
                    )
    ax.set_xlabel(PHI)
    ax.set_ylabel("max |z − z_cap| / z₀  (%)")
    ax.set_ylim(0.0, None)
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    modes = set(table["mode"].astype(str)) if table is not None and len(table) and "mode" in table else set()
    for mode in ("LT", "EB", "EMI"):
        if mode in modes:
            handles.append(Line2D([], [], color="k", marker=MODE_MARKERS[mode], ls="none", mew=2))
            labels.append(f"first failure: {MODE_NAMES[mode]} ({mode})")
    ax.legend(handles, labels, fontsize=8)
    ax.set_title("Deviation of the computed lens from a spherical cap", fontsize=10)
    fixed = _fixed_text(deviation.iloc[0], varied)
    solved = deviation[np.isfinite(deviation.relative_deviation)]
    at_edge = int((solved.deviation_r_over_r_edge == 1.0).sum())
    below = int((solved.edge_deviation_over_z0 < 0).sum())
    text = (
        f"Beyond the paper: largest |z − z_cap| over the lens, relative to the apex height z₀ above the lens edge, where "
        f"z_cap is the sphere of the computed apex radius of curvature through the apex; voltages from 0 to each "
        f"design's first failure. {fixed} The largest deviation is at the lens edge in {at_edge} of {len(solved)} "
        f"states; at the edge the computed lens lies below the cap (z < z_cap) in {below} of {len(solved)}."
    )
    unsolved = deviation[~np.isfinite(deviation.relative_deviation)]
    if len(unsolved):
        text += f" Not solved: {len(unsolved)} state(s) ({', '.join(sorted(unsolved.status.astype(str).unique()))})."
    _caption(figure, text)
    return figure


# ----------------------------------------------------------------------------------------------
# Figs. 4-5: distributions along R/A
# ----------------------------------------------------------------------------------------------


def _distributions(frame: pd.DataFrame, table: pd.DataFrame | None, panels, shape, size, title: str, extra=None) -> Figure:
    frame = _single_design(frame, "profiles")
    row = None if table is None or len(table) == 0 else _one(_single_design(table, "table"), "table")
    states = list(_states(frame))
    colors = _voltage_colors([v for v, _s, _g in states], row)
    figure = _figure(*size)
    axes = figure.subplots(*shape, squeeze=False).ravel()
    unsolved = []
    for voltage, status, group in states:
        if status not in SOLVED:
            unsolved.append(f"φ = {voltage:.3g}: {status}")
            continue
        tag = _failure_tag(voltage, row)
        style = "--" if _beyond(voltage, status, row) else "-"
        for ax, (column, _label) in zip(axes, panels):
            ax.plot(group.R, group[column], style, color=colors[voltage], lw=1.5, label=_voltage_label(voltage, tag, status, row))
    for k, (ax, (column, label)) in enumerate(zip(axes, panels)):
        ax.set_title(f"({'abcdefgh'[k]}) {label}", fontsize=9, loc="left")
        ax.set_xlabel("R / A")
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))
        ax.set_ylabel(column_label(column))
        ax.grid(alpha=0.3)
        if extra:
            extra(ax, column, frame)
    handles, labels = axes[0].get_legend_handles_labels()
    if len(axes) > len(panels):
        for ax in axes[len(panels) :]:
            ax.axis("off")
        axes[len(panels)].legend(handles, labels, fontsize=8, loc="center", title="voltage", title_fontsize=8)
    else:
        figure.legend(handles, labels, fontsize=8, loc="outside upper center", ncols=min(len(labels), 4))
    design = frame.iloc[0]
    text = (
        f"{title} b/B = {design.prestretch:g}, v/a³ = {design.volume:g}, B/A = {design['size']:g}, J_lim = "
        f"{design.get('jlim', 120):g}; R is the radius in the reference state over the lens radius A; stresses are "
        f"nominal (force per reference area) over μ. Dashed: solved beyond loss of tension (flat membrane in compression, "
        f"not valid)."
    )
    if row is not None and math.isfinite(row.get("lt_voltage", math.nan)):
        text += f" Computed LT at φ = {row.lt_voltage:.4f} (R/A = {row.lt_radius:.3g})"
        if math.isfinite(row.get("eb_voltage", math.nan)):
            text += f", EB at φ = {row.eb_voltage:.4f} (R/A = {row.eb_radius:.3g})"
        text += "."
    if unsolved:
        text += " Not solved: " + "; ".join(unsolved) + "."
    _caption(figure, text)
    return figure


COLUMN_LABELS = {
    "s1": "s₁ / μ",
    "s2": "s₂ / μ",
    "l1": "λ₁",
    "l2": "λ₂",
    "e": "E / √(μ/ε)",
    "rho_over_a": "ρ / a",
    "lens_radius_over_a": "lens radius / a",
}


def column_label(column: str) -> str:
    return COLUMN_LABELS.get(column, column)


def fig4(lens_profiles: pd.DataFrame, table: pd.DataFrame | None = None, **_options) -> Figure:
    """Fig. 4: radial and hoop stress, radial and hoop stretch in the lens membrane vs R/A."""
    _require(lens_profiles, "lens_profiles", ("voltage", "R", "l1", "l2", "s1", "s2", "status"))
    panels = (("s1", "radial stress"), ("s2", "hoop stress"), ("l1", "radial stretch"), ("l2", "hoop stretch"))
    return _distributions(
        lens_profiles, table, panels, (2, 2), (PAGE_WIDTH, 6.4), "Fig. 4 (regenerated). Lens membrane (one layer, R/A in (0, 1))."
    )


def fig5(actuator_profiles: pd.DataFrame, table: pd.DataFrame | None = None, **_options) -> Figure:
    """Fig. 5: radial and hoop stress (with the Maxwell terms, eqs 19-20), radial and hoop
    stretch and the true field E = phi l1 l2 in the actuator vs R/A; zero hoop stress and the
    breakdown strength drawn."""
    _require(actuator_profiles, "actuator_profiles", ("voltage", "R", "l1", "l2", "s1", "s2", "e", "status"))
    panels = (
        ("s1", "radial stress"),
        ("s2", "hoop stress"),
        ("l1", "radial stretch"),
        ("l2", "hoop stretch"),
        ("e", "true electric field"),
    )

    def extra(ax, column, frame):
        if column == "s2":
            ax.axhline(0.0, color=MARK, lw=1.3, ls=":")
            ax.text(0.02, 0.03, "s₂ = 0: loss of tension", transform=ax.transAxes, fontsize=7, color=MARK)
        if column == "e" and "breakdown_field" in frame:
            eb = float(frame.breakdown_field.iloc[0])
            ax.axhline(eb, color=MARK, lw=1.3, ls=":")
            top = max(ax.get_ylim()[1], 1.18 * eb)
            ax.set_ylim(None, top)
            ax.annotate(  # above the line, clear of it and of the curves (which start low at R = A)
                f"breakdown strength {eb:.3g}",
                (0.03, eb),
                xycoords=ax.get_yaxis_transform(),
                xytext=(0, 3),
                textcoords="offset points",
                fontsize=7,
                color=MARK,
                va="bottom",
                ha="left",
            )

    return _distributions(
        actuator_profiles,
        table,
        panels,
        (2, 3),
        (PAGE_WIDTH, 5.6),
        "Fig. 5 (regenerated). Actuator (R/A in (1, B/A)); stresses include the Maxwell terms (eqs 19-20);"
        " E = φ λ₁ λ₂ is the true field.",
        extra,
    )


# ----------------------------------------------------------------------------------------------
# Fig. 6: characteristic curves rho/a vs phi
# ----------------------------------------------------------------------------------------------


def _varied(frame: pd.DataFrame) -> list[str]:
    return [p for p in PARAMETERS if p in frame.columns and frame[p].nunique() > 1]


def _design_label(row: pd.Series, varied: list[str]) -> str:
    if not varied:
        return f"b/B = {row.prestretch:g}, v/a³ = {row.volume:g}, B/A = {row['size']:g}"
    return ", ".join(f"{PARAMETERS[p]} = {row[p]:g}" for p in varied)


def _fixed_text(row: pd.Series, varied: list[str]) -> str:
    fixed = [p for p in ("prestretch", "volume", "size") if p not in varied]
    return ", ".join(f"{PARAMETERS[p]} = {row[p]:g}" for p in fixed) + ("." if fixed else "")


def fig6(
    curves: pd.DataFrame,
    table: pd.DataFrame | None = None,
    *,
    panel: str | None = None,
    vary: str | None = None,
    tension_loss: str | None = None,
    **_options,
) -> Figure:
    """Fig. 6: rho/a against phi for designs differing in one parameter (``vary``, else found
    from the data), each curve ending at its first failure with the mode marked (LT dot, EB cross)."""
    _require(curves, "curves", ("design_id", "voltage", "rho_over_a", "status", "failure_mode", "failure_voltage"))
    if vary is not None and vary not in PARAMETERS:
        raise ValueError(f"vary must be one of {sorted(PARAMETERS)}, got {vary!r}")
    varied = [vary] if vary else _varied(curves)
    figure = _figure(PAGE_WIDTH, 4.6)
    ax = figure.add_subplot()
    designs = sorted(curves.design_id.unique())
    palette = series_colors(len(designs))
    notes = []
    for i, design_id in enumerate(designs):
        curve = curves[curves.design_id == design_id].sort_values("voltage")
        first = curve.iloc[0]
        color = palette[i]
        solved = curve[curve.status.isin(SOLVED)]
        within = solved[~solved.beyond_failure] if "beyond_failure" in solved else solved
        label = _design_label(first, varied)
        ax.plot(within.voltage, within.rho_over_a, "-", color=color, lw=1.6, label=label)
        beyond = solved[solved.beyond_failure] if "beyond_failure" in solved else solved.iloc[:0]
        if len(beyond):
            ax.plot(beyond.voltage, beyond.rho_over_a, ":", color=color, lw=1.0)
        mode, voltage = first.failure_mode, first.failure_voltage
        if isinstance(mode, str) and mode in MODE_MARKERS and math.isfinite(voltage):
            at = solved[np.isclose(solved.voltage, voltage, rtol=0, atol=1e-9)]
            value = at.rho_over_a.iloc[0] if len(at) else _curve_value(curve, "rho_over_a", voltage)
            if math.isfinite(value):
                ax.plot(voltage, value, MODE_MARKERS[mode], color=color, ms=8, mew=2, mfc=color if mode == "LT" else "none")
        else:
            notes.append(f"{label}: {mode if isinstance(mode, str) else 'no failure'}")
        unsolved = curve[~curve.status.isin(SOLVED)]
        if len(unsolved):
            notes.append(f"{label}: {len(unsolved)} point(s) not solved ({', '.join(sorted(unsolved.status.unique()))})")
    ax.set_xlabel(PHI)
    ax.set_ylabel("apex radius of curvature ρ / a")
    ax.set_xlim(0.0, None)
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    present = set(curves.failure_mode.dropna().unique())
    for mode in ("LT", "EB", "EMI"):
        if mode in present:
            handles.append(
                Line2D([], [], color="k", marker=MODE_MARKERS[mode], ls="none", mew=2, mfc="k" if mode == "LT" else "none")
            )
            labels.append(f"ends at {MODE_NAMES[mode]} ({mode})")
    ax.legend(handles, labels, fontsize=8, loc="upper right")
    what = {"prestretch": "prestretch b/B", "volume": "liquid volume v/a³", "size": "actuator size B/A"}
    title = "Effect of " + " and ".join(what.get(p, p) for p in varied) if varied else "Characteristic curve"
    if panel:
        title = f"({panel}) {title}"
    ax.set_title(title, fontsize=10)
    text = (
        f"Fig. 6{f'({panel})' if panel else ''} (regenerated). Apex radius of curvature over the prestretched lens radius a against the "
        f"voltage; {_fixed_text(first, varied)} Each curve ends at the design's first failure."
    )
    if tension_loss:
        text += (
            f" Loss of tension read '{tension_loss}' (in the actuator)."
            if tension_loss == "anywhere"
            else f" Loss of tension read '{tension_loss}' (at the frame only)."
        )
    if notes:
        text += " " + "; ".join(notes) + "."
    _caption(figure, text)
    return figure


#: plot kind -> (function, the frames it takes)
PLOTS = {
    "fig2": (fig2, ("table", "curves")),
    "fig3": (fig3, ("lens_profiles", "table")),
    "fig4": (fig4, ("lens_profiles", "table")),
    "fig5": (fig5, ("actuator_profiles", "table")),
    "fig6": (fig6, ("curves", "table")),
    "fig_cap_deviation": (fig_cap_deviation, ("lens_profiles", "table")),
}


def plot(kind: str, frames: dict, options: dict | None = None) -> Figure:
    """Draw figure ``kind`` (a key of :data:`PLOTS`) from ``frames`` (name -> DataFrame)."""
    if kind not in PLOTS:
        raise ValueError(f"plot kind must be one of {sorted(PLOTS)}, got {kind!r}")
    function, names = PLOTS[kind]
    return function(*(frames.get(name) for name in names), **(options or {}))
