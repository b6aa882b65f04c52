"""The equilibrium branch past the point where the voltage stops being a good parameter, and
the electromechanical instability (EMI) at its end.

Where the voltage ramp of :mod:`delens._core.failure` stalls (its Newton solves at fixed phi
fail however short the step), the branch is followed by pseudo-arclength continuation
(Keller's bordered system): unknowns ``z = (l0, P, l1(B), phi)`` in scaled coordinates
``u = z / s``, the three shooting residuals of :mod:`delens._core.newton` bordered by
``tau . (u - u_k) = ds`` with ``tau`` the unit secant of the last two points. Folds of the
branch do not stop it. Along it the margins of LT and EB are watched as in the ramp; the
branch ends in one of two ways (Sec. V of the paper, eq 19):

* a fold, ``dphi/ds = 0``: phi decreases along the branch after a maximum. The fold is the
  maximum of phi over the branch, located by successive parabolic interpolation of phi along
  the chord through the bracketing points (each trial a bordered solve with the chord
  coordinate fixed); at it the 3x3 shooting Jacobian at fixed phi is singular. Mode EMI, at
  its voltage, with R/A where ``ds1/dl1`` is least.
* a singular end: the actuator's ``ds1/dl1`` reaches 0 and eq 19 has no solution past it (the
  shots report ``electromechanical_instability``). For the neo-Hookean membrane the frame's
  stretch runs away: ``ds1/dl1 = 1 + 3 l1^-4 l2^-2 - phi^2 l2^2`` at the frame, where
  ``l2 = b/B``, tends to ``1 - (phi b/B)^2`` as ``l1 -> inf``; the branch tends to
  ``phi = B/b``. That limit is reported (mode EMI, at the frame) when the followed branch
  approaches it from below with the least ``ds1/dl1`` at the frame. Other singular ends are
  not located: they keep the status ``electromechanical_instability`` with the last voltage.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.arrays import copy_into
from delens._core.bordered import (
    bordered_newton,
    jacobian,
    linear_newton,
    make_solution,
    margin,
    margin_radius,
    margin_scale,
    shoot_actuator,
    shoot_lens,
    solve_small,
)
from delens._core.codes import BranchEnd, Condition, Status
from delens._core.continuation import voltage_scale
from delens._core.material import is_neo_hookean, jit, jit_separate, material_actuator_stresses
from delens._core.records import Crossings
from delens._core.rk45 import MAX_STATE

#: Accepted pseudo-arclength steps one branch may take.
MAX_BRANCH_STEPS = 400
#: Parabolic iterations of the fold location, and its stopping rule on the chord coordinate.
FOLD_ITERATIONS = 40
FOLD_TOLERANCE = 1e-6
#: The runaway of a neo-Hookean frame is claimed only once ds1/dl1 at the frame has fallen
#: below this fraction of its value in the prestretched state and still falls.
ASYMPTOTE_STIFFNESS = 0.1
#: Largest pseudo-arclength step (scaled coordinates).
MAX_ARC_STEP = 0.1


@jit
def least_stiffness(work, settings, voltage, material):
    """``(min ds1/dl1, its R/A)`` over the actuator nodes of the last recorded shot."""
    nodes = work.nodes
    best = math.inf
    where = math.nan
    for j in range(settings.actuator_steps + 1):
        s11 = material_actuator_stresses(nodes[j, 0], nodes[j, 1], voltage, material)[2]
        if s11 < best:
            best = s11
            where = nodes[j, MAX_STATE]
    return best, where


@jit
def frame_stiffness(frame_stretch, voltage, design):
    """``ds1/dl1`` at the frame, where ``l2 = b/B``."""
    return material_actuator_stresses(frame_stretch, design.prestretch, voltage, design.material)[2]


@jit
def _runaway(z_a, z_b, stiffness_falls, design, settings, work, solution):
    """True if the branch at ``z_b`` shows the neo-Hookean frame's runaway (module docstring):
    phi rising below B/b, ds1/dl1 least at the frame, fallen below ASYMPTOTE_STIFFNESS of its
    value in the prestretched state and falling over the last step."""
    if not (is_neo_hookean(design.material) and z_a[3] < z_b[3] < 1.0 / design.prestretch and stiffness_falls >= 1):
        return False
    prestretched = frame_stiffness(design.prestretch, 0.0, design)
    if not (frame_stiffness(z_b[2], z_b[3], design) < ASYMPTOTE_STIFFNESS * prestretched):
        return False
    work.counters[0].actuator_shots += 1
    if shoot_actuator(z_b[2], z_b[3], design, settings, work, solution.actuator, solution.scan, True) != Status.CONVERGED:
        return False
    _stiffness, where = least_stiffness(work, settings, z_b[3], design.material)
    return where == design.size


@jit
def _set_end(end, kind, voltage, radius, z):
    end[0].kind = kind
    end[0].voltage = voltage
    end[0].radius = radius
    end[0].apex_stretch = z[0]
    end[0].pressure = z[1]
    end[0].frame_stretch = z[2]


@jit
def clear_branch_end(end):
    """No branch end: kind NONE, NaN numbers."""
    end[0].kind = BranchEnd.NONE
    end[0].voltage = math.nan
    end[0].radius = math.nan
    end[0].apex_stretch = math.nan
    end[0].pressure = math.nan
    end[0].frame_stretch = math.nan


@jit
def _unit(v):
    norm = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3])
    if not (norm > 0.0 and math.isfinite(norm)):
        return 0.0
    for i in range(4):
        v[i] /= norm
    return norm


@jit
def _chord_solve(z, z_a, z_b, p, scale, tension_reading, design, settings, work, solution):
    """The branch point whose coordinate along the chord ``z_a -> z_b`` (scaled) is ``p``
    (0 at ``z_a``, 1 at ``z_b``), predicted by linear interpolation; into ``z``."""
    w = np.empty(4)
    c = 0.0
    length2 = 0.0
    for i in range(4):
        d = (z_b[i] - z_a[i]) / scale[i]
        w[i] = d / scale[i]
        length2 += d * d
        c += w[i] * z_a[i]
    for i in range(4):
        w[i] /= length2
    c = c / length2 + p
    for i in range(4):
        z[i] = z_a[i] + p * (z_b[i] - z_a[i])
    return linear_newton(z, w, c, tension_reading, design, settings, work, solution)


@jit_separate
def locate_fold(z_a, z_m, z_b, scale, tension_reading, design, settings, work, solution, z_fold):
    """The maximum of phi on the branch through ``z_a``, ``z_m``, ``z_b`` (phi largest at
    ``z_m``), by successive parabolic interpolation in the chord coordinate ``p`` of
    ``z_a -> z_b``. Returns a status code; ``z_fold`` receives the fold (``solution`` the
    bordered solves' outputs of the last trial)."""
    z = np.empty(4)
    # Chord coordinates of the three points.
    length2 = 0.0
    pm = 0.0
    for i in range(4):
        d = (z_b[i] - z_a[i]) / scale[i]
        length2 += d * d
        pm += d * (z_m[i] - z_a[i]) / scale[i]
    pm /= length2
    p = np.array([0.0, pm, 1.0])
    f = np.array([z_a[3], z_m[3], z_b[3]])
    copy_into(z_fold, z_m)
    for _ in range(FOLD_ITERATIONS):
        # Vertex of the parabola through the three points.
        d01 = (f[1] - f[0]) / (p[1] - p[0])
        d12 = (f[2] - f[1]) / (p[2] - p[1])
        curvature = (d12 - d01) / (p[2] - p[0])
        if not (curvature < 0.0):
            return Status.NO_CONVERGENCE
        vertex = 0.5 * (p[0] + p[1]) - d01 / (2.0 * curvature)
        if not (p[0] < vertex < p[2]):
            return Status.NO_CONVERGENCE
        if abs(vertex - p[1]) <= FOLD_TOLERANCE:
            return Status.CONVERGED
        code = _chord_solve(z, z_a, z_b, vertex, scale, tension_reading, design, settings, work, solution)
        if code != Status.CONVERGED:
            return code
        if abs(z[3] - f[1]) <= 1e-14 * f[1]:
            if z[3] > f[1]:
                copy_into(z_fold, z)
            return Status.CONVERGED
        # Keep the best point in the middle and its neighbours around it.
        if z[3] >= f[1]:
            if vertex < p[1]:
                p[2], f[2] = p[1], f[1]
            else:
                p[0], f[0] = p[1], f[1]
            p[1], f[1] = vertex, z[3]
            copy_into(z_fold, z)
        elif vertex < p[1]:
            p[0], f[0] = vertex, z[3]
        else:
            p[2], f[2] = vertex, z[3]
    return Status.NO_CONVERGENCE


#: Secant iterations of :func:`solve_fold`, its stopping rule on the coordinate along the
#: branch (scaled), and its first probe's length (scaled).
FOLD_SOLVE_ITERATIONS = 16
FOLD_SOLVE_TOLERANCE = 1e-9
FOLD_PROBE = 1e-3


@jit
def branch_tangent(z, w, tension_reading, design, settings, work, solution, t):
    """The branch's tangent ``dz/dp`` at its point ``z`` solved with the linear row
    ``w . z = c + p`` (``solution`` holding the shots there): a Jacobian at ``z`` (forward
    differences), ``[F_z; w] t = e_4``. Returns a status code."""
    code = jacobian(z, Condition.LINEAR, tension_reading, True, design, settings, work, solution)
    if code != Status.CONVERGED:
        return code
    J = solution.jacobian
    for j in range(4):
        J[3, j] = w[j]
    rhs = np.zeros(4)
    rhs[3] = 1.0
    if not solve_small(4, J, rhs, t):
        return Status.NO_CONVERGENCE
    return Status.CONVERGED


@jit
def _point_on_line(z, w, c, tension_reading, design, settings, work, solution, t):
    code = linear_newton(z, w, c, tension_reading, design, settings, work, solution)
    if code != Status.CONVERGED:
        return code
    return branch_tangent(z, w, tension_reading, design, settings, work, solution, t)


@jit
def solve_fold(z, direction, scale, tension_reading, design, settings, work, solution):
    """The fold of the branch near ``z``: the maximum of phi along it, where ``dphi/dp = 0``
    (``p`` the coordinate ``direction . (z / scale)``, ``direction`` roughly the branch's
    tangent there in scaled coordinates), by the secant method on ``dphi/dp`` from the branch's
    tangents (:func:`branch_tangent`), each point a bordered solve of the linear row with the
    tangent as predictor. Unlike a search on phi's values (flat at the maximum: its location
    resolved to about the square root of the solves' tolerance) the tangent's zero is
    resolved to the Jacobian's accuracy. Into ``z`` (and ``solution``: the shots there).
    Returns a status code: ``CONVERGED`` at a maximum of phi (dphi/dp falling through 0),
    ``NO_CONVERGENCE`` otherwise."""
    w = np.empty(4)
    t1 = np.empty(4)
    t2 = np.empty(4)
    z1 = np.empty(4)
    c0 = 0.0
    for i in range(4):
        w[i] = direction[i] / scale[i]
        c0 += w[i] * z[i]
    copy_into(z1, z)
    code = _point_on_line(z1, w, c0, tension_reading, design, settings, work, solution, t1)
    if code != Status.CONVERGED:
        return code
    p1 = 0.0
    g1 = t1[3]
    p2 = FOLD_PROBE if g1 > 0.0 else -FOLD_PROBE
    for i in range(4):
        z[i] = z1[i] + p2 * t1[i]
    code = _point_on_line(z, w, c0 + p2, tension_reading, design, settings, work, solution, t2)
    if code != Status.CONVERGED:
        return code
    g2 = t2[3]
    for _ in range(FOLD_SOLVE_ITERATIONS):
        slope = (g2 - g1) / (p2 - p1)
        if not (slope < 0.0):
            return Status.NO_CONVERGENCE  # not a maximum of phi (or dphi/dp not resolved)
        p3 = p2 - g2 / slope
        if abs(p3 - p2) <= FOLD_SOLVE_TOLERANCE:
            return Status.CONVERGED  # z (and solution) at p2, within the tolerance of the zero
        copy_into(z1, z)
        copy_into(t1, t2)
        p1 = p2
        g1 = g2
        for i in range(4):
            z[i] = z1[i] + (p3 - p1) * t1[i]
        code = _point_on_line(z, w, c0 + p3, tension_reading, design, settings, work, solution, t2)
        if code != Status.CONVERGED:
            return code
        p2 = p3
        g2 = t2[3]
    return Status.NO_CONVERGENCE


@jit
def _scaled_margins(tension_reading, design, scan, margins):
    margins[0] = margin(0, tension_reading, design, scan) / margin_scale(Condition.LOSS_OF_TENSION, design)
    margins[1] = margin(1, tension_reading, design, scan) / design.breakdown_field


@jit
def _root(condition, z_a, m_a, z_b, m_b, tension_reading, design, settings, work, solution, z):
    """The crossing of ``condition`` between two branch points (margins ``m_a > 0 >= m_b``):
    the bordered solve of :mod:`delens._core.direct` from the linear interpolation, into ``z``
    (and ``solution``). Accepted only with phi inside the bracket."""
    weight = m_a / (m_a - m_b)
    for i in range(4):
        z[i] = z_a[i] + weight * (z_b[i] - z_a[i])
    code = bordered_newton(z, condition, tension_reading, design, settings, work, solution)
    if code != Status.CONVERGED:
        return code
    if not (min(z_a[3], z_b[3]) <= z[3] <= max(z_a[3], z_b[3])):
        return Status.NO_CONVERGENCE
    return Status.CONVERGED


@jit
def make_crossings():
    """No crossing found yet (:class:`delens._core.records.Crossings`)."""
    return Crossings(np.zeros(2, dtype=np.bool_), np.full(2, math.inf), np.full(2, math.nan), np.zeros((2, 3)))


@jit
def _record_crossings(z_a, margins_a, z_b, margins_b, tension_reading, design, settings, work, solution, crossings, z):
    """Solve each condition not found yet whose margin crosses between the branch points
    ``z_a`` and ``z_b`` (:func:`_root`, the solution into the scratch ``z``) and record it in
    ``crossings``. Returns a status code."""
    for condition in range(2):
        if not crossings.found[condition] and margins_b[condition] <= 0.0:
            code = _root(
                condition,
                z_a,
                margins_a[condition],
                z_b,
                margins_b[condition],
                tension_reading,
                design,
                settings,
                work,
                solution,
                z,
            )
            if code != Status.CONVERGED:
                return code
            crossings.found[condition] = True
            crossings.voltage[condition] = z[3]
            crossings.radius[condition] = margin_radius(condition, tension_reading, design, solution.scan)
            copy_into(crossings.state[condition], z[:3])
    return Status.CONVERGED


@jit_separate
def follow_branch(z_previous, z_current, tension_reading, both_modes, design, settings, work, crossings, end):
    """Follow the branch on from its last two points (pseudo-arclength, module docstring).

    LT/EB crossings met on the way fill ``crossings`` like the ramp's (the first one ends the
    branch unless ``both_modes``). ``end`` (a one-record array of
    :data:`delens._core.records.BRANCH_END_DTYPE`) receives the branch end: its kind
    (:attr:`BranchEnd.FOLD`, :attr:`BranchEnd.ASYMPTOTE` or :attr:`BranchEnd.NONE`), voltage,
    R/A, and the state ``(l0, P, l1(B))`` there. Returns ``(status, accepted steps, last voltage)``: CONVERGED
    when a crossing or the EMI was located, else the reason the branch stopped.
    """
    clear_branch_end(end)
    scale = np.empty(4)
    for i in range(3):
        scale[i] = abs(z_current[i])
    scale[3] = voltage_scale(design)
    counters = work.counters
    solution = make_solution()
    lens_out = solution.lens
    act_out = solution.actuator
    scan = solution.scan
    found = crossings.found
    z = np.empty(4)
    z_root = np.empty(4)
    w = np.empty(4)
    tau = np.empty(4)
    for i in range(4):
        tau[i] = (z_current[i] - z_previous[i]) / scale[i]
    ds = min(_unit(tau), MAX_ARC_STEP)
    if not (ds > 0.0):
        return Status.NO_CONVERGENCE, 0, z_current[3]
    z_a = z_previous.copy()
    z_b = z_current.copy()
    margins_b = np.empty(2)
    margins = np.empty(2)
    # The margins at the start point (its scanned shots).
    counters[0].actuator_shots += 1
    code = shoot_actuator(z_b[2], z_b[3], design, settings, work, act_out, scan, True)
    if code != Status.CONVERGED:
        return code, 0, z_b[3]
    _scaled_margins(tension_reading, design, scan, margins_b)
    stiffness_b = frame_stiffness(z_b[2], z_b[3], design)
    stiffness_falls = 0
    steps = 0
    last_code = Status.NO_CONVERGENCE
    minimum_ds = 1e-7 * ds
    while steps < MAX_BRANCH_STEPS:
        c = 0.0
        for i in range(4):
            w[i] = tau[i] / scale[i]
            c += w[i] * z_b[i]
            z[i] = z_b[i] + ds * tau[i] * scale[i]
        c += ds
        iterations = counters[0].newton_iterations
        code = linear_newton(z, w, c, tension_reading, design, settings, work, solution)
        if code == Status.WORK_LIMIT:
            return code, steps, z_b[3]
        if code != Status.CONVERGED:
            last_code = code
            ds *= 0.5
            if ds < minimum_ds:
                break
            continue
        steps += 1
        _scaled_margins(tension_reading, design, scan, margins)
        if z[3] < z_b[3] and _runaway(z_a, z_b, stiffness_falls, design, settings, work, solution):
            # An unresolved runaway shows as a spurious fold on the mesh: the limit is B/b.
            _set_end(end, BranchEnd.ASYMPTOTE, 1.0 / design.prestretch, design.size, z_b)
            return Status.CONVERGED, steps, z_b[3]
        if z[3] < z_b[3]:
            # phi fell: a fold between z_a and z, with the largest phi so far at z_b.
            code = locate_fold(z_a, z_b, z, scale, tension_reading, design, settings, work, solution, z_root)
            if code != Status.CONVERGED:
                return code, steps, z_b[3]
            counters[0].lens_shots += 1
            code = shoot_lens(z_root[0], z_root[1], design, settings, work, lens_out)
            if code == Status.CONVERGED:
                counters[0].actuator_shots += 1
                code = shoot_actuator(z_root[2], z_root[3], design, settings, work, act_out, scan, True)
            if code != Status.CONVERGED:
                return code, steps, z_b[3]
            _scaled_margins(tension_reading, design, scan, margins)
            # A crossing between z_b and the fold comes before the fold.
            code = _record_crossings(
                z_b, margins_b, z_root, margins, tension_reading, design, settings, work, solution, crossings, z
            )
            if code != Status.CONVERGED:
                return code, steps, z_b[3]
            counters[0].actuator_shots += 1
            shoot_actuator(z_root[2], z_root[3], design, settings, work, act_out, scan, True)
            _stiffness, where = least_stiffness(work, settings, z_root[3], design.material)
            _set_end(end, BranchEnd.FOLD, z_root[3], where, z_root)
            return Status.CONVERGED, steps, z_root[3]
        code = _record_crossings(z_b, margins_b, z, margins, tension_reading, design, settings, work, solution, crossings, z_root)
        if code != Status.CONVERGED:
            return code, steps, z_b[3]
        if (found[0] or found[1]) and not both_modes:
            return Status.CONVERGED, steps, z[3]
        stiffness = frame_stiffness(z[2], z[3], design)
        stiffness_falls = stiffness_falls + 1 if stiffness < stiffness_b else 0
        stiffness_b = stiffness
        for i in range(4):
            tau[i] = (z[i] - z_b[i]) / scale[i]
        _unit(tau)
        copy_into(z_a, z_b)
        copy_into(z_b, z)
        copy_into(margins_b, margins)
        if counters[0].newton_iterations - iterations <= 4:
            ds = min(1.5 * ds, MAX_ARC_STEP)
    if steps >= MAX_BRANCH_STEPS:
        return Status.WORK_LIMIT, steps, z_b[3]
    # A singular end. The neo-Hookean frame's runaway tends to phi = B/b (module docstring).
    if _runaway(z_a, z_b, stiffness_falls, design, settings, work, solution):
        _set_end(end, BranchEnd.ASYMPTOTE, 1.0 / design.prestretch, design.size, z_b)
        return Status.CONVERGED, steps, z_b[3]
    return last_code, steps, z_b[3]
