"""The creep output of a sweep: ``[outputs] creep = {hold_times = [...], ramp_rates = [...]}``.

Per design, the viscoelastic membrane's time-aware limits (docs/model.md, "Viscoelastic creep"):
the hold-limited voltage for every hold time (:func:`delens.lens_creep.hold_limits`: three creep
curves shared by all hold times), with the apex radius at the end of the hold, and the failure
voltage under a voltage ramp at every rate (:func:`delens.lens_creep.ramp_failure_voltage`).
One row per (design, hold time) and per (design, ramp rate), each with a status, in
``<stem>_creep.parquet``. The relaxed failure voltage of each design (the band's lower end) is
the failure table's. The kernel records become these columns here and only here
(:func:`compute`), for the sweep and the API alike.

Keys: ``hold_times`` (s, each > 0), ``ramp_rates`` (phi per s, each > 0; at least one of the
two lists), ``branches`` (the Maxwell branches: ``"wang_2016_vhb4910"``, Wang et al.'s VHB 4910
branches, times in s, moduli over the scene's ``[material]``'s mu, or without one over Wang et
al.'s equilibrium modulus, g_k = G_k / 15.36 kPa: in proportion to the equilibrium network), ``time_steps`` (steps of the shared hold curves, default
:data:`delens.lens_creep.HOLD_TIME_STEPS`), ``ramp_steps`` (uniform steps of a ramp up to 1.05
times the instantaneous failure voltage, default 24; the ramp failure voltage to about 5e-5 relative at 0.01/s, docs/model.md),
``lens_steps`` and ``actuator_steps`` (the fixed mesh of the creep solves, default 10 and 16:
its error, below 1e-7 relative in the hold limits against 40/64, is far below the time steps').
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
import pyarrow as pa

from delens._core.codes import STATUS_TEXTS
from delens.lens_creep import HOLD_TIME_STEPS, hold_limits, instantaneous_failure, ramp_failure_voltage
from delens.viscoelastic import WANG_2016_VHB4910, WANG_2016_VHB4910_EQUILIBRIUM_PA

KEYS = ("hold_times", "ramp_rates", "branches", "time_steps", "ramp_steps", "lens_steps", "actuator_steps")
#: The branch sets a scene names (:class:`delens.viscoelastic.ViscousBranches`, Pa and s) and the
#: modulus their moduli are taken over when the scene has no material.
BRANCH_SETS = {"wang_2016_vhb4910": (WANG_2016_VHB4910, WANG_2016_VHB4910_EQUILIBRIUM_PA)}
#: A ramp runs up to this multiple of the instantaneous failure voltage.
RAMP_UPPER = 1.05
DEFAULT_RAMP_STEPS = 24
#: The creep solves' fixed mesh (lens, actuator steps): half the elastic solver's starting mesh.
DEFAULT_MESH = (10, 16)
#: The statuses of a creep row: the solver's (a design whose failure search failed keeps its
#: status), and ``by_bisection`` (a hold limit outside the three curves' band, solved by
#: bisection instead), ``no_failure`` (a ramp that reached its top voltage intact),
#: ``no_band`` (no relaxed or instantaneous failure voltage to bound the search; see reason).
STATUS_VALUES = tuple(STATUS_TEXTS) + ("by_bisection", "no_failure", "no_band")
PROGRAM_VALUES = ("hold", "ramp")
MODE_VALUES = ("LT", "EB", "EMI", "none")


@dataclass(frozen=True)
class CreepSpec:
    """The creep inputs of a scene (see the module docstring)."""

    hold_times: tuple[float, ...] = ()
    ramp_rates: tuple[float, ...] = ()
    branches: str = "wang_2016_vhb4910"
    time_steps: int = HOLD_TIME_STEPS
    ramp_steps: int = DEFAULT_RAMP_STEPS
    lens_steps: int = DEFAULT_MESH[0]
    actuator_steps: int = DEFAULT_MESH[1]

    def spec(self) -> dict:
        return asdict(self)

    @property
    def rows(self) -> int:
        """Rows per design: one per hold time, one per ramp rate."""
        return len(self.hold_times) + len(self.ramp_rates)

    def settings(self, settings):
        """The scene's solver ``settings`` on the creep mesh (fixed steps: no refinement)."""
        return replace(settings, steps=self.lens_steps, actuator_steps=self.actuator_steps, rtol=None)

    def branch_array(self, material=None) -> np.ndarray:
        """The kernels' ``(n, 2)`` branches: moduli over ``material``'s mu (a
        :class:`delens.materials.Material`; None: over the set's own equilibrium modulus), s."""
        branches, equilibrium_pa = BRANCH_SETS[self.branches]
        return branches.array(equilibrium_pa if material is None else material.shear_modulus_pa)

    def row_keys(self) -> dict:
        """The per-row columns that do not depend on the design: program, hold_time, ramp_rate."""
        programs = ["hold"] * len(self.hold_times) + ["ramp"] * len(self.ramp_rates)
        return {
            "program": _dictionary(programs, PROGRAM_VALUES),
            "hold_time": np.array(list(self.hold_times) + [math.nan] * len(self.ramp_rates)),
            "ramp_rate": np.array([math.nan] * len(self.hold_times) + list(self.ramp_rates)),
        }


def parse_creep(where: str, value) -> CreepSpec:
    """A :class:`CreepSpec` from a scene's inline table; ``ValueError`` naming the key."""
    if not isinstance(value, dict):
        raise ValueError(f"scene {where}: must be a table {{ hold_times = [...], ramp_rates = [...] }}, got {value!r}")
    for key in value:
        if key not in KEYS:
            raise ValueError(f"scene {where}: unknown key {key!r} (valid keys: {', '.join(KEYS)})")
    lists = {}
    for key in ("hold_times", "ramp_rates"):
        items = value.get(key, [])
        if not isinstance(items, list) or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in items):
            raise ValueError(f"scene {where}.{key}: must be a list of numbers, got {items!r}")
        items = tuple(float(v) for v in items)
        if not all(math.isfinite(v) and v > 0.0 for v in items) or len(set(items)) != len(items):
            raise ValueError(f"scene {where}.{key}: values must be finite, > 0 and distinct, got {list(items)}")
        lists[key] = items
    if not lists["hold_times"] and not lists["ramp_rates"]:
        raise ValueError(f"scene {where}: give hold_times (s) or ramp_rates (phi per s), or both")
    branches = value.get("branches", "wang_2016_vhb4910")
    if branches not in BRANCH_SETS:
        raise ValueError(f"scene {where}.branches: must be one of {', '.join(BRANCH_SETS)}, got {branches!r}")
    counts = {}
    for key, default, low in (
        ("time_steps", HOLD_TIME_STEPS, 4),
        ("ramp_steps", DEFAULT_RAMP_STEPS, 4),
        ("lens_steps", DEFAULT_MESH[0], 4),
        ("actuator_steps", DEFAULT_MESH[1], 2),
    ):
        count = value.get(key, default)
        if isinstance(count, bool) or not isinstance(count, int) or not (low <= count <= 10_000):
            raise ValueError(f"scene {where}.{key}: must be an integer in [{low}, 10000], got {count!r}")
        counts[key] = count
    return CreepSpec(branches=branches, **lists, **counts)


_DICT = pa.dictionary(pa.int32(), pa.string())
#: The creep output's columns after the design parameters: (name, Arrow type, description).
FIELDS = [
    ("program", _DICT, "hold: a voltage step held for hold_time; ramp: a voltage ramp from 0 at ramp_rate"),
    ("hold_time", pa.float64(), "s, the hold of a hold row; NaN on ramp rows"),
    ("ramp_rate", pa.float64(), "phi per s, the rate of a ramp row; NaN on hold rows"),
    (
        "voltage",
        pa.float64(),
        "hold: the largest step voltage phi that neither loses tension nor breaks down at any time node of the hold; "
        "ramp: the failure voltage under the ramp (located within its time step); NaN unless status is converged or by_bisection",
    ),
    (
        "rho_min_over_a",
        pa.float64(),
        "hold: the apex radius of curvature over a at the end of the hold at that voltage (the time-aware rho_min); "
        "ramp: at the failure; NaN as voltage",
    ),
    ("mode", _DICT, "hold: the failure just above the voltage; ramp: the failure met (LT, EB, EMI); none where none"),
    (
        "failure_time",
        pa.float64(),
        "s; hold: the time node where the limit binds (at or before the hold's end); ramp: the time of the failure; NaN as voltage",
    ),
    ("relaxed_voltage", pa.float64(), "the design's failure voltage of the equilibrium network alone (the failure table's)"),
    (
        "instantaneous_voltage",
        pa.float64(),
        "the design's failure voltage with every internal variable frozen at rest (a ramp over a vanishing time); NaN if not found",
    ),
    ("status", _DICT, "converged, by_bisection, no_failure, no_band, or the design's failure-search status (see reason)"),
    (
        "reason",
        pa.string(),
        "why a row has no value (status no_band, bad_input, error), or how a by_bisection hold left the band; null otherwise",
    ),
    (
        "lens_shots",
        pa.int32(),
        "lens shots of the row's creep solves: a hold row the design's shared curves and frozen ramp (the same on each hold row), a ramp row its ramp",
    ),
]


def _dictionary(names, values) -> pa.DictionaryArray:
    lookup = {n: i for i, n in enumerate(values)}
    return pa.DictionaryArray.from_arrays(pa.array([lookup[n] for n in names], pa.int32()), pa.array(list(values)))


def error_columns(spec: CreepSpec, designs: int, status: str, reason: str | None) -> dict:
    """The creep columns of ``designs`` designs that have no creep answer (all NaN, ``status``)."""
    rows = spec.rows * designs
    keys = spec.row_keys()
    return {
        "program": pa.concat_arrays([keys["program"]] * designs) if designs else keys["program"][:0],
        "hold_time": np.tile(keys["hold_time"], designs),
        "ramp_rate": np.tile(keys["ramp_rate"], designs),
        "voltage": np.full(rows, np.nan),
        "rho_min_over_a": np.full(rows, np.nan),
        "mode": _dictionary(["none"] * rows, MODE_VALUES),
        "failure_time": np.full(rows, np.nan),
        "relaxed_voltage": np.full(rows, np.nan),
        "instantaneous_voltage": np.full(rows, np.nan),
        "status": _dictionary([status] * rows, STATUS_VALUES),
        "reason": pa.array([reason] * rows, pa.string()),
        "lens_shots": np.zeros(rows, dtype=np.int32),
    }


def design_rows(spec: CreepSpec, design, relaxed_voltage: float, settings, tension_loss: str, branches) -> list[dict]:
    """The creep rows of one design (dicts of the :data:`FIELDS` but ``program``, ``hold_time``,
    ``ramp_rate``): its hold limits, then its ramp failures; ``branches`` the kernels' array."""
    rows = []
    shared = {"relaxed_voltage": relaxed_voltage, "instantaneous_voltage": math.nan}

    def empty(status, reason, count):
        return [dict(shared, voltage=math.nan, rho_min_over_a=math.nan, mode="none", failure_time=math.nan,
                     status=status, reason=reason, lens_shots=0) for _ in range(count)]  # fmt: skip

    if not (math.isfinite(relaxed_voltage) and relaxed_voltage > 0.0):
        return empty("no_band", f"no relaxed failure voltage ({relaxed_voltage}) to bound the creep limits", spec.rows)
    try:
        if spec.hold_times:
            limits = hold_limits(
                design, spec.hold_times, branches, steps=spec.time_steps, settings=settings, tension_loss=tension_loss,
                relaxed_voltage=relaxed_voltage,
            )  # fmt: skip
            instantaneous = limits.instantaneous_voltage
            shared["instantaneous_voltage"] = instantaneous
            for k in range(len(spec.hold_times)):
                status = limits.status[k]
                rows.append(
                    dict(
                        shared,
                        voltage=limits.voltage[k],
                        rho_min_over_a=limits.rho_min_over_a[k],
                        mode=limits.mode[k],
                        failure_time=limits.failure_time[k],
                        status="converged" if status == "converged" else "by_bisection",
                        reason=None if status == "converged" else status,
                        lens_shots=limits.lens_shots,
                    )
                )
        elif spec.ramp_rates:
            failure, _shots = instantaneous_failure(
                design, branches, relaxed_voltage, settings=settings, tension_loss=tension_loss
            )
            instantaneous = failure.voltage
            shared["instantaneous_voltage"] = instantaneous
    except ValueError as error:
        return empty("no_band", str(error), spec.rows)
    for rate in spec.ramp_rates:
        upper = RAMP_UPPER * max(instantaneous, relaxed_voltage)
        failure, out = ramp_failure_voltage(
            design, rate, branches, upper=upper, steps=spec.ramp_steps, settings=settings, tension_loss=tension_loss, history=True
        )
        found = failure.mode in ("LT", "EB", "EMI")
        rows.append(
            dict(
                shared,
                voltage=failure.voltage if found else math.nan,
                rho_min_over_a=failure.rho_over_a if found else math.nan,
                mode=failure.mode if failure.mode in MODE_VALUES else "none",
                failure_time=failure.time if found else math.nan,
                status="converged" if found else ("no_failure" if failure.mode == "none" else failure.mode),
                reason=None
                if found
                else f"the ramp reached phi = {upper:.6g} without failing"
                if failure.mode == "none"
                else None,
                lens_shots=int(out["lens_shots"].sum()),
            )
        )
    return rows


def compute(
    spec: CreepSpec, designs, valid, relaxed_voltages, failure_status, settings, tension_loss: str, material=None
) -> dict:
    """The creep output's columns (after the design parameters) for ``designs`` (a list of
    :class:`delens.Design`, None where invalid): ``valid`` per design, ``relaxed_voltages`` and
    ``failure_status`` (names) from the failure table; ``material`` the scene's (the branches'
    moduli are over its mu); the solves run on the spec's mesh (:meth:`CreepSpec.settings`)."""
    branches = spec.branch_array(material)
    settings = spec.settings(settings)
    rows: list[dict] = []
    for i, design in enumerate(designs):
        if not valid[i]:
            rows += [dict(voltage=math.nan, rho_min_over_a=math.nan, mode="none", failure_time=math.nan, relaxed_voltage=math.nan,
                          instantaneous_voltage=math.nan, status="bad_input", reason=None, lens_shots=0)] * spec.rows  # fmt: skip
            continue
        if failure_status[i] != "converged" and not math.isfinite(relaxed_voltages[i]):
            rows += [dict(voltage=math.nan, rho_min_over_a=math.nan, mode="none", failure_time=math.nan, relaxed_voltage=math.nan,
                          instantaneous_voltage=math.nan, status=failure_status[i], reason=None, lens_shots=0)] * spec.rows  # fmt: skip
            continue
        rows += design_rows(spec, design, float(relaxed_voltages[i]), settings, tension_loss, branches)
    keys = spec.row_keys()
    n = len(designs)
    columns = {
        "program": pa.concat_arrays([keys["program"]] * n) if n else keys["program"][:0],
        "hold_time": np.tile(keys["hold_time"], n),
        "ramp_rate": np.tile(keys["ramp_rate"], n),
    }
    for name in ("voltage", "rho_min_over_a", "failure_time", "relaxed_voltage", "instantaneous_voltage"):
        columns[name] = np.array([row[name] for row in rows], dtype=np.float64)
    columns["mode"] = _dictionary([row["mode"] for row in rows], MODE_VALUES)
    columns["status"] = _dictionary([row["status"] for row in rows], STATUS_VALUES)
    columns["reason"] = pa.array([row["reason"] for row in rows], pa.string())
    columns["lens_shots"] = np.array([row["lens_shots"] for row in rows], dtype=np.int32)
    return columns
