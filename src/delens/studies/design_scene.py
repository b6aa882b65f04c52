"""Design search, parse: a design scene file as a :class:`DesignProblem` (the format:
:mod:`delens.studies.design_search`)."""

from __future__ import annotations

import importlib.util
import math
import re
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from delens.design import MAX_PRESTRETCH, MAX_SIZE, MAX_VOLUME
from delens.solver import TENSION_READINGS, Settings
from delens.studies.design_evaluate import DEFAULT_FIXED, OBJECTIVES, PARAMETERS, Objective
from delens.sweep.provenance import code_fingerprint
from delens.sweep.scene import check_keys, material_spec, parse_material

_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")

# ---------------------------------------------------------------------------------------------
# The problem: scene parsing.


@dataclass(frozen=True)
class DesignProblem:
    """A parsed design scene (see the module docstring)."""

    name: str
    description: str
    objective: Objective
    free: dict[str, tuple[float, float]]
    fixed: dict[str, float]
    settings: Settings = field(default_factory=Settings)
    tension_loss: str = "anywhere"
    seed: int = 1
    popsize: int = 12
    maxiter: int = 100
    tol: float = 1e-7
    refine: str = "nelder-mead"
    slices: int = 25
    margin: float = 0.0
    max_voltage: float = math.inf
    thickness_mm: float | None = None
    sqrt_mu_over_eps: float | None = None
    front_budgets: tuple[float, ...] = ()
    optics: dict | None = None  # lens_radius_mm, refractive_index, aperture ([design.optics])
    min_f_number: float = 0.0
    compare: dict[str, dict[str, float]] = field(default_factory=dict)
    text: str = ""
    material: Any = None  # [material]: a delens.materials.Material (None: Gent, jlim a parameter)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.free)

    @property
    def lower(self) -> np.ndarray:
        return np.array([self.free[k][0] for k in self.names])

    @property
    def upper(self) -> np.ndarray:
        return np.array([self.free[k][1] for k in self.names])

    def point(self, x) -> np.ndarray:
        """The full parameter row (:data:`PARAMETERS`) of free values ``x``."""
        values = dict(self.fixed)
        values.update(zip(self.names, (float(v) for v in np.atleast_1d(x))))
        return np.array([values[p] for p in PARAMETERS])

    def kilovolts(self, phi: float) -> float:
        """``Phi`` in kV for a dimensionless voltage (NaN without ``[design.units]``)."""
        if self.thickness_mm is None or self.sqrt_mu_over_eps is None:
            return math.nan
        return phi * self.thickness_mm * 1e-3 * self.sqrt_mu_over_eps / 1e3

    def store_key(self) -> dict:
        """What an evaluation depends on besides its parameters (a store must match it to be reused)."""
        return {
            "settings": asdict(self.settings),
            "tension_loss": self.tension_loss,
            "margin": self.margin,
            "optics": self.optics,
            "code_fingerprint": code_fingerprint(),
            **({} if self.material is None else {"material": material_spec(self.material)}),
        }

    def spec(self) -> dict:
        spec = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("objective", "text", "material")}
        spec = {k: (asdict(v) if hasattr(v, "__dataclass_fields__") else v) for k, v in spec.items()}
        spec["objective"] = self.objective.name
        if self.material is not None:
            spec["material"] = material_spec(self.material)
        return spec


def _fail(where: str, message: str):
    raise ValueError(f"design scene {where}: {message}")


def _keys(where: str, table, allowed) -> dict:
    check_keys(where, table, tuple(allowed), kind="design scene")
    return table


def _number(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(where, f"must be a number, got {value!r}")
    value = float(value)
    if math.isnan(value):
        _fail(where, "must not be nan")
    return value


def _integer(where: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not (low <= value <= high):
        _fail(where, f"must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


_PARAMETER_LOW = {"prestretch": 1.0, "volume": 0.0, "size": 1.0, "jlim": 0.0, "breakdown_field": 0.0}
#: The upper bounds of :class:`delens.Design` (inf allowed where the model has a meaning for it,
#: as a fixed value only: neo-Hookean, no breakdown).
_PARAMETER_HIGH = {
    "prestretch": MAX_PRESTRETCH,
    "volume": MAX_VOLUME,
    "size": MAX_SIZE,
    "jlim": math.inf,
    "breakdown_field": math.inf,
}


def _check_parameter(where: str, name: str, value: float, allow_inf: bool = False) -> float:
    low, high = _PARAMETER_LOW[name], _PARAMETER_HIGH[name]
    infinite_ok = allow_inf and name in ("jlim", "breakdown_field")
    if not (low < value <= high) or (math.isinf(value) and not infinite_ok):
        bound = f"{high:g}]" if math.isfinite(high) else ("inf]" if infinite_ok else "inf)")
        _fail(where, f"{name} must be in ({low:g}, {bound}, got {value}")
    return value


def parse_design_scene(data: dict, text: str = "") -> DesignProblem:
    """Validate a design scene as ``tomllib`` reads it; ``ValueError`` naming what is wrong."""
    _keys("file", data, ("scene", "design", "solver", "failure", "material", "plot"))
    if "scene" not in data:
        _fail("file", "missing section [scene]")
    head = _keys("[scene]", data["scene"], ("name", "description"))
    name = head.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        _fail("[scene] name", f"is required: letters, digits, '_', '.', '-' only, got {name!r}")
    if "design" not in data:
        _fail("file", "missing section [design]")
    design = _keys(
        "[design]",
        data["design"],
        (
            "objective",
            "seed",
            "popsize",
            "maxiter",
            "tol",
            "refine",
            "slices",
            "free",
            "fixed",
            "constraints",
            "units",
            "front",
            "compare",
            "optics",
        ),
    )
    objective_name = design.get("objective", "rho0_over_rho_min")
    if objective_name not in OBJECTIVES:
        _fail("[design] objective", f"must be one of {sorted(OBJECTIVES)}, got {objective_name!r}")
    objective = OBJECTIVES[objective_name]
    if objective.requires and importlib.util.find_spec(objective.requires) is None:
        _fail("[design] objective", f"{objective_name!r} needs {objective.requires}, which is not installed")

    free = {}
    for key, bounds in _keys("[design.free]", design.get("free", {}), PARAMETERS).items():
        where = f"[design.free] {key}"
        if not isinstance(bounds, list) or len(bounds) != 2:
            _fail(where, f"must be [low, high], got {bounds!r}")
        low, high = _number(where, bounds[0]), _number(where, bounds[1])
        _check_parameter(where, key, low)
        _check_parameter(where, key, high)
        if not low < high:
            _fail(where, f"needs low < high, got [{low}, {high}]")
        free[key] = (low, high)
    if not free:
        _fail("[design.free]", "names no free parameter (give bounds [low, high] of at least one)")
    fixed = {}
    for key, value in _keys("[design.fixed]", design.get("fixed", {}), PARAMETERS).items():
        if key in free:
            _fail(f"[design.fixed] {key}", "is also free")
        fixed[key] = _check_parameter(f"[design.fixed] {key}", key, _number(f"[design.fixed] {key}", value), allow_inf=True)
    material = parse_material(data["material"]) if "material" in data else None
    if material is not None:  # the membrane's own J_lim (inf for a model without one) and breakdown field
        if "jlim" in free or "jlim" in fixed:
            _fail(
                "[design] jlim", "is the material's with a [material] section: leave it out of [design.free] and [design.fixed]"
            )
        fixed["jlim"] = material.jlim if material.model in ("gent", "neo_hookean") else math.inf
        if "breakdown_field" not in free and "breakdown_field" not in fixed:
            fixed["breakdown_field"] = material.dimensionless_breakdown_field
    for key in PARAMETERS:
        if key not in free and key not in fixed:
            if key not in DEFAULT_FIXED:
                _fail("[design]", f"{key} is neither free ([design.free]) nor fixed ([design.fixed])")
            fixed[key] = DEFAULT_FIXED[key]

    units = _keys("[design.units]", design.get("units", {}), ("thickness_mm", "sqrt_mu_over_eps"))
    thickness = sqrt_mu = None
    if units:
        if set(units) != {"thickness_mm", "sqrt_mu_over_eps"}:
            _fail("[design.units]", "give both thickness_mm (H) and sqrt_mu_over_eps (V/m)")
        thickness = _number("[design.units] thickness_mm", units["thickness_mm"])
        sqrt_mu = _number("[design.units] sqrt_mu_over_eps", units["sqrt_mu_over_eps"])
        if not (0 < thickness < math.inf and 0 < sqrt_mu < math.inf):
            _fail("[design.units]", f"thickness_mm and sqrt_mu_over_eps must be in (0, inf), got {thickness}, {sqrt_mu}")

    optics_table = _keys("[design.optics]", design.get("optics", {}), ("lens_radius_mm", "refractive_index", "aperture"))
    optics = None
    if optics_table:
        for key in ("lens_radius_mm", "refractive_index"):
            if key not in optics_table:
                _fail("[design.optics]", f"needs {key}")
        optics = {
            "lens_radius_mm": _number("[design.optics] lens_radius_mm", optics_table["lens_radius_mm"]),
            "refractive_index": _number("[design.optics] refractive_index", optics_table["refractive_index"]),
            "aperture": _number("[design.optics] aperture", optics_table.get("aperture", 0.9)),
        }
        if not (0 < optics["lens_radius_mm"] < math.inf and optics["refractive_index"] > 1.0 and 0 < optics["aperture"] <= 1):
            _fail("[design.optics]", f"needs lens_radius_mm > 0, refractive_index > 1 and aperture in (0, 1], got {optics}")
    if objective.name == "power_range_diopters" and optics is None:
        _fail("[design] objective", "power_range_diopters needs [design.optics] lens_radius_mm and refractive_index")
    constraints = _keys(
        "[design.constraints]", design.get("constraints", {}), ("margin", "max_voltage", "max_voltage_kv", "min_f_number")
    )
    min_f_number = _number("[design.constraints] min_f_number", constraints.get("min_f_number", 0.0))
    if min_f_number < 0:
        _fail("[design.constraints] min_f_number", f"must be >= 0, got {min_f_number}")
    if min_f_number > 0 and optics is None:
        _fail("[design.constraints] min_f_number", "needs [design.optics] (the f-number comes from the optics)")
    margin = _number("[design.constraints] margin", constraints.get("margin", 0.0))
    if not (0.0 <= margin < 1.0):
        _fail("[design.constraints] margin", f"must be in [0, 1), got {margin}")
    if "max_voltage" in constraints and "max_voltage_kv" in constraints:
        _fail("[design.constraints]", "give max_voltage (phi) or max_voltage_kv, not both")
    max_voltage = math.inf
    if "max_voltage" in constraints:
        max_voltage = _number("[design.constraints] max_voltage", constraints["max_voltage"])
    elif "max_voltage_kv" in constraints:
        if thickness is None:
            _fail("[design.constraints] max_voltage_kv", "needs [design.units] thickness_mm and sqrt_mu_over_eps")
        kv = _number("[design.constraints] max_voltage_kv", constraints["max_voltage_kv"])
        max_voltage = kv * 1e3 / (thickness * 1e-3 * sqrt_mu)
    if not (max_voltage > 0.0):
        _fail("[design.constraints]", f"the voltage budget must be > 0, got {max_voltage}")

    front = _keys("[design.front]", design.get("front", {}), ("budgets",))
    budgets = ()
    if front:
        values = front.get("budgets")
        if not isinstance(values, list) or not values:
            _fail("[design.front] budgets", f"must be a non-empty list of voltages (phi), got {values!r}")
        budgets = tuple(_number(f"[design.front] budgets[{i}]", v) for i, v in enumerate(values))
        if any(not (0 < b < math.inf) for b in budgets) or any(b2 <= b1 for b1, b2 in zip(budgets, budgets[1:])):
            _fail("[design.front] budgets", f"must be positive, finite and increasing, got {list(budgets)}")

    compare = {}
    compare_table = design.get("compare", {})
    _keys("[design.compare]", compare_table, tuple(compare_table) if isinstance(compare_table, dict) else ())
    for label, values in compare_table.items():
        where = f"[design.compare] {label}"
        _keys(where, values, tuple(free))
        if set(values) != set(free):
            _fail(where, f"must give every free parameter ({', '.join(free)})")
        compare[label] = {k: _number(f"{where}.{k}", v) for k, v in values.items()}

    solver = _keys("[solver]", data.get("solver", {}), tuple(f.name for f in fields(Settings)))
    try:
        settings = Settings(**solver)
    except ValueError as error:
        _fail("[solver]", str(error))
    failure = _keys("[failure]", data.get("failure", {}), ("tension_loss",))
    tension_loss = failure.get("tension_loss", "anywhere")
    if tension_loss not in TENSION_READINGS:
        _fail("[failure] tension_loss", f"must be one of {sorted(TENSION_READINGS)}, got {tension_loss!r}")
    refine = design.get("refine", "nelder-mead")
    if refine not in ("nelder-mead", "none"):
        _fail("[design] refine", f"must be 'nelder-mead' or 'none', got {refine!r}")
    tol = _number("[design] tol", design.get("tol", 1e-7))
    if not (0.0 < tol < 1.0):
        _fail("[design] tol", f"must be in (0, 1), got {tol}")
    return DesignProblem(
        name=name,
        description=str(head.get("description", "")),
        objective=objective,
        free=free,
        fixed=fixed,
        settings=settings,
        tension_loss=tension_loss,
        seed=_integer("[design] seed", design.get("seed", 1), 0, 2**63 - 1),
        popsize=_integer("[design] popsize", design.get("popsize", 12), 2, 1000),
        maxiter=_integer("[design] maxiter", design.get("maxiter", 100), 1, 100_000),
        tol=tol,
        refine=refine,
        slices=_integer("[design] slices", design.get("slices", 25), 0, 10_000),
        margin=margin,
        max_voltage=max_voltage,
        thickness_mm=thickness,
        sqrt_mu_over_eps=sqrt_mu,
        front_budgets=budgets,
        optics=optics,
        min_f_number=min_f_number,
        compare=compare,
        text=text,
        material=material,
    )


def load_design_scene(path) -> DesignProblem:
    """Read a design scene file (a path, or the name of a shipped scene)."""
    from delens.sweep.scene import read_scene_file

    path, text, data = read_scene_file(path, "design scene")
    try:
        return parse_design_scene(data, text)
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
