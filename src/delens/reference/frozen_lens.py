"""An independent scipy solution of the instantaneous response: the lens and the actuator with
every internal variable frozen at the relaxed rest state (no creep kernel shared).

A voltage step over a vanishing time meets the material as it was at rest: the equilibrium
network (Gent, the shared :func:`delens._core.material.gent_stresses`) plus, per Maxwell
branch ``k`` (modulus ``g_k`` over mu), a network relaxed at the rest stretches ``(L1, L2)`` of
that material point (docs/model.md, "Viscoelastic creep"): with ``a = (L1^-2, L2^-2,
(L1 L2)^2)`` the branch's Cauchy stress is ``g_k diag(a_i l_i^2)`` less a pressure, so, plane
stress eliminating it, its nominal stresses are

    s1 = g_k (a1 l1 - a3 / (l1^3 l2^2)),    s2 = g_k (a2 l2 - a3 / (l1^2 l2^3)).

The material varies along R through the rest state, so the force balances (eqs 18, 19) get the
term ``-(ds1/dR at fixed stretches) / (ds1/dl1)``. Here the rest state is solved by the scipy
baseline (:mod:`delens.reference.scipy_baseline`) and integrated again beside the loaded state
(one ``solve_ivp`` DOP853 per membrane over the augmented state), so that ``a(R)`` and its
R-derivative come from the rest solution's own equations; ``scipy.optimize.root`` zeroes the
junction conditions of the loaded state. Near the apex the frozen state is taken as uniform
(its R^2 variation enters the start at ``R0 = 1e-4`` at O(1e-8)).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize
from scipy.integrate import solve_ivp

from delens.design import Design
from delens.reference.scipy_baseline import APEX_START, _Problem

_PI = math.pi


def _frozen(l1, l2, a1, a2, a3, da1, da2, da3, moduli_sum, inverse_jlim, phi, gent):
    """``(s1, s2, ds1/dl1, ds1/dl2, ds1/dR at fixed stretches)`` of the frozen material (the
    branches share one rest state, so they add as one network of modulus ``moduli_sum``)."""
    s1, s2, s11, s12, _s22, q = gent(l1, l2, inverse_jlim)
    g = moduli_sum
    c = 1.0 / (l1**3 * l2**2)
    s1 += g * (a1 * l1 - a3 * c)
    s2 += g * (a2 * l2 - a3 / (l1**2 * l2**3))
    s11 += g * (a1 + 3.0 * a3 / (l1**4 * l2**2))
    s12 += g * (2.0 * a3 / (l1**3 * l2**3))
    slope = g * (da1 * l1 - da3 * c)
    phi2 = phi * phi
    return s1 - phi2 * l1 * l2 * l2, s2 - phi2 * l1 * l1 * l2, s11 - phi2 * l2 * l2, s12 - 2.0 * phi2 * l1 * l2, slope, q


def _relaxed(L1, L2, dL1, dL2):
    """``a = (L1^-2, L2^-2, (L1 L2)^2)`` and its R-derivative from the rest stretches' slopes."""
    a1, a2, a3 = 1.0 / L1**2, 1.0 / L2**2, (L1 * L2) ** 2
    return a1, a2, a3, -2.0 * a1 * dL1 / L1, -2.0 * a2 * dL2 / L2, 2.0 * a3 * (dL1 / L1 + dL2 / L2)


class FrozenProblem:
    """The instantaneous response of ``design`` with branches of total modulus ``moduli_sum``."""

    def __init__(self, design: Design, moduli_sum: float, rtol: float = 1e-12):
        from delens._core.material import gent_stresses

        if design.model not in ("gent", "neo_hookean"):
            raise ValueError(f"the frozen reference takes Gent designs, got {design.model}")
        self.base = _Problem(design, rtol)
        self.gent = gent_stresses.py_func
        self.inverse_jlim = float(design.inverse_jlim)
        self.g = float(moduli_sum)
        rest, status = self.base.rest()
        if status != "converged":
            raise RuntimeError(f"the baseline's rest state is {status}")
        self.rest = np.asarray(rest.x, dtype=float)
        self.design = design

    def _lens_rhs(self, pressure, rest_pressure):
        gent, ij, g = self.gent, self.inverse_jlim, self.g

        def rhs(R, y):
            l1, r, th, _v, L1, Rr, Th, _vr = y
            L2 = Rr / R
            S1, S2, S11, S12, _S22, _ = gent(L1, L2, ij)
            C, Sn = math.cos(Th), math.sin(Th)
            dL1 = (S2 * C - S1 + S12 * (L2 - L1 * C)) / (R * S11)
            dL2 = (L1 * C - L2) / R
            a = _relaxed(L1, L2, dL1, dL2)
            l2 = r / R
            s1, s2, s11, s12, slope, _q = _frozen(l1, l2, *a, g, ij, 0.0, gent)
            c, sn = math.cos(th), math.sin(th)
            return [
                (s2 * c - s1 + s12 * (l2 - l1 * c)) / (R * s11) - slope / s11,
                l1 * c,
                (2.0 * pressure * l1 * l2 - s2 * sn / R) / s1,
                _PI * r * r * l1 * sn,
                dL1,
                L1 * C,
                (2.0 * rest_pressure * L1 * L2 - S2 * Sn / R) / S1,
                _PI * Rr * Rr * L1 * Sn,
            ]

        return rhs

    def _apex(self, l0, pressure, L0, rest_pressure):
        """The apex series of both states (the loaded one in the frozen material, uniform there)."""
        rest = self.base.apex_series(L0, rest_pressure, APEX_START)
        gent, ij, g = self.gent, self.inverse_jlim, self.g
        a = _relaxed(L0, L0, 0.0, 0.0)
        s, _s2, A11, A12, _slope, _q = _frozen(l0, l0, *a, g, ij, 0.0, gent)
        k = pressure * l0 * l0 / s
        aa = k * k * ((3.0 * A12 - A11) * l0 - 3.0 * s) / (16.0 * A11)
        b = (aa - 0.5 * l0 * k * k) / 3.0
        c = (2.0 * pressure * l0 * (aa + b) + s * k**3 / 6.0 - ((A11 * aa + A12 * b) + (A12 * aa + A11 * b)) * k) / (4.0 * s)
        R2 = APEX_START**2
        loaded = [l0 + aa * R2, APEX_START * (l0 + b * R2), APEX_START * (k + c * R2), 0.25 * _PI * l0**3 * k * R2 * R2]
        return loaded + list(rest)

    def _actuator_rhs(self, phi):
        gent, ij, g = self.gent, self.inverse_jlim, self.g

        def rhs(R, y):
            l1, l2, L1, L2 = y
            S1, S2, S11, S12, _S22, _ = gent(L1, L2, ij)
            dL1 = (S2 - S1 + S12 * (L2 - L1)) / (R * S11)
            dL2 = (L1 - L2) / R
            a = _relaxed(L1, L2, dL1, dL2)
            s1, s2, s11, s12, slope, _q = _frozen(l1, l2, *a, g, ij, phi, gent)
            return [(s2 - s1 + s12 * (l2 - l1)) / (R * s11) - slope / s11, (l1 - l2) / R, dL1, dL2]

        return rhs

    def shots(self, x, phi):
        """The loaded lens at R = 1 ``(l1, r, theta, V)`` and actuator ``(l1, l2)`` from ``x``."""
        L0, rest_pressure, U = self.rest
        rtol, atol = self.base.rtol, self.base.atol
        lens = solve_ivp(
            self._lens_rhs(x[1], rest_pressure), (APEX_START, 1.0), self._apex(x[0], x[1], L0, rest_pressure),
            method="DOP853", rtol=rtol, atol=atol,
        )  # fmt: skip
        actuator = solve_ivp(
            self._actuator_rhs(phi), (self.design.size, 1.0), [x[2], self.design.prestretch, U, self.design.prestretch],
            method="DOP853", rtol=rtol, atol=atol,
        )  # fmt: skip
        return lens.y[:, -1], actuator.y[:, -1]

    def residual(self, x, phi):
        (l1, r, th, v, L1, Rr, _Th, _v), (a1, a2, A1, A2) = self.shots(x, phi)
        ij, g, gent = self.inverse_jlim, self.g, self.gent
        lens_s1 = _frozen(l1, r, *_relaxed(L1, Rr, 0.0, 0.0), g, ij, 0.0, gent)[0]
        actuator_s1 = _frozen(a1, a2, *_relaxed(A1, A2, 0.0, 0.0), g, ij, phi, gent)[0]
        return np.array(
            [
                (r - a2) / self.design.prestretch,
                lens_s1 * math.cos(th) - actuator_s1,
                (v - self.design.cap_volume) / self.design.cap_volume,
            ]
        )

    def solve(self, phi, guess=None):
        """``(l0, P, l1(B))`` of the instantaneous response at ``phi`` and its residual's max-norm."""
        guess = self.rest if guess is None else np.asarray(guess, dtype=float)
        result = optimize.root(lambda x: self.residual(x, phi), guess, method="hybr", options={"xtol": 1e-14, "maxfev": 200})
        return result.x, float(np.max(np.abs(self.residual(result.x, phi))))

    def rho_over_a(self, x):
        """``rho/a = s1(l0, l0) / (P l0) / (b/B)`` in the frozen material at the apex."""
        L0 = self.rest[0]
        s = _frozen(x[0], x[0], *_relaxed(L0, L0, 0.0, 0.0), self.g, self.inverse_jlim, 0.0, self.gent)[0]
        return s / (x[1] * x[0]) / self.design.prestretch


def instantaneous_state(design: Design, moduli_sum: float, phi: float, rtol: float = 1e-12):
    """The instantaneous response at ``phi``: ``(unknowns, rho/a, residual)``."""
    problem = FrozenProblem(design, moduli_sum, rtol)
    x, residual = problem.solve(phi)
    return x, problem.rho_over_a(x), residual
