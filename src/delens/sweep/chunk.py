"""Computing one chunk of a scene's grid: only what the scene asks for."""

from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np

from delens._core.batch import curve_batch, profile_batch
from delens._core.codes import Status
from delens._core.profiles import ACTUATOR_COLUMNS, LENS_COLUMNS
from delens._core.records import ACTUATOR_ROW_DTYPE, DESIGN_DTYPE, EQUILIBRIUM_DTYPE, LENS_ROW_DTYPE, nan_records
from delens.design import Design
from delens.failure_columns import failure_columns
from delens.optics import columns as optics_columns
from delens.refine import failure_batch_to_target
from delens.solver import classify_states, design_parameters, tension_reading_code
from delens.sweep import creep as creep_columns
from delens.sweep import physical
from delens.sweep.scene import AXES, Scene
from delens.sweep.schema import MODE_VALUES, SEARCH_VALUES, STATUS_NAMES, _dictionary, _parameter_columns, _table

_SOLVED_NAMES = ("converged", "loss_of_tension", "electrical_breakdown")
#: The table's columns read from :func:`delens.failure_columns.failure_columns` as they are
#: (status, mode and search are dictionary-encoded here).
TABLE_COLUMNS = (
    "voltage",
    "radius",
    "rho0_over_a",
    "rest_lens_radius_over_a",
    "rho_min_over_a",
    "rho_min_over_rho0",
    "lens_radius_over_a",
    "lt_voltage",
    "lt_radius",
    "eb_voltage",
    "eb_radius",
    "emi_voltage",
    "emi_radius",
    "embedded_error",
    "estimated_error",
    "steps",
    "actuator_steps",
    "newton_iterations",
    "lens_shots",
    "actuator_shots",
    "continuation_steps",
)

# ---------------------------------------------------------------------------------------------
# Computing one chunk.


def default_chunk_size(designs: int) -> int:
    """Designs per chunk: about 32 chunks, at most 512 designs (a function of the count only)."""
    return int(min(512, max(1, math.ceil(designs / 32))))


def warm_blocks(shape: tuple[int, ...], ids: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    """The warm-start block of each design id of a grid of ``shape`` (design-id order, the last
    axis fastest) and the first id of its block: runs of ``block`` designs along the innermost
    axis with more than one value, cut at multiples of ``block`` of that axis's index. A block
    is a function of the grid alone, never of the chunks (:mod:`delens._core.batch`)."""
    ids = np.asarray(ids, dtype=np.int64)
    axis = max((k for k, n in enumerate(shape) if n > 1), default=len(shape) - 1)
    length = int(shape[axis])  # the later axes have one value each: the axis is contiguous in id
    block = max(1, min(int(block), length))
    line, inner = np.divmod(ids, length)
    labels = line * (-(-length // block)) + inner // block
    return labels, ids - inner % block


def _design_records(params: dict, n: int, material=None) -> tuple[np.ndarray, np.ndarray]:
    """The designs of parameter columns (and the scene's material) as DESIGN_DTYPE records, and
    which are valid."""
    designs = nan_records(n, DESIGN_DTYPE)
    valid = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        try:
            design = Design(**{a: float(params[a][i]) for a in AXES}, material=material)
        except ValueError:
            continue
        designs[i] = design_parameters(design)
        valid[i] = True
    return designs, valid


def _failure_to_target(scene: Scene, ids: np.ndarray, designs, valid, tension_reading: int, parallel: bool):
    """:func:`delens.refine.failure_batch_to_target` on the chunk's designs, warm-started in the
    grid's blocks (:func:`warm_blocks`): a block that begins before the chunk is solved from its
    first design (those rows are dropped), so any chunking gives the same bits."""
    blocks, first = warm_blocks(scene.shape, ids, scene.settings.warm_block)
    lead = int(ids[0] - first[0]) if len(ids) and scene.settings.warm_block > 0 else 0
    if lead:
        lead_ids = np.arange(ids[0] - lead, ids[0], dtype=np.int64)
        lead_designs, lead_valid = _design_records(_parameter_columns(scene, lead_ids), lead, scene.material)
        designs = np.concatenate([lead_designs, designs])
        valid = np.concatenate([lead_valid, valid])
        blocks = np.concatenate([warm_blocks(scene.shape, lead_ids, scene.settings.warm_block)[0], blocks])
    results = failure_batch_to_target(designs, valid, tension_reading, scene.both_modes, scene.settings, parallel, blocks=blocks)
    return tuple(part[lead:] for part in results)


def compute_chunk(scene: Scene, chunk: int, start: int, stop: int, parallel: bool = False):
    """Compute designs ``start..stop-1`` of the scene: ``(tables by output, status counts, seconds)``.

    Only what the scene asks for: the failure kernel runs iff some output needs phi_fail,
    the curve continuation iff curves are asked, profiles iff profiles are asked.
    """
    began = time.perf_counter()
    ids = np.arange(start, stop, dtype=np.int64)
    n = len(ids)
    params = _parameter_columns(scene, ids)
    designs, valid = _design_records(params, n, scene.material)
    settings = scene.settings.kernel_settings()
    tension_reading = tension_reading_code(scene.tension_loss)
    tables = {}
    counts: Counter = Counter()
    prestretch = params["prestretch"]

    failure = None
    # The mesh level of each design: its failure row's (curves and profiles are solved there too,
    # so that they are as fine as the failure voltage they are scaled by), else the starting mesh.
    factor = np.ones(n, dtype=np.int64)
    if scene.needs_failure:
        # Refined per design to the scene's accuracy target (delens.refine; rtol = None: fixed).
        failure, factor, estimated_error, accurate = _failure_to_target(scene, ids, designs, valid, tension_reading, parallel)
        result = failure_columns(failure, prestretch, scene.settings, factor, estimated_error, accurate, valid)
        failure_status = list(result["status"])
        counts.update(failure_status)
        failure_mode = list(result["mode"])
        phi_fail = failure["voltage"]

    if scene.table:
        columns = dict(params)
        columns.update({name: result[name] for name in TABLE_COLUMNS})
        columns.update(
            status=_dictionary(failure_status, STATUS_NAMES),
            mode=_dictionary(failure_mode, MODE_VALUES),
            search=_dictionary(list(result["search"]), SEARCH_VALUES),
        )
        if scene.device is not None:  # the same in kV and mm (delens.sweep.physical)
            columns.update(physical.columns(scene.device, columns))
        if scene.optics is not None:  # the lens at rest and at the failure limit (delens.optics.columns)
            columns.update(
                optics_columns.from_failure(
                    scene.optics, designs, valid, failure, scene.settings.mesh_at(factor)[0], scene.settings.grading
                )
            )
        tables["table"] = _table("table", columns, chunk)

    if scene.creep is not None:  # the viscoelastic limits (delens.sweep.creep), on the starting mesh
        creep_designs = [
            Design(**{a: float(params[a][i]) for a in AXES}, material=scene.material) if valid[i] else None for i in range(n)
        ]
        columns = _parameter_columns(scene, ids, repeat=scene.creep.rows)
        columns.update(
            creep_columns.compute(
                scene.creep, creep_designs, valid, phi_fail, failure_status, scene.settings, scene.tension_loss, scene.material
            )
        )
        tables["creep"] = _table("creep", columns, chunk)

    def level_settings(level):
        return settings if level == 1 else scene.settings.refined(int(level)).kernel_settings()

    def states(voltages):
        equilibria = np.empty(voltages.shape, EQUILIBRIUM_DTYPE)
        unknowns = np.empty(voltages.shape + (3,))
        for level in np.unique(factor):  # each design on its failure row's mesh
            rows = np.flatnonzero(factor == level)
            part = np.empty((len(rows), voltages.shape[1]), EQUILIBRIUM_DTYPE)
            part_unknowns = np.empty((len(rows), voltages.shape[1], 3))
            curve_batch(
                designs[rows], valid[rows], np.ascontiguousarray(voltages[rows]), level_settings(level), part, part_unknowns
            )
            equilibria[rows] = part
            unknowns[rows] = part_unknowns
        names = [classify_states(equilibria[i], designs[i]["breakdown_field"], scene.tension_loss) for i in range(n)]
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
        flat = equilibria.reshape(n * points)
        columns = _parameter_columns(scene, ids, repeat=points)
        failure_voltage = np.repeat(phi_fail, points)
        flat_voltages = voltages.reshape(-1)
        columns.update(
            point=np.tile(np.arange(points, dtype=np.int32), n),
            voltage=flat_voltages,
            rho_over_a=flat["rho"] / a,
            lens_radius_over_a=flat["lens_radius"] / a,
            pressure=np.array(flat["pressure"]),
            apex_stretch=np.array(flat["apex_stretch"]),
            min_hoop_stress=np.array(flat["min_hoop_stress"]),
            max_field=np.array(flat["max_field"]),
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
        lens, actuator = [None] * n, [None] * n  # per design: (m, nodes) records on its mesh
        codes = np.empty((n, m), dtype=np.int64)
        for level in np.unique(factor):
            rows = np.flatnonzero(factor == level)
            steps, actuator_steps = scene.settings.mesh_at(int(level))
            part_lens = np.empty((len(rows), m, steps), LENS_ROW_DTYPE)
            part_actuator = np.empty((len(rows), m, actuator_steps + 1), ACTUATOR_ROW_DTYPE)
            codes[rows] = profile_batch(
                designs[rows],
                np.ascontiguousarray(voltages[rows]),
                equilibria[rows],
                unknowns[rows],
                level_settings(level),
                part_lens,
                part_actuator,
            )
            for k, i in enumerate(rows):
                lens[i], actuator[i] = part_lens[k], part_actuator[k]
        for profile, profile_columns, output in (
            (lens, LENS_COLUMNS, "lens_profiles"),
            (actuator, ACTUATOR_COLUMNS, "actuator_profiles"),
        ):
            dtype = LENS_ROW_DTYPE if output == "lens_profiles" else ACTUATOR_ROW_DTYPE
            blocks, counts_per_point, point_index, point_voltage, point_status = [], [], [], [], []
            for i in range(n):
                for j in range(m):
                    solved = codes[i, j] == Status.CONVERGED
                    block = profile[i][j] if solved else nan_records(1, dtype)
                    name = names[i][j]
                    if not solved and name in _SOLVED_NAMES:  # solved state, but its profile failed
                        name = Status.text_of(codes[i, j])
                    blocks.append(block)
                    counts_per_point.append(len(block))
                    point_index += [j] * len(block)
                    point_voltage += [voltages[i, j]] * len(block)
                    point_status += [name] * len(block)
            data = np.concatenate(blocks)
            columns = {k: np.repeat(np.repeat(v, m), counts_per_point) for k, v in params.items()}
            columns["design_id"] = np.repeat(np.repeat(ids, m), counts_per_point)
            columns.update(point=np.array(point_index, dtype=np.int32), voltage=np.array(point_voltage, dtype=np.float64))
            for name in profile_columns:
                columns[name] = np.array(data[name])
            columns["status"] = _dictionary(point_status, STATUS_NAMES)
            tables[output] = _table(output, columns, chunk)
    return tables, dict(counts), time.perf_counter() - began
