"""Independent scipy reference solution of the lens / actuator boundary-value problem.

This module solves the model of the paper (J. Appl. Phys. 114, 2013, "Computational model of
deformable lenses actuated by dielectric elastomers") in the dimensionless form of
``docs/model.md`` with adaptive scipy tools only (``solve_ivp`` DOP853, ``optimize.root``,
``optimize.brentq``). It shares nothing with the compiled solver but the material formulas of
:mod:`delens._core.material` and the :class:`~delens.design.Design` container, so that it can serve as
an independent cross-check and as the speed reference.

Dimensionless form
------------------
Lengths over the reference lens radius ``A``, nominal stresses over ``mu``, pressure
``P = p A / (mu H)``, voltage ``phi = Phi / (H sqrt(mu/eps))``.

Lens, ``R in (0, 1)`` (one layer of reference thickness ``H/2``), state ``(l1, r, theta, V)``
with ``l2 = r/R``; ``V`` is the volume of one cap over ``A^3`` accumulated from the apex::

    dr/dR     = l1 cos(theta)                                                    (eq 1)
    dtheta/dR = -s2 sin(theta)/(s1 R) + 2 P l1 l2 / s1                            (eq 17)
    dl1/dR    = [s2 cos(theta) - s1 + ds1/dl2 (l2 - l1 cos(theta))]/(R ds1/dl1)   (eq 18)
    dV/dR     = pi r^2 l1 sin(theta)      (disc form of v = int 2 pi z r dr, with z(A) = 0)

Eqs (17), (18) follow from eq (3) and eq (4) with the sign of its pressure term corrected
(``-l1 l2 R p sin(theta)``, as the variation of Appendix A gives): ``(3) cos - (4) sin`` gives
``R s1 theta' + s2 sin(theta) = 2 P l1 l2 R`` and ``(3) sin + (4) cos`` gives
``(R s1)' = s2 cos(theta)``; with ``l2' = (l1 cos(theta) - l2)/R`` the latter is eq (18).

Actuator, ``R in (1, B/A)`` (thickness ``H``, flat), state ``(l1, l2)``::

    dl1/dR = [s2 - s1 + ds1/dl2 (l2 - l1)]/(R ds1/dl1)                           (eq 19)
    dl2/dR = (l1 - l2)/R                                                          (eq 20)

with the stresses of the ideal dielectric (eq 11 with eqs 14-16, Maxwell terms included,
derivatives at fixed ``phi``) from :func:`delens._core.material.actuator_stresses`.

Boundary and coupling conditions: ``theta(0) = r(0) = 0`` (eq 6); frame ``l2(B/A) = b/B``
(eq 12); at ``R = 1`` continuity of ``r`` and of the radial force,
``(s1 cos theta)_lens = (s1)_actuator`` (eqs 8, 13: two lens layers of ``H/2`` meet an actuator
of thickness ``H``), and the volume ``V(1) = v/A^3`` (``Design.cap_volume``).

Apex series
-----------
``R = 0`` is a regular singular point. Writing ``l1 = l0 + a R^2``, ``l2 = l0 + b R^2``,
``theta = k R + c R^3`` and ``s = s1(l0, l0) = s2(l0, l0)``, ``A11 = ds1/dl1``,
``A12 = ds1/dl2`` at ``(l0, l0)`` (so ``ds2/dl2 = A11``, ``ds2/dl1 = A12`` there)::

    k = P l0^2 / s                                   (eq 17 at O(1))
    a = k^2 [(3 A12 - A11) l0 - 3 s] / (16 A11)      ((R s1)' = s2 cos(theta) at O(R^2)
    b = (a - l0 k^2 / 2) / 3                          and r' = l1 cos(theta) at O(R^2))
    c = [2 P l0 (a + b) + s k^3/6 - (s1_2 + s2_2) k]/(4 s)      (eq 17 at O(R^2))

with ``s1_2 = A11 a + A12 b`` and ``s2_2 = A12 a + A11 b``; ``r = l0 R + b R^3`` and
``V = pi l0^3 k R^4 / 4``. The start at ``R0 = 1e-4`` is then accurate to ``O(R0^4)``.
The apex radius of curvature is ``rho/A = l0 / k = s / (P l0)``.

Shooting
--------
Unknowns ``x = (l0, P, l1(B/A))``: the lens is integrated outward from the apex, the actuator
inward from the frame, and ``scipy.optimize.root`` zeroes the three junction conditions.
The rest state starts from the homogeneous prestretched state and the spherical-cap estimate of
``P``; voltages are reached by natural continuation in ``phi`` with a secant predictor.

Failure (Sec. V): loss of tension (LT) when the hoop stress ``s2`` (Maxwell term included)
reaches 0 in the actuator (anywhere, or at the frame only), electrical breakdown (EB) when the
true field ``e = phi l1 l2`` reaches the breakdown strength. Extrema over ``R`` are taken on the
DOP853 dense output, the failure voltages are roots in ``phi`` found with ``brentq``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import optimize
from scipy.integrate import solve_ivp

from delens._core.material import material_actuator_energy as actuator_energy
from delens._core.material import material_actuator_stresses as actuator_stresses
from delens._core.material import membrane_energy as gent_energy
from delens._core.material import membrane_stresses as gent_stresses
from delens.design import Design, check_voltage

__all__ = [
    "BaselineState",
    "BaselineFailure",
    "rest_state",
    "equilibrium",
    "failure_limit",
    "energy_check",
]

#: Start of the lens integration (the apex series is accurate to O(R0^4)).
APEX_START = 1e-4
#: First continuation step in phi, its bounds, and the smallest step before giving up.
PHI_STEP = 0.02
PHI_STEP_MAX = 0.04
PHI_STEP_MIN = 1e-6
#: Right-hand-side evaluations allowed in one integration (a shot running into a singular
#: point of eq 18/19 would otherwise crawl with ever smaller steps).
SHOT_BUDGET = 100_000
#: Residual returned to the root finder when a shot cannot be completed.
_BAD_RESIDUAL = 1e3

_PI = math.pi


class _ShotFailure(Exception):
    """A shot ended early: the Gent limit, a singular actuator, or an integration failure."""

    def __init__(self, reason: str, where: float = math.nan):
        super().__init__(reason)
        self.reason = reason
        self.where = where


@dataclass(frozen=True)
class BaselineState:
    """An equilibrium at one voltage.

    ``rho_over_a`` is the apex radius of curvature over ``a = (b/B) A``,
    ``lens_radius_over_a`` the lens radius ``r(A)/a``, ``pressure`` is ``P = p A/(mu H)``,
    ``apex_stretch`` is ``l0`` and ``actuator_stretch`` the radial stretch ``l1`` at the frame.
    ``status`` is ``"converged"`` or a named reason (then the numbers are NaN). ``nfev`` counts
    every right-hand-side evaluation spent (continuation included); ``wall_time`` is in seconds.
    The remaining fields are diagnostics of the actuator: the minimum hoop stress ``s2`` and
    where (``R/A``), the maximum true field ``phi l1 l2`` and where, and the junction residual.
    """

    phi: float
    rho_over_a: float
    lens_radius_over_a: float
    pressure: float
    apex_stretch: float
    actuator_stretch: float
    status: str
    nfev: int
    wall_time: float
    min_hoop_stress: float = math.nan
    min_hoop_radius: float = math.nan
    max_field: float = math.nan
    max_field_radius: float = math.nan
    residual: float = math.nan


@dataclass(frozen=True)
class BaselineFailure:
    """The failure limit of a design.

    ``mode`` is ``"LT"`` or ``"EB"`` (the first to occur), ``voltage`` its ``phi``, ``radius``
    the ``R/A`` in the actuator where it occurs, ``rho0_over_a`` the rest value of ``rho/a``,
    ``rho_min_over_a`` the value at the failure voltage. ``lt_voltage``/``eb_voltage`` are the
    thresholds of each mode (NaN when the continuation stopped before reaching it; ``detail``
    then says why). ``stopped_voltage`` is the ``phi`` where the continuation stopped short
    (its last solution, or where a root's refinement failed), also when a failure found before
    it is reported; NaN where it did not stop short (it found what it searched for or reached
    ``phi_max``) or never started (no rest state, loss of tension at rest). ``status`` is
    ``"converged"`` or a named reason.
    """

    mode: str | None
    voltage: float
    radius: float
    rho0_over_a: float
    rho_min_over_a: float
    rho_min_over_rho0: float
    lt_voltage: float
    eb_voltage: float
    status: str
    nfev: int
    wall_time: float
    lt_radius: float = math.nan
    eb_radius: float = math.nan
    detail: str = ""
    stopped_voltage: float = math.nan


@dataclass
class _Solution:
    """A converged equilibrium and its actuator profile (dense output)."""

    phi: float
    x: np.ndarray
    lens_end: np.ndarray
    actuator: object  # OdeSolution, R from B/A down to 1
    actuator_t: np.ndarray
    residual: float


class _Problem:
    """The shooting problem of one design at one tolerance."""

    def __init__(self, design: Design, rtol: float):
        if not (0.0 < rtol < 1e-2):
            raise ValueError(f"rtol must be in (0, 1e-2), got {rtol}")
        self.design = design
        self.rtol = float(rtol)
        self.atol = float(rtol) * 1e-2
        self.ij = design.kernel_material  # the membrane's model and parameters (any model)
        self.limit_name = "gent_limit" if design.model in ("gent", "neo_hookean") else "locking_stretch"
        self.pre = float(design.prestretch)
        self.size = float(design.size)
        self.vcap = float(design.cap_volume)
        self.nfev = 0

    # ----------------------------------------------------------------- lens (eqs 1, 17, 18)
    def apex_series(self, l0: float, P: float, R0: float) -> list[float]:
        """State ``(l1, r, theta, V)`` at ``R0`` from the regular series at the apex."""
        s, _, A11, A12, _, _ = gent_stresses(l0, l0, self.ij)
        k = P * l0 * l0 / s
        a = k * k * ((3.0 * A12 - A11) * l0 - 3.0 * s) / (16.0 * A11)
        b = (a - 0.5 * l0 * k * k) / 3.0
        s1_2 = A11 * a + A12 * b
        s2_2 = A12 * a + A11 * b
        c = (2.0 * P * l0 * (a + b) + s * k**3 / 6.0 - (s1_2 + s2_2) * k) / (4.0 * s)
        R2 = R0 * R0
        return [
            l0 + a * R2,
            R0 * (l0 + b * R2),
            R0 * (k + c * R2),
            0.25 * _PI * l0**3 * k * R2 * R2,
        ]

    def shoot_lens(self, l0: float, P: float, dense: bool = False):
        """Integrate the lens from the apex to ``R = 1`` (``solve_ivp`` result; state
        ``(l1, r, theta, V)``)."""
        ij = self.ij
        twoP = 2.0 * P
        gent = gent_stresses
        cos = math.cos
        sin = math.sin

        count = [0]

        def rhs(R, y):
            count[0] += 1
            if count[0] > SHOT_BUDGET:
                raise _ShotFailure("integration_failure", R)
            l1 = y[0]
            r = y[1]
            th = y[2]
            l2 = r / R
            s1, s2, s11, s12, _, _ = gent(l1, l2, ij)
            c = cos(th)
            sn = sin(th)
            return [
                (s2 * c - s1 + s12 * (l2 - l1 * c)) / (R * s11),  # eq 18
                l1 * c,  # eq 1
                (twoP * l1 * l2 - s2 * sn / R) / s1,  # eq 17
                _PI * r * r * l1 * sn,  # dV/dR
            ]

        def gent_event(R, y):
            return gent(y[0], y[1] / R, ij)[5]

        def tension_event(R, y):
            return gent(y[0], y[1] / R, ij)[0]

        gent_event.terminal = True
        tension_event.terminal = True
        if l0 <= 0.0 or not math.isfinite(l0) or not math.isfinite(P):
            raise _ShotFailure("no_convergence")
        if gent(l0, l0, ij)[5] <= 0.0:
            raise _ShotFailure(self.limit_name, 0.0)
        y0 = self.apex_series(l0, P, APEX_START)
        try:
            sol = solve_ivp(
                rhs,
                (APEX_START, 1.0),
                y0,
                method="DOP853",
                rtol=self.rtol,
                atol=self.atol,
                events=(gent_event, tension_event),
                dense_output=dense,
            )
        finally:
            self.nfev += count[0]
        if sol.status == 1:
            if sol.t_events[0].size:
                raise _ShotFailure(self.limit_name, float(sol.t_events[0][0]))
            raise _ShotFailure("lens_loses_tension", float(sol.t_events[1][0]))
        if sol.status != 0:
            raise _ShotFailure("integration_failure")
        return sol

    # ---------------------------------------------------------------- actuator (eqs 19, 20)
    def shoot_actuator(self, u: float, phi: float, dense: bool = False):
        """Integrate the actuator from the frame (``l1 = u``, ``l2 = b/B``) inward to ``R = 1``."""
        ij = self.ij
        act = actuator_stresses

        count = [0]

        def rhs(R, y):
            count[0] += 1
            if count[0] > SHOT_BUDGET:
                raise _ShotFailure("integration_failure", R)
            l1 = y[0]
            l2 = y[1]
            s1, s2, s11, s12, _, _ = act(l1, l2, phi, ij)
            return [(s2 - s1 + s12 * (l2 - l1)) / (R * s11), (l1 - l2) / R]  # eqs 19, 20

        def gent_event(R, y):
            return act(y[0], y[1], phi, ij)[5]

        def emi_event(R, y):  # ds1/dl1 = 0: eq 19 singular (electromechanical instability)
            return act(y[0], y[1], phi, ij)[2]

        gent_event.terminal = True
        emi_event.terminal = True
        if u <= 0.0 or not math.isfinite(u):
            raise _ShotFailure("no_convergence")
        s11_frame, q_frame = (lambda t: (t[2], t[5]))(act(u, self.pre, phi, ij))
        if q_frame <= 0.0:
            raise _ShotFailure(self.limit_name, self.size)
        if s11_frame <= 0.0:
            raise _ShotFailure("electromechanical_instability", self.size)
        try:
            sol = solve_ivp(
                rhs,
                (self.size, 1.0),
                [u, self.pre],
                method="DOP853",
                rtol=self.rtol,
                atol=self.atol,
                events=(gent_event, emi_event),
                dense_output=dense,
            )
        finally:
            self.nfev += count[0]
        if sol.status == 1:
            if sol.t_events[0].size:
                raise _ShotFailure(self.limit_name, float(sol.t_events[0][0]))
            raise _ShotFailure("electromechanical_instability", float(sol.t_events[1][0]))
        if sol.status != 0:
            raise _ShotFailure("integration_failure")
        return sol

    # ------------------------------------------------------------ junction (eqs 8, 13, volume)
    def residual(self, x, phi: float, dense: bool = False):
        """Junction residuals: r continuity, force balance, volume (relative)."""
        l0, P, u = float(x[0]), float(x[1]), float(x[2])
        l1, r, th, V = (float(v) for v in self.shoot_lens(l0, P).y[:, -1])
        s1_lens = gent_stresses(l1, r, self.ij)[0]  # at R = 1, l2 = r
        act = self.shoot_actuator(u, phi, dense)
        l1a, l2a = float(act.y[0, -1]), float(act.y[1, -1])
        s1_act = actuator_stresses(l1a, l2a, phi, self.ij)[0]
        F = np.array([r - l2a, s1_lens * math.cos(th) - s1_act, (V - self.vcap) / self.vcap])
        return F, act, np.array([l1, r, th, V])

    def solve(self, phi: float, guess) -> tuple[_Solution | None, str]:
        """Newton-type solve (MINPACK hybrd) of the junction conditions at fixed ``phi``."""
        last = ["no_convergence"]

        def fun(x):
            try:
                return self.residual(x, phi)[0]
            except _ShotFailure as exc:
                last[0] = exc.reason
                return np.full(3, _BAD_RESIDUAL)

        guess = np.asarray(guess, dtype=float)
        res = optimize.root(
            fun,
            guess,
            method="hybr",
            options={"xtol": 1e-13, "eps": max(self.rtol, 1e-15), "maxfev": 100},
        )
        x = res.x
        try:
            F, act, lens_end = self.residual(x, phi, dense=True)
        except _ShotFailure as exc:
            return None, exc.reason
        norm = float(np.max(np.abs(F)))
        # The residual decides, not MINPACK's flag: hybrd may report "not making good
        # progress" once the residual is down to the noise of the integrations, and its xtol
        # test can pass at a point that is not a root.
        if not norm <= self.accept_tol:
            return None, last[0]
        return _Solution(phi, x.copy(), lens_end, act.sol, act.t, norm), "converged"

    @property
    def accept_tol(self) -> float:
        """Largest junction residual accepted as converged."""
        return max(1e2 * self.rtol, 1e-11)

    # --------------------------------------------------------------------- rest-state guess
    def rest_guess(self) -> np.ndarray:
        """Homogeneous prestretch and the spherical-cap pressure (Laplace, ``p = 2T/rho``)."""
        a = self.pre
        # cap of base radius a and volume vcap: pi h (3 a^2 + h^2)/6 = vcap (monotone in h)
        h = optimize.brentq(lambda h: _PI * h * (3.0 * a * a + h * h) / 6.0 - self.vcap, 0.0, 2.0 * a + self.vcap)
        rho = (a * a + h * h) / (2.0 * h)
        s = gent_stresses(a, a, self.ij)[0]
        return np.array([a, s / (a * rho), a])

    # ------------------------------------------------------------------------- observables
    def rho_over_a(self, sol: _Solution) -> float:
        """Apex radius of curvature ``rho/a = s1(l0,l0)/(P l0)/(b/B)``."""
        l0, P = float(sol.x[0]), float(sol.x[1])
        if P <= 0.0:
            return math.inf
        return gent_stresses(l0, l0, self.ij)[0] / (P * l0) / self.pre

    def _extremum(self, sol: _Solution, f, sign: float, edge_only: bool) -> tuple[float, float]:
        """``min`` (sign=+1) or ``max`` (sign=-1) of ``f(l1, l2)`` over ``R in [1, B/A]``.

        Endpoints, plus every interior local extremum of the values at the solver's steps,
        refined with a bounded Brent search on the dense output.
        """
        dense = sol.actuator

        def g(R):
            y = dense(R)
            return sign * f(float(y[0]), float(y[1]))

        if edge_only:
            return f(*(float(v) for v in dense(self.size))), self.size
        ts = np.asarray(sol.actuator_t)[::-1]  # increasing R, from 1 to B/A
        vals = [g(float(t)) for t in ts]
        n = len(ts)
        best_v, best_R = vals[0], float(ts[0])
        if vals[-1] < best_v:
            best_v, best_R = vals[-1], float(ts[-1])
        for i in range(n):
            lo, hi = max(i - 1, 0), min(i + 1, n - 1)
            if not (vals[i] <= vals[lo] and vals[i] <= vals[hi]):
                continue
            # a sampled local extremum (an endpoint included: the true extremum may lie
            # between it and its neighbour); refine on the dense output
            opt = optimize.minimize_scalar(
                g,
                bounds=(float(ts[lo]), float(ts[hi])),
                method="bounded",
                options={"xatol": 1e-12 * self.size},
            )
            if opt.fun < best_v:
                best_v, best_R = float(opt.fun), float(opt.x)
        return sign * best_v, best_R

    def min_hoop(self, sol: _Solution, edge_only: bool = False) -> tuple[float, float]:
        """Minimum over the actuator of the hoop stress ``s2`` (Maxwell term included)."""
        phi, ij = sol.phi, self.ij
        return self._extremum(sol, lambda l1, l2: actuator_stresses(l1, l2, phi, ij)[1], 1.0, edge_only)

    def max_field(self, sol: _Solution) -> tuple[float, float]:
        """Maximum over the actuator of the true field ``e = phi l1 l2``."""
        phi = sol.phi
        return self._extremum(sol, lambda l1, l2: phi * l1 * l2, -1.0, False)

    def state(self, sol: _Solution | None, phi: float, status: str, t0: float) -> BaselineState:
        """Package a solution (or a failure) as a :class:`BaselineState`."""
        wall = time.perf_counter() - t0
        if sol is None:
            nan = math.nan
            return BaselineState(phi, nan, nan, nan, nan, nan, status, self.nfev, wall)
        s2min, s2R = self.min_hoop(sol)
        emax, eR = self.max_field(sol)
        return BaselineState(
            phi=phi,
            rho_over_a=self.rho_over_a(sol),
            lens_radius_over_a=float(sol.lens_end[1]) / self.pre,
            pressure=float(sol.x[1]),
            apex_stretch=float(sol.x[0]),
            actuator_stretch=float(sol.x[2]),
            status=status,
            nfev=self.nfev,
            wall_time=wall,
            min_hoop_stress=s2min,
            min_hoop_radius=s2R,
            max_field=emax,
            max_field_radius=eR,
            residual=sol.residual,
        )

    # ------------------------------------------------------------------------ continuation
    def rest(self) -> tuple[_Solution | None, str]:
        """The rest state (``phi = 0``) from the homogeneous state and the cap estimate.

        If Newton does not converge from that guess (large volumes, where the cap estimate on
        the base radius ``a`` is poor), the volume is continued up from a smaller one.
        """
        sol, why = self.solve(0.0, self.rest_guess())
        if sol is not None:
            return sol, why
        target = self.vcap
        try:
            for k in range(1, 11):  # a smaller volume the cap guess reaches
                self.vcap = target * 0.5**k
                sol, _ = self.solve(0.0, self.rest_guess())
                if sol is not None:
                    break
            else:
                return None, why
            # continuation in log(volume) with a secant predictor
            path = [(math.log(self.vcap), sol)]
            step = math.log(2.0)
            while path[-1][0] < math.log(target):
                t = min(path[-1][0] + step, math.log(target))
                if len(path) > 1:
                    (t0, s0), (t1, s1) = path[-2], path[-1]
                    guess = s1.x + (t - t1) / (t1 - t0) * (s1.x - s0.x)
                else:
                    guess = path[-1][1].x
                self.vcap = target if t == math.log(target) else math.exp(t)
                sol, why = self.solve(0.0, guess)
                if sol is None:
                    step *= 0.5
                    if step < 1e-4:
                        return None, self.classify_volume_stop(path[-1][1], why)
                    continue
                path.append((t, sol))
                if self.vcap != target and self.classify_volume_stop(sol, "", 1e-3):
                    return None, self.limit_name  # the lens locks up before the volume is in
                step = min(step * 1.5, math.log(2.0))
            return path[-1][1], "converged"
        finally:
            self.vcap = target

    def classify_volume_stop(self, last: _Solution, reason: str, qmin: float = 1e-2) -> str:
        """Why the volume continuation of the rest state stopped at ``last``.

        The lens can hold only a bounded volume: as it is filled its membrane approaches
        the Gent lock-up (``I -> J_lim``) and ``P`` diverges. ``gent_limit`` when the lens
        stretch at the apex or at the edge is within 1 % of the limit (``q < qmin``).
        """
        l1, r = float(last.lens_end[0]), float(last.lens_end[1])
        l0 = float(last.x[0])
        q = min(gent_stresses(l0, l0, self.ij)[5], gent_stresses(l1, r, self.ij)[5])
        if reason == self.limit_name or q < qmin:
            return self.limit_name
        return reason

    def continue_to(self, path: list[_Solution], phi_target: float, step: float):
        """Natural continuation in ``phi`` from ``path[-1]`` up to ``phi_target`` (inclusive).

        Secant predictor from the last two solutions; the step halves on failure and grows
        (x1.5, up to ``PHI_STEP_MAX``) after two successes in a row. Returns
        ``(status, step)``; ``path`` is extended in place. A step shrinking below
        ``PHI_STEP_MIN`` stops the continuation with the reason named by
        :meth:`classify_stop`.
        """
        reason = "converged"
        streak = 0
        while path[-1].phi < phi_target:
            cur = path[-1]
            phi = min(cur.phi + step, phi_target)
            if phi_target - phi < 1e-3 * step:
                phi = phi_target
            guess = self.predict(path, phi)
            sol, reason = self.solve(phi, guess)
            if sol is None:
                step *= 0.5
                streak = 0
                if step < PHI_STEP_MIN:
                    return self.classify_stop(path, reason), step
                continue
            path.append(sol)
            streak += 1
            if streak >= 2:
                step = min(step * 1.5, PHI_STEP_MAX)
        return "converged", step

    def actuator_extrema(self, sol: _Solution) -> tuple[float, float]:
        """``(min ds1/dl1, min q)`` over the actuator (``q = 1 - I/J_lim``)."""
        phi, ij = sol.phi, self.ij
        s11 = self._extremum(sol, lambda l1, l2: actuator_stresses(l1, l2, phi, ij)[2], 1.0, False)[0]
        q = self._extremum(sol, lambda l1, l2: actuator_stresses(l1, l2, phi, ij)[5], 1.0, False)
        return s11, q[0]

    def classify_stop(self, path: list[_Solution], reason: str) -> str:
        """Name the reason why continuation in ``phi`` cannot pass ``path[-1]``.

        * ``electromechanical_instability``: ``ds1/dl1`` of the actuator (at fixed phi) has
          fallen to below 1 % of its rest value somewhere (eq 19 turns singular), or the
          local slope ``dx/dphi`` is a hundred times the mean slope since rest (a limit point
          of the voltage response), or the failing shots ended on ``ds1/dl1 = 0``;
        * ``gent_limit``: the failing shots ran into ``I = J_lim``, or ``q = 1 - I/J_lim``
          is below 1 % in the actuator;
        * otherwise the reason of the last failed solve (``no_convergence`` or
          ``integration_failure``).
        """
        last, rest = path[-1], path[0]
        s11_last, q_last = self.actuator_extrema(last)
        s11_rest = self.actuator_extrema(rest)[0]
        if reason == "electromechanical_instability" or s11_last < 1e-2 * s11_rest:
            return "electromechanical_instability"
        if reason == self.limit_name or q_last < 1e-2:
            return self.limit_name
        if len(path) >= 3:
            slope = lambda a, b: np.abs(b.x - a.x) / (b.phi - a.phi)  # noqa: E731
            local, mean = slope(path[-2], path[-1]), slope(rest, last)
            if np.max(local / np.maximum(mean, 1e-300)) > 100.0:
                return "electromechanical_instability"
        return reason if reason != "converged" else "no_convergence"

    @staticmethod
    def predict(path: list[_Solution], phi: float) -> np.ndarray:
        """Secant (linear) predictor through the two known solutions nearest to ``phi``."""
        if len(path) == 1:
            return path[0].x.copy()
        near = sorted(path, key=lambda s: abs(s.phi - phi))[:2]
        a, b = near
        if a.phi == b.phi:
            return a.x.copy()
        w = (phi - a.phi) / (b.phi - a.phi)
        return a.x + w * (b.x - a.x)


# ---------------------------------------------------------------------------------- API
def rest_state(design: Design, rtol: float = 1e-12) -> BaselineState:
    """The rest state (liquid injected, no voltage; Fig. 1(c))."""
    t0 = time.perf_counter()
    prob = _Problem(design, rtol)
    sol, status = prob.rest()
    return prob.state(sol, 0.0, status, t0)


def equilibrium(design: Design, phi: float, rtol: float = 1e-12) -> BaselineState:
    """The equilibrium at voltage ``phi``, reached by continuation from the rest state.

    No failure criterion is applied: past loss of tension the flat, compressed membrane is
    still solved (as in the paper's figures). When the continuation cannot reach ``phi`` the
    state carries NaN numbers and the reason as ``status`` (``electromechanical_instability``,
    ``gent_limit``, ``no_convergence``, ...).
    """
    t0 = time.perf_counter()
    phi = check_voltage(phi)
    prob = _Problem(design, rtol)
    sol, status = prob.rest()
    if sol is None:
        return prob.state(None, phi, status, t0)
    path = [sol]
    status, _ = prob.continue_to(path, phi, PHI_STEP)
    if status != "converged":
        return prob.state(None, phi, status, t0)
    return prob.state(path[-1], phi, "converged", t0)


def failure_limit(
    design: Design,
    tension_loss: str = "anywhere",
    rtol: float = 1e-12,
    phi_max: float = 5.0,
    find_both: bool = False,
) -> BaselineFailure:
    """Voltage of the first failure, loss of tension (LT) or electrical breakdown (EB).

    LT: ``min s2 = 0`` over the actuator (``tension_loss="anywhere"``) or at the frame only
    (``"outer_edge"``); ``"ignored"``: never. EB: ``max phi l1 l2 = breakdown_field``. Both thresholds are bracketed
    by continuation in ``phi`` and solved with ``brentq``. By default the continuation stops at
    the first failure (the other threshold is then NaN), like ``delens.failure_limit``;
    ``find_both=True`` goes on past it (flat, compressed membrane, as in the paper's figures)
    to find the second, up to ``phi_max`` (the counterpart of ``both_modes=True``).
    """
    if tension_loss not in ("anywhere", "outer_edge", "ignored"):
        raise ValueError(f"tension_loss must be 'anywhere', 'outer_edge' or 'ignored', got {tension_loss!r}")
    t0 = time.perf_counter()
    prob = _Problem(design, rtol)
    edge = tension_loss == "outer_edge"
    eb = float(design.breakdown_field)
    nan = math.nan

    def done(status, detail="", **kw):
        vals = dict(
            mode=None,
            voltage=nan,
            radius=nan,
            rho0_over_a=nan,
            rho_min_over_a=nan,
            rho_min_over_rho0=nan,
            lt_voltage=nan,
            eb_voltage=nan,
        )
        vals.update(kw)
        return BaselineFailure(
            status=status,
            nfev=prob.nfev,
            wall_time=time.perf_counter() - t0,
            detail=detail,
            **vals,
        )

    rest, status = prob.rest()
    if rest is None:
        return done(status, "rest state not found")
    rho0 = prob.rho_over_a(rest)
    path = [rest]
    if tension_loss == "ignored":  # LT never fails the design: a constant positive margin
        g_lt = lambda s: 1.0  # noqa: E731
    else:
        g_lt = lambda s: prob.min_hoop(s, edge)[0]  # noqa: E731
    g_eb = lambda s: prob.max_field(s)[0] - eb  # noqa: E731
    if g_lt(rest) <= 0.0:
        return done("loss_of_tension_at_rest", rho0_over_a=rho0, lt_voltage=0.0)

    cache: dict[float, _Solution] = {0.0: rest}

    def solve_at(phi: float) -> _Solution:
        if phi in cache:
            return cache[phi]
        sol, why = prob.solve(phi, prob.predict(list(cache.values()), phi))
        if sol is None:  # fall back on a short continuation from the nearest solution
            start = max((s for s in cache.values() if s.phi <= phi), key=lambda s: s.phi)
            sub = [s for s in cache.values() if s.phi <= start.phi]
            sub.sort(key=lambda s: s.phi)
            why, _ = prob.continue_to(sub, phi, (phi - start.phi) / 4.0)
            if why != "converged":
                raise _ShotFailure(why, phi)
            sol = sub[-1]
        cache[phi] = sol
        return sol

    def root(g, lo: _Solution, hi: _Solution) -> float:
        return optimize.brentq(lambda p: g(solve_at(p)), lo.phi, hi.phi, xtol=1e-12, rtol=1e-15)

    lt_v = eb_v = stopped = nan
    stop, detail = "converged", ""
    step = PHI_STEP
    prev_lt, prev_eb = g_lt(rest), g_eb(rest)

    def searching() -> bool:
        if find_both:
            return math.isnan(lt_v) or math.isnan(eb_v)
        return math.isnan(lt_v) and math.isnan(eb_v)

    while searching() and path[-1].phi < phi_max:
        n = len(path)
        stop, step = prob.continue_to(path, min(path[-1].phi + step, phi_max), step)
        try:
            for k in range(n, len(path)):
                lo, hi = path[k - 1], path[k]
                cache[hi.phi] = hi
                cur_lt, cur_eb = g_lt(hi), g_eb(hi)
                if math.isnan(lt_v) and prev_lt > 0.0 >= cur_lt:
                    lt_v = root(g_lt, lo, hi)
                if math.isnan(eb_v) and prev_eb < 0.0 <= cur_eb:
                    eb_v = root(g_eb, lo, hi)
                prev_lt, prev_eb = cur_lt, cur_eb
        except _ShotFailure as exc:
            stop, detail, stopped = exc.reason, f"root refinement failed near phi = {exc.where:.6g}", exc.where
            break
        if stop != "converged":
            stopped = path[-1].phi
            detail = f"continuation stopped at phi = {stopped:.6g} ({stop})"
            break

    found = [(v, m) for v, m in ((lt_v, "LT"), (eb_v, "EB")) if not math.isnan(v)]
    if not found:
        return done(
            stop if stop != "converged" else "no_failure_below_phi_max",
            detail or f"no failure up to phi = {phi_max}",
            rho0_over_a=rho0,
            stopped_voltage=stopped,
        )
    voltage, mode = min(found)
    # A failure found before the continuation stopped is valid; the other threshold may be NaN.
    if len(found) < 2:
        other = "EB" if mode == "LT" else "LT"
        if stop != "converged":
            detail = detail + f"; {other} not reached"
        elif not find_both:
            detail = f"{other} not searched (find_both=False)"
        else:
            detail = f"{other} not reached up to phi = {phi_max}"
    lt_R = prob.min_hoop(solve_at(lt_v), edge)[1] if not math.isnan(lt_v) else nan
    eb_R = prob.max_field(solve_at(eb_v))[1] if not math.isnan(eb_v) else nan
    fail = solve_at(voltage)
    rho_min = prob.rho_over_a(fail)
    return done(
        "converged",
        detail,
        mode=mode,
        voltage=voltage,
        radius=lt_R if mode == "LT" else eb_R,
        rho0_over_a=rho0,
        rho_min_over_a=rho_min,
        rho_min_over_rho0=rho_min / rho0,
        lt_voltage=lt_v,
        eb_voltage=eb_v,
        stopped_voltage=stopped,
        lt_radius=lt_R,
        eb_radius=eb_R,
    )


# ------------------------------------------------------------------------- consistency
def energy_check(design: Design, phi: float, dv: float = 1e-4, rtol: float = 1e-12) -> tuple[float, float]:
    """Thermodynamic check ``dG/dV = P`` at fixed ``phi`` (docs/model.md, "Checks").

    ``G = 2 pi int_0^1 W_gent R dR + 2 pi int_1^(B/A) (W_gent - phi^2 (l1 l2)^2/2) R dR``
    (both lens layers together, over ``mu H A^2``) and ``V = 2 v/A^3``. ``dG/dV`` is taken by a
    central difference in the prescribed volume. Returns ``(dG/dV, P)``.
    """
    from scipy.integrate import quad

    def energy(volume: float) -> tuple[float, float]:
        d = Design(design.prestretch, volume, design.size, design.jlim, design.breakdown_field)
        prob = _Problem(d, rtol)
        sol, status = prob.rest()
        path = [sol]
        if sol is None or (status := prob.continue_to(path, phi, PHI_STEP)[0]) != "converged":
            raise RuntimeError(f"equilibrium failed ({status})")
        s = path[-1]
        l0, P = float(s.x[0]), float(s.x[1])
        ij = prob.ij
        lens = prob.shoot_lens(l0, P, dense=True).sol  # re-shot with dense output

        def w_lens(R):
            y = lens(R)
            return gent_energy(float(y[0]), float(y[1]) / R, ij) * R

        def w_act(R):
            y = s.actuator(R)
            return actuator_energy(float(y[0]), float(y[1]), phi, ij) * R

        opts = dict(epsabs=0.0, epsrel=1e-13, limit=200)
        g = (
            2.0
            * _PI
            * (
                quad(w_lens, APEX_START, 1.0, **opts)[0]
                + gent_energy(l0, l0, ij) * APEX_START**2 / 2.0  # the apex disc R < R0
                + quad(w_act, 1.0, prob.size, **opts)[0]
            )
        )
        return g, P

    v = design.volume
    g_p, _ = energy(v * (1.0 + dv))
    g_m, _ = energy(v * (1.0 - dv))
    _, P = energy(v)
    dV = 2.0 * design.cap_volume * 2.0 * dv
    return (g_p - g_m) / dV, P
