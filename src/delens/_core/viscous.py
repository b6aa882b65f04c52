"""Maxwell branches of finite linear viscoelasticity in a membrane, as numba kernels.

The viscous part of the material (docs/model.md, "Viscoelastic creep"): branches in parallel with
the equilibrium network, branch ``k`` with shear modulus ``g_k`` (over the scaling modulus mu)
and relaxation time ``tau_k``. Its internal variable is a symmetric tensor ``A_k`` (the identity
in a virgin material) that relaxes towards ``C^-1``; in an axisymmetric membrane ``A_k`` is
diagonal in the material's radial, hoop and normal directions, ``A_k = diag(a1, a2, a3)``, so a
branch carries three numbers per material point.

Branch energy over mu, with ``l3 = 1/(l1 l2)``::

    psi_k = (g_k / 2) (a1 l1^2 + a2 l2^2 + a3 l3^2 - 3 - log(a1 a2 a3))

Nominal membrane stresses at fixed internal state (plane stress, the normal pressure eliminated)::

    s1 += g_k (a1 l1 - a3 l3^2 / l1),    s2 += g_k (a2 l2 - a3 l3^2 / l2)

Evolution: ``da_i/dt = (l_i^-2 - a_i) / tau_k`` (linear in ``a``). The time update is the
exponential integrator with the forcing ``f_i = l_i^-2`` linear over the step (second order,
exact for a relaxation at fixed stretch, unconditionally stable, and ``a -> f`` as
``dt/tau -> inf``)::

    a(t + dt) = E a(t) + w_start f(t) + w_end f(t + dt),
    E = exp(-x),  w_end = 1 - (1 - E)/x,  w_start = (1 - E)/x - E,  x = dt / tau

The ``w_end f(t + dt)`` part carries no stress (``a = c l^-2`` gives ``s = 0`` identically), so
the stresses at ``t + dt`` are those of :func:`history_state` alone: the quasi-static solve at a
time step sees fixed internal variables, and the update completes after it
(:func:`complete_state`).

Arrays: ``branches`` is ``(n, 2)``, rows ``(g_k, tau_k)``; a point's state is ``(n, 3)``.
"""

from __future__ import annotations

import math

from delens._core.material import jit, jit_inline, material_actuator_stresses

#: Internal variables per branch and material point: ``(a1, a2, a3)``.
BRANCH_STATE = 3
#: Parameters per branch: ``(modulus over mu, relaxation time)``.
BRANCH_PARAMETERS = 2
#: Below this ``dt/tau`` the weights come from their Taylor series (no cancellation).
SERIES_BELOW = 1e-3


@jit_inline
def branch_stresses_at(l1, l2, states, p, branches):
    """Sum of the branches' nominal stresses over mu at the internal state ``states[p]`` (an
    index, not a view: a view of an array is a reference-counted array of its own, and the
    shots take this at every stage).

    Returns ``(s1, s2, ds1/dl1, ds1/dl2, ds2/dl2)``; ``ds2/dl1 = ds1/dl2`` (one energy).
    """
    c = 1.0 / (l1 * l1 * l2 * l2)  # l3^2
    inv_l1 = 1.0 / l1
    inv_l2 = 1.0 / l2
    s1 = 0.0
    s2 = 0.0
    s11 = 0.0
    s12 = 0.0
    s22 = 0.0
    for k in range(branches.shape[0]):
        g = branches[k, 0]
        a1 = states[p, k, 0]
        a2 = states[p, k, 1]
        b3 = states[p, k, 2] * c
        s1 += g * (a1 * l1 - b3 * inv_l1)
        s2 += g * (a2 * l2 - b3 * inv_l2)
        s11 += g * (a1 + 3.0 * b3 * inv_l1 * inv_l1)
        s12 += g * (2.0 * b3 * inv_l1 * inv_l2)
        s22 += g * (a2 + 3.0 * b3 * inv_l2 * inv_l2)
    return s1, s2, s11, s12, s22


@jit
def branch_stresses(l1, l2, state, branches):
    """:func:`branch_stresses_at` of one point's ``(branches, 3)`` state."""
    return branch_stresses_at(l1, l2, state.reshape((1, state.shape[0], state.shape[1])), 0, branches)


@jit_inline
def viscous_stresses_at(l1, l2, voltage, material, states, p, branches):
    """The membrane's total nominal stresses over mu at the internal state ``states[p]``: the
    equilibrium network (``material``, a :class:`delens._core.material.MaterialParameters`,
    through the elastic solver's dispatch) less the Maxwell terms at ``voltage`` (0 in the
    lens), plus the branches. Returns ``(s1, s2, ds1/dl1, ds1/dl2, ds2/dl2, q)``, ``q`` the
    model's locking margin; with every branch modulus 0 it is
    :func:`delens._core.material.material_actuator_stresses` to the bit."""
    s1, s2, s11, s12, s22, q = material_actuator_stresses(l1, l2, voltage, material)
    b1, b2, b11, b12, b22 = branch_stresses_at(l1, l2, states, p, branches)
    return s1 + b1, s2 + b2, s11 + b11, s12 + b12, s22 + b22, q


@jit
def viscous_stresses(l1, l2, voltage, material, state, branches):
    """:func:`viscous_stresses_at` of one point's ``(branches, 3)`` state."""
    return viscous_stresses_at(l1, l2, voltage, material, state.reshape((1, state.shape[0], state.shape[1])), 0, branches)


@jit_inline
def branch_gradient(l1, l2, branches, slopes, p):
    """``(ds1/dA . A_R, ds2/dA . A_R)`` at ``slopes[p]``: the change of the branches' stresses
    along R from that of their internal variables ``A_R`` at fixed stretches (a material that
    varies along R)."""
    c = 1.0 / (l1 * l1 * l2 * l2)
    g1 = 0.0
    g2 = 0.0
    for k in range(branches.shape[0]):
        g = branches[k, 0]
        g1 += g * (slopes[p, k, 0] * l1 - slopes[p, k, 2] * c / l1)
        g2 += g * (slopes[p, k, 1] * l2 - slopes[p, k, 2] * c / l2)
    return g1, g2


@jit
def branch_energy(l1, l2, state, branches):
    """Free energy of the branches over mu (zero at ``a = l^-2``, the relaxed state)."""
    c = 1.0 / (l1 * l1 * l2 * l2)
    energy = 0.0
    for k in range(branches.shape[0]):
        a1 = state[k, 0]
        a2 = state[k, 1]
        a3 = state[k, 2]
        energy += 0.5 * branches[k, 0] * (a1 * l1 * l1 + a2 * l2 * l2 + a3 * c - 3.0 - math.log(a1 * a2 * a3))
    return energy


@jit
def dissipation_rate(l1, l2, state, branches):
    """``-dpsi/dA : dA/dt`` over mu per unit time: ``sum g/(2 tau) (a_i c_i - 1)^2 / (a_i c_i)``.

    Non-negative for positive ``a_i`` (which the update keeps); zero only when relaxed.
    """
    c1 = l1 * l1
    c2 = l2 * l2
    c3 = 1.0 / (c1 * c2)
    rate = 0.0
    for k in range(branches.shape[0]):
        coefficient = 0.5 * branches[k, 0] / branches[k, 1]
        for i in range(3):
            ci = c1 if i == 0 else (c2 if i == 1 else c3)
            p = state[k, i] * ci
            rate += coefficient * (p - 1.0) ** 2 / p
    return rate


@jit
def relaxation_weights(dt, tau):
    """``(E, w_start, w_end)`` of the exponential update over ``dt`` for relaxation time ``tau``.

    ``dt = 0`` gives ``(1, 0, 0)`` (the instantaneous response); ``tau = inf`` too (a branch
    that never relaxes); ``dt/tau -> inf`` gives ``(0, 0, 1)`` (the relaxed state).
    """
    x = dt / tau
    if x == 0.0:
        return 1.0, 0.0, 0.0
    if x < SERIES_BELOW:
        w_end = x * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0 - x / 120.0)))
        w_start = x * (0.5 - x * (1.0 / 3.0 - x * (1.0 / 8.0 - x / 30.0)))
        return 1.0 - w_start - w_end, w_start, w_end
    decay = math.exp(-x)
    phi1 = -math.expm1(-x) / x  # (1 - E)/x
    return decay, phi1 - decay, 1.0 - phi1


@jit
def relaxed_state(l1, l2, branches, out):
    """The fully relaxed internal state at stretches ``(l1, l2)``: ``a = l^-2`` (no branch stress)."""
    for k in range(branches.shape[0]):
        out[k, 0] = 1.0 / (l1 * l1)
        out[k, 1] = 1.0 / (l2 * l2)
        out[k, 2] = l1 * l1 * l2 * l2


@jit
def history_state(state, l1, l2, dt, branches, out):
    """``E a(t) + w_start f(t)``: the part of ``a(t + dt)`` known before the step is solved.

    The stresses at ``t + dt`` are :func:`branch_stresses` at this state (the rest of the
    update carries no stress). ``out`` may be ``state``.
    """
    f1 = 1.0 / (l1 * l1)
    f2 = 1.0 / (l2 * l2)
    f3 = l1 * l1 * l2 * l2
    for k in range(branches.shape[0]):
        decay, w_start, w_end = relaxation_weights(dt, branches[k, 1])
        out[k, 0] = decay * state[k, 0] + w_start * f1
        out[k, 1] = decay * state[k, 1] + w_start * f2
        out[k, 2] = decay * state[k, 2] + w_start * f3


@jit
def complete_state(history, l1, l2, dt, branches, out):
    """``a(t + dt) = history + w_end f(t + dt)`` once the stretches at ``t + dt`` are solved.

    ``out`` may be ``history``.
    """
    f1 = 1.0 / (l1 * l1)
    f2 = 1.0 / (l2 * l2)
    f3 = l1 * l1 * l2 * l2
    for k in range(branches.shape[0]):
        w_end = relaxation_weights(dt, branches[k, 1])[2]
        out[k, 0] = history[k, 0] + w_end * f1
        out[k, 1] = history[k, 1] + w_end * f2
        out[k, 2] = history[k, 2] + w_end * f3
