"""A homogeneous membrane point of the viscoelastic material under a voltage program (numba).

The test bed of the time integration (docs/model.md, "Viscoelastic creep"): one material point
of the actuator (both faces under electrodes, the ideal dielectric's Maxwell terms of eq 11),
prestretched long ago and relaxed, held by the dead radial load that balances the relaxed
prestretch, then driven by a voltage program. Two kinematics:

- equibiaxial (``hoop_stretch <= 0``): ``l1 = l2 = l``, the dead load on both axes;
- hoop fixed (``hoop_stretch > 0``): ``l2`` stays at ``hoop_stretch`` (the frame's constraint,
  eq 12) and the dead load acts on ``l1``; the hoop stress ``s2`` can then pass zero (loss of
  tension), which does not stop the history.

At each time the quasi-static balance ``s1(l1, l2; A) - phi^2 l1 l2^2 = load`` is solved by
Newton for ``l1`` with the internal variables at :func:`delens._core.viscous.history_state`,
then the update is completed. The equilibrium network is any model of the material record
(:func:`delens._core.material.membrane_stresses`, the elastic solver's one dispatch point).
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.codes import Status
from delens._core.material import jit, locking_status, membrane_stresses
from delens._core.viscous import complete_state, history_state, relaxed_state, viscous_stresses


@jit
def solve_point(l1_guess, hoop_stretch, voltage, load, material, state, branches, tolerance, max_iterations):
    """Newton on the radial balance; returns ``(status, l1)``.

    ``ELECTROMECHANICAL_INSTABILITY`` where the balance's slope is not positive (the stable
    branch has folded: the point snaps through), the model's locking status (``GENT_LIMIT``,
    ``LOCKING_STRETCH``) where the state is locked, ``NO_CONVERGENCE`` after ``max_iterations``.
    """
    equibiaxial = hoop_stretch <= 0.0
    l1 = l1_guess
    for _ in range(max_iterations):
        l2 = l1 if equibiaxial else hoop_stretch
        s1, s2, s11, s12, s22, q = viscous_stresses(l1, l2, voltage, material, state, branches)
        if not (q > 0.0):
            return (locking_status(material) if q > -math.inf else Status.NON_FINITE), l1
        residual = s1 - load
        slope = s11 + s12 if equibiaxial else s11
        if not (slope > 0.0):
            return Status.ELECTROMECHANICAL_INSTABILITY, l1
        step = -residual / slope
        if abs(step) <= tolerance * l1 and abs(residual) <= tolerance * (1.0 + abs(load)):
            return Status.CONVERGED, l1
        limit = 0.25 * l1
        if step > limit:
            step = limit
        elif step < -limit:
            step = -limit
        trial = l1 + step
        for _ in range(60):  # stay inside the locking limit
            l2t = trial if equibiaxial else hoop_stretch
            if trial > 0.0 and membrane_stresses(trial, l2t, material)[5] > 0.0:
                break
            step *= 0.5
            trial = l1 + step
        l1 = trial
    return Status.NO_CONVERGENCE, l1


@jit
def point_creep(
    times,
    voltages,
    rest_stretch,
    hoop_stretch,
    material,
    branches,
    tolerance,
    max_iterations,
    stretch_out,
    state_out,
    status_out,
):
    """The point's history over a voltage program given at ``times`` (non-decreasing).

    Before ``times[0]`` the point rests relaxed at ``rest_stretch`` without voltage; a repeated
    time is a jump of the voltage over a vanishing step (the instantaneous response). Writes
    ``l1`` per time to ``stretch_out``, the internal state after each time to ``state_out``
    (``(times, branches, 3)``) and a status per time; after a failure the rest is NaN with the
    failure's status. Returns the index of the first failed time (``len(times)`` if none).
    """
    n_branches = branches.shape[0]
    state = np.empty((n_branches, 3))
    history = np.empty((n_branches, 3))
    l1 = rest_stretch
    l2 = rest_stretch if hoop_stretch <= 0.0 else hoop_stretch
    relaxed_state(l1, l2, branches, state)
    load = membrane_stresses(l1, l2, material)[0]
    previous_time = times[0]
    for n in range(times.shape[0]):
        dt = times[n] - previous_time
        previous_time = times[n]
        history_state(state, l1, l2, dt, branches, history)
        code, l1_new = solve_point(l1, hoop_stretch, voltages[n], load, material, history, branches, tolerance, max_iterations)
        if code != Status.CONVERGED:
            for m in range(n, times.shape[0]):
                status_out[m] = code
                stretch_out[m] = np.nan
                state_out[m, :, :] = np.nan
            return n
        l1 = l1_new
        l2 = l1 if hoop_stretch <= 0.0 else hoop_stretch
        complete_state(history, l1, l2, dt, branches, state)
        stretch_out[n] = l1
        state_out[n, :, :] = state
        status_out[n] = Status.CONVERGED
    return times.shape[0]
