"""Design search, compute: the physical evaluation of designs (the failure limit and the state at
the operating voltage, :func:`evaluate_designs`), the objectives read from an evaluation row,
and the score (objective, constraints, penalties) of a row (:func:`score`). The scene format and
the penalties: :mod:`delens.studies.design_search`."""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from delens._core.codes import Status
from delens._core.records import DESIGN_DTYPE, FAILURE_DTYPE, nan_records
from delens.design import DEFAULT_BREAKDOWN_FIELD, DEFAULT_JLIM, Design
from delens.failure_columns import failure_columns
from delens.refine import failure_batch_to_target
from delens.solver import Settings, design_parameters, equilibrium, failure_from_columns, tension_reading_code

#: Design parameters in the kernels' order.
PARAMETERS = ("prestretch", "volume", "size", "jlim", "breakdown_field")
DEFAULT_FIXED = {"jlim": DEFAULT_JLIM, "breakdown_field": DEFAULT_BREAKDOWN_FIELD}
#: Added to the ceiling for a design whose failure limit was not found.
FAILURE_PENALTY = 1000.0
#: Relative constraint violation is capped here (so it stays below FAILURE_PENALTY).
MAX_VIOLATION = 100.0
#: Status name -> code (a state's status, e.g. "loss_of_tension" or "inaccurate", as stored).
STATUS_CODES = {member.text: int(member) for member in Status}

# ---------------------------------------------------------------------------------------------
# Physical evaluation of designs (the failure limit, and the state at the operating voltage).

#: Columns of one evaluation (physical results; what the store keeps besides the parameters).
RESULT_COLUMNS = (
    "status_code",
    "mode_code",
    "voltage",
    "radius",
    "rho0_over_a",
    "rho_min_over_a",
    "rho_min_over_rho0",
    "lt_voltage",
    "eb_voltage",
    "operating_voltage",
    "operating_status_code",
    "rho_op_over_rho0",
    "embedded_error",
    "newton_iterations",
    "lens_shots",
    "actuator_shots",
    "power_rest_diopters",
    "power_op_diopters",
    "f_number_op",
    "optics_converged",
)
_R = {name: i for i, name in enumerate(RESULT_COLUMNS)}
#: Columns that only a problem with ``[design.optics]`` computes (NaN otherwise).
OPTICS_COLUMNS = ("power_rest_diopters", "power_op_diopters", "f_number_op", "optics_converged")


#: Designs per slice of :func:`evaluate_designs` (the unit of its progress).
EVALUATION_SLICE = 64


def evaluate_designs(
    points: np.ndarray,
    settings: Settings,
    tension_loss: str,
    margin: float,
    workers: int,
    optics: dict | None = None,
    progress=None,
    material=None,
) -> np.ndarray:
    """Failure limit (and, with ``margin > 0``, the equilibrium at ``(1 - margin) phi_fail``) of
    each row of ``points`` (columns :data:`PARAMETERS`): rows in :data:`RESULT_COLUMNS`.

    The rows are cut into contiguous slices of at most :data:`EVALUATION_SLICE` designs solved on
    ``workers`` threads (the kernels release the GIL); each design is solved independently, so the
    result depends neither on ``workers`` nor on the slices. ``progress(n)`` (optional) is called
    as each slice of ``n`` designs is done.
    An invalid design (the model rejects it) gets the status ``bad_input``; a failure limit that
    missed the accuracy target ``settings.rtol`` the status ``inaccurate`` (code ``INACCURATE``:
    no operating state, no optics, and :func:`score` treats it as not found). With ``optics``
    (``lens_radius_mm``, ``refractive_index``, ``aperture``) the device power (diopters) at rest
    and at the operating voltage and the f-number there (:func:`delens.optical_performance`, on
    the failure-limited state, or on the equilibrium at ``phi_op`` when ``margin > 0``).
    ``material``: the membrane of every design (a :class:`delens.materials.Material`; None: Gent
    with the ``jlim`` column).
    """
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    n = len(points)
    designs = nan_records(n, DESIGN_DTYPE)
    valid = np.zeros(n, dtype=np.bool_)
    for i, row in enumerate(points):
        try:
            designs[i] = design_parameters(Design(*row, material=material))
            valid[i] = True
        except ValueError:
            pass
    reading = tension_reading_code(tension_loss)
    failure = np.empty(n, FAILURE_DTYPE)
    factor = np.ones(n, dtype=np.int64)
    estimate = np.full(n, np.nan)
    accurate = np.zeros(n, dtype=np.bool_)
    operating = np.full((n, 2), np.nan)  # rho at phi_op over a, status code
    optical = np.full((n, len(OPTICS_COLUMNS)), np.nan)

    def solve(bounds: tuple[int, int]) -> None:
        start, stop = bounds
        # to the accuracy target of the settings (docs/accuracy_contract.md), as failure_limit and sweeps do
        failure[start:stop], factor[start:stop], estimate[start:stop], accurate[start:stop] = failure_batch_to_target(
            designs[start:stop], valid[start:stop], reading, False, settings
        )
        part = failure_columns(
            failure[start:stop], points[start:stop, 0], settings, factor[start:stop], estimate[start:stop], accurate[start:stop]
        )
        found = valid[start:stop] & (part["status_code"] == Status.CONVERGED)  # accurate failure limits only
        for k in np.flatnonzero(found):
            i = start + k
            design = Design(*points[i], material=material)
            if margin > 0.0:  # the state at phi_op, refined to the same target (delens.equilibrium)
                state = equilibrium(design, (1.0 - margin) * part["voltage"][k], settings=settings, tension_loss=tension_loss)
                operating[i] = state.rho_over_a, STATUS_CODES[state.status]
            if optics is not None:
                optical[i] = _optics(
                    design, failure_from_columns(design, tension_loss, part, k), settings, tension_loss, margin, optics
                )

    workers = max(1, min(int(workers), n))
    per_slice = max(1, min(EVALUATION_SLICE, -(-n // workers)))
    slices = [(start, min(start + per_slice, n)) for start in range(0, n, per_slice)]
    done = progress if progress is not None else (lambda _n: None)
    if workers == 1 or len(slices) == 1:
        for bounds in slices:
            solve(bounds)
            done(bounds[1] - bounds[0])
    else:
        with ThreadPoolExecutor(workers) as pool:
            for bounds, _ in zip(slices, pool.map(solve, slices)):
                done(bounds[1] - bounds[0])

    columns = failure_columns(failure, points[:, 0], settings, factor, estimate, accurate, valid)
    status = columns["status_code"].astype(np.float64)
    converged = columns["status_code"] == Status.CONVERGED  # "inaccurate" is not a found failure limit
    result = np.full((n, len(RESULT_COLUMNS)), np.nan)
    result[:, _R["status_code"]] = status
    result[:, _R["mode_code"]] = columns["mode_code"]
    for column in (
        "voltage",
        "radius",
        "rho0_over_a",
        "rho_min_over_a",
        "rho_min_over_rho0",
        "lt_voltage",
        "eb_voltage",
        "embedded_error",
        "newton_iterations",
        "lens_shots",
        "actuator_shots",
    ):
        result[:, _R[column]] = columns[column]
    ratio = columns["rho_min_over_rho0"]
    if margin > 0.0:
        result[:, _R["operating_voltage"]] = np.where(converged, (1.0 - margin) * columns["voltage"], np.nan)
        result[:, _R["operating_status_code"]] = np.where(converged, operating[:, 1], Status.BAD_INPUT)
        with np.errstate(invalid="ignore", divide="ignore"):
            result[:, _R["rho_op_over_rho0"]] = np.where(
                converged & (operating[:, 1] == Status.CONVERGED), operating[:, 0] / columns["rho0_over_a"], np.nan
            )
    else:
        result[:, _R["operating_voltage"]] = np.where(converged, columns["voltage"], np.nan)
        result[:, _R["operating_status_code"]] = status
        result[:, _R["rho_op_over_rho0"]] = np.where(converged, ratio, np.nan)
    for k, column in enumerate(OPTICS_COLUMNS):
        result[:, _R[column]] = optical[:, k]
    return result


def _optics(design: Design, limit, settings: Settings, tension_loss: str, margin: float, optics: dict) -> tuple:
    """(power at rest, power at phi_op, f-number at phi_op, 1.0 if both optics converged else 0.0)
    of a design whose failure limit (a :class:`delens.FailureLimit`) was found."""
    from delens.optics import optical_performance
    from delens.solver import rest_state

    options = {
        "lens_radius_mm": optics["lens_radius_mm"],
        "refractive_index": optics["refractive_index"],
        "aperture": optics["aperture"],
        "mtf_frequencies_cpmm": (),  # the objectives read the power and f-number only:
        "max_strehl": False,  # the costly image quantities are never asked for
    }
    rest = optical_performance(rest_state(design, settings=settings, tension_loss=tension_loss), settings=settings, **options)
    state = (
        limit
        if margin == 0.0
        else equilibrium(design, (1.0 - margin) * limit.voltage, settings=settings, tension_loss=tension_loss)
    )
    operating = optical_performance(state, settings=settings, **options)
    ok = rest.status == "converged" and operating.status == "converged"
    return rest.power_diopters, operating.power_diopters, operating.f_number, 1.0 if ok else 0.0


# ---------------------------------------------------------------------------------------------
# Objectives.


@dataclass(frozen=True)
class Objective:
    """A design objective read from an evaluation row (:data:`RESULT_COLUMNS`).

    ``sense`` is "minimise" or "maximise"; ``ceiling`` the worst value any design that tunes
    at all can have, in minimised form (penalties start there); ``value(row)`` the objective
    in its natural units (NaN where it is undefined); ``requires`` a module it needs.
    """

    name: str
    description: str
    sense: str
    ceiling: float
    value: Callable[[np.ndarray], float]
    requires: str | None = None

    def minimised(self, value: float) -> float:
        return value if self.sense == "minimise" else -value


def _rho0_over_rho(row: np.ndarray) -> float:
    ratio = row[_R["rho_op_over_rho0"]]
    return 1.0 / ratio if ratio > 0.0 else math.nan


OBJECTIVES: dict[str, Objective] = {}


def register_objective(objective: Objective) -> None:
    """Add an objective (e.g. the optics' tuning range in diopters, once ``delens.optical_performance`` exists)."""
    OBJECTIVES[objective.name] = objective


register_objective(
    Objective(
        "rho0_over_rho_min",
        "maximise rho0/rho_min: the apex radius of curvature at rest over the one at the (operating) failure voltage",
        "maximise",
        -1.0,
        _rho0_over_rho,
    )
)
register_objective(
    Objective(
        "rho_min_over_rho0",
        "minimise rho_min/rho0 (Table II of the paper), at the (operating) failure voltage",
        "minimise",
        1.0,
        lambda row: float(row[_R["rho_op_over_rho0"]]),
    )
)


def _power_range(row: np.ndarray) -> float:
    if row[_R["optics_converged"]] != 1.0:
        return math.nan
    return float(row[_R["power_op_diopters"]] - row[_R["power_rest_diopters"]])


register_objective(
    Objective(
        "power_range_diopters",
        "maximise the tuning range in diopters, P(phi_op) - P(rest) of the device (needs [design.optics])",
        "maximise",
        0.0,
        _power_range,
        requires="delens.optics",
    )
)
#: Second objectives of a front (minimised), read from the same row.
FRONT_OBJECTIVES = {"operating_voltage": "phi_op = (1 - margin) phi_fail, the voltage the lens is driven to"}


# ---------------------------------------------------------------------------------------------
# Scoring: objective, constraints, penalties.

TREATMENTS = ("feasible", "constraint_penalty", "failure_penalty")


def score(problem, row: np.ndarray, max_voltage: float | None = None) -> tuple[float, float, float, str]:
    """``(objective value, relative violation, penalised minimised value, treatment)`` of one row
    for a :class:`delens.studies.design_scene.DesignProblem`."""
    budget = problem.max_voltage if max_voltage is None else max_voltage
    objective = problem.objective
    value = objective.value(row) if row[_R["status_code"]] == Status.CONVERGED else math.nan
    if not math.isfinite(value):
        return math.nan, math.nan, objective.ceiling + FAILURE_PENALTY, "failure_penalty"
    phi = row[_R["operating_voltage"]]
    violation = max(0.0, (phi - budget) / budget) if math.isfinite(budget) else 0.0
    if problem.min_f_number > 0.0:
        f_number = row[_R["f_number_op"]]
        violation += (
            max(0.0, (problem.min_f_number - f_number) / problem.min_f_number) if math.isfinite(f_number) else MAX_VIOLATION
        )
    if violation > 0.0:
        return value, violation, objective.ceiling + min(violation, MAX_VIOLATION), "constraint_penalty"
    return value, 0.0, objective.minimised(value), "feasible"
