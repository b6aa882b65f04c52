"""A hand-written fixed-step Dormand-Prince 5(4) integrator (numba).

One stepping routine serves both systems; the system is chosen by an integer code
(:class:`delens._core.codes.System`) so that no jitted function is passed as an argument (that would defeat numba's on-disk cache). The
embedded 4th-order solution gives a local error estimate per step; :func:`integrate` returns
their sum, a per-solve error estimate, instead of throwing it away.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.actuator import actuator_rhs
from delens._core.codes import Status, System
from delens._core.lens import lens_rhs
from delens._core.material import jit, jit_inline
from delens._core.tableau import DORMAND_PRINCE_5_4

MAX_STATE = 5
STAGES = DORMAND_PRINCE_5_4.stages
NODES_C, TABLEAU_A, WEIGHTS_B, WEIGHTS_ERROR = DORMAND_PRINCE_5_4.arrays()


@jit
def state_size(system):
    return 5 if system == System.LENS else 2


@jit
def rhs(system, radius, y, parameter, material, dy):
    """Dispatch to the system's right-hand side; ``parameter`` is P (lens) or phi (actuator)."""
    if system == System.LENS:
        return lens_rhs(radius, y, parameter, material, dy)
    return actuator_rhs(radius, y, parameter, material, dy)


@jit_inline
def stage_state(stage, h, y, k, n, y_stage):
    """The input of stage ``stage`` of a step of size ``h`` from ``y``: ``y + h sum_j a_ij k_j``
    (first ``n`` entries) into ``y_stage``. Shared by every stage loop (:func:`rk_step`, the
    creep's :func:`delens._core.viscous_shots.viscous_step`)."""
    for i in range(n):
        acc = 0.0
        for j in range(stage):
            acc += TABLEAU_A[stage, j] * k[j, i]
        y_stage[i] = y[i] + h * acc


@jit_inline
def step_result(h, n, k, y_stage, y_out):
    """The end of a step whose stages ``k`` are done: the 5th-order solution (the last stage's
    input, first same as last) into ``y_out`` and ``(status, local error estimate)``, the
    max-norm of ``y5 - y4`` scaled by ``1 + |y|``."""
    error = 0.0
    for i in range(n):
        y_out[i] = y_stage[i]
        e = 0.0
        for j in range(STAGES):
            e += WEIGHTS_ERROR[j] * k[j, i]
        e = abs(h * e) / (1.0 + abs(y_out[i]))
        if e > error:
            error = e
        if not math.isfinite(y_out[i]):
            return Status.NON_FINITE, math.inf
    return Status.CONVERGED, error


@jit
def rk_step(system, radius, h, y, parameter, material, k, y_stage, y_out):
    """One Dormand-Prince step of size ``h`` from ``(radius, y)``; ``k[0]`` must hold f(R, y).

    Writes the 5th-order solution to ``y_out`` and leaves ``f(R + h, y_out)`` in ``k[6]``
    (first same as last). Returns ``(status, local error estimate)``, the estimate being the
    max-norm of ``y5 - y4`` scaled by ``1 + |y|``.
    """
    n = state_size(system)
    for stage in range(1, STAGES):
        stage_state(stage, h, y, k, n, y_stage)
        code = rhs(system, radius + NODES_C[stage] * h, y_stage, parameter, material, k[stage])
        if code != Status.CONVERGED:
            return code, math.inf
    # The last stage of Dormand-Prince is evaluated at the 5th-order solution itself.
    return step_result(h, n, k, y_stage, y_out)


@jit
def integrate(system, radius, h, steps, y, parameter, material, k, y_stage, nodes, first_node):
    """Take ``steps`` fixed steps of size ``h`` from ``radius``, updating ``y`` in place.

    If ``nodes`` has rows, the state after step ``j`` is written to ``nodes[first_node + j + 1]``
    with the radius in the last column (``nodes[first_node]`` gets the start). Returns
    ``(status, summed local error estimate)``.
    """
    n = state_size(system)
    record = nodes.shape[0] > 0
    code = rhs(system, radius, y, parameter, material, k[0])
    if code != Status.CONVERGED:
        return code, math.inf
    if record:
        for i in range(n):
            nodes[first_node, i] = y[i]
        nodes[first_node, MAX_STATE] = radius
    total_error = 0.0
    start = radius
    here = radius
    for step in range(steps):
        code, error = rk_step(system, here, h, y, parameter, material, k, y_stage, y)
        if code != Status.CONVERGED:
            return code, math.inf
        total_error += error
        here = start + (step + 1) * h
        for i in range(n):
            k[0, i] = k[STAGES - 1, i]
        if record:
            row = first_node + step + 1
            for i in range(n):
                nodes[row, i] = y[i]
            nodes[row, MAX_STATE] = here
    return Status.CONVERGED, total_error


def work_arrays():
    """Fresh stage and scratch arrays for :func:`integrate` (allocate once, reuse)."""
    return np.zeros((STAGES, MAX_STATE)), np.zeros(MAX_STATE)


NO_NODES = np.zeros((0, MAX_STATE + 1))
