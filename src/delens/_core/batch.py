"""The core kernels over many designs (record arrays in, record arrays out).

Each design is solved independently from its own rest-state guess (no warm start from a
neighbour, see :mod:`delens.sweep`), so a batch gives bit-identical results however it is
split into chunks or spread over workers.

``designs`` is a record array of :data:`delens._core.records.DESIGN_DTYPE`; rows with
``valid[i]`` false get the ``bad_input`` status. The batches are cached like every kernel
(the cache directory is keyed to the core's source, :mod:`delens._core`), release the GIL,
and :func:`failure_batch_parallel` runs its loop under numba's ``prange`` (numba's threads in
one process).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from delens._core import status
from delens._core.continuation import clear_equilibrium, curve_kernel
from delens._core.direct import failure_search
from delens._core.failure import clear_failure
from delens._core.material import jit
from delens._core.profiles import profile_kernel
from delens._core.records import DesignParameters

__all__ = ["curve_batch", "design_parameters", "failure_batch", "failure_batch_parallel", "profile_batch"]


@jit
def design_parameters(record):
    """One record of a DESIGN_DTYPE array as the kernels' :class:`DesignParameters`."""
    return DesignParameters(record.prestretch, record.cap_volume, record.size, record.inverse_jlim, record.breakdown_field)


@jit
def failure_batch(designs, valid, tension_reading, both_modes, settings, out):
    """:func:`delens._core.direct.failure_search` on each design into the record ``out[i]``."""
    for i in range(designs.shape[0]):
        if valid[i]:
            failure_search(design_parameters(designs[i]), tension_reading, both_modes, settings, out[i])
        else:
            clear_failure(out[i])


@numba.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def failure_batch_parallel(designs, valid, tension_reading, both_modes, settings, out):
    """:func:`failure_batch` with the loop under ``prange`` (numba threads in one process)."""
    for i in numba.prange(designs.shape[0]):
        if valid[i]:
            failure_search(design_parameters(designs[i]), tension_reading, both_modes, settings, out[i])
        else:
            clear_failure(out[i])


@jit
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
                out[i, j].status = status.BAD_INPUT
                unknowns[i, j, :] = math.nan


def profile_batch(designs, voltages, equilibria, unknowns, settings, lens_out, actuator_out):
    """Profiles (:func:`delens._core.profiles.profile_kernel`) at each solved point of a
    :func:`curve_batch` result; other points are left NaN.

    ``lens_out[i, j]``: ``steps`` LENS_ROW_DTYPE records; ``actuator_out[i, j]``:
    ``actuator_steps + 1`` ACTUATOR_ROW_DTYPE records. Returns the status codes ``[i, j]``.
    """
    codes = np.full(voltages.shape, status.BAD_INPUT, dtype=np.int64)
    for profile in (lens_out, actuator_out):
        for name in profile.dtype.names:
            profile[name] = math.nan
    for i in range(designs.shape[0]):
        for j in range(voltages.shape[1]):
            code = int(equilibria[i, j]["status"])
            if code == status.CONVERGED:
                code = profile_kernel(
                    unknowns[i, j], voltages[i, j], design_parameters(designs[i]), settings, lens_out[i, j], actuator_out[i, j]
                )
            codes[i, j] = code
    return codes
