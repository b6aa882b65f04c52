"""Scene files: what a sweep computes, as a TOML file (shipped ones in ``delens/scenes/``, found by name) (read with ``tomllib``).

Format (every section but ``[scene]`` and ``[grid]`` is optional)::

    [scene]
    name = "fig6a"                 # required: letters, digits, _ . -; output delens-results/<name>.parquet
    description = "..."            # optional free text
    [grid]                         # the designs: the Cartesian product of the axes
    prestretch = [2, 3, 4, 5, 6]   # b/B, each in (1, inf)             (required)
    volume = [0.16]                # v/a^3, each in (0, inf)            (required)
    size = {linspace = [1.5, 6, 10]}   # B/A, each in (1, inf)          (required)
    jlim = [120]                   # Gent limit J_lim (eq 16), > 0, inf allowed; default [120]
    breakdown_field = [7.042]      # over sqrt(mu/eps), in (0, inf); default [200e6/2.84e7]
    [solver]                       # any delens.Settings field: steps, actuator_steps, grading,
    steps = 24                     #   tolerance, max_iterations, rtol, max_refinement
    rtol = 1e-6                    #   accuracy target per design; "none": fixed steps (defaults: delens.Settings())
    [failure]
    tension_loss = "anywhere"      # or "outer_edge", "ignored" (see delens.failure_limit)
    both_modes = false             # also continue past the first failure to the other one
    [outputs]                      # compute ONLY these (default, if the section is absent: table)
    table = true                   # failure table, one row per design
    curves = { points = 40, beyond = 0.0 }   # rho/a etc. at `points` voltages from 0 to
                                   #   phi_fail (1 + beyond), one continuation per design
    profiles = { voltages = [0.0, 0.1, 0.2] }  # or { fractions = [0.0, 0.5, 1.0] } of phi_fail
    optics = { lens_radius_mm = 3.8, refractive_index = 1.40 }  # optical columns in the table
                                   #   (delens.optics.columns; needs table = true)
    creep = { hold_times = [1, 10, 60, 600], ramp_rates = [0.01] }  # viscoelastic limits,
                                   #   one row per hold / ramp (delens.sweep.creep: <stem>_creep.parquet)
    [material]                     # the membrane (default: Gent with the [grid] jlim axis)
    name = "vhb4910_arruda_boyce"  # a shipped material (delens.materials.LIBRARY), or a user one:
    # model = "mooney_rivlin"      #   a key of delens.materials.MODELS, with its constants
    # constants = { c1_pa = 50e3, c2_pa = 10e3 }     #   (Pa; a model's names: delens.materials.MODELS)
    # relative_permittivity = 2.8  #   and optionally breakdown_field_v_per_m = 80e6
    [plot]                         # free-form, ignored by the sweep driver (``delens figure``)
    kind = "fig6"

With a ``[material]`` the grid has no ``jlim`` axis (a Gent material's J_lim is its own, the
other models have none: the column holds ``inf``) and ``breakdown_field`` defaults to the
material's breakdown field over its ``sqrt(mu/eps)`` (``inf`` where none is known: then no
breakdown is checked); all else is dimensionless as without one.

An axis is a list of numbers, a single number (an axis of one value), ``{linspace = [start,
stop, n]}`` or ``{geomspace = [start, stop, n]}`` (numpy's, endpoints included). Values of an
axis must be distinct. A range of more than :data:`LAZY_AXIS` values is never built: it is a
:class:`RangeAxis`, whose values are computed for the designs of each chunk (bit for bit
numpy's), and the grid's size is known (in Python integers, no overflow) before any value is. Profile voltages (or fractions) must be finite, >= 0 and strictly
increasing (one continuation passes through them). An unknown section or key is a
``ValueError`` naming it. The designs are numbered ``design_id`` in C order over the axes
``prestretch, volume, size, jlim, breakdown_field`` (the last varies fastest). A combination
the model rejects (``jlim`` not above the Gent invariant of the prestretch) is not an error of
the scene: its row gets the status ``bad_input``.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from delens.design import PARAMETER_DEFAULTS, PARAMETERS, Design
from delens.optics.columns import OpticsSpec, parse_optics
from delens.solver import TENSION_READINGS, Settings
from delens.sweep import physical
from delens.sweep.creep import CreepSpec, parse_creep

#: Grid axes in design-id order (the last varies fastest): the fields of :class:`delens.Design`.
AXES = PARAMETERS
REQUIRED_AXES = tuple(a for a in AXES if a not in PARAMETER_DEFAULTS)
AXIS_DEFAULTS = PARAMETER_DEFAULTS
#: Open lower bound of each axis, and whether inf is allowed.
AXIS_RANGES = {
    "prestretch": (1.0, False),
    "volume": (0.0, False),
    "size": (1.0, False),
    "jlim": (0.0, True),
    "breakdown_field": (0.0, True),
    # the physical axes of a [device] scene (delens.sweep.physical), each replacing one above
    "liquid_volume_ul": (0.0, False),
    "frame_radius_mm": (0.0, False),
}
SECTIONS = ("scene", "grid", "solver", "failure", "outputs", "material", "device", "plot")
#: The keys of a ``[material]`` section.
MATERIAL_KEYS = ("name", "model", "constants", "relative_permittivity", "breakdown_field_v_per_m")
#: Ranges longer than this are kept lazy (:class:`RangeAxis`); shorter ones are arrays as before
#: (their fingerprints list every value, so existing outputs keep their fingerprints).
LAZY_AXIS = 100_000
#: Design ids are int64: a grid has fewer designs than this.
MAX_GRID = 2**63 - 1
OUTPUTS = ("table", "curves", "lens_profiles", "actuator_profiles", "creep")
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True)
class Curves:
    """``points`` voltages from 0 to ``phi_fail (1 + beyond)`` per design."""

    points: int
    beyond: float = 0.0


@dataclass(frozen=True)
class Profiles:
    """Profiles at fixed ``voltages`` or at ``fractions`` of each design's phi_fail (one is None)."""

    voltages: tuple[float, ...] | None = None
    fractions: tuple[float, ...] | None = None

    @property
    def values(self) -> tuple[float, ...]:
        return self.voltages if self.voltages is not None else self.fractions


@dataclass(frozen=True, eq=False)
class Scene:
    """A parsed, validated scene (see the module docstring for the file format)."""

    name: str
    description: str
    axes: dict[str, np.ndarray]
    settings: Settings
    tension_loss: str
    both_modes: bool
    table: bool
    curves: Curves | None
    profiles: Profiles | None
    plot: dict = field(default_factory=dict)
    text: str = ""
    path: Path | None = None
    optics: OpticsSpec | None = None  # [outputs] optics: the table's optical columns
    material: Any = None  # [material]: a delens.materials.Material (None: Gent from the jlim axis)
    device: Any = None  # [device]: a delens.sweep.physical.DeviceSpec (the table's physical columns)
    creep: CreepSpec | None = None  # [outputs] creep: hold-limited and ramp failure voltages

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(self.axes[a]) for a in AXES)

    @property
    def size(self) -> int:
        """Number of designs (a Python integer: the product of the axis lengths never wraps)."""
        return math.prod(self.shape)

    @property
    def needs_failure(self) -> bool:
        """Whether any output needs the failure limit (phi_fail) of each design."""
        return (
            self.table
            or self.curves is not None
            or (self.profiles is not None and self.profiles.fractions is not None)
            or self.creep is not None  # its band starts at the relaxed failure voltage
        )

    @property
    def outputs(self) -> tuple[str, ...]:
        """The output keys this scene writes (a subset of :data:`OUTPUTS`)."""
        keys = []
        if self.table:
            keys.append("table")
        if self.curves is not None:
            keys.append("curves")
        if self.profiles is not None:
            keys += ["lens_profiles", "actuator_profiles"]
        if self.creep is not None:
            keys.append("creep")
        return tuple(keys)

    def grid_indices(self, design_ids: np.ndarray) -> tuple[np.ndarray, ...]:
        """The axis indices ``(i_prestretch, ..., i_breakdown_field)`` of the designs."""
        if self.size > MAX_GRID:
            raise ValueError(f"the grid has {self.size} designs: design ids are int64, at most {MAX_GRID}")
        return np.unravel_index(np.asarray(design_ids, dtype=np.int64), self.shape)

    def axis_values(self, axis: str, index: np.ndarray) -> np.ndarray:
        """The values of ``axis`` at the indices ``index`` (an array, or a lazy range's values)."""
        values = self.axes[axis]
        return values.at(index) if isinstance(values, RangeAxis) else values[index]

    def spec(self) -> dict:
        """The computational content (what the results depend on), JSON-ready."""
        return {
            "axes": {a: axis_spec(self.axes[a]) for a in AXES},
            "settings": asdict(self.settings),
            "failure": {"tension_loss": self.tension_loss, "both_modes": self.both_modes},
            "outputs": {
                "table": self.table,
                "curves": None if self.curves is None else asdict(self.curves),
                "profiles": None if self.profiles is None else asdict(self.profiles),
                **({} if self.optics is None else {"optics": self.optics.spec()}),
                **({} if self.creep is None else {"creep": self.creep.spec()}),
            },
            **({} if self.material is None else {"material": material_spec(self.material)}),
            **({} if self.device is None else {"device": self.device.spec()}),
        }

    def fingerprint(self) -> str:
        """SHA-256 of :meth:`spec` (``inf`` as a string): a resumed sweep must match it."""
        text = json.dumps(self.spec(), sort_keys=True, default=str, allow_nan=True)
        return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class RangeAxis:
    """A long ``linspace`` / ``geomspace`` axis, never built whole: :meth:`at` computes the values
    at given indices exactly as numpy computes them (``start + i * step``, the last value
    ``stop``; geomspace: ``10 ** linspace(log10 start, log10 stop)`` with both endpoints exact)."""

    kind: str
    start: float
    stop: float
    n: int

    def __len__(self) -> int:
        return self.n

    @property
    def dtype(self):
        return np.dtype(np.float64)

    def at(self, index) -> np.ndarray:
        index = np.asarray(index, dtype=np.int64)
        low, high = (np.log10(self.start), np.log10(self.stop)) if self.kind == "geomspace" else (self.start, self.stop)
        low, high = np.float64(low), np.float64(high)
        step = (high - low) / (self.n - 1)
        values = index.astype(np.float64) * step + low
        if self.kind == "geomspace":
            values = np.power(10.0, values)
            values[index == 0] = self.start
        values[index == self.n - 1] = self.stop if self.kind == "geomspace" else high
        return values

    def __getitem__(self, index):
        if isinstance(index, slice):
            return self.at(np.arange(self.n)[index])
        if np.ndim(index) == 0:
            return float(self.at(np.array([index]))[0])
        return self.at(index)

    def __array__(self, dtype=None, copy=None):
        return self.at(np.arange(self.n)).astype(dtype or np.float64, copy=False)

    def __iter__(self):
        return iter(self.__array__())

    def tolist(self) -> list[float]:
        return self.__array__().tolist()

    def copy(self) -> np.ndarray:
        return self.__array__()

    def spec(self) -> dict:
        return {self.kind: [self.start, self.stop, self.n]}


def axis_spec(values) -> list[float] | dict:
    """An axis in a scene's :meth:`Scene.spec`: its values, or a lazy range's ``{kind: [start, stop, n]}``."""
    return values.spec() if isinstance(values, RangeAxis) else [float(v) for v in values]


def _range_axis(where: str, kind: str, start: float, stop: float, n: int) -> RangeAxis:
    """A lazy range, checked without building it: in range at its ends (it is monotonic) and
    its values distinct (a step well above the float resolution of its values)."""
    axis = RangeAxis(kind, start, stop, n)
    if kind == "linspace":
        resolution = np.spacing(max(abs(start), abs(stop)))
        if abs(stop - start) / (n - 1) <= 8 * resolution:
            _fail(where, f"values must be distinct: {n} values from {start} to {stop} are closer than the float resolution")
    else:
        high = max(abs(math.log10(start)), abs(math.log10(stop)))
        ratio = abs(math.log(stop / start)) / (n - 1)
        if ratio <= 8 * (np.finfo(np.float64).eps + math.log(10) * np.spacing(high)):
            _fail(where, f"values must be distinct: {n} values from {start} to {stop} are closer than the float resolution")
    return axis


def _describe_axis(values) -> str:
    if isinstance(values, dict):  # a lazy range's spec
        kind, (start, stop, n) = next(iter(values.items()))
        return f"{kind}({start:g}, {stop:g}, {n})"
    if len(values) <= 6:
        return "[" + ", ".join(f"{float(v):g}" for v in values) + "]"
    return f"{len(values)} values {float(values[0]):g}..{float(values[-1]):g}"


def spec_differences(old: dict, new: dict) -> list[str]:
    """What differs between two scenes' :meth:`Scene.spec`, by name: ``"[grid] volume: [0.05,
    0.3] -> [0.1, 0.2]"``, ``"[solver] steps: 20 -> 16"``, ..."""
    old, new = (json.loads(json.dumps(spec, default=str)) for spec in (old, new))  # tuples as lists, as stored
    found = []
    old_axes, new_axes = old.get("axes", {}), new.get("axes", {})
    for axis in AXES:
        if old_axes.get(axis) != new_axes.get(axis):
            before = _describe_axis(old_axes[axis]) if axis in old_axes else "absent"
            found.append(f"[grid] {axis}: {before} -> {_describe_axis(new_axes.get(axis, []))}")
    for section, key in (("[solver]", "settings"), ("[failure]", "failure"), ("[outputs]", "outputs")):
        before, after = old.get(key, {}) or {}, new.get(key, {}) or {}
        for name in sorted(set(before) | set(after)):
            if before.get(name) != after.get(name):
                found.append(f"{section} {name}: {before.get(name)!r} -> {after.get(name)!r}")
    return found


def _fail(where: str, message: str, kind: str = "scene") -> None:
    raise ValueError(f"{kind} {where}: {message}")


def _check_keys(where: str, table: Any, allowed: tuple[str, ...], kind: str = "scene") -> None:
    """``ValueError`` (``"<kind> <where>: ..."``) unless ``table`` is a TOML table with only ``allowed`` keys."""
    if not isinstance(table, dict):
        _fail(where, f"must be a table, got {table!r}", kind)
    for key in table:
        if key not in allowed:
            _fail(where, f"unknown key {key!r} (valid keys: {', '.join(allowed)})", kind)


check_keys = _check_keys


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(where, f"must be a number, got {value!r}")
    return float(value)


def _axis(name: str, value: Any) -> np.ndarray:
    where = f"[grid] {name}"
    if isinstance(value, dict):
        if len(value) != 1 or next(iter(value)) not in ("linspace", "geomspace"):
            _fail(where, f"a range must be {{linspace = [start, stop, n]}} or {{geomspace = [start, stop, n]}}, got {value!r}")
        kind, spec = next(iter(value.items()))
        if not isinstance(spec, list) or len(spec) != 3:
            _fail(where, f"{kind} takes [start, stop, n], got {spec!r}")
        start, stop = _number(f"{where} {kind} start", spec[0]), _number(f"{where} {kind} stop", spec[1])
        n = spec[2]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            _fail(where, f"{kind} n must be an integer >= 1, got {n!r}")
        if not (math.isfinite(start) and math.isfinite(stop)):
            _fail(where, f"{kind} start and stop must be finite, got {start}, {stop}")
        if kind == "geomspace" and not (start > 0.0 and stop > 0.0):
            _fail(where, f"geomspace start and stop must be > 0, got {start}, {stop}")
        if n > LAZY_AXIS:  # never built: checked from its ends (the values are monotonic)
            values = _range_axis(where, kind, start, stop, n)
            low, allow_inf = AXIS_RANGES[name]
            for v in (start, stop):
                if not (v > low):
                    upper = "inf]" if allow_inf else "inf)"
                    _fail(where, f"values must be in ({low:g}, {upper}, got {v}")
            return values
        values = np.linspace(start, stop, n) if kind == "linspace" else np.geomspace(start, stop, n)
    elif isinstance(value, list):
        if not value:
            _fail(where, "must not be empty")
        values = np.array([_number(f"{where}[{i}]", v) for i, v in enumerate(value)], dtype=np.float64)
    else:
        values = np.array([_number(where, value)], dtype=np.float64)
    low, allow_inf = AXIS_RANGES[name]
    for v in values:
        if math.isnan(v) or not (v > low) or (math.isinf(v) and not allow_inf):
            upper = "inf]" if allow_inf else "inf)"
            _fail(where, f"values must be in ({low:g}, {upper}, got {v}")
    if len(np.unique(values)) != len(values):
        _fail(where, f"values must be distinct, got {values.tolist()}")
    return values.astype(np.float64)


def _increasing(where: str, value: Any) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        _fail(where, f"must be a non-empty list of numbers, got {value!r}")
    values = tuple(_number(f"{where}[{i}]", v) for i, v in enumerate(value))
    for v in values:
        if not (math.isfinite(v) and v >= 0.0):
            _fail(where, f"values must be finite and >= 0, got {v}")
    if any(b <= a for a, b in zip(values, values[1:])):
        _fail(where, f"values must be strictly increasing, got {list(values)}")
    return values


def parse_grid(grid: Any) -> dict[str, np.ndarray]:
    """The axes of a scene's ``[grid]`` table (as ``tomllib`` reads it), defaults filled in;
    ``ValueError`` naming the axis that is wrong."""
    _check_keys("[grid]", grid, AXES)
    for axis in REQUIRED_AXES:
        if axis not in grid:
            _fail("[grid]", f"missing required axis {axis!r}")
    return {a: _axis(a, grid.get(a, [AXIS_DEFAULTS.get(a)])) for a in AXES}


def grid_designs(axes: dict[str, np.ndarray], material=None) -> list[Design]:
    """The designs of a grid, in design-id order (C order over :data:`AXES`)."""
    shape = tuple(len(axes[a]) for a in AXES)
    axes = {a: np.asarray(axes[a]) for a in AXES}
    return [Design(**{a: float(axes[a][i]) for a, i in zip(AXES, index)}, material=material) for index in np.ndindex(*shape)]


def material_spec(material) -> dict:
    """What the results depend on of a material (its name is not: two names, one material)."""
    return {
        "model": material.model,
        "constants": dict(sorted(material.constants.items())),
        "relative_permittivity": material.relative_permittivity,
        "breakdown_field_v_per_m": material.breakdown_field_v_per_m,
    }


def parse_material(section: Any):
    """The :class:`delens.materials.Material` of a ``[material]`` table: ``name`` of a shipped
    material, or ``model`` and ``constants`` (and ``relative_permittivity``, default 1: the
    dimensionless solve does not use it; ``breakdown_field_v_per_m``, default none)."""
    from delens import materials

    if not isinstance(section, dict):
        _fail("[material]", f"must be a table, got {section!r}")
    _check_keys("[material]", section, MATERIAL_KEYS)
    if "name" in section and "model" not in section:
        if len(section) != 1:
            _fail("[material]", "give a shipped material's name alone, or model and constants (with a name if you like)")
        try:
            return materials.get(section["name"])
        except ValueError as error:
            _fail("[material] name", str(error))
    if "model" not in section or "constants" not in section:
        _fail("[material]", f"give name = one of {sorted(materials.LIBRARY)}, or model and constants")
    constants = section["constants"]
    if not isinstance(constants, dict):
        _fail("[material] constants", f"must be a table of numbers, got {constants!r}")
    allowed = materials.MODELS[section["model"]].constants if section["model"] in materials.MODELS else ()
    for key, value in constants.items():
        if allowed and key not in allowed:
            _fail("[material] constants", f"unknown constant {key!r} for model {section['model']!r}: one of {allowed}")
        _number(f"[material] constants.{key}", value)
    permittivity = _number("[material] relative_permittivity", section.get("relative_permittivity", 1.0))
    breakdown = section.get("breakdown_field_v_per_m")
    if breakdown is not None:
        breakdown = _number("[material] breakdown_field_v_per_m", breakdown)
        if not (0.0 < breakdown < math.inf):
            _fail("[material] breakdown_field_v_per_m", f"must be in (0, inf) V/m, got {breakdown}")
    if not (0.0 < permittivity < math.inf):
        _fail("[material] relative_permittivity", f"must be in (0, inf), got {permittivity}")
    try:
        material = materials.Material(
            name=str(section.get("name", f"user_{section['model']}")),
            model=section["model"],
            constants={k: float(v) for k, v in constants.items()},
            relative_permittivity=permittivity,
            breakdown_field_v_per_m=breakdown,
            sources={"constants": "given in the scene"},
        )
        material.kernel_parameters()  # the model's own checks of its constants
    except (KeyError, ValueError) as error:
        _fail("[material]", str(error).strip("'\""))
    return material


def physical_grid(grid: dict, device) -> dict:
    """``[grid]`` with its physical axes (:data:`delens.sweep.physical.PHYSICAL_AXES`) replaced
    by the dimensionless ones they give, with the device's lens radius."""
    grid = dict(grid)
    for name, target in physical.PHYSICAL_AXES.items():
        if name not in grid:
            continue
        if device is None:
            _fail(f"[grid] {name}", "is in physical units: it needs a [device] section (lens_radius_mm, layer_thickness_mm)")
        if target in grid:
            _fail(f"[grid] {name}", f"replaces the {target} axis: give one of {target} and {name}")
        values = _axis(name, grid.pop(name))
        if isinstance(values, RangeAxis):
            _fail(f"[grid] {name}", f"a physical axis holds at most {LAZY_AXIS} values, got {len(values)}")
        if name == "frame_radius_mm" and not (values > device.lens_radius_mm).all():
            _fail(
                f"[grid] {name}",
                f"every frame radius must exceed [device] lens_radius_mm = {device.lens_radius_mm}, got {values.min()}",
            )
        grid[target] = [float(v) for v in physical.dimensionless_axis(name, values, device)]
    return grid


def material_axes(axes: dict[str, np.ndarray], grid: dict, material) -> dict[str, np.ndarray]:
    """The axes with a material: ``jlim`` its own (``inf`` for a model without one), and the
    breakdown field its own unless the grid gives one."""
    if material is None:
        return axes
    if "jlim" in grid:
        _fail(
            "[grid] jlim", "is the material's with a [material] section (a Gent material's J_lim, inf otherwise): remove the axis"
        )
    axes = dict(axes)
    own = material.jlim if material.model in ("gent", "neo_hookean") else math.inf
    axes["jlim"] = np.array([own])
    if "breakdown_field" not in grid:
        axes["breakdown_field"] = np.array([material.dimensionless_breakdown_field])
    return axes


#: The type of each ``[solver]`` key (``rtol`` may also be "none").
_SOLVER_TYPES = {
    "steps": int,
    "actuator_steps": int,
    "grading": float,
    "tolerance": float,
    "max_iterations": int,
    "rtol": float,
    "max_refinement": int,
    "warm_block": int,
}
#: The int32 columns ``steps`` / ``actuator_steps`` of a sweep table hold the finest mesh.
_MAX_MESH = 2**31 - 1


def parse_solver(solver: Any) -> Settings:
    """The :class:`delens.Settings` of a ``[solver]`` table: each key's type checked (a list or a
    string where a number belongs is named, not a TypeError), then the meshes it implies
    checked up front: the starting mesh must leave the kernels' step budget at least
    ``max_iterations`` Newton iterations (else every design would end ``work_limit``), and the
    finest mesh of the refinement ladder must fit the table's int32 columns."""
    from delens._core.newton import STEP_BUDGET, iteration_budget

    _check_keys("[solver]", solver, tuple(f.name for f in fields(Settings)))
    if isinstance(solver.get("rtol"), str) and solver["rtol"].lower() == "none":
        solver = {**solver, "rtol": None}  # TOML has no null: rtol = "none" means fixed steps
    for name, value in solver.items():
        if value is None and name == "rtol":
            continue
        if _SOLVER_TYPES.get(name) is int and (isinstance(value, bool) or not isinstance(value, int)):
            _fail(f"[solver] {name}", f"must be an integer, got {value!r}")
        if _SOLVER_TYPES.get(name) is float:
            _number(f"[solver] {name}", value)
    try:
        settings = Settings(**solver)
    except (TypeError, ValueError) as error:
        _fail("[solver]", str(error))
    budget = iteration_budget.py_func(settings.kernel_settings())
    if budget < settings.max_iterations:
        per_iteration = 3 * settings.steps + 2 * settings.actuator_steps
        _fail(
            "[solver] steps",
            f"steps = {settings.steps} with actuator_steps = {settings.actuator_steps} cost {per_iteration} integrator "
            f"steps a Newton iteration: the kernels' budget of {STEP_BUDGET} steps a call allows {budget} iterations, "
            f"fewer than max_iterations = {settings.max_iterations} (every design would end work_limit); "
            f"keep 3 steps + 2 actuator_steps <= {STEP_BUDGET // settings.max_iterations}",
        )
    finest = settings.mesh_at(settings.max_refinement)
    if max(finest) > _MAX_MESH:
        _fail(
            "[solver] max_refinement",
            f"refined {settings.max_refinement} times the mesh is {finest[0]}/{finest[1]} steps, above {_MAX_MESH}; "
            "lower max_refinement or the starting steps",
        )
    return settings


def parse_scene(data: dict, *, text: str | None = None, path: Path | None = None, material=None) -> Scene:
    """Validate a scene given as the dict ``tomllib`` reads; ``ValueError`` naming what is wrong.
    ``material``: a :class:`delens.materials.Material` object instead of a ``[material]`` table
    (for :func:`delens.explore`; not both)."""
    _check_keys("file", data, SECTIONS)
    for section in ("scene", "grid"):
        if section not in data:
            _fail("file", f"missing section [{section}]")
    head = data["scene"]
    _check_keys("[scene]", head, ("name", "description"))
    name = head.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        _fail("[scene] name", f"is required: letters, digits, '_', '.', '-' only, got {name!r}")
    description = head.get("description", "")
    if not isinstance(description, str):
        _fail("[scene] description", f"must be a string, got {description!r}")

    if material is not None and "material" in data:
        _fail("[material]", "given twice: as a table and as a Material object")
    if material is None and "material" in data:
        material = parse_material(data["material"])
    device = None
    grid = data["grid"]
    if "device" in data:
        _check_keys("[device]", data["device"], physical.DEVICE_KEYS)
        device = physical.parse_device(data["device"], material, _fail, _number)
    if isinstance(grid, dict) and any(name in grid for name in physical.PHYSICAL_AXES):
        grid = physical_grid(grid, device)
    axes = material_axes(parse_grid(grid), grid, material)

    settings = parse_solver(data.get("solver", {}))

    failure = data.get("failure", {})
    _check_keys("[failure]", failure, ("tension_loss", "both_modes"))
    tension_loss = failure.get("tension_loss", "anywhere")
    if tension_loss not in TENSION_READINGS:
        _fail("[failure] tension_loss", f"must be one of {sorted(TENSION_READINGS)}, got {tension_loss!r}")
    both_modes = failure.get("both_modes", False)
    if not isinstance(both_modes, bool):
        _fail("[failure] both_modes", f"must be true or false, got {both_modes!r}")

    outputs = data.get("outputs", {"table": True})
    _check_keys("[outputs]", outputs, ("table", "curves", "profiles", "optics", "creep"))
    table = outputs.get("table", False)
    if not isinstance(table, bool):
        _fail("[outputs] table", f"must be true or false, got {table!r}")
    curves = None
    if "curves" in outputs:
        spec = outputs["curves"]
        _check_keys("[outputs] curves", spec, ("points", "beyond"))
        points = spec.get("points")
        if isinstance(points, bool) or not isinstance(points, int) or not (2 <= points <= 100_000):
            _fail("[outputs] curves.points", f"is required, an integer in [2, 100000], got {points!r}")
        beyond = _number("[outputs] curves.beyond", spec.get("beyond", 0.0))
        if not (math.isfinite(beyond) and beyond >= 0.0):
            _fail("[outputs] curves.beyond", f"must be finite and >= 0, got {beyond}")
        curves = Curves(points=points, beyond=beyond)
    profiles = None
    if "profiles" in outputs:
        spec = outputs["profiles"]
        _check_keys("[outputs] profiles", spec, ("voltages", "fractions"))
        if len(spec) != 1:
            _fail("[outputs] profiles", "give exactly one of voltages or fractions")
        key = next(iter(spec))
        values = _increasing(f"[outputs] profiles.{key}", spec[key])
        profiles = Profiles(**{key: values})
    creep = parse_creep("[outputs] creep", outputs["creep"]) if "creep" in outputs else None
    if not (table or curves or profiles or creep):
        _fail("[outputs]", "asks for nothing: set table = true, curves, profiles or creep")
    optics = parse_optics("[outputs] optics", outputs["optics"]) if "optics" in outputs else None
    if optics is not None and not table:
        _fail("[outputs] optics", "adds columns to the table: set table = true")

    plot = data.get("plot", {})
    if not isinstance(plot, dict):
        _fail("[plot]", f"must be a table, got {plot!r}")
    return Scene(
        name=name,
        description=description,
        axes=axes,
        settings=settings,
        tension_loss=tension_loss,
        both_modes=both_modes,
        table=table,
        curves=curves,
        profiles=profiles,
        plot=dict(plot),
        text=text if text is not None else to_toml(data),
        path=path,
        optics=optics,
        creep=creep,
        material=material,
        device=device,
    )


def read_scene_file(path, kind: str = "scene") -> tuple[Path, str, dict]:
    """Find a scene file (a path, or the name of a shipped scene), read it as UTF-8 text and
    parse its TOML: ``(path, text, data)``. ``ValueError`` naming the file (``"<kind> file
    PATH: ..."``) if it is not text or not TOML; ``FileNotFoundError`` if there is none."""
    path = find_scene(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except UnicodeDecodeError as error:
        raise ValueError(
            f"{kind} file {path}: not a text file (byte {error.start} is not UTF-8): a scene is a TOML text file"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{kind} file {path}: not valid TOML: {error}") from None
    return Path(path), text, data


def load_scene(path) -> Scene:
    """Read and validate a scene file (``ValueError`` on a bad scene, ``FileNotFoundError`` if absent)."""
    path, text, data = read_scene_file(path)
    try:
        return parse_scene(data, text=text, path=path)
    except ValueError as error:  # name the file: "scene file PATH: [grid] prestretch: ..."
        message = str(error).removeprefix("scene ").removeprefix("file: ")
        raise ValueError(f"scene file {path}: {message}") from None


def as_scene(scene) -> Scene:
    """A :class:`Scene` from a Scene, a scene dict, a path to a scene file or the name of a
    shipped scene (``"grid"``, ``"tables"``: :mod:`delens.scenes`)."""
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, dict):
        return parse_scene(scene)
    if isinstance(scene, (str, Path)):
        return load_scene(find_scene(scene))
    raise ValueError(f"scene must be a path, a dict or a Scene, got {type(scene).__name__}")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        if math.isnan(value):
            return "nan"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise ValueError(f"cannot write {value!r} to TOML")


def to_toml(data: dict) -> str:
    """TOML text of a scene dict (sections of keys with scalar, list or inline-table values)."""
    lines = []
    for section, table in data.items():
        if not isinstance(table, dict):
            raise ValueError(f"scene section {section!r} must be a table")
        lines.append(f"[{section}]")
        lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()]
        lines.append("")
    return "\n".join(lines)


def find_scene(name_or_path) -> Path:
    """A scene path: as given if that file exists, else the shipped scene of that name
    (:mod:`delens.scenes`, package data)."""
    from delens.scenes import names, scene_path

    path = Path(name_or_path)
    if path.is_file():
        return path
    try:
        return scene_path(path.name)
    except FileNotFoundError:
        raise FileNotFoundError(
            f"scene {name_or_path} not found: not a file, and not a shipped scene ({', '.join(names())})"
        ) from None
