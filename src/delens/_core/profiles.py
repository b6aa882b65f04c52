"""Profiles along R at a solved state: the lens shape and stretches, the actuator fields."""

from __future__ import annotations

import numpy as np

from delens._core import status
from delens._core.material import actuator_stresses, gent_stresses, jit
from delens._core.newton import D_INVERSE_JLIM, D_PRESTRETCH, D_SIZE, make_workspace
from delens._core.rk45 import MAX_STATE
from delens._core.shots import actuator_shot, lens_shot

#: Columns of the lens profile: material radius, stretches, slope, position, stresses.
LENS_COLUMNS = ("R", "l1", "l2", "theta", "r", "z", "s1", "s2")
#: Columns of the actuator profile; ``e`` is the true field ``phi l1 l2`` over sqrt(mu/eps).
ACTUATOR_COLUMNS = ("R", "l1", "l2", "r", "s1", "s2", "e")


@jit
def profile_kernel(x, voltage, design, steps, actuator_steps, grading, lens_out, actuator_out):
    """Fill the lens (``steps`` rows) and actuator (``actuator_steps + 1`` rows) profiles."""
    work = make_workspace(actuator_steps)
    k, vectors, nodes = work[0], work[1], work[3]
    inverse_jlim = design[D_INVERSE_JLIM]
    lens_nodes = np.zeros((steps, MAX_STATE + 1))
    code, _ = lens_shot(x[0], x[1], inverse_jlim, steps, grading, k, vectors[0], vectors[1], lens_nodes)
    if code != status.CONVERGED:
        return code
    z_edge = lens_nodes[steps - 1, 3]
    for j in range(steps):
        radius = lens_nodes[j, MAX_STATE]
        l1 = lens_nodes[j, 0]
        r = lens_nodes[j, 1]
        l2 = r / radius
        s1, s2, _a, _b, _c, _q = gent_stresses(l1, l2, inverse_jlim)
        lens_out[j, 0] = radius
        lens_out[j, 1] = l1
        lens_out[j, 2] = l2
        lens_out[j, 3] = lens_nodes[j, 2]
        lens_out[j, 4] = r
        lens_out[j, 5] = lens_nodes[j, 3] - z_edge  # z(A) = 0 (eq 7)
        lens_out[j, 6] = s1
        lens_out[j, 7] = s2
    code, _ = actuator_shot(
        x[2], design[D_PRESTRETCH], design[D_SIZE], voltage, inverse_jlim, actuator_steps, k, vectors[0], vectors[1], nodes
    )
    if code != status.CONVERGED:
        return code
    for j in range(actuator_steps + 1):
        row = actuator_steps - j  # store with R increasing
        radius = nodes[j, MAX_STATE]
        l1 = nodes[j, 0]
        l2 = nodes[j, 1]
        s1, s2, _a, _b, _c, _q = actuator_stresses(l1, l2, voltage, inverse_jlim)
        actuator_out[row, 0] = radius
        actuator_out[row, 1] = l1
        actuator_out[row, 2] = l2
        actuator_out[row, 3] = l2 * radius
        actuator_out[row, 4] = s1
        actuator_out[row, 5] = s2
        actuator_out[row, 6] = voltage * l1 * l2
    return status.CONVERGED
