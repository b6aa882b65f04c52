"""The core kernels over many designs (record arrays in, record arrays out).

``designs`` is a record array of :data:`delens._core.records.DESIGN_DTYPE`; rows with
``valid[i]`` false get the ``bad_input`` status. The batches are cached like every kernel
(the cache directory is keyed to the core's source, :mod:`delens._core`), release the GIL,
and :func:`failure_batch_parallel` runs its loop under numba's ``prange`` (numba's threads in
one process).

Warm starts (``settings.warm_block`` > 0). The failure batches take a block label per row
(``blocks``): each run of rows with one label is a block, solved in order, each design from the
solution of the nearest earlier design of its block that the bordered solve solved
(:func:`nearest_solved`; :func:`delens._core.direct.failure_search_from`); the first design of
a block, and any design without such a neighbour, is solved cold. With ``warm_block = 0`` (or
all labels distinct) every design is its own block, solved cold. The blocks are independent:
:func:`failure_batch_parallel` runs them under ``prange``, so the results depend neither on the
number of threads nor on how the blocks are shared out. A warm and a cold solve converge to the
same Newton tolerance from different starts and may differ in the last digits, so the results
depend on the blocks: a sweep defines them on its grid's own index (``delens.sweep.chunk``),
never on its chunks, and so gives the same bits for any chunk size and worker count.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from delens._core.codes import Condition, Status
from delens._core.continuation import clear_equilibrium, curve_kernel
from delens._core.direct import clear_warm_start, failure_search_from
from delens._core.failure import clear_failure
from delens._core.material import jit, jit_separate, record_material
from delens._core.newton import make_workspace
from delens._core.profiles import profile_kernel
from delens._core.records import WARM_START_DTYPE, DesignParameters

__all__ = [
    "block_bounds",
    "curve_batch",
    "design_parameters",
    "failure_batch",
    "failure_batch_parallel",
    "failure_block",
    "nearest_solved",
    "no_starts",
    "profile_batch",
]

#: Weight of 1/J_lim beside the logarithms of b/B, v/A^3, B/A and the breakdown field in the
#: distance of :func:`nearest_solved` (J_lim = 30 then counts as one unit of log).
JLIM_WEIGHT = 30.0


@jit
def design_parameters(record):
    """One record of a DESIGN_DTYPE array as the kernels' :class:`DesignParameters`."""
    return DesignParameters(
        record.prestretch,
        record.cap_volume,
        record.size,
        record.inverse_jlim,
        record.breakdown_field,
        record_material(record.material),
    )


@jit
def design_key(design, key):
    """The coordinates of a design in which :func:`nearest_solved` measures distances."""
    key[0] = math.log(design.prestretch)
    key[1] = math.log(design.cap_volume)
    key[2] = math.log(design.size)
    key[3] = JLIM_WEIGHT * design.material.parameters[0]  # 1/J_lim for Gent (designs of a batch share the model)
    key[4] = math.log(design.breakdown_field)


@jit
def nearest_solved(keys, solutions, k):
    """The row ``j < k`` with a solution and its prediction (``solutions[j].predicted_voltage``
    finite: a WARM_START_DTYPE record array) nearest to row ``k`` in ``keys`` (sum of absolute
    differences; the earliest of equals), or -1 if none."""
    nearest = -1
    best = math.inf
    for j in range(k):
        if math.isfinite(solutions[j].predicted_voltage):
            distance = 0.0
            for c in range(keys.shape[1]):
                distance += abs(keys[j, c] - keys[k, c])
            if distance < best:
                best = distance
                nearest = j
    return nearest


@jit_separate
def failure_block(designs, valid, starts, tension_reading, both_modes, settings, out, first, stop):
    """Rows ``first..stop-1`` in order, each started from its own ``starts[i]`` (a coarser mesh
    level's solution, :mod:`delens.refine`) where that has a condition, else warm-started from
    :func:`nearest_solved` among the earlier rows of this block (the first cold), in one
    workspace (one block runs on one thread)."""
    count = stop - first
    solutions = np.empty(count, WARM_START_DTYPE)
    for k in range(count):
        clear_warm_start(solutions[k])
    keys = np.zeros((count, 5))
    cold = np.empty(1, WARM_START_DTYPE)
    clear_warm_start(cold[0])
    work = make_workspace(settings.actuator_steps)
    for k in range(count):
        i = first + k
        if not valid[i]:
            clear_failure(out[i])
            continue
        design = design_parameters(designs[i])
        design_key(design, keys[k])
        nearest = nearest_solved(keys, solutions, k)
        start = starts[i] if starts[i].condition != Condition.NONE else solutions[nearest] if nearest >= 0 else cold[0]
        failure_search_from(design, tension_reading, both_modes, settings, work, out[i], start, solutions[k])


@jit
def block_bounds(blocks, warm):
    """Where the warm-start blocks of a batch begin: a run of rows with one label ``blocks[i]``
    is a block; with ``warm`` false every row is its own (cold) block. Returns the ``count + 1``
    bounds: block ``b`` is rows ``bounds[b]..bounds[b + 1] - 1``."""
    n = blocks.shape[0]
    bounds = np.empty(n + 1, np.int64)
    count = 0
    for i in range(n):
        if i == 0 or not warm or blocks[i] != blocks[i - 1]:
            bounds[count] = i
            count += 1
    bounds[count] = n
    return bounds[: count + 1]


@jit_separate
def failure_batch(designs, valid, blocks, starts, tension_reading, both_modes, settings, out):
    """:func:`delens._core.direct.failure_search` on each design into the record ``out[i]``,
    block by block (:func:`failure_block`: one code path, cold or warm); the blocks are the runs
    of equal labels in ``blocks`` when ``settings.warm_block`` > 0, else single rows (module
    docstring). ``starts``: a WARM_START_DTYPE record per row, a coarser level's solution of
    the design (condition NONE: none; :func:`no_starts`)."""
    bounds = block_bounds(blocks, settings.warm_block > 0)
    for b in range(bounds.shape[0] - 1):
        failure_block(designs, valid, starts, tension_reading, both_modes, settings, out, bounds[b], bounds[b + 1])


@numba.njit(cache=True, nogil=True, parallel=True, error_model="numpy", no_cfunc_wrapper=True)
def failure_batch_parallel(designs, valid, blocks, starts, tension_reading, both_modes, settings, out):
    """:func:`failure_batch` with the loop over its blocks under ``prange`` (numba threads in one
    process); the same results as :func:`failure_batch` (the blocks are independent)."""
    bounds = block_bounds(blocks, settings.warm_block > 0)
    for b in numba.prange(bounds.shape[0] - 1):
        failure_block(designs, valid, starts, tension_reading, both_modes, settings, out, bounds[b], bounds[b + 1])


def no_starts(n: int) -> np.ndarray:
    """``n`` WARM_START_DTYPE records without a solution (condition NONE): the ``starts`` of a
    batch solved without a coarser level."""
    starts = np.empty(n, WARM_START_DTYPE)
    for name in starts.dtype.names:
        starts[name] = Condition.NONE if name == "condition" else math.nan
    return starts


@jit_separate
def curve_batch(designs, valid, voltages, settings, out, unknowns):
    """One continuation (:func:`delens._core.continuation.curve_kernel`) per design along its row
    of non-decreasing ``voltages``: ``out[i, j]`` an EQUILIBRIUM_DTYPE record, ``unknowns[i, j]``
    the solution x. A row with a NaN voltage (no failure voltage to scale by) or an invalid
    design is left NaN with status ``bad_input`` (the caller names the real reason)."""
    for i in range(designs.shape[0]):
        finite = True
        for j in range(voltages.shape[1]):
            if not math.isfinite(voltages[i, j]):
                finite = False
        if valid[i] and finite:
            curve_kernel(design_parameters(designs[i]), voltages[i], settings, out[i], unknowns[i])
        else:
            for j in range(voltages.shape[1]):
                clear_equilibrium(out[i, j])
                out[i, j].status = Status.BAD_INPUT
                unknowns[i, j, :] = math.nan


def profile_batch(designs, voltages, equilibria, unknowns, settings, lens_out, actuator_out):
    """Profiles (:func:`delens._core.profiles.profile_kernel`) at each solved point of a
    :func:`curve_batch` result; other points are left NaN.

    ``lens_out[i, j]``: ``steps`` LENS_ROW_DTYPE records; ``actuator_out[i, j]``:
    ``actuator_steps + 1`` ACTUATOR_ROW_DTYPE records. Returns the status codes ``[i, j]``.
    """
    codes = np.full(voltages.shape, Status.BAD_INPUT, dtype=np.int64)
    for profile in (lens_out, actuator_out):
        for name in profile.dtype.names:
            profile[name] = math.nan
    for i in range(designs.shape[0]):
        for j in range(voltages.shape[1]):
            code = int(equilibria[i, j]["status"])
            if code == Status.CONVERGED:
                code = profile_kernel(
                    unknowns[i, j], voltages[i, j], design_parameters(designs[i]), settings, lens_out[i, j], actuator_out[i, j]
                )
            codes[i, j] = code
    return codes
