"""Computing one chunk of a scene's grid: only what the scene asks for."""

from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np

from delens._core import status as status_codes
from delens._core.batch import curve_batch, failure_batch, failure_batch_parallel, profile_batch
from delens._core.continuation import (
    E_APEX,
    E_EDGE,
    E_PRESSURE,
    E_RHO,
    E_SCAN,
    E_STATUS,
    EQUILIBRIUM_FIELDS,
    F_ACTUATOR_SHOTS,
    F_EB_RADIUS,
    F_EB_VOLTAGE,
    F_EDGE,
    F_ERROR_ESTIMATE,
    F_ITERATIONS,
    F_LENS_SHOTS,
    F_LT_RADIUS,
    F_LT_VOLTAGE,
    F_MODE,
    F_RADIUS,
    F_REST_EDGE,
    F_REST_RHO,
    F_RHO,
    F_SEARCH,
    F_STATUS,
    F_STEPS,
    F_VOLTAGE,
    FAILURE_FIELDS,
)
from delens._core.newton import SCAN_FRAME_HOOP, SCAN_MAX_FIELD, SCAN_MIN_HOOP, TENSION_OUTER_EDGE
from delens._core.profiles import ACTUATOR_COLUMNS, LENS_COLUMNS
from delens.design import Design
from delens.solver import MODE_NAMES, design_vector, search_name, tension_reading_code
from delens.sweep.scene import AXES, Scene
from delens.sweep.schema import (
    MODE_VALUES,
    SEARCH_VALUES,
    STATUS_NAMES,
    _counter,
    _dictionary,
    _parameter_columns,
    _status_names,
    _table,
)

_SOLVED_NAMES = ("converged", "loss_of_tension", "electrical_breakdown")

# ---------------------------------------------------------------------------------------------
# Computing one chunk.


def default_chunk_size(designs: int) -> int:
    """Designs per chunk: about 32 chunks, at most 512 designs (a function of the count only)."""
    return int(min(512, max(1, math.ceil(designs / 32))))


def _point_status(equilibria: np.ndarray, designs: np.ndarray, tension_reading: int) -> list[str]:
    """Status names of states (rows ``E_*``) in the scene's reading of loss of tension."""
    names = []
    hoop_index = E_SCAN + (SCAN_FRAME_HOOP if tension_reading == TENSION_OUTER_EDGE else SCAN_MIN_HOOP)
    for row, design in zip(equilibria, designs):
        code = int(row[E_STATUS])
        if code == status_codes.CONVERGED:
            if row[hoop_index] <= 0.0:
                names.append("loss_of_tension")
            elif row[E_SCAN + SCAN_MAX_FIELD] >= design[4]:
                names.append("electrical_breakdown")
            else:
                names.append("converged")
        else:
            names.append(status_codes.name(code))
    return names


def compute_chunk(scene: Scene, chunk: int, start: int, stop: int, parallel: bool = False):
    """Compute designs ``start..stop-1`` of the scene: ``(tables by output, status counts, seconds)``.

    Only what the scene asks for: the failure kernel runs iff some output needs phi_fail,
    the curve continuation iff curves are asked, profiles iff profiles are asked.
    """
    began = time.perf_counter()
    ids = np.arange(start, stop, dtype=np.int64)
    n = len(ids)
    params = _parameter_columns(scene, ids)
    designs = np.full((n, 5), np.nan)
    valid = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        try:
            design = Design(**{a: float(params[a][i]) for a in AXES})
        except ValueError:
            continue
        designs[i] = design_vector(design)
        valid[i] = True
    settings = scene.settings.kernel_arguments()
    tension_reading = tension_reading_code(scene.tension_loss)
    tables = {}
    counts: Counter = Counter()
    prestretch = params["prestretch"]

    failure = None
    if scene.needs_failure:
        failure = np.empty((n, FAILURE_FIELDS))
        kernel = failure_batch_parallel if parallel else failure_batch
        kernel(designs, valid, tension_reading, scene.both_modes, *settings, failure)
        failure_status = _status_names(failure[:, F_STATUS])
        counts.update(failure_status)
        failure_mode = [MODE_NAMES[int(m)] for m in failure[:, F_MODE]]
        phi_fail = failure[:, F_VOLTAGE]

    if scene.table:
        rho0 = failure[:, F_REST_RHO] / prestretch
        rho = failure[:, F_RHO] / prestretch
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(np.isfinite(rho0), rho / rho0, np.nan)
        columns = dict(params)
        columns.update(
            status=_dictionary(failure_status, STATUS_NAMES),
            mode=_dictionary(failure_mode, MODE_VALUES),
            voltage=failure[:, F_VOLTAGE],
            radius=failure[:, F_RADIUS],
            rho0_over_a=rho0,
            rest_lens_radius_over_a=failure[:, F_REST_EDGE] / prestretch,
            rho_min_over_a=rho,
            rho_min_over_rho0=ratio,
            lens_radius_over_a=failure[:, F_EDGE] / prestretch,
            lt_voltage=failure[:, F_LT_VOLTAGE],
            lt_radius=failure[:, F_LT_RADIUS],
            eb_voltage=failure[:, F_EB_VOLTAGE],
            eb_radius=failure[:, F_EB_RADIUS],
            error_estimate=failure[:, F_ERROR_ESTIMATE],
            newton_iterations=_counter(failure[:, F_ITERATIONS]),
            lens_shots=_counter(failure[:, F_LENS_SHOTS]),
            actuator_shots=_counter(failure[:, F_ACTUATOR_SHOTS]),
            continuation_steps=_counter(failure[:, F_STEPS]),
            search=_dictionary([search_name(v) for v in failure[:, F_SEARCH]], SEARCH_VALUES),
        )
        tables["table"] = _table("table", columns, chunk)

    def states(voltages):
        equilibria = np.empty(voltages.shape + (EQUILIBRIUM_FIELDS,))
        unknowns = np.empty(voltages.shape + (3,))
        curve_batch(designs, valid, voltages, *settings, equilibria, unknowns)
        names = [
            _point_status(equilibria[i], np.repeat(designs[i : i + 1], voltages.shape[1], 0), tension_reading) for i in range(n)
        ]
        for i in range(n):
            if not valid[i]:
                names[i] = ["bad_input"] * voltages.shape[1]
            elif not np.all(np.isfinite(voltages[i])):
                names[i] = [failure_status[i]] * voltages.shape[1]
        return equilibria, unknowns, names

    if scene.curves is not None:
        points, beyond = scene.curves.points, scene.curves.beyond
        voltages = np.full((n, points), np.nan)
        for i in range(n):
            if valid[i] and math.isfinite(phi_fail[i]):
                voltages[i] = np.linspace(0.0, phi_fail[i] * (1.0 + beyond), points)
        equilibria, _unknowns, names = states(voltages)
        a = np.repeat(prestretch, points)
        flat = equilibria.reshape(n * points, EQUILIBRIUM_FIELDS)
        columns = _parameter_columns(scene, ids, repeat=points)
        failure_voltage = np.repeat(phi_fail, points)
        flat_voltages = voltages.reshape(-1)
        columns.update(
            point=np.tile(np.arange(points, dtype=np.int32), n),
            voltage=flat_voltages,
            rho_over_a=flat[:, E_RHO] / a,
            lens_radius_over_a=flat[:, E_EDGE] / a,
            pressure=flat[:, E_PRESSURE],
            apex_stretch=flat[:, E_APEX],
            min_hoop_stress=flat[:, E_SCAN + SCAN_MIN_HOOP],
            max_field=flat[:, E_SCAN + SCAN_MAX_FIELD],
            status=_dictionary([s for row in names for s in row], STATUS_NAMES),
            failure_mode=_dictionary(np.repeat(failure_mode, points), MODE_VALUES),
            failure_voltage=failure_voltage,
            beyond_failure=np.where(np.isfinite(flat_voltages), flat_voltages > failure_voltage, False),
        )
        tables["curves"] = _table("curves", columns, chunk)

    if scene.profiles is not None:
        values = np.asarray(scene.profiles.values, dtype=np.float64)
        m = len(values)
        if scene.profiles.voltages is not None:
            voltages = np.tile(values, (n, 1))
        else:
            voltages = np.full((n, m), np.nan)
            for i in range(n):
                if valid[i] and math.isfinite(phi_fail[i]):
                    voltages[i] = values * phi_fail[i]
        equilibria, unknowns, names = states(voltages)
        if failure is None:
            counts.update(s for row in names for s in row)
        steps, actuator_steps, grading = scene.settings.steps, scene.settings.actuator_steps, scene.settings.grading
        lens = np.empty((n, m, steps, len(LENS_COLUMNS)))
        actuator = np.empty((n, m, actuator_steps + 1, len(ACTUATOR_COLUMNS)))
        codes = profile_batch(designs, voltages, equilibria, unknowns, steps, actuator_steps, grading, lens, actuator)
        for profile, profile_columns, output in (
            (lens, LENS_COLUMNS, "lens_profiles"),
            (actuator, ACTUATOR_COLUMNS, "actuator_profiles"),
        ):
            blocks, counts_per_point, point_index, point_voltage, point_status = [], [], [], [], []
            for i in range(n):
                for j in range(m):
                    solved = codes[i, j] == status_codes.CONVERGED
                    block = profile[i, j] if solved else np.full((1, profile.shape[3]), np.nan)
                    name = names[i][j]
                    if not solved and name in _SOLVED_NAMES:  # solved state, but its profile failed
                        name = status_codes.name(codes[i, j])
                    blocks.append(block)
                    counts_per_point.append(len(block))
                    point_index += [j] * len(block)
                    point_voltage += [voltages[i, j]] * len(block)
                    point_status += [name] * len(block)
            data = np.vstack(blocks)
            columns = {k: np.repeat(np.repeat(v, m), counts_per_point) for k, v in params.items()}
            columns["design_id"] = np.repeat(np.repeat(ids, m), counts_per_point)
            columns.update(point=np.array(point_index, dtype=np.int32), voltage=np.array(point_voltage, dtype=np.float64))
            for c, name in enumerate(profile_columns):
                columns[name] = data[:, c]
            columns["status"] = _dictionary(point_status, STATUS_NAMES)
            tables[output] = _table(output, columns, chunk)
    return tables, dict(counts), time.perf_counter() - began
