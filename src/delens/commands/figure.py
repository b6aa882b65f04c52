"""``delens figure NAME``: run ``sweeps/NAME.toml`` and draw its figure (``delens.figures``).

Writes ``OUT_DIR/NAME.png`` and the figure's data beside it, ``OUT_DIR/NAME_<frame>.parquet``
(frames: table, curves, lens_profiles, actuator_profiles, as the scene asks; fig_cap_deviation
also ``NAME_deviation.parquet``). ``delens figure all`` draws every figure scene.

The scene's ``[plot]`` table names the plot function (``kind``) and its options; two options are
handled here: ``add_failure_profiles = true`` adds profiles at each design's computed LT and EB
voltages (not known before the run), and ``panel`` labels a Fig. 6 panel.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

#: Figure scenes drawn by ``delens figure all`` (fig6a-c: scenes of the sweep driver).
FIGURES = ("fig2", "fig3", "fig4", "fig5", "fig6a", "fig6b", "fig6c", "fig_cap_deviation")
FRAMES = ("table", "curves", "lens_profiles", "actuator_profiles")
PARAMETER_COLUMNS = ("prestretch", "volume", "size", "jlim", "breakdown_field")


def add_arguments(parser) -> None:
    parser.add_argument("name", help=f"figure scene in sweeps/ ({', '.join(FIGURES)}) or 'all'")
    parser.add_argument("--out-dir", default="results/figures", help="where NAME.png and NAME_*.parquet go (default results/figures)")
    parser.add_argument("--scene-dir", default="sweeps", help="directory of the scene files (default sweeps)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes for the sweep (default 1)")
    parser.add_argument("--points", type=int, default=None,
                        help="override the number of curve points (for quick checks; the committed figures use the scene's)")


def run(args) -> int:
    names = FIGURES if args.name == "all" else (args.name,)
    failed = 0
    for name in names:
        start = time.perf_counter()
        result = make_figure(name, out_dir=args.out_dir, scene_dir=args.scene_dir, workers=args.workers, points=args.points)
        bad = result["bad_rows"]
        print(f"{name}: {result['png']} ({time.perf_counter() - start:.1f} s)"
              + (f"; {bad} row(s) not converged" if bad else ""))
        for path in result["parquet"]:
            print(f"  {path}")
        failed += bool(bad)
    return 1 if failed else 0


def plot_kind(name: str, scene: dict) -> str:
    """The plot function of a scene: ``[plot] kind``, else 'fig6' for fig6a/b/c, else the name."""
    kind = scene.get("plot", {}).get("kind")
    if kind:
        return kind
    if name.startswith("fig6"):
        return "fig6"
    return name


def load_scene(path: Path) -> dict:
    if not path.is_file():
        raise ValueError(f"scene file {path} does not exist")
    with path.open("rb") as handle:
        return tomllib.load(handle)


def make_figure(name: str, *, out_dir="results/figures", scene_dir="sweeps", workers: int = 1, points: int | None = None) -> dict:
    """Run the scene ``scene_dir/name.toml``, write its frames and PNG into ``out_dir``."""
    from delens import figures

    scene_path = Path(scene_dir) / f"{name}.toml"
    scene = load_scene(scene_path)
    kind = plot_kind(name, scene)
    if kind not in figures.PLOTS:
        raise ValueError(f"[plot] kind of {scene_path} must be one of {sorted(figures.PLOTS)}, got {kind!r}")
    options = dict(scene.get("plot", {}))
    options.pop("kind", None)
    add_failure_profiles = bool(options.pop("add_failure_profiles", False))
    if kind == "fig6" and "panel" not in options and len(name) == 5 and name[:4] == "fig6":
        options["panel"] = name[4]
    if points is not None and "curves" in scene.get("outputs", {}):
        if points < 2:
            raise ValueError(f"points must be >= 2, got {points}")
        scene.setdefault("outputs", {})["curves"] = dict(scene["outputs"]["curves"], points=points)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frames = run_scene_frames(scene, scene_path, workers=workers)
    if add_failure_profiles:
        add_profiles_at_failures(frames, scene)
    written = []
    for key in FRAMES:
        if key in frames:
            path = out_dir / f"{name}_{key}.parquet"
            frames[key].to_parquet(path, index=False)
            written.append(path)
    if kind == "fig_cap_deviation":
        frames["deviation"] = figures.cap_deviation(frames["lens_profiles"])
        path = out_dir / f"{name}_deviation.parquet"
        frames["deviation"].to_parquet(path, index=False)
        written.append(path)
        options.setdefault("deviation", frames["deviation"])
    figure = figures.plot(kind, frames, options)
    png = out_dir / f"{name}.png"
    figure.savefig(png, dpi=150)
    bad = sum(int((~frame.status.isin(figures.SOLVED)).sum()) if key != "table" else int((frame.status != "converged").sum())
              for key, frame in frames.items() if "status" in frame)
    return dict(png=png, parquet=written, frames=frames, bad_rows=bad)


def run_scene_frames(scene: dict, scene_path: Path, *, workers: int = 1) -> dict:
    """The scene's frames, from the sweep driver ``delens.sweep.run_scene`` when it exists,
    else from :func:`compute_scene` (same layout)."""
    try:
        from delens.sweep import run_scene
    except ImportError:
        return compute_scene(scene)
    with tempfile.TemporaryDirectory() as tmp:
        scene_file = Path(tmp) / scene_path.name
        with scene_file.open("w") as handle:
            handle.write(_dump_toml(scene))
        paths = run_scene(scene_file, out=Path(tmp) / "out", workers=workers, resume=False, progress=sys.stderr.isatty())
        return {key: pd.read_parquet(path) for key, path in paths.items() if key in FRAMES and path}


def _dump_toml(data: dict) -> str:
    """A minimal TOML writer for scene tables (scalars, lists, inline tables)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(float(v)) if isinstance(v, float) else str(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        raise ValueError(f"cannot write {v!r} to TOML")

    lines = []
    for table, entries in data.items():
        lines.append(f"[{table}]")
        lines.extend(f"{key} = {value(v)}" for key, v in entries.items())
        lines.append("")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# The data step used until (or unless) delens.sweep is available: same Parquet layout.
# ----------------------------------------------------------------------------------------------

def _axis(name: str, spec) -> list[float]:
    if isinstance(spec, dict):
        (kind, args), = spec.items()
        if kind not in ("linspace", "geomspace") or len(args) != 3:
            raise ValueError(f"grid axis {name} must be a list or {{linspace|geomspace = [a, b, n]}}, got {spec!r}")
        return list(getattr(np, kind)(float(args[0]), float(args[1]), int(args[2])))
    values = spec if isinstance(spec, list) else [spec]
    return [float(v) for v in values]


def _profile_voltages(spec: dict, fail_voltage: float) -> list[float]:
    if "voltages" in spec:
        return sorted(float(v) for v in spec["voltages"])
    if "fractions" in spec:
        if not math.isfinite(fail_voltage):
            return []
        return sorted(float(f) * fail_voltage for f in spec["fractions"])
    raise ValueError("outputs.profiles needs 'voltages' or 'fractions'")


def compute_scene(scene: dict) -> dict:
    """Frames of a scene computed with the core API directly (the sweep driver's layout)."""
    import itertools

    import delens

    grid = scene.get("grid", {})
    axes = {name: _axis(name, grid[name]) for name in PARAMETER_COLUMNS if name in grid}
    for name in ("prestretch", "volume", "size"):
        if name not in axes:
            raise ValueError(f"[grid] needs the axis {name}")
    settings = delens.Settings(**scene.get("solver", {}))
    failure = scene.get("failure", {})
    tension_loss = failure.get("tension_loss", "anywhere")
    both_modes = bool(failure.get("both_modes", False))
    outputs = scene.get("outputs", {})
    rows, curves, lens, actuator = [], [], [], []
    names = list(axes)
    for design_id, values in enumerate(itertools.product(*(axes[n] for n in names))):
        params = dict(zip(names, values))
        design = delens.Design(**params)
        params = {p: getattr(design, p) for p in PARAMETER_COLUMNS}
        f = delens.failure_limit(design, tension_loss=tension_loss, both_modes=both_modes, settings=settings)
        rows.append(dict(design_id=design_id, **params, status=f.status, mode=f.mode, voltage=f.voltage, radius=f.radius,
                         rho0_over_a=f.rho0_over_a, rest_lens_radius_over_a=f.rest_lens_radius_over_a,
                         rho_min_over_a=f.rho_min_over_a, rho_min_over_rho0=f.rho_min_over_rho0,
                         lens_radius_over_a=f.lens_radius_over_a, lt_voltage=f.lt_voltage, lt_radius=f.lt_radius,
                         eb_voltage=f.eb_voltage, eb_radius=f.eb_radius, tension_loss=tension_loss))
        fail = f.voltage if f.status == "converged" else math.nan
        spec = outputs.get("curves")
        if spec and math.isfinite(fail):
            spec = spec if isinstance(spec, dict) else {}
            voltages = np.linspace(0.0, fail * (1.0 + float(spec.get("beyond", 0.0))), int(spec.get("points", 40)))
            for point, s in enumerate(delens.characteristic_curve(design, voltages, settings=settings)):
                curves.append(dict(design_id=design_id, **params, point=point, voltage=s.voltage, rho_over_a=s.rho_over_a,
                                   lens_radius_over_a=s.lens_radius_over_a, pressure=s.pressure, apex_stretch=s.apex_stretch,
                                   min_hoop_stress=s.min_hoop_stress, max_field=s.max_field, status=s.status,
                                   failure_mode=f.mode, failure_voltage=fail, beyond_failure=bool(s.voltage > fail * (1 + 1e-12))))
        spec = outputs.get("profiles")
        if spec:
            voltages = _profile_voltages(spec, fail)
            _profiles(design_id, params, design, voltages, settings, lens, actuator)
    frames = {"table": pd.DataFrame(rows)} if outputs.get("table", True) else {}
    if outputs.get("curves"):
        frames["curves"] = pd.DataFrame(curves)
    if outputs.get("profiles"):
        frames["lens_profiles"] = pd.DataFrame(lens)
        frames["actuator_profiles"] = pd.DataFrame(actuator)
    return frames


def _profiles(design_id, params, design, voltages, settings, lens_rows, actuator_rows) -> None:
    """Append the lens and actuator profile rows at ``voltages`` (one continuation)."""
    import delens
    from delens.profiles import ACTUATOR_COLUMNS, LENS_COLUMNS

    if not voltages:
        return
    for s in delens.characteristic_curve(design, sorted(voltages), profiles=True, settings=settings):
        for rows, profile, columns in ((lens_rows, s.lens_profile, LENS_COLUMNS), (actuator_rows, s.actuator_profile, ACTUATOR_COLUMNS)):
            if profile is None:  # not solved: one row carrying the status
                rows.append(dict(design_id=design_id, **params, voltage=s.voltage, **{c: math.nan for c in columns}, status=s.status))
                continue
            for j in range(len(profile["R"])):
                rows.append(dict(design_id=design_id, **params, voltage=s.voltage, **{c: float(profile[c][j]) for c in columns},
                                 status=s.status))


def add_profiles_at_failures(frames: dict, scene: dict) -> None:
    """Append lens/actuator profiles at each design's computed LT and EB voltages (from the
    table), in the profile frames' layout, unless that voltage is already there."""
    import delens

    table = frames.get("table")
    if table is None or "lens_profiles" not in frames:
        raise ValueError("add_failure_profiles needs outputs.table and outputs.profiles in the scene")
    settings = delens.Settings(**scene.get("solver", {}))
    lens, actuator = [], []
    for _, row in table.iterrows():
        voltages = [v for v in (row.lt_voltage, row.eb_voltage) if math.isfinite(v)]
        present = frames["lens_profiles"]
        present = present[present.design_id == row.design_id].voltage.unique()
        voltages = [v for v in voltages if not np.any(np.isclose(present, v, rtol=0, atol=1e-12))]
        if not voltages:
            continue
        params = {p: row[p] for p in PARAMETER_COLUMNS}
        design = delens.Design(**params)
        _profiles(row.design_id, params, design, voltages, settings, lens, actuator)
    for key, rows in (("lens_profiles", lens), ("actuator_profiles", actuator)):
        if rows and key in frames:
            extra = pd.DataFrame(rows)
            frame = frames[key]
            extra = extra[[c for c in frame.columns if c in extra.columns]]
            frames[key] = pd.concat([frame, extra], ignore_index=True).sort_values(["design_id", "voltage", "R"], kind="stable",
                                                                                  ignore_index=True)
