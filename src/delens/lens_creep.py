"""The lens over time: viscoelastic creep, failure during a hold, the safe voltage for a hold.

``delens.creep(design, program, branches=...)`` solves the lens and actuator quasi-statically at
every node of a voltage program (:class:`delens.voltage_program.VoltageProgram`) with Maxwell
branches in both membranes (:mod:`delens._core.viscous_shots`; docs/model.md, "Viscoelastic
creep") and returns a DataFrame over time. :func:`hold_limited_voltage` is the largest step
voltage that survives a hold without LT or EB; :func:`ramp_failure_voltage` the failure under a
ramp at a rate. Dimensionless throughout: voltage phi, lengths over A (``rho_over_a`` over
the prestretched radius a, as the elastic results), time in the unit of the branches' times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from delens._core.codes import Status, Tension
from delens._core.material import membrane_stresses
from delens._core.viscous_shots import (
    CREEP_DTYPE,
    FAILURE_DTYPE,
    creep_kernel,
)
from delens.design import Design
from delens.solver import Settings, design_parameters, rest_state
from delens.voltage_program import VoltageProgram

TENSION_READINGS = {"anywhere": int(Tension.ANYWHERE), "outer_edge": int(Tension.OUTER_EDGE), "ignored": int(Tension.IGNORED)}
#: Failure modes by kernel status.
MODES = {
    int(Status.LOSS_OF_TENSION): "LT",
    int(Status.ELECTRICAL_BREAKDOWN): "EB",
    int(Status.ELECTROMECHANICAL_INSTABILITY): "EMI",
    int(Status.NO_FAILURE): "none",
}
#: The fixed mesh of creep solves (the elastic solver's starting mesh, no refinement).
CREEP_SETTINGS = Settings(rtol=None)


@dataclass(frozen=True)
class CreepFailure:
    """The first failure of a history: ``mode`` "LT", "EB", "EMI" (no quasi-static state past
    ``time``), "none", or the numerical status that stopped it; ``time``, ``voltage`` and
    ``radius`` (R/A) where it happened, ``rho_over_a`` there."""

    mode: str
    time: float
    voltage: float
    radius: float
    rho_over_a: float


def _branches_array(branches) -> np.ndarray:
    array = np.ascontiguousarray(branches, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2 or not np.all(np.isfinite(array[:, 0])) or np.any(array[:, 0] < 0.0):
        raise ValueError("branches must be an (n, 2) array of (modulus over mu >= 0, relaxation time > 0)")
    if np.any(~(array[:, 1] > 0.0)):
        raise ValueError("branches' relaxation times must be > 0")
    return array


def _rest_unknowns(design: Design, settings: Settings) -> np.ndarray:
    rest = rest_state(design, settings=settings)
    if rest.status != "converged":
        raise ValueError(f"the design's rest state is {rest.status}: no creep history from it")
    return np.array([rest.apex_stretch, rest.pressure, rest.frame_stretch])


def creep_history(
    design: Design,
    times,
    voltages,
    branches,
    *,
    settings: Settings | None = None,
    tension_loss: str = "anywhere",
    stop_at_failure: bool = False,
    rest_unknowns: np.ndarray | None = None,
):
    """The kernel over explicit time nodes: ``(records, failure record)``. The equilibrium
    network is the design's material (:attr:`delens.Design.kernel_material`: the paper's Gent
    model, or ``Design.material`` of any model)."""
    settings = CREEP_SETTINGS if settings is None else settings
    if tension_loss not in TENSION_READINGS:
        raise ValueError(f"tension_loss must be one of {sorted(TENSION_READINGS)}, got {tension_loss!r}")
    times = np.ascontiguousarray(times, dtype=np.float64)
    voltages = np.ascontiguousarray(voltages, dtype=np.float64)
    if times.ndim != 1 or times.shape != voltages.shape or len(times) == 0 or np.any(np.diff(times) < 0.0):
        raise ValueError("times must be a non-decreasing 1-d array with one voltage each")
    x = _rest_unknowns(design, settings) if rest_unknowns is None else np.array(rest_unknowns, dtype=np.float64)
    out = np.zeros(len(times), CREEP_DTYPE)
    failure = np.zeros(1, FAILURE_DTYPE)
    creep_kernel(
        design_parameters(design),
        _branches_array(branches),
        settings.kernel_settings(),
        times,
        voltages,
        TENSION_READINGS[tension_loss],
        bool(stop_at_failure),
        x,
        out,
        failure,
    )
    return out, failure[0]


def _failure(design: Design, record) -> CreepFailure:
    code = int(record["status"])
    return CreepFailure(
        mode=MODES.get(code, Status.text_of(code)),
        time=float(record["time"]),
        voltage=float(record["voltage"]),
        radius=float(record["radius"]),
        rho_over_a=float(record["rho"]) / design.prestretch,
    )


def creep(
    design: Design,
    program: VoltageProgram,
    branches,
    *,
    steps: int = 100,
    first_step: float | None = None,
    settings: Settings | None = None,
    tension_loss: str = "anywhere",
    stop_at_failure: bool = False,
):
    """The design over ``program``: a DataFrame over its time nodes (``program.grid(steps,
    first_step)``; a jump gives two rows at its time, before and after).

    ``branches``: the ``(n, 2)`` array of Maxwell branches, moduli over the design's modulus mu,
    times in the program's time unit (e.g. ``WANG_2016_VHB4910.array(mu_pa)``). Columns: ``t``,
    ``voltage``, ``rho_over_a``, ``lens_radius_over_a``, the unknowns, ``lt_margin`` (the hoop
    stress per the ``tension_loss`` reading, over the prestress), ``eb_margin`` (``1 - e_max /
    E_EB``), where each is least, ``apex_height_over_a`` (the cap's height over its rim), ``newton_iterations``, ``status`` ("converged", or
    "loss_of_tension"/"electrical_breakdown" past that failure, or why no state was found).
    ``frame.attrs["failure"]`` is the first failure (:class:`CreepFailure`), located within its
    time step.
    """
    import pandas as pd

    if not isinstance(program, VoltageProgram):
        raise ValueError("program must be a delens.voltage_program.VoltageProgram")
    times, voltages = program.grid(steps=steps, first_step=first_step)
    out, failure = creep_history(
        design,
        times,
        voltages,
        branches,
        settings=settings,
        tension_loss=tension_loss,
        stop_at_failure=stop_at_failure,
    )
    prestress = _prestress(design)
    lt = out["frame_hoop_stress"] if tension_loss == "outer_edge" else out["min_hoop_stress"]
    lt_margin = lt / prestress if tension_loss != "ignored" else np.full(len(out), np.inf)
    eb_margin = 1.0 - out["max_field"] / design.breakdown_field
    names = []
    for code, lt_value, eb_value in zip(out["status"], lt_margin, eb_margin):
        if code != Status.CONVERGED:
            names.append(Status.text_of(code))
        elif lt_value <= 0.0:
            names.append("loss_of_tension")
        elif eb_value <= 0.0:
            names.append("electrical_breakdown")
        else:
            names.append("converged")
    solved = out["status"] == Status.CONVERGED
    frame = pd.DataFrame(
        {
            "t": times,
            "voltage": voltages,
            "rho_over_a": np.where(solved, out["rho"] / design.prestretch, np.nan),
            "lens_radius_over_a": np.where(solved, out["lens_radius"] / design.prestretch, np.nan),
            "apex_height_over_a": np.where(solved, out["apex_height"] / design.prestretch, np.nan),
            "apex_stretch": np.where(solved, out["apex_stretch"], np.nan),
            "pressure": np.where(solved, out["pressure"], np.nan),
            "frame_stretch": np.where(solved, out["frame_stretch"], np.nan),
            "lt_margin": np.where(solved, lt_margin, np.nan),
            "lt_radius": np.where(solved, design.size if tension_loss == "outer_edge" else out["min_hoop_stress_radius"], np.nan),
            "eb_margin": np.where(solved, eb_margin, np.nan),
            "max_field_radius": np.where(solved, out["max_field_radius"], np.nan),
            "newton_iterations": out["newton_iterations"],
            "status": names,
        }
    )
    frame.attrs["failure"] = _failure(design, failure)
    return frame


def _prestress(design: Design) -> float:
    return float(membrane_stresses(design.prestretch, design.prestretch, design.kernel_material)[0])


@dataclass(frozen=True)
class HoldLimit:
    """The largest step voltage surviving a hold of ``hold`` without LT or EB (to ``xtol``), the
    apex radius at its end (``rho_min_over_a``: the time-aware failure-limited rho_min), and
    the failure just above it (mode, time)."""

    hold: float
    voltage: float
    rho_min_over_a: float
    mode: str
    failure_time: float
    curves: int


def _hold_margin(design, voltage, hold, branches, steps, first_step, settings, tension_loss, x_rest, times=None):
    """The least failure margin over the nodes of a step to ``voltage`` held ``hold`` (NaN where
    a node has no state), the history, and its first failure; ``times``: the nodes (a jump at 0,
    then the hold's nodes) instead of the program's grid."""
    if times is None:
        times, voltages = VoltageProgram.step(voltage, hold).grid(steps=steps, first_step=first_step)
    else:
        times = np.asarray(times, dtype=np.float64)
        times = times[times <= hold * (1.0 + 1e-12)]
        voltages = np.full(len(times), float(voltage))
        voltages[0] = 0.0
    out, failure = creep_history(
        design, times, voltages, branches, settings=settings, tension_loss=tension_loss, rest_unknowns=x_rest
    )
    if np.any(out["status"] != Status.CONVERGED):
        return math.nan, out, failure
    prestress = _prestress(design)
    if tension_loss == "ignored":
        lt = np.full(len(out), np.inf)
    else:
        lt = (out["frame_hoop_stress"] if tension_loss == "outer_edge" else out["min_hoop_stress"]) / prestress
    eb = 1.0 - out["max_field"] / design.breakdown_field
    return float(np.min(np.minimum(lt, eb))), out, failure


def hold_limited_voltage(
    design: Design,
    hold: float,
    branches,
    *,
    upper: float,
    xtol: float = 1e-9,
    steps: int = 60,
    first_step: float | None = None,
    settings: Settings | None = None,
    tension_loss: str = "anywhere",
    times=None,
) -> HoldLimit:
    """The largest phi whose step, held for ``hold``, fails neither by LT nor EB at any time node
    (nor ends the quasi-static branch): the root in (0, ``upper``) of the least margin over the
    hold, by the Illinois method (bisection where a history has no state), to ``xtol``.

    ``upper`` must fail (e.g. above the instantaneous material's failure voltage).
    ``first_step`` defaults to 1e-3 of the hold. ``times``: the time nodes (0 twice, a jump,
    then the hold's; e.g. :func:`hold_grid`) instead of ``steps`` geometric ones.
    """
    settings = CREEP_SETTINGS if settings is None else settings
    first_step = 1e-3 * hold if first_step is None else first_step
    x_rest = _rest_unknowns(design, settings)

    def evaluate(voltage):
        return _hold_margin(design, voltage, hold, branches, steps, first_step, settings, tension_loss, x_rest, times)

    a, (fa, a_out, _) = 0.0, evaluate(0.0)
    b = float(upper)
    fb, _, b_failure = evaluate(b)
    if fb > 0.0:
        raise ValueError(f"upper = {upper} survives the hold; give a voltage that fails")
    curves = 2
    side = 0
    while b - a > xtol and curves < 100:
        if math.isnan(fb):
            c = 0.5 * (a + b)
        else:
            c = b - fb * (b - a) / (fb - fa)
            if not (a < c < b):
                c = 0.5 * (a + b)
        fc, c_out, c_failure = evaluate(c)
        curves += 1
        if fc > 0.0:
            a, fa, a_out = c, fc, c_out
            if side == 1 and not math.isnan(fb):
                fb *= 0.5
            side = 1
        else:
            b, fb, b_failure = c, fc, c_failure
            if side == -1:
                fa *= 0.5
            side = -1
        if fc == 0.0:
            break
    solved = a_out["status"] == Status.CONVERGED
    rho = float(np.min(a_out["rho"][solved][1:])) / design.prestretch if a > 0.0 else math.nan
    mode = MODES.get(int(b_failure["status"]), Status.text_of(int(b_failure["status"])))
    return HoldLimit(
        hold=float(hold), voltage=a, rho_min_over_a=rho, mode=mode, failure_time=float(b_failure["time"]), curves=curves
    )


def ramp_failure_voltage(
    design: Design,
    rate: float,
    branches,
    *,
    upper: float,
    steps: int = 200,
    settings: Settings | None = None,
    tension_loss: str = "anywhere",
    history: bool = False,
):
    """The first failure under a ramp from 0 at ``rate`` (phi per time unit) up to ``upper``,
    located within its time step (``steps`` uniform steps over the ramp): a
    :class:`CreepFailure` (mode "none" if ``upper`` is reached intact); with ``history`` also
    the kernel's records of the ramp (``(failure, records)``)."""
    program = VoltageProgram.ramp(rate, upper)
    times, voltages = program.grid(steps=steps)
    out, failure = creep_history(
        design, times, voltages, branches, settings=settings, tension_loss=tension_loss, stop_at_failure=True
    )
    return (_failure(design, failure), out) if history else _failure(design, failure)


def hold_limited_grid(
    designs,
    holds,
    branches,
    *,
    workers: int = 1,
    steps: int | None = None,
    settings: Settings | None = None,
    tension_loss: str = "anywhere",
):
    """The hold-limited voltage of every design for every hold time (:func:`hold_limits`, all
    holds of a design from its shared curves): a DataFrame, one row per (design, hold) with the
    design's parameters, ``hold``, ``voltage``, ``rho_min_over_a``, ``mode``, ``failure_time``,
    ``curves`` (the design's) and ``status`` ("converged", "converged (by bisection: ...)", or
    why the design has no answer: one bad design never stops the grid). The kernels release
    the GIL: ``workers`` threads share the designs."""
    from concurrent.futures import ThreadPoolExecutor

    import pandas as pd

    designs = list(designs)
    holds = [float(h) for h in holds]
    steps = HOLD_TIME_STEPS if steps is None else int(steps)

    def one(design):
        base = {name: getattr(design, name) for name in ("prestretch", "volume", "size", "jlim", "breakdown_field")}
        try:
            limits = hold_limits(design, holds, branches, steps=steps, settings=settings, tension_loss=tension_loss)
        except ValueError as error:  # a rest state that fails, no failure to bound the band
            return [
                dict(
                    base,
                    hold=h,
                    voltage=math.nan,
                    rho_min_over_a=math.nan,
                    mode="none",
                    failure_time=math.nan,
                    curves=0,
                    status=str(error),
                )
                for h in holds
            ]
        return [
            dict(
                base,
                hold=h,
                voltage=limits.voltage[k],
                rho_min_over_a=limits.rho_min_over_a[k],
                mode=limits.mode[k],
                failure_time=limits.failure_time[k],
                curves=limits.curves,
                status=limits.status[k],
            )
            for k, h in enumerate(holds)
        ]

    with ThreadPoolExecutor(max(1, int(workers))) as pool:
        results = list(pool.map(one, designs))
    return pd.DataFrame([row for rows in results for row in rows])


# --- Every hold time at once: the hold-limited voltages from three creep curves --------------

#: Time steps of the shared creep curves of :func:`hold_limits` (geometric from ``first_step``
#: to the longest hold, every hold time a node).
HOLD_TIME_STEPS = 24
#: The frozen ramp of :func:`instantaneous_failure`: its nodes as multiples of the relaxed
#: failure voltage (dense near it, where the instantaneous failure of a relaxed membrane is).
FROZEN_RAMP = (0.5, 0.8, 0.9, 0.95, 1.0, 1.02, 1.05, 1.1, 1.2, 1.4, 1.7, 2.0, 3.0)
#: The band of the three curves reaches this fraction of ``|V_inst - V_relaxed|`` below the
#: lower of the two (the hold-limited voltage of a long hold lies a little below the relaxed
#: failure: the hoop stress overshoots during the hold), and at least this much of V_relaxed.
BAND_BELOW = 0.25
BAND_FLOOR = 1e-3


@dataclass(frozen=True)
class HoldLimits:
    """The hold-limited voltages of one design for a list of hold times (:func:`hold_limits`):
    per hold ``voltage``, ``rho_min_over_a`` (the apex radius at the end of the hold at that
    voltage), ``mode`` (the failure just above it: "LT", "EB") and ``failure_time`` (the node
    where it binds), and ``status`` ("converged", or why there is none); the relaxed and the
    instantaneous failure voltages that set the band, the curves run and their lens shots."""

    holds: tuple[float, ...]
    voltage: tuple[float, ...]
    rho_min_over_a: tuple[float, ...]
    mode: tuple[str, ...]
    failure_time: tuple[float, ...]
    status: tuple[str, ...]
    relaxed_voltage: float
    instantaneous_voltage: float
    curves: int
    lens_shots: int


def hold_grid(holds, steps: int = HOLD_TIME_STEPS, first_step: float = 1e-3) -> np.ndarray:
    """The time nodes of the shared curves: a jump at 0 (two nodes), then ``steps`` steps growing
    geometrically from ``first_step`` to the longest hold (:meth:`VoltageProgram.grid`), with
    every hold time added as a node."""
    longest = max(holds)
    times, _ = VoltageProgram.step(1.0, longest).grid(steps=steps, first_step=min(first_step, longest / steps))
    return np.concatenate([times[:2], np.unique(np.concatenate([times[2:], np.asarray(holds, dtype=np.float64)]))])


def instantaneous_failure(
    design: Design, branches, relaxed_voltage: float, *, settings=None, tension_loss="anywhere", x_rest=None
):
    """The failure of the instantaneous material (every internal variable frozen at rest): a
    ramp over a vanishing time (:data:`FROZEN_RAMP` times the relaxed failure voltage), its
    failure located within the voltage increment. Returns ``(CreepFailure, lens shots)``."""
    voltages = np.array((0.0,) + tuple(f * relaxed_voltage for f in FROZEN_RAMP))
    out, failure = creep_history(
        design,
        np.zeros(len(voltages)),
        voltages,
        branches,
        settings=settings,
        tension_loss=tension_loss,
        stop_at_failure=True,
        rest_unknowns=x_rest,
    )
    return _failure(design, failure), int(out["lens_shots"].sum())


def _margins(design: Design, out, tension_loss: str):
    """The LT and EB margins at the nodes of a history (NaN where a node has no state)."""
    solved = out["status"] == Status.CONVERGED
    if tension_loss == "ignored":
        lt = np.full(len(out), np.inf)
    else:
        lt = (out["frame_hoop_stress"] if tension_loss == "outer_edge" else out["min_hoop_stress"]) / _prestress(design)
    eb = 1.0 - out["max_field"] / design.breakdown_field
    return np.where(solved, lt, np.nan), np.where(solved, eb, np.nan)


def _lagrange(points, at):
    """The polynomial through ``points`` ``[(level, value), ...]`` (two or three) at ``at``."""
    total = 0.0
    for i, (vi, fi) in enumerate(points):
        weight = 1.0
        for j, (vj, _fj) in enumerate(points):
            if j != i:
                weight *= (at - vj) / (vi - vj)
        total += weight * fi
    return total


def _node_root(levels, values):
    """The least voltage where a margin, known at the sorted ``levels`` (NaN: no state there, a
    failure), reaches 0 from above: ``inf`` if it stays > 0 at every level, ``-inf`` if it is
    <= 0 already at the lowest. Between the last level above 0 and the first not, the root of
    the parabola through three neighbouring levels (the line through two where fewer have a
    state): a margin is smooth in the step voltage, and the parabola has exactly one root there
    (it is > 0 at the one and <= 0 at the other, and a parabola with a second root in that
    interval would have a third)."""
    first = next((j for j, f in enumerate(values) if not (f > 0.0)), None)
    if first is None:
        return math.inf
    if first == 0:
        return -math.inf
    lo, hi = levels[first - 1], levels[first]
    if math.isnan(values[first]):  # no state at ``hi``: the line through the two below, capped there
        if first < 2:
            return math.nan
        v0, v1 = levels[first - 2], levels[first - 1]
        f0, f1 = values[first - 2], values[first - 1]
        root = v1 - f1 * (v1 - v0) / (f1 - f0) if f1 < f0 else hi
        return min(max(root, lo), hi)
    if first + 1 < len(levels) and math.isfinite(values[first + 1]):
        points = [(levels[k], values[k]) for k in (first - 1, first, first + 1)]
    elif first >= 2 and math.isfinite(values[first - 2]):
        points = [(levels[k], values[k]) for k in (first - 2, first - 1, first)]
    else:
        points = [(lo, values[first - 1]), (hi, values[first])]

    def polynomial(v):
        return _lagrange(points, v)

    if not (polynomial(hi) < 0.0):  # 0 there, or a roundoff above it
        return hi
    if not (polynomial(lo) > 0.0):
        return lo
    return brentq(polynomial, lo, hi, xtol=1e-15, rtol=1e-15)


def _node_value(levels, values, at):
    """A quantity known at the sorted ``levels`` at the voltage ``at`` inside them: the parabola
    through the three levels nearest ``at`` with a value (the line through two)."""
    known = [(v, f) for v, f in zip(levels, values) if math.isfinite(f)]
    if len(known) < 2:
        return math.nan
    known.sort(key=lambda point: abs(point[0] - at))
    return _lagrange(sorted(known[:3]), at)


#: At most this many curves are added below the band where a hold's limit lies under it.
MAX_EXTENSIONS = 3


def hold_limits(
    design: Design,
    holds,
    branches,
    *,
    steps: int = HOLD_TIME_STEPS,
    first_step: float = 1e-3,
    settings: Settings | None = None,
    tension_loss: str = "anywhere",
    relaxed_voltage: float | None = None,
) -> HoldLimits:
    """The hold-limited voltage for every hold time in ``holds`` from three creep curves (more
    below where a limit lies under the band).

    The safe voltage of a hold ``t_h`` is the largest step voltage whose margins stay > 0 at
    every node up to ``t_h`` (as :func:`hold_limited_voltage`). Each margin (LT, EB) at a time
    node is a smooth function of the step voltage; the three curves (steps to the bottom, the
    middle and the top of a band, run to the longest hold on the shared grid of
    :func:`hold_grid`) give it as a parabola at every node, whose first root in the band is
    that node's limit; the hold's limit is the least over its nodes. A limit below the band
    adds a curve further down (at most :data:`MAX_EXTENSIONS`). The band runs from a
    little below the lower of the relaxed failure voltage (the equilibrium network's,
    ``relaxed_voltage`` or :func:`delens.failure_limit`'s) and the instantaneous one
    (:func:`instantaneous_failure`) to the higher: every hold's limit lies in it. A hold whose
    limit falls outside it, or where the band's top has no state beyond the middle, is solved
    by :func:`hold_limited_voltage` on the same grid instead (its ``status`` says which).
    The interpolation's error is in docs/model.md (Viscoelastic creep, "every hold at once").
    """
    from delens.solver import failure_limit

    settings = CREEP_SETTINGS if settings is None else settings
    holds = tuple(float(h) for h in holds)
    if not holds or not all(math.isfinite(h) and h > 0.0 for h in holds):
        raise ValueError(f"holds must be a non-empty list of finite times > 0, got {holds}")
    branches = _branches_array(branches)
    x_rest = _rest_unknowns(design, settings)
    if relaxed_voltage is None:
        relaxed = failure_limit(design, settings=settings, tension_loss=tension_loss)
        relaxed_voltage = relaxed.voltage
    if not (math.isfinite(relaxed_voltage) and relaxed_voltage > 0.0):
        raise ValueError(f"the design's relaxed failure voltage is {relaxed_voltage}: no band for the hold limits")
    instantaneous, shots = instantaneous_failure(
        design, branches, relaxed_voltage, settings=settings, tension_loss=tension_loss, x_rest=x_rest
    )
    v_inst = instantaneous.voltage if instantaneous.mode in ("LT", "EB", "EMI") else math.nan
    if not math.isfinite(v_inst):
        raise ValueError(f"the instantaneous material does not fail below {FROZEN_RAMP[-1]} x the relaxed failure voltage")
    low = min(relaxed_voltage, v_inst)
    high = max(relaxed_voltage, v_inst)
    bottom = low - max(BAND_BELOW * (high - low), BAND_FLOOR * relaxed_voltage)
    levels = [bottom, low, high]  # the middle where the long holds cluster (their limits: about the lower)
    times = hold_grid(holds, steps, first_step)
    nodes = times[1:]
    curves = {}

    def run(level):
        voltages = np.full(len(times), level)
        voltages[0] = 0.0
        out, _ = creep_history(
            design, times, voltages, branches, settings=settings, tension_loss=tension_loss, rest_unknowns=x_rest
        )
        margin_lt, margin_eb = _margins(design, out, tension_loss)
        rho = np.where(out["status"] == Status.CONVERGED, out["rho"], np.nan)
        curves[level] = (margin_lt[1:], margin_eb[1:], rho[1:], int(out["lens_shots"].sum()))

    for level in levels:
        run(level)
    for extension in range(MAX_EXTENSIONS + 1):
        levels = sorted(curves)
        node_limit = np.empty(len(nodes))
        node_mode = []
        for n in range(len(nodes)):
            v_lt = _node_root(levels, [curves[v][0][n] for v in levels])
            v_eb = _node_root(levels, [curves[v][1][n] for v in levels])
            node_limit[n] = v_lt if (math.isnan(v_eb) or v_lt <= v_eb) else v_eb
            node_mode.append("LT" if node_limit[n] == v_lt else "EB")
        if extension == MAX_EXTENSIONS or not np.any(node_limit == -math.inf):
            break
        run(levels[0] - 2.0 * (levels[1] - levels[0]))  # a limit below the band: a curve further down
    shots += sum(c[3] for c in curves.values())
    results = {"voltage": [], "rho_min_over_a": [], "mode": [], "failure_time": [], "status": []}
    count = len(curves)
    for hold in holds:
        inside = np.flatnonzero(nodes <= hold * (1.0 + 1e-12))
        limits = node_limit[inside]
        if np.any(np.isnan(limits)) or np.any(limits == -math.inf) or np.all(limits == math.inf):
            reason = (
                "below the band"
                if np.any(limits == -math.inf)
                else ("above the band" if np.all(limits == math.inf) else "no state at the band's top")
            )
            single = hold_limited_voltage(
                design, hold, branches, upper=high * 1.5, settings=settings, tension_loss=tension_loss, times=times
            )
            count += single.curves
            results["voltage"].append(single.voltage)
            results["rho_min_over_a"].append(single.rho_min_over_a)
            results["mode"].append(single.mode)
            results["failure_time"].append(single.failure_time)
            results["status"].append(f"converged (by bisection: {reason})")
            continue
        k = int(np.argmin(limits))
        voltage = float(limits[k])
        rho_nodes = [_node_value(levels, [curves[v][2][i] for v in levels], voltage) for i in inside]
        results["voltage"].append(voltage)
        results["rho_min_over_a"].append(float(np.nanmin(rho_nodes)) / design.prestretch if rho_nodes else math.nan)
        results["mode"].append(node_mode[inside[k]])
        results["failure_time"].append(float(nodes[inside[k]]))
        results["status"].append("converged")
    return HoldLimits(
        holds=holds,
        voltage=tuple(results["voltage"]),
        rho_min_over_a=tuple(results["rho_min_over_a"]),
        mode=tuple(results["mode"]),
        failure_time=tuple(results["failure_time"]),
        status=tuple(results["status"]),
        relaxed_voltage=float(relaxed_voltage),
        instantaneous_voltage=float(v_inst),
        curves=count,
        lens_shots=shots,
    )
