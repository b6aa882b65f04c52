"""The typed Python front end over the numba kernels: rest state, equilibrium, failure limit.

Units: ``volume`` is v/a^3, ``size`` B/A, ``prestretch`` b/B, voltages are
``phi = Phi / (H sqrt(mu/eps))``; ``rho_over_a`` is the apex radius of curvature over the
prestretched lens radius ``a``; stresses are nominal over ``mu``; fields are over sqrt(mu/eps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from delens import refine
from delens._core.batch import failure_batch, no_starts
from delens._core.codes import Status, Tension
from delens._core.continuation import curve_kernel, equilibrium_kernel
from delens._core.failure import failure_kernel
from delens._core.newton import STEP_BUDGET
from delens._core.profiles import profile_kernel
from delens._core.records import (
    ACTUATOR_ROW_DTYPE,
    DESIGN_DTYPE,
    EQUILIBRIUM_DTYPE,
    FAILURE_DTYPE,
    LENS_ROW_DTYPE,
    NO_BREAKDOWN,
    DesignParameters,
    SolverSettings,
    columns,
)
from delens.design import Design, check_voltage
from delens.failure_columns import COLUMNS as FAILURE_COLUMNS
from delens.failure_columns import failure_columns
from delens.results import Curve, ResultMixin

TensionReading = Literal["anywhere", "outer_edge", "ignored"]
#: The tension-loss readings by text (:class:`delens._core.codes.Tension`).
TENSION_READINGS = {reading.text: reading for reading in Tension}
SearchPath = Literal["auto", "ramp"]


@dataclass(frozen=True)
class Settings:
    """Numerical settings of the fixed-step solver.

    ``steps`` and ``actuator_steps`` are the RK45 steps on the lens (0, 1) and on the actuator
    (1, B/A); ``grading`` the exponent of the lens mesh near the apex (1 = uniform); Newton stops
    at a scaled residual ``tolerance`` or after ``max_iterations``. The defaults come from the
    work-precision study (README, ``delens converge --defaults``): worst error 1.8e-8 relative
    over the 15 table cells (rho0/a, phi_fail, rho_min/a), and below 1e-6 on the stiff and
    extreme cases too (Gent lock-up at J_lim = 1.05 I: 1.9e-7; B/A = 10: 3.7e-7). The actuator
    error grows like ((B/A - 1)/actuator_steps)^5: for B/A well above 10 raise ``actuator_steps``.

    ``rtol`` is the accuracy target of :func:`failure_limit` and of sweep table rows: the worst
    relative error of rho0/a, phi_fail and rho_min/a. Each design starts at ``steps`` /
    ``actuator_steps`` and the mesh is doubled until the error estimate is at most ``rtol``, up
    to ``max_refinement`` times the starting mesh; beyond that the status is "inaccurate"
    (:mod:`delens.refine`, ``docs/accuracy_contract.md``). ``rtol=None``: fixed steps, one solve
    per design (the work-precision study). States (:func:`rest_state`, :func:`equilibrium`,
    :func:`characteristic_curve`, with their profiles) are refined the same way on their
    embedded estimate and the difference of rho, lens radius and stretches between levels (a
    curve as a whole); a sweep's curves and profiles are solved on the mesh of the design's
    failure row (its failure voltage scales them).

    ``warm_block`` applies to sweeps (:func:`delens.explore` too): their designs are solved in
    blocks of up to ``warm_block`` designs along the grid's innermost axis with more than one
    value (the blocks are defined on the grid's index, so the results do not depend on the
    chunk size or the number of workers: ``delens.sweep.chunk.warm_blocks``), each from the
    solution of the nearest earlier design of its block, checked like a cold solve and solved
    cold where the warm solve fails (:mod:`delens._core.batch`). A warm and a cold solve agree
    to the Newton tolerance, not to the bit (~1e-12 relative; ``docs/speed.md``). 0 solves every
    design cold. Levels refined to ``rtol``, single-design calls (:func:`failure_limit`) and
    batches without a grid (the design search, the census) are always cold.
    """

    steps: int = 20
    actuator_steps: int = 32
    grading: float = 3.0
    tolerance: float = 1e-12
    max_iterations: int = 30
    rtol: float | None = 1e-6
    max_refinement: int = 64
    warm_block: int = 64

    def __post_init__(self) -> None:
        for name in ("steps", "actuator_steps", "max_iterations", "warm_block"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
                raise ValueError(f"{name} must be an integer, got {value!r}")
        if not (4 <= self.steps <= 1_000_000):
            raise ValueError(f"steps must be in [4, 1000000], got {self.steps}")
        if not (2 <= self.actuator_steps <= 1_000_000):
            raise ValueError(f"actuator_steps must be in [2, 1000000], got {self.actuator_steps}")
        if not (1.0 <= float(self.grading) <= 8.0):
            raise ValueError(f"grading must be in [1, 8], got {self.grading}")
        if not (0.0 < float(self.tolerance) < 1e-3):
            raise ValueError(f"tolerance must be in (0, 1e-3), got {self.tolerance}")
        if not (1 <= self.max_iterations <= 1000):
            raise ValueError(f"max_iterations must be in [1, 1000], got {self.max_iterations}")
        if not (0 <= self.warm_block <= 1_000_000):
            raise ValueError(f"warm_block must be in [0, 1000000] (0: no warm starts), got {self.warm_block}")
        if self.rtol is not None:
            if isinstance(self.rtol, bool) or not isinstance(self.rtol, (int, float, np.floating)):
                raise ValueError(f"rtol must be a number in [1e-12, 1e-2] or None (fixed steps), got {self.rtol!r}")
            if not (1e-12 <= float(self.rtol) <= 1e-2):
                raise ValueError(f"rtol must be in [1e-12, 1e-2] or None (fixed steps), got {self.rtol}")
        if (
            not isinstance(self.max_refinement, (int, np.integer))
            or isinstance(self.max_refinement, bool)
            or self.max_refinement not in (1, 2, 4, 8, 16, 32, 64)
        ):
            raise ValueError(f"max_refinement must be a power of 2 in [1, 64], got {self.max_refinement!r}")

    def refined(self, factor: int) -> Settings:
        """The fixed-step settings at refinement level ``factor`` of this starting mesh
        (:meth:`mesh_at`); cold (``warm_block = 0``) above level 1."""
        steps, actuator_steps = self.mesh_at(factor)
        return replace(
            self,
            steps=int(steps),
            actuator_steps=int(actuator_steps),
            rtol=None,
            warm_block=int(self.warm_block) if factor == 1 else 0,
        )

    def mesh_at(self, factor):
        """``(lens steps, actuator steps)`` at refinement level ``factor`` (an int or an integer
        array): ``factor`` times the lens steps; the actuator steps ``factor`` times at the first
        doubling and ``factor**2`` times beyond it (2x: 40/64, 4x: 80/512, 8x: 160/2048 from
        20/32). The actuator's error is the one that stays large where the ladder runs out
        (census designs at v/a^3 > 2: at 160/256 steps an embedded estimate of 2e-4, at 160/1024
        1e-6, the lens steps making no difference), while the grid's refined rows stop at 2x,
        where the ladder is the plain doubling."""
        actuator = np.where(np.asarray(factor) <= 2, factor, np.asarray(factor) * factor)
        if np.ndim(factor) == 0:
            actuator = int(actuator)
        return self.steps * factor, self.actuator_steps * actuator

    def kernel_settings(self) -> SolverSettings:
        """The settings as the kernels take them (:class:`delens._core.records.SolverSettings`)."""
        return SolverSettings(
            int(self.steps),
            int(self.actuator_steps),
            float(self.grading),
            float(self.tolerance),
            int(self.max_iterations),
            int(self.warm_block),
            STEP_BUDGET,
        )


DEFAULT_SETTINGS = Settings()


def design_parameters(design: Design) -> DesignParameters:
    """The design as the kernels take it (:class:`delens._core.records.DesignParameters`)."""
    return DesignParameters(
        float(design.prestretch),
        float(design.cap_volume),
        float(design.size),
        float(design.inverse_jlim),
        min(float(design.breakdown_field), NO_BREAKDOWN),
        design.kernel_material,
    )


def tension_reading_code(tension_loss: str) -> int:
    try:
        return TENSION_READINGS[tension_loss]
    except KeyError:
        raise ValueError(f"tension_loss must be one of {sorted(TENSION_READINGS)}, got {tension_loss!r}") from None


def classify_states(equilibria: np.ndarray, breakdown_field, tension_loss: str = "anywhere") -> list[str]:
    """Status names of equilibria (EQUILIBRIUM_DTYPE records), the one classifier of the API
    and the sweep: a converged state whose hoop stress has reached 0 (the minimum over the
    actuator, or at the frame for ``tension_loss="outer_edge"``) is "loss_of_tension", else one
    whose maximum field has reached ``breakdown_field`` is "electrical_breakdown" (solved, but
    beyond that failure); any other status is the kernel's."""
    equilibria = np.atleast_1d(equilibria)
    reading = tension_reading_code(tension_loss)
    hoop_field = "frame_hoop_stress" if reading == Tension.OUTER_EDGE else "min_hoop_stress"
    breakdown = np.broadcast_to(np.asarray(breakdown_field, dtype=np.float64), equilibria.shape)
    names = []
    for code, hoop, field_max, limit in zip(equilibria["status"], equilibria[hoop_field], equilibria["max_field"], breakdown):
        if code == Status.CONVERGED and hoop <= 0.0 and reading != Tension.IGNORED:
            names.append(Status.LOSS_OF_TENSION.text)
        elif code == Status.CONVERGED and field_max >= limit:
            names.append(Status.ELECTRICAL_BREAKDOWN.text)
        else:
            names.append(Status.text_of(code))
    return names


@dataclass(frozen=True, repr=False)
class State(ResultMixin):
    """An equilibrium at one voltage (``voltage = 0``: the rest state).

    ``status`` is "converged", "loss_of_tension" or "electrical_breakdown" for a solved state
    (the latter two: solved, but beyond that failure, where the flat-membrane model is not
    valid), "inaccurate" for a state solved but not to the accuracy target ``Settings.rtol``
    by ``max_refinement`` (numbers kept, at the finest mesh), or the reason no state was found
    ("no_convergence", "gent_limit", "electromechanical_instability", ...), in which case the
    numbers are NaN. ``steps``/``actuator_steps`` are the mesh it was solved at,
    ``estimated_error`` the estimate of :mod:`delens.refine` (NaN for ``rtol=None``).
    """

    design: Design
    voltage: float
    status: str
    rho_over_a: float
    lens_radius_over_a: float
    pressure: float
    apex_stretch: float
    frame_stretch: float
    min_hoop_stress: float
    min_hoop_stress_radius: float
    frame_hoop_stress: float
    max_field: float
    max_field_radius: float
    frame_field: float
    min_stiffness: float
    max_gent_ratio: float
    newton_iterations: int
    embedded_error: float
    lens_profile: dict | None = field(default=None, repr=False)
    actuator_profile: dict | None = field(default=None, repr=False)
    tension_loss: str = "anywhere"
    steps: int = 0
    actuator_steps: int = 0
    estimated_error: float = math.nan
    _SUMMARY = ("voltage", "status", "rho_over_a", "lens_radius_over_a")

    @property
    def solved(self) -> bool:
        """The state was found (its numbers are kept), whatever its label."""
        return self.status in ("converged", "loss_of_tension", "electrical_breakdown", "inaccurate")


@dataclass(frozen=True, repr=False)
class FailureLimit(ResultMixin):
    """The failure-limited state of a design as the voltage ramps from 0.

    ``mode`` is "LT" (loss of tension), "EB" (electrical breakdown), "EMI" (the equilibrium
    branch ends in an electromechanical instability first: a fold in phi, or the neo-Hookean
    frame's runaway towards phi = B/b, :mod:`delens._core.branch`) or "none"; ``voltage`` the
    failure voltage phi; ``radius`` the R/A where it happens (for EMI where ds1/dl1 is least).
    ``emi_voltage``/``emi_radius`` are the instability's where the search followed the branch
    to its end (``both_modes``, or when no LT/EB came first; NaN otherwise). ``lt_voltage``/``eb_voltage`` are each
    condition's voltage where computed (NaN if not reached: then ``continuation_end`` names why
    the voltage ramp stopped, at ``continuation_end_voltage``; "converged" there means it stopped
    because the failure was found). ``status`` is "converged" or the named reason; "inaccurate"
    when the accuracy target ``Settings.rtol`` was not met by ``max_refinement`` (numbers at the
    finest mesh, ``estimated_error`` says how far). ``steps``/``actuator_steps`` are the mesh
    the result was solved at; ``estimated_error`` the estimated worst relative error of
    rho0/a, phi_fail and rho_min/a (:mod:`delens.refine`); ``embedded_error`` the raw embedded
    Dormand-Prince estimate of the final solve.
    ``search`` names the path that solved it: "direct" (the bordered Newton solve of the failure
    point, :mod:`delens._core.direct`), "ramp" (voltage continuation and failure roots: the
    fallback, and the ``both_modes`` search) or "none" (bad input).
    """

    design: Design
    tension_loss: str
    status: str
    mode: str
    voltage: float
    radius: float
    rho0_over_a: float
    rest_lens_radius_over_a: float
    rho_min_over_a: float
    rho_min_over_rho0: float
    lens_radius_over_a: float
    apex_stretch: float
    pressure: float
    frame_stretch: float
    lt_voltage: float
    lt_radius: float
    eb_voltage: float
    eb_radius: float
    emi_voltage: float
    emi_radius: float
    newton_iterations: int
    lens_shots: int
    actuator_shots: int
    continuation_steps: int
    embedded_error: float
    continuation_end: str
    continuation_end_voltage: float
    steps: int = 0
    actuator_steps: int = 0
    estimated_error: float = math.nan
    search: str = "none"
    _SUMMARY = ("status", "mode", "voltage", "rho_min_over_a", "rho_min_over_rho0")


def _settings(settings: Settings | None) -> Settings:
    if settings is None:
        return DEFAULT_SETTINGS
    if not isinstance(settings, Settings):
        raise ValueError(f"settings must be a delens.Settings, got {type(settings).__name__}")
    return settings


def _check_design(design: Design) -> Design:
    if not isinstance(design, Design):
        raise ValueError(f"design must be a delens.Design, got {type(design).__name__}")
    return design


def _state_quantities(out) -> np.ndarray:
    """The compared quantities of states (rho, lens radius, apex stretch, frame stretch), one
    row of ``4 len(out)`` columns; 0 where a state was not solved."""
    solved = np.asarray(out["status"]) == Status.CONVERGED
    fields = ("rho", "lens_radius", "apex_stretch", "frame_stretch")
    values = np.column_stack([np.where(solved, out[f], 0.0) for f in fields])
    return values.reshape(1, -1)


def _solve_states(run, settings: Settings):
    """Solve states to the accuracy target (:mod:`delens.refine`): ``run(level_settings)``
    returns ``(out, unknowns)`` (EQUILIBRIUM_DTYPE records and their x) for a mesh level. The
    states of one call are refined together, on the worst embedded estimate of the solved ones;
    a level pairs with the one below only if the same states were solved. Where no state is
    found at the starting mesh and no state failed for a reason a finer mesh may cure
    (:data:`delens.refine.NUMERICAL_FAILURES`), that is the answer (a failure of the model, not
    of the mesh); otherwise the finer levels are tried too (two failed levels end it).

    Returns ``(out, unknowns, level settings, estimate, accurate)``, ``newton_iterations``
    summed over the levels; ``accurate`` is None for ``rtol=None`` (one solve at the starting
    mesh, no accuracy claim)."""
    if settings.rtol is None:
        out, unknowns = run(settings)
        return out, unknowns, settings, math.nan, None
    levels = {}

    def solve(factor, rows):
        if factor not in levels:
            level = settings.refined(factor)
            levels[factor] = (*run(level), level)
        out = levels[factor][0]
        solved = np.asarray(out["status"]) == Status.CONVERGED
        return refine.LevelResult(
            converged=np.array([bool(solved.any())]),
            mode=np.array([hash(solved.tobytes())]),
            quantities=_state_quantities(out),
            embedded=np.array([float(np.max(out["embedded_error"][solved])) if solved.any() else math.nan]),
            numerical=np.array([bool(refine.numerical_failure(out["status"]).any())]),
            reach=np.array([math.nan]),  # a numerical failure goes on to 4x (refine._progressing)
        )

    if not solve(1, None).converged[0] and not refine.numerical_failure(levels[1][0]["status"]).any():
        # no state was found at the starting mesh, for a reason not the mesh's (no retry)
        out, unknowns, level = levels[1]
        return out, unknowns, level, math.nan, None
    plan = refine.refine(solve, 1, float(settings.rtol), int(settings.max_refinement))
    out, unknowns, level = levels[int(plan.factor[0])]
    if len(levels) > 1:  # the Newton iterations of every level solved, as failure_limit counts them
        out = out.copy()
        out["newton_iterations"] = sum(solved[0]["newton_iterations"] for solved in levels.values())
    estimate = float(plan.estimate[0])
    return out, unknowns, level, estimate if math.isfinite(estimate) else math.nan, bool(plan.accurate[0])


def _state(
    design: Design,
    voltage: float,
    out,
    x: np.ndarray,
    profiles: bool,
    settings: Settings,
    tension_loss: str,
    estimate: float = math.nan,
    accurate: bool | None = None,
) -> State:
    code = int(out["status"])
    name = classify_states(out, design.breakdown_field, tension_loss)[0]
    if name == "converged" and accurate is False:
        name = "inaccurate"
    lens_profile = actuator_profile = None
    if profiles and code == Status.CONVERGED:
        lens = np.empty(settings.steps, LENS_ROW_DTYPE)
        act = np.empty(settings.actuator_steps + 1, ACTUATOR_ROW_DTYPE)
        profile_kernel(x, voltage, design_parameters(design), settings.kernel_settings(), lens, act)
        lens_profile = columns(lens)
        actuator_profile = columns(act)
    a = design.prestretch
    return State(
        design=design,
        voltage=float(voltage),
        status=name,
        rho_over_a=float(out["rho"] / a),
        lens_radius_over_a=float(out["lens_radius"] / a),
        pressure=float(out["pressure"]),
        apex_stretch=float(out["apex_stretch"]),
        frame_stretch=float(out["frame_stretch"]),
        min_hoop_stress=float(out["min_hoop_stress"]),
        min_hoop_stress_radius=float(out["min_hoop_stress_radius"]),
        frame_hoop_stress=float(out["frame_hoop_stress"]),
        max_field=float(out["max_field"]),
        max_field_radius=float(out["max_field_radius"]),
        frame_field=float(out["frame_field"]),
        min_stiffness=float(out["min_stiffness"]),
        max_gent_ratio=float(out["max_gent_ratio"]),
        newton_iterations=int(out["newton_iterations"]),
        embedded_error=float(out["embedded_error"]),
        lens_profile=lens_profile,
        actuator_profile=actuator_profile,
        tension_loss=tension_loss,
        steps=int(settings.steps),
        actuator_steps=int(settings.actuator_steps),
        estimated_error=estimate,
    )


def equilibrium(
    design: Design,
    voltage: float,
    *,
    profiles: bool = False,
    settings: Settings | None = None,
    tension_loss: TensionReading = "anywhere",
) -> State:
    """The equilibrium at voltage ``phi``, by continuation from the rest state.

    With ``profiles=True`` the result carries ``lens_profile`` (columns ``LENS_COLUMNS``; ``z``
    with ``z(A) = 0``) and ``actuator_profile`` (``ACTUATOR_COLUMNS``), dicts of arrays along R/A.
    ``tension_loss`` is the reading of loss of tension that labels a solved state (see
    :func:`classify_states`, :func:`failure_limit`).
    """
    design = _check_design(design)
    voltage = check_voltage(voltage)
    settings = _settings(settings)
    tension_reading_code(tension_loss)

    def run(level: Settings):
        out = np.empty(1, EQUILIBRIUM_DTYPE)
        x = np.empty(3)
        equilibrium_kernel(design_parameters(design), voltage, level.kernel_settings(), out[0], x)
        return out, x

    out, x, level, estimate, accurate = _solve_states(run, settings)
    return _state(design, voltage, out[0], x, profiles, level, tension_loss, estimate, accurate)


def characteristic_curve(
    design: Design,
    voltages,
    *,
    profiles: bool = False,
    settings: Settings | None = None,
    tension_loss: TensionReading = "anywhere",
) -> Curve:
    """Equilibria at increasing ``voltages`` (one continuation from rest, not one per point): a
    list of :class:`State` with ``to_frame()`` (:class:`delens.results.Curve`)."""
    design = _check_design(design)
    settings = _settings(settings)
    tension_reading_code(tension_loss)
    voltages = np.asarray([check_voltage(v) for v in np.atleast_1d(voltages)], dtype=float)
    if np.any(np.diff(voltages) < 0.0):
        raise ValueError("voltages must be non-decreasing")

    def run(level: Settings):
        out = np.empty(len(voltages), EQUILIBRIUM_DTYPE)
        unknowns = np.empty((len(voltages), 3))
        curve_kernel(design_parameters(design), voltages, level.kernel_settings(), out, unknowns)
        return out, unknowns

    out, unknowns, level, estimate, accurate = _solve_states(run, settings)
    return Curve(
        _state(design, v, out[j], unknowns[j], profiles, level, tension_loss, estimate, accurate) for j, v in enumerate(voltages)
    )


def rest_state(
    design: Design, *, profiles: bool = False, settings: Settings | None = None, tension_loss: TensionReading = "anywhere"
) -> State:
    """The rest state (no voltage) at the prescribed liquid volume."""
    return equilibrium(design, 0.0, profiles=profiles, settings=settings, tension_loss=tension_loss)


def failure_record(
    design: Design,
    tension_loss: str = "anywhere",
    both_modes: bool = False,
    settings: Settings | None = None,
    search: SearchPath = "auto",
) -> np.ndarray:
    """The raw failure kernel output for one design: a FAILURE_DTYPE record (0-d array).

    ``search="auto"`` is :func:`delens._core.direct.failure_search` (through the batch kernel; the
    bordered solve of the failure point, the voltage ramp as its fallback); ``"ramp"`` forces the voltage ramp
    (:func:`delens._core.failure.failure_kernel`, the search before the bordered solve).
    """
    settings = _settings(settings)
    if search not in ("auto", "ramp"):
        raise ValueError(f"search must be 'auto' or 'ramp', got {search!r}")
    out = np.empty(1, FAILURE_DTYPE)
    reading, kernel_settings = tension_reading_code(tension_loss), settings.kernel_settings()
    if search == "ramp":
        failure_kernel(design_parameters(design), reading, bool(both_modes), kernel_settings, out[0])
        return out[0]
    # failure_search as a batch of one (the kernel a sweep compiles: no compile of its own)
    record = np.empty(1, DESIGN_DTYPE)
    record[0] = design_parameters(design)
    one = np.ones(1, dtype=np.bool_)
    failure_batch(record, one, np.zeros(1, dtype=np.int64), no_starts(1), reading, bool(both_modes), kernel_settings, out)
    return out[0]


def failure_from_columns(design: Design, tension_loss: str, columns: dict, row: int = 0) -> FailureLimit:
    """Row ``row`` of :func:`delens.failure_columns.failure_columns` as a :class:`FailureLimit`."""
    values = {}
    for name in _FAILURE_FIELDS:
        value = columns[name][row]
        values[name] = str(value) if isinstance(value, str) else int(value) if isinstance(value, np.integer) else float(value)
    return FailureLimit(design=design, tension_loss=tension_loss, **values)


_FAILURE_FIELDS = tuple(name for name in FAILURE_COLUMNS if name not in ("status_code", "mode_code"))


def failure_from_record(design: Design, tension_loss: str, out) -> FailureLimit:
    """Wrap a failure kernel output (a FAILURE_DTYPE record) as a :class:`FailureLimit` (no
    accuracy verdict: mesh 0, ``estimated_error`` NaN; :func:`failure_limit` gives them)."""
    return failure_from_columns(design, tension_loss, failure_columns(out, design.prestretch))


def failure_limit(
    design: Design,
    *,
    tension_loss: TensionReading = "anywhere",
    both_modes: bool = False,
    settings: Settings | None = None,
    search: SearchPath = "auto",
) -> FailureLimit:
    """The failure-limited minimum apex radius of curvature as the voltage ramps up.

    ``tension_loss="anywhere"`` takes loss of tension where the hoop stress first vanishes in
    the actuator; ``"outer_edge"`` only at the frame (the paper's wording); ``"ignored"`` never
    (a membrane allowed to wrinkle: only EB and EMI end the search; with
    ``Design(breakdown_field=inf)`` too, only EMI, see ``docs/model.md``). ``both_modes=True``
    also continues past the first failure to report the other condition's voltage (by the
    voltage ramp). ``search="ramp"`` forces the voltage ramp for the first failure too (the
    search before the bordered solve; for comparisons); ``result.search`` names the path.
    """
    design = _check_design(design)
    reading = tension_reading_code(tension_loss)
    settings = replace(_settings(settings), warm_block=0)  # one design: always cold
    if search not in ("auto", "ramp"):
        raise ValueError(f"search must be 'auto' or 'ramp', got {search!r}")
    designs = np.empty(1, DESIGN_DTYPE)
    designs[0] = design_parameters(design)
    valid = np.ones(1, dtype=np.bool_)
    # the batch of one: the same refinement and the same columns as a sweep's table row
    out, factor, estimate, accurate = refine.failure_batch_to_target(designs, valid, reading, both_modes, settings, search=search)
    return failure_from_columns(
        design, tension_loss, failure_columns(out, design.prestretch, settings, factor, estimate, accurate)
    )
