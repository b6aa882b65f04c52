"""The core kernels of :mod:`delens._core.continuation` over many designs.

Each design is solved independently from its own rest-state guess (no warm start from a
neighbour, see :mod:`delens.sweep`), so a batch gives bit-identical results however it is
split into chunks or spread over workers.

The serial batches are Python loops over the core's cached kernels, not jitted wrappers:
numba's ``cache=True`` keys a cached function on its own source file only, so a cached
wrapper here would keep (and link into the process) stale copies of the core kernels after
the core changes, which can crash the process. The loop costs a few microseconds per design
against milliseconds of kernel, and the kernels release the GIL (``nogil``), so Python
threads running these loops run in parallel.

:func:`failure_batch_parallel` is the same loop under numba's ``prange`` (numba's threads in
one process). For the reason above it is compiled once per process (``cache=False``), on
first use, from the cached core kernels.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from delens._core import status
from delens._core.continuation import (
    E_STATUS,
    EQUILIBRIUM_FIELDS,
    F_MODE,
    F_STATUS,
    FAILURE_FIELDS,
    MODE_NONE,
    curve_kernel,
)
from delens._core.direct import failure_search
from delens._core.profiles import profile_kernel

__all__ = ["EQUILIBRIUM_FIELDS", "FAILURE_FIELDS", "curve_batch", "failure_batch", "failure_batch_parallel", "profile_batch"]


def _bad_input(out: np.ndarray) -> None:
    out[:] = math.nan
    out[F_STATUS] = status.BAD_INPUT
    out[F_MODE] = MODE_NONE


def failure_batch(designs, valid, tension_reading, both_modes, steps, actuator_steps, grading, tolerance, max_iterations, out):
    """:func:`delens._core.direct.failure_search` on each row of ``designs`` into ``out[i]``
    (rows with ``valid[i]`` false get the ``bad_input`` status)."""
    for i in range(designs.shape[0]):
        if valid[i]:
            failure_search(
                designs[i], tension_reading, both_modes, steps, actuator_steps, grading, tolerance, max_iterations, out[i]
            )
        else:
            _bad_input(out[i])


@numba.njit(cache=False, nogil=True, parallel=True)
def failure_batch_parallel(
    designs, valid, tension_reading, both_modes, steps, actuator_steps, grading, tolerance, max_iterations, out
):
    """:func:`failure_batch` with the loop under ``prange`` (numba threads in one process)."""
    for i in numba.prange(designs.shape[0]):
        if valid[i]:
            failure_search(
                designs[i], tension_reading, both_modes, steps, actuator_steps, grading, tolerance, max_iterations, out[i]
            )
        else:
            out[i, :] = math.nan
            out[i, F_STATUS] = status.BAD_INPUT
            out[i, F_MODE] = MODE_NONE


def curve_batch(designs, valid, voltages, steps, actuator_steps, grading, tolerance, max_iterations, out, unknowns):
    """One continuation (:func:`delens._core.continuation.curve_kernel`) per design along its row of
    non-decreasing ``voltages``: ``out[i, j]`` in the ``E_*`` layout, ``unknowns[i, j]`` the
    solution x. A row with a NaN voltage (no failure voltage to scale by) or an invalid
    design is left NaN with ``E_STATUS`` = ``bad_input`` (the driver names the real reason)."""
    for i in range(designs.shape[0]):
        if valid[i] and np.all(np.isfinite(voltages[i])):
            curve_kernel(designs[i], voltages[i], steps, actuator_steps, grading, tolerance, max_iterations, out[i], unknowns[i])
        else:
            out[i] = math.nan
            unknowns[i] = math.nan
            out[i, :, E_STATUS] = status.BAD_INPUT


def profile_batch(designs, voltages, equilibria, unknowns, steps, actuator_steps, grading, lens_out, actuator_out):
    """Profiles (:func:`delens._core.profiles.profile_kernel`) at each solved point of a
    :func:`curve_batch` result; other points are left NaN.

    ``lens_out[i, j]``: ``steps`` rows of ``LENS_COLUMNS``; ``actuator_out[i, j]``:
    ``actuator_steps + 1`` rows of ``ACTUATOR_COLUMNS``. Returns the status codes ``[i, j]``.
    """
    codes = np.full(voltages.shape, status.BAD_INPUT, dtype=np.int64)
    lens_out[:] = math.nan
    actuator_out[:] = math.nan
    for i in range(designs.shape[0]):
        for j in range(voltages.shape[1]):
            code = int(equilibria[i, j, E_STATUS])
            if code == status.CONVERGED:
                code = profile_kernel(
                    unknowns[i, j], voltages[i, j], designs[i], steps, actuator_steps, grading, lens_out[i, j], actuator_out[i, j]
                )
            codes[i, j] = code
    return codes
