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


def _hold_margin(design, voltage, hold, branches, steps, first_step, settings, tension_loss, x_rest):
    """The least failure margin over the nodes of a step to ``voltage`` held ``hold`` (NaN where
    a node has no state), the history, and its first failure."""
    times, voltages = VoltageProgram.step(voltage, hold).grid(steps=steps, first_step=first_step)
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
) -> HoldLimit:
    """The largest phi whose step, held for ``hold``, fails neither by LT nor EB at any time node
    (nor ends the quasi-static branch): the root in (0, ``upper``) of the least margin over the
    hold, by the Illinois method (bisection where a history has no state), to ``xtol``.

    ``upper`` must fail (e.g. above the instantaneous material's failure voltage).
    ``first_step`` defaults to 1e-3 of the hold.
    """
    settings = CREEP_SETTINGS if settings is None else settings
    first_step = 1e-3 * hold if first_step is None else first_step
    x_rest = _rest_unknowns(design, settings)

    def evaluate(voltage):
        return _hold_margin(design, voltage, hold, branches, steps, first_step, settings, tension_loss, x_rest)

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
) -> CreepFailure:
    """The first failure under a ramp from 0 at ``rate`` (phi per time unit) up to ``upper``,
    located within its time step (``steps`` uniform steps over the ramp)."""
    program = VoltageProgram.ramp(rate, upper)
    times, voltages = program.grid(steps=steps)
    out, failure = creep_history(
        design, times, voltages, branches, settings=settings, tension_loss=tension_loss, stop_at_failure=True
    )
    return _failure(design, failure)


def hold_limited_grid(
    designs,
    holds,
    branches,
    *,
    upper: float,
    workers: int = 1,
    xtol: float = 1e-6,
    steps: int = 40,
    settings: Settings | None = None,
    tension_loss: str = "anywhere",
):
    """The hold-limited voltage of every design for every hold time: a DataFrame, one row per
    (design, hold) with the design's parameters, ``hold``, ``voltage``, ``rho_min_over_a``,
    ``mode``, ``curves`` and ``status`` ("converged", or why the design has no answer: one bad
    design never stops the grid). The kernels release the GIL: ``workers`` threads share the
    designs."""
    from concurrent.futures import ThreadPoolExecutor

    import pandas as pd

    designs = list(designs)
    holds = [float(h) for h in holds]

    def one(design):
        rows = []
        for hold in holds:
            row = {name: getattr(design, name) for name in ("prestretch", "volume", "size", "jlim", "breakdown_field")}
            row["hold"] = hold
            try:
                limit = hold_limited_voltage(
                    design, hold, branches, upper=upper, xtol=xtol, steps=steps, settings=settings, tension_loss=tension_loss
                )
                row.update(
                    voltage=limit.voltage,
                    rho_min_over_a=limit.rho_min_over_a,
                    mode=limit.mode,
                    curves=limit.curves,
                    status="converged",
                )
            except ValueError as error:  # a rest state that fails, an upper voltage that survives
                row.update(voltage=math.nan, rho_min_over_a=math.nan, mode="none", curves=0, status=str(error))
            rows.append(row)
        return rows

    with ThreadPoolExecutor(max(1, int(workers))) as pool:
        results = list(pool.map(one, designs))
    return pd.DataFrame([row for rows in results for row in rows])
