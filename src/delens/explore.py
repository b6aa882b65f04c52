"""Sweeping a grid of designs in memory: ``delens.explore(prestretch=..., volume=..., size=...)``.

The axes make a scene (:func:`delens.sweep.scene.parse_scene`, the same validation as a scene
file's ``[grid]``), computed by the sweep driver's chunk computation
(:func:`delens.sweep.isolate.compute_isolated`: same chunks, same kernels, so the rows are those of the
Parquet table of the same scene, bit for bit) over threads (the kernels release the GIL). The
result is a pandas DataFrame with the columns and dtypes of the Parquet table as
``pandas.read_parquet`` gives them (``status`` and ``mode`` categorical); ``.to_xarray()`` puts
it on the grid's coordinates (needs ``pip install "delens[xarray]"``).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict

import numpy as np
import pandas as pd
import pyarrow as pa

from delens.design import DEFAULT_BREAKDOWN_FIELD, DEFAULT_JLIM, Design
from delens.solver import Settings

#: Output names explore accepts; "profiles" gives both lens_profiles and actuator_profiles.
EXPLORE_OUTPUTS = ("table", "curves", "profiles")
_AXES = ("prestretch", "volume", "size", "jlim", "breakdown_field")


def resolve_workers(workers) -> int:
    """``"auto"`` (or -1): the cores this process may use; else an integer in [1, 256]."""
    if isinstance(workers, str):
        if workers.strip().lower() != "auto":
            raise ValueError(f"workers must be 'auto' or an integer in [1, 256], got {workers!r}")
        workers = -1
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)):
        raise ValueError(f"workers must be 'auto' or an integer in [1, 256], got {workers!r}")
    if workers == -1:
        try:
            return max(1, min(256, len(os.sched_getaffinity(0))))
        except AttributeError:  # not on Linux
            return max(1, min(256, os.cpu_count() or 1))
    if not (1 <= workers <= 256):
        raise ValueError(f"workers must be 'auto', -1 or an integer in [1, 256], got {workers}")
    return int(workers)


def _axis(name: str, value):
    """An axis as the scene's [grid] takes it: a list of floats, or a {linspace|geomspace} range."""
    if isinstance(value, dict):
        return dict(value)
    if isinstance(value, range):
        value = list(value)
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a number, a sequence of numbers or a range, got the string {value!r}")
    array = np.asarray(value)
    if array.dtype.kind not in "iuf" or array.ndim > 1:
        raise ValueError(
            f"{name} must be a number, a 1-d sequence of numbers or a {{'linspace': [start, stop, n]}} range, got {value!r}"
        )
    return [float(v) for v in np.atleast_1d(array)]


def _outputs(outputs, points: int, beyond: float, profile_voltages, profile_fractions) -> dict:
    if isinstance(outputs, str):
        outputs = (outputs,)
    outputs = tuple(outputs)
    unknown = [o for o in outputs if o not in EXPLORE_OUTPUTS + ("lens_profiles", "actuator_profiles")]
    if unknown or not outputs:
        raise ValueError(f"outputs must be a non-empty subset of {EXPLORE_OUTPUTS}, got {outputs!r}")
    section: dict = {"table": "table" in outputs}
    if "curves" in outputs:
        section["curves"] = {"points": points, "beyond": beyond}
    if any(o in outputs for o in ("profiles", "lens_profiles", "actuator_profiles")):
        if profile_voltages is not None and profile_fractions is not None:
            raise ValueError("give profile_voltages or profile_fractions, not both")
        if profile_voltages is not None:
            section["profiles"] = {"voltages": [float(v) for v in np.atleast_1d(profile_voltages)]}
        else:
            fractions = (0.0, 0.5, 1.0) if profile_fractions is None else profile_fractions
            section["profiles"] = {"fractions": [float(v) for v in np.atleast_1d(fractions)]}
    return section


def explore_scene(
    prestretch,
    volume,
    size,
    jlim=None,
    breakdown_field=None,
    *,
    outputs=("table",),
    settings: Settings | None = None,
    tension_loss: str = "anywhere",
    both_modes: bool = False,
    points: int = 40,
    beyond: float = 0.0,
    profile_voltages=None,
    profile_fractions=None,
    name: str = "explore",
    material=None,
):
    """The :class:`delens.sweep.scene.Scene` that :func:`explore` computes (``ValueError`` on bad axes)."""
    from delens.sweep.scene import parse_scene

    if settings is None:
        settings = Settings()
    if not isinstance(settings, Settings):
        raise ValueError(f"settings must be a delens.Settings, got {type(settings).__name__}")
    values = dict(prestretch=prestretch, volume=volume, size=size, jlim=jlim, breakdown_field=breakdown_field)
    given = list(_AXES)
    if material is not None:
        from delens.materials import Material

        if not isinstance(material, Material):
            raise ValueError(f"material must be None or a delens.materials.Material, got {type(material).__name__}")
        if jlim is not None:
            raise ValueError(f"jlim is the material's with material={material.name!r}: leave jlim out, got {jlim!r}")
        given = [a for a in _AXES if a != "jlim" and (a != "breakdown_field" or breakdown_field is not None)]
    values["jlim"] = DEFAULT_JLIM if jlim is None else jlim
    values["breakdown_field"] = DEFAULT_BREAKDOWN_FIELD if breakdown_field is None else breakdown_field
    data = {
        "scene": {"name": name},
        "grid": {a: _axis(a, values[a]) for a in given},
        "solver": asdict(settings),
        "failure": {"tension_loss": tension_loss, "both_modes": both_modes},
        "outputs": _outputs(outputs, points, beyond, profile_voltages, profile_fractions),
    }
    scene = parse_scene(data, material=material)
    check_domain(scene.axes)
    return scene


#: A design inside the domain of every single parameter, used to check one axis at a time.
_PROBE = {"prestretch": 2.0, "volume": 0.16, "size": 2.76, "jlim": math.inf, "breakdown_field": DEFAULT_BREAKDOWN_FIELD}


def check_domain(axes: dict) -> None:
    """Every axis value inside the domain of :class:`delens.Design` (the one rule: its
    validation, checked on one parameter at a time): ``ValueError`` naming the parameter, its
    range and the value. What depends on two parameters (``jlim`` above the Gent invariant of the
    prestretch) is left to each design: such a grid point is a row with status ``bad_input``."""
    for name in _AXES:
        if name == "jlim":  # its lower bound depends on the prestretch: per design
            continue
        for value in np.asarray(axes[name], dtype=np.float64):
            try:
                Design(**{**_PROBE, name: float(value)})
            except ValueError as error:
                raise ValueError(f"{name} axis: {error}") from None


def compute_scene(scene, *, workers="auto", progress=False, chunk_size: int | None = None) -> dict[str, pa.Table]:
    """Every chunk of ``scene`` by :func:`delens.sweep.isolate.compute_isolated` over threads, as one Arrow
    table per output (the schema of the Parquet file, without the ``chunk`` column). ``progress``:
    True, False or "auto" (:func:`delens.progress.wants_progress`); the bar appears after 2 s."""
    from delens.progress import bar as progress_bar
    from delens.sweep.chunk import default_chunk_size
    from delens.sweep.isolate import compute_isolated
    from delens.sweep.schema import schema

    workers = resolve_workers(workers)
    designs = scene.size
    chunk_size = default_chunk_size(designs) if chunk_size is None else int(chunk_size)
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    chunks = [(c, s, min(s + chunk_size, designs)) for c, s in enumerate(range(0, designs, chunk_size))]
    results: dict[int, dict] = {}
    bar = progress_bar(designs, scene.name, progress)
    try:
        if workers == 1:
            for c, s, e in chunks:
                results[c] = compute_isolated(scene, c, s, e)[0]
                bar.update(e - s)
        else:
            with ThreadPoolExecutor(min(workers, len(chunks))) as executor:
                futures = {executor.submit(compute_isolated, scene, c, s, e): (c, e - s) for c, s, e in chunks}
                for future in futures:  # in chunk order; all run concurrently
                    c, n = futures[future]
                    results[c] = future.result()[0]
                    bar.update(n)
    finally:
        bar.close()
    tables = {}
    for key in scene.outputs:
        table = pa.concat_tables([results[c][key] for c, _s, _e in chunks]).drop_columns(["chunk"])
        tables[key] = table.cast(schema(key))
    return tables


class GridFrame(pd.DataFrame):
    """A DataFrame of sweep rows that knows its grid: :meth:`to_xarray` puts it on the grid's
    coordinates (dims prestretch, volume, size, jlim, breakdown_field, and ``point`` for curves);
    ``outputs``: every frame the same :func:`explore` call computed, by output name."""

    _metadata = ["grid_axes", "grid_attrs", "outputs"]

    @property
    def _constructor(self):
        return GridFrame

    def to_xarray(self):
        """An ``xarray.Dataset`` with one variable per result column on the grid's axes.

        Needs xarray (``pip install "delens[xarray]"``). Rows must be table or curve rows (one per
        design, or per design and ``point``); categorical columns become strings.
        """
        return frame_to_xarray(self, getattr(self, "grid_axes", None), getattr(self, "grid_attrs", None))


def frame_to_xarray(frame: pd.DataFrame, axes: dict | None = None, attrs: dict | None = None):
    """A table or curves frame of a sweep (in memory or read from Parquet) as an xarray Dataset
    on the grid's coordinates (see :meth:`GridFrame.to_xarray`)."""
    try:
        import xarray as xr
    except ImportError:
        raise ImportError('to_xarray needs xarray, an optional dependency: pip install "delens[xarray]"') from None
    from delens.sweep.schema import column_descriptions

    index_columns = [f"i_{a}" for a in _AXES]
    missing = [c for c in index_columns + list(_AXES) if c not in frame.columns]
    if missing:
        raise ValueError(f"to_xarray needs the grid columns of a sweep output; missing {missing}")
    if axes is None:  # read the axes back from the rows (a frame read from Parquet)
        axes = {}
        for a in _AXES:
            pairs = frame[[f"i_{a}", a]].drop_duplicates().sort_values(f"i_{a}")
            values = np.full(int(pairs[f"i_{a}"].max()) + 1, np.nan)
            values[pairs[f"i_{a}"].to_numpy()] = pairs[a].to_numpy()
            axes[a] = values
    dims = list(_AXES)
    shape = [len(axes[a]) for a in _AXES]
    index = [frame[c].to_numpy(np.int64) for c in index_columns]
    coords = {a: np.asarray(axes[a], dtype=np.float64) for a in _AXES}
    if "point" in frame.columns:
        if "R" in frame.columns:
            raise ValueError("to_xarray takes table or curves rows; profiles have a varying number of rows per state")
        points = frame["point"].to_numpy(np.int64)
        dims.append("point")
        shape.append(int(points.max()) + 1)
        index.append(points)
        coords["point"] = np.arange(shape[-1])
    flat = np.ravel_multi_index(index, shape)
    if len(np.unique(flat)) != len(flat):
        raise ValueError("to_xarray: more than one row per grid point")
    skip = set(index_columns) | set(_AXES) | {"point"}
    descriptions = {}
    for output in ("table", "curves"):
        for k, v in column_descriptions(output).items():
            descriptions.setdefault(k, v)
    variables = {}
    for column in frame.columns:
        if column in skip:
            continue
        values = frame[column]
        if isinstance(values.dtype, (pd.CategoricalDtype, pd.StringDtype)) or values.dtype == object:
            array = np.full(int(np.prod(shape)), "", dtype=object)
            array[flat] = values.astype(object).where(values.notna(), "").astype(str).to_numpy(dtype=object)
        elif values.dtype.kind == "f":
            array = np.full(int(np.prod(shape)), np.nan)
            array[flat] = values.to_numpy()
        else:  # integers and booleans: complete grids keep their dtype
            if len(flat) == int(np.prod(shape)):
                array = np.empty(int(np.prod(shape)), dtype=values.dtype)
            else:
                array = np.full(int(np.prod(shape)), np.nan)
            array[flat] = values.to_numpy()
        attributes = {"description": descriptions[column]} if column in descriptions else {}
        variables[column] = (dims, array.reshape(shape), attributes)
    return xr.Dataset(variables, coords=coords, attrs=dict(attrs or {}))


def explore(
    prestretch,
    volume,
    size,
    jlim=None,
    breakdown_field=None,
    *,
    outputs=("table",),
    workers="auto",
    settings: Settings | None = None,
    tension_loss: str = "anywhere",
    both_modes: bool = False,
    points: int = 40,
    beyond: float = 0.0,
    profile_voltages=None,
    profile_fractions=None,
    progress="auto",
    as_xarray: bool = False,
    chunk_size: int | None = None,
    allow_large: bool = False,
    material=None,
):
    """The failure table (or curves, profiles) of every design of a grid, in memory.

    Each axis (``prestretch`` b/B, ``volume`` v/a^3, ``size`` B/A, ``jlim``, ``breakdown_field``
    over sqrt(mu/eps); the units of :class:`delens.Design`) is a number, a sequence or array of
    numbers, a ``range``, or ``{"linspace": [start, stop, n]}`` / ``{"geomspace": [...]}``; the
    designs are their Cartesian product, numbered ``design_id`` in C order (the last axis
    varies fastest), as in a scene file. ``jlim`` defaults to 120 and ``breakdown_field`` to the
    paper's 200 MV/m over 2.84e7 V/m. ``material``: a :class:`delens.materials.Material` (as a
    scene's ``[material]``): then ``jlim`` is the material's (leave it out) and
    ``breakdown_field`` defaults to the material's.

    The domain is that of :class:`delens.Design` (its docstring gives each range): a value
    outside it is a ``ValueError`` naming the axis, as ``Design`` raises. The one bound that
    depends on two axes (``jlim`` above the Gent invariant of the prestretch) is checked per
    design: such a grid point is a row with status ``bad_input``.

    ``outputs``: any of "table" (one row per design), "curves" (``points`` voltages from 0 to
    phi_fail (1 + ``beyond``)), "profiles" (lens and actuator profiles at ``profile_voltages``,
    or at ``profile_fractions`` of phi_fail, default 0, 0.5, 1). ``workers``: threads ("auto":
    every core). ``settings``, ``tension_loss``, ``both_modes``: as :func:`delens.failure_limit`;
    ``settings.warm_block`` (default 64; 0: cold) warm-starts the failure searches from
    neighbouring designs along the grid's innermost axis (fewer shots; the rows depend on neither
    ``chunk_size`` nor ``workers``: ``delens.Settings``). ``progress``: a bar once the work takes
    over 2 s; "auto" (default) when someone watches (a terminal or a notebook), or True/False.
    A grid of more than 1e7 designs (:data:`delens.sweep.driver.MAX_DESIGNS`) is refused with a
    time estimate unless ``allow_large=True`` (the command line's ``--yes``).

    Returns a :class:`GridFrame`, always a pandas DataFrame with the Parquet table's columns and
    dtypes, and ``to_xarray()``: the first output asked for (the table, else the curves, else the
    lens profiles); every output asked for is in its ``outputs`` dict (``frame.outputs["curves"]``;
    "profiles" gives "lens_profiles" and "actuator_profiles"). ``as_xarray=True``: that frame's
    ``to_xarray()`` instead (an xarray Dataset).
    """
    import delens
    from delens.sweep.provenance import code_fingerprint

    scene = explore_scene(
        prestretch,
        volume,
        size,
        jlim,
        breakdown_field,
        outputs=outputs,
        settings=settings,
        tension_loss=tension_loss,
        both_modes=both_modes,
        points=points,
        beyond=beyond,
        profile_voltages=profile_voltages,
        profile_fractions=profile_fractions,
        material=material,
    )
    from delens.sweep.driver import MAX_DESIGNS, GridTooLarge, estimate_seconds

    if scene.size > MAX_DESIGNS and not allow_large:
        seconds, timed = estimate_seconds(scene, resolve_workers(workers))
        raise GridTooLarge(
            f"the grid has {scene.size:.3g} designs (more than {MAX_DESIGNS:.0e}); estimated time {seconds / 60:.0f} min "
            f"(from a timed sample of {timed} designs); pass allow_large=True to run it"
        )
    tables = compute_scene(scene, workers=workers, progress=progress, chunk_size=chunk_size)
    attrs = {
        "delens_version": delens.__version__,
        "code_fingerprint": code_fingerprint(),
        "tension_loss": scene.tension_loss,
        "both_modes": int(scene.both_modes),
        **{f"settings_{k}": v for k, v in asdict(scene.settings).items()},
    }
    frames = {}
    for key in ("table", "curves", "lens_profiles", "actuator_profiles"):
        if key not in tables:
            continue
        frame = GridFrame(tables[key].to_pandas())
        frame.grid_axes = {a: scene.axes[a].copy() for a in _AXES}
        frame.grid_attrs = dict(attrs, output=key)
        frames[key] = frame
    for frame in frames.values():
        frame.outputs = frames
    first = next(iter(frames.values()))
    return first.to_xarray() if as_xarray else first
