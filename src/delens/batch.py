"""Numba batch kernels: the core kernels of :mod:`delens.continuation` over many designs.

Each design is solved independently (no warm start from a neighbour, see the sweep notes
in :mod:`delens.sweep`), so a batch gives bit-identical results however it is split into
chunks or spread over workers. The serial kernels release the GIL (``nogil``), so Python
threads can run them side by side; :func:`failure_batch_parallel` is the same loop under
numba's ``prange`` (one process, numba's thread pool).

Designs come as rows of the kernels' design vector (``delens.shooting.D_*``); rows whose
``valid`` flag is false are skipped and get the ``bad_input`` status.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from delens import status
from delens.continuation import (
    E_STATUS, EQUILIBRIUM_FIELDS, F_MODE, F_STATUS, FAILURE_FIELDS, MODE_NONE,
    curve_kernel, failure_kernel,
)
from delens.material import jit
from delens.profiles import profile_kernel

__all__ = [
    "EQUILIBRIUM_FIELDS", "FAILURE_FIELDS", "curve_batch", "failure_batch", "failure_batch_parallel", "profile_batch",
]


@jit
def _bad_input(out):
    out[:] = math.nan
    out[F_STATUS] = status.BAD_INPUT
    out[F_MODE] = MODE_NONE


@jit
def failure_batch(designs, valid, tension_reading, both_modes, steps, actuator_steps, grading, tolerance,
                  max_iterations, out):
    """:func:`delens.continuation.failure_kernel` on each row of ``designs`` into ``out[i]``."""
    for i in range(designs.shape[0]):
        if valid[i]:
            failure_kernel(designs[i], tension_reading, both_modes, steps, actuator_steps, grading, tolerance,
                           max_iterations, out[i])
        else:
            _bad_input(out[i])


@numba.njit(cache=True, nogil=True, parallel=True)
def failure_batch_parallel(designs, valid, tension_reading, both_modes, steps, actuator_steps, grading,
                           tolerance, max_iterations, out):
    """:func:`failure_batch` with the loop under ``prange`` (numba threads in one process)."""
    for i in numba.prange(designs.shape[0]):
        if valid[i]:
            failure_kernel(designs[i], tension_reading, both_modes, steps, actuator_steps, grading, tolerance,
                           max_iterations, out[i])
        else:
            _bad_input(out[i])


@jit
def curve_batch(designs, valid, voltages, steps, actuator_steps, grading, tolerance, max_iterations, out, unknowns):
    """One continuation per design along its row of non-decreasing ``voltages``.

    ``out[i, j]`` gets the ``E_*`` layout of :mod:`delens.continuation` at ``voltages[i, j]``
    and ``unknowns[i, j]`` the solution x. A row with a NaN voltage (its failure limit was
    not found) or an invalid design is left with ``E_STATUS`` = ``bad_input`` and NaN.
    """
    for i in range(designs.shape[0]):
        usable = valid[i]
        for j in range(voltages.shape[1]):
            if not math.isfinite(voltages[i, j]):
                usable = False
        if usable:
            curve_kernel(designs[i], voltages[i], steps, actuator_steps, grading, tolerance, max_iterations, out[i],
                         unknowns[i])
        else:
            out[i] = math.nan
            unknowns[i] = math.nan
            for j in range(voltages.shape[1]):
                out[i, j, E_STATUS] = status.BAD_INPUT


@jit
def profile_batch(designs, voltages, equilibria, unknowns, steps, actuator_steps, grading, lens_out, actuator_out):
    """Profiles (:func:`delens.profiles.profile_kernel`) at each converged point of a
    :func:`curve_batch` result; points that did not converge are left NaN.

    ``lens_out[i, j]``: ``steps`` rows of ``LENS_COLUMNS``; ``actuator_out[i, j]``:
    ``actuator_steps + 1`` rows of ``ACTUATOR_COLUMNS``. Returns codes ``[i, j]``.
    """
    codes = np.full(voltages.shape, status.BAD_INPUT, dtype=np.int64)
    for i in range(designs.shape[0]):
        for j in range(voltages.shape[1]):
            lens_out[i, j] = math.nan
            actuator_out[i, j] = math.nan
            if equilibria[i, j, E_STATUS] == status.CONVERGED:
                codes[i, j] = profile_kernel(unknowns[i, j], voltages[i, j], designs[i], steps, actuator_steps, grading,
                                             lens_out[i, j], actuator_out[i, j])
            else:
                codes[i, j] = int(equilibria[i, j, E_STATUS])
    return codes
