"""The typed Python front end over the numba kernels: rest state, equilibrium, failure limit.

Units: ``volume`` is v/a^3, ``size`` B/A, ``prestretch`` b/B, voltages are
``phi = Phi / (H sqrt(mu/eps))``; ``rho_over_a`` is the apex radius of curvature over the
prestretched lens radius ``a``; stresses are nominal over ``mu``; fields are over sqrt(mu/eps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from delens._core import status as status_codes
from delens._core.continuation import (
    E_APEX,
    E_EDGE,
    E_ERROR_ESTIMATE,
    E_FRAME,
    E_ITERATIONS,
    E_PRESSURE,
    E_RHO,
    E_SCAN,
    E_STATUS,
    EQUILIBRIUM_FIELDS,
    F_ACTUATOR_SHOTS,
    F_APEX,
    F_EB_RADIUS,
    F_EB_VOLTAGE,
    F_EDGE,
    F_END_STATUS,
    F_END_VOLTAGE,
    F_ERROR_ESTIMATE,
    F_FRAME,
    F_ITERATIONS,
    F_LENS_SHOTS,
    F_LT_RADIUS,
    F_LT_VOLTAGE,
    F_MODE,
    F_PRESSURE,
    F_RADIUS,
    F_REST_EDGE,
    F_REST_RHO,
    F_RHO,
    F_SEARCH,
    F_STATUS,
    F_STEPS,
    F_VOLTAGE,
    FAILURE_FIELDS,
    MODE_EB,
    MODE_EMI,
    MODE_LT,
    curve_kernel,
    equilibrium_kernel,
    failure_kernel,
)
from delens._core.direct import PATH_DIRECT, PATH_RAMP, failure_search
from delens._core.newton import (
    SCAN_FRAME_FIELD,
    SCAN_FRAME_HOOP,
    SCAN_MAX_FIELD,
    SCAN_MAX_FIELD_RADIUS,
    SCAN_MAX_GENT_RATIO,
    SCAN_MIN_HOOP,
    SCAN_MIN_HOOP_RADIUS,
    SCAN_MIN_STIFFNESS,
    TENSION_ANYWHERE,
    TENSION_OUTER_EDGE,
)
from delens._core.profiles import ACTUATOR_COLUMNS, LENS_COLUMNS, profile_kernel
from delens.design import Design, check_voltage

TensionReading = Literal["anywhere", "outer_edge"]
TENSION_READINGS = {"anywhere": TENSION_ANYWHERE, "outer_edge": TENSION_OUTER_EDGE}
MODE_NAMES = {MODE_LT: "LT", MODE_EB: "EB", MODE_EMI: "EMI", -1: "none"}
SEARCH_NAMES = {PATH_DIRECT: "direct", PATH_RAMP: "ramp"}
Search = Literal["auto", "ramp"]


def search_name(code: float) -> str:
    """Name of the search path code of a failure kernel output (``none`` if it did not run)."""
    return SEARCH_NAMES.get(int(code), "none") if math.isfinite(code) else "none"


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
    """

    steps: int = 20
    actuator_steps: int = 32
    grading: float = 3.0
    tolerance: float = 1e-12
    max_iterations: int = 30

    def __post_init__(self) -> None:
        for name in ("steps", "actuator_steps", "max_iterations"):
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

    def kernel_arguments(self):
        return (int(self.steps), int(self.actuator_steps), float(self.grading), float(self.tolerance), int(self.max_iterations))


DEFAULT_SETTINGS = Settings()


def design_vector(design: Design) -> np.ndarray:
    """The design as the kernels take it (layout ``delens._core.newton.D_*``)."""
    return np.array([design.prestretch, design.cap_volume, design.size, design.inverse_jlim, design.breakdown_field])


def tension_reading_code(tension_loss: str) -> int:
    try:
        return TENSION_READINGS[tension_loss]
    except KeyError:
        raise ValueError(f"tension_loss must be one of {sorted(TENSION_READINGS)}, got {tension_loss!r}") from None


@dataclass(frozen=True)
class State:
    """An equilibrium at one voltage (``voltage = 0``: the rest state).

    ``status`` is "converged", "loss_of_tension" or "electrical_breakdown" for a solved state
    (the latter two: solved, but beyond that failure, where the flat-membrane model is not
    valid), or the reason no state was found ("no_convergence", "gent_limit",
    "electromechanical_instability", ...), in which case the numbers are NaN.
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
    error_estimate: float
    lens_profile: dict | None = field(default=None, repr=False)
    actuator_profile: dict | None = field(default=None, repr=False)

    @property
    def solved(self) -> bool:
        return self.status in ("converged", "loss_of_tension", "electrical_breakdown")


@dataclass(frozen=True)
class FailureLimit:
    """The failure-limited state of a design as the voltage ramps from 0.

    ``search`` names the path that solved it: "direct" (the bordered Newton solve of the failure
    point, :mod:`delens._core.direct`) or "ramp" (voltage continuation and failure roots, the
    fallback and the ``both_modes`` search).

    ``mode`` is "LT" (loss of tension), "EB" (electrical breakdown), "EMI" (the continuation
    met an electromechanical instability first) or "none"; ``voltage`` the failure voltage
    phi; ``radius`` the R/A where it happens. ``lt_voltage``/``eb_voltage`` are each
    condition's voltage where computed (NaN if not reached: then ``continuation_end`` names why
    the voltage ramp stopped, at ``continuation_end_voltage``; "converged" there means it stopped
    because the failure was found). ``status`` is "converged" or the named reason.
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
    newton_iterations: int
    lens_shots: int
    actuator_shots: int
    continuation_steps: int
    error_estimate: float
    continuation_end: str
    continuation_end_voltage: float
    search: str = "none"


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


def _state(design: Design, voltage: float, out: np.ndarray, x: np.ndarray, profiles: bool, settings: Settings) -> State:
    code = int(out[E_STATUS])
    name = status_codes.name(code)
    scan = out[E_SCAN:]
    if code == status_codes.CONVERGED:
        if scan[SCAN_MIN_HOOP] <= 0.0:
            name = "loss_of_tension"
        elif scan[SCAN_MAX_FIELD] >= design.breakdown_field:
            name = "electrical_breakdown"
    lens_profile = actuator_profile = None
    if profiles and code == status_codes.CONVERGED:
        steps, actuator_steps, grading = settings.steps, settings.actuator_steps, settings.grading
        lens = np.empty((steps, len(LENS_COLUMNS)))
        act = np.empty((actuator_steps + 1, len(ACTUATOR_COLUMNS)))
        profile_kernel(x, voltage, design_vector(design), steps, actuator_steps, grading, lens, act)
        lens_profile = {c: lens[:, i].copy() for i, c in enumerate(LENS_COLUMNS)}
        actuator_profile = {c: act[:, i].copy() for i, c in enumerate(ACTUATOR_COLUMNS)}
    a = design.prestretch
    return State(
        design=design,
        voltage=float(voltage),
        status=name,
        rho_over_a=float(out[E_RHO] / a),
        lens_radius_over_a=float(out[E_EDGE] / a),
        pressure=float(out[E_PRESSURE]),
        apex_stretch=float(out[E_APEX]),
        frame_stretch=float(out[E_FRAME]),
        min_hoop_stress=float(scan[SCAN_MIN_HOOP]),
        min_hoop_stress_radius=float(scan[SCAN_MIN_HOOP_RADIUS]),
        frame_hoop_stress=float(scan[SCAN_FRAME_HOOP]),
        max_field=float(scan[SCAN_MAX_FIELD]),
        max_field_radius=float(scan[SCAN_MAX_FIELD_RADIUS]),
        frame_field=float(scan[SCAN_FRAME_FIELD]),
        min_stiffness=float(scan[SCAN_MIN_STIFFNESS]),
        max_gent_ratio=float(scan[SCAN_MAX_GENT_RATIO]),
        newton_iterations=int(out[E_ITERATIONS]),
        error_estimate=float(out[E_ERROR_ESTIMATE]),
        lens_profile=lens_profile,
        actuator_profile=actuator_profile,
    )


def equilibrium(design: Design, voltage: float, *, profiles: bool = False, settings: Settings | None = None) -> State:
    """The equilibrium at voltage ``phi``, by continuation from the rest state.

    With ``profiles=True`` the result carries ``lens_profile`` (columns ``LENS_COLUMNS``; ``z``
    with ``z(A) = 0``) and ``actuator_profile`` (``ACTUATOR_COLUMNS``), dicts of arrays along R/A.
    """
    design = _check_design(design)
    voltage = check_voltage(voltage)
    settings = _settings(settings)
    out = np.empty(EQUILIBRIUM_FIELDS)
    x = np.empty(3)
    equilibrium_kernel(design_vector(design), voltage, *settings.kernel_arguments(), out, x)
    return _state(design, voltage, out, x, profiles, settings)


def characteristic_curve(design: Design, voltages, *, profiles: bool = False, settings: Settings | None = None) -> list[State]:
    """Equilibria at increasing ``voltages`` (one continuation from rest, not one per point)."""
    design = _check_design(design)
    settings = _settings(settings)
    voltages = np.asarray([check_voltage(v) for v in np.atleast_1d(voltages)], dtype=float)
    if np.any(np.diff(voltages) < 0.0):
        raise ValueError("voltages must be non-decreasing")
    out = np.empty((len(voltages), EQUILIBRIUM_FIELDS))
    unknowns = np.empty((len(voltages), 3))
    curve_kernel(design_vector(design), voltages, *settings.kernel_arguments(), out, unknowns)
    return [_state(design, v, out[j], unknowns[j], profiles, settings) for j, v in enumerate(voltages)]


def rest_state(design: Design, *, profiles: bool = False, settings: Settings | None = None) -> State:
    """The rest state (no voltage) at the prescribed liquid volume."""
    return equilibrium(design, 0.0, profiles=profiles, settings=settings)


def failure_vector(
    design: Design,
    tension_loss: str = "anywhere",
    both_modes: bool = False,
    settings: Settings | None = None,
    search: Search = "auto",
) -> np.ndarray:
    """The raw failure kernel output (layout ``delens._core.continuation.F_*``) for one design.

    ``search="auto"`` is :func:`delens._core.direct.failure_search` (the bordered solve, the ramp
    as its fallback); ``"ramp"`` forces the voltage ramp (the search before the bordered solve).
    """
    settings = _settings(settings)
    out = np.empty(FAILURE_FIELDS)
    arguments = (design_vector(design), tension_reading_code(tension_loss), bool(both_modes), *settings.kernel_arguments(), out)
    if search == "auto":
        failure_search(*arguments)
    elif search == "ramp":
        failure_kernel(*arguments)
        out[F_SEARCH] = PATH_RAMP
    else:
        raise ValueError(f"search must be 'auto' or 'ramp', got {search!r}")
    return out


def failure_from_vector(design: Design, tension_loss: str, out: np.ndarray) -> FailureLimit:
    """Wrap a failure kernel output as a :class:`FailureLimit`."""
    out = [float(v) for v in out]
    a = design.prestretch
    code = int(out[F_STATUS])
    rho0 = out[F_REST_RHO] / a
    rho = out[F_RHO] / a
    return FailureLimit(
        design=design,
        tension_loss=tension_loss,
        status=status_codes.name(code),
        mode=MODE_NAMES[int(out[F_MODE])],
        voltage=out[F_VOLTAGE],
        radius=out[F_RADIUS],
        rho0_over_a=rho0,
        rest_lens_radius_over_a=out[F_REST_EDGE] / a,
        rho_min_over_a=rho,
        rho_min_over_rho0=rho / rho0 if math.isfinite(rho0) else math.nan,
        lens_radius_over_a=out[F_EDGE] / a,
        apex_stretch=out[F_APEX],
        pressure=out[F_PRESSURE],
        frame_stretch=out[F_FRAME],
        lt_voltage=out[F_LT_VOLTAGE],
        lt_radius=out[F_LT_RADIUS],
        eb_voltage=out[F_EB_VOLTAGE],
        eb_radius=out[F_EB_RADIUS],
        newton_iterations=int(out[F_ITERATIONS]) if math.isfinite(out[F_ITERATIONS]) else 0,
        lens_shots=int(out[F_LENS_SHOTS]) if math.isfinite(out[F_LENS_SHOTS]) else 0,
        actuator_shots=int(out[F_ACTUATOR_SHOTS]) if math.isfinite(out[F_ACTUATOR_SHOTS]) else 0,
        continuation_steps=int(out[F_STEPS]) if math.isfinite(out[F_STEPS]) else 0,
        error_estimate=out[F_ERROR_ESTIMATE],
        continuation_end=status_codes.name(out[F_END_STATUS]) if math.isfinite(out[F_END_STATUS]) else "not_started",
        continuation_end_voltage=out[F_END_VOLTAGE],
        search=search_name(out[F_SEARCH]),
    )


def failure_limit(
    design: Design,
    *,
    tension_loss: TensionReading = "anywhere",
    both_modes: bool = False,
    settings: Settings | None = None,
    search: Search = "auto",
) -> FailureLimit:
    """The failure-limited minimum apex radius of curvature as the voltage ramps up.

    ``tension_loss="anywhere"`` takes loss of tension where the hoop stress first vanishes in
    the actuator; ``"outer_edge"`` only at the frame (the paper's wording). ``both_modes=True``
    also continues past the first failure to report the other condition's voltage (by the
    voltage ramp). ``search="ramp"`` forces the voltage ramp also for the first failure.
    """
    design = _check_design(design)
    tension_reading_code(tension_loss)
    return failure_from_vector(design, tension_loss, failure_vector(design, tension_loss, both_modes, settings, search))
