"""The Langevin function ``L(b) = coth(b) - 1/b`` and its inverse (numba), for the
Arruda-Boyce 8-chain model (:mod:`delens._core.material`).

``L`` is evaluated from its Taylor series (Bernoulli numbers, ten terms) for ``|b| < 1/2`` and
above from ``coth b = 1 + 2/m``, ``csch^2 b = 4 (1 + m)/m^2`` with ``m = expm1(2|b|)``: one
exponential gives ``L``, ``L'`` and ``L''``. The inverse starts from Cohen's Pade approximant
``b0 = x (3 - x^2) / (1 - x^2)`` (relative error below 5 % on [0, 1)) and takes Halley steps on
``L(b) = x`` until the step is below 2 ulp of ``b`` (at most :data:`NEWTON_STEPS`; 3-4 from the
Pade start); it returns ``L'`` at the root too, which the stresses' derivatives need.
``docs/model.md`` (Material) has the measured accuracy.
"""

from __future__ import annotations

import math

import numba

jit = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", no_cfunc_wrapper=True)

#: Taylor coefficients of ``L(b) = sum_n c_n b^(2n - 1)``: ``c_n = 2^(2n) B_2n / (2n)!``.
_C1 = 1.0 / 3.0
_C3 = -1.0 / 45.0
_C5 = 2.0 / 945.0
_C7 = -1.0 / 4725.0
_C9 = 2.0 / 93555.0
_C11 = -1382.0 / 638512875.0
_C13 = 4.0 / 18243225.0
_C15 = -3617.0 / 162820783125.0
_C17 = 87734.0 / 38979295480125.0
_C19 = -349222.0 / 1531329465290625.0
#: Below this ``|b|`` the series is used (ten terms: truncation below 1e-16 relative).
SERIES_LIMIT = 0.5
#: Most Newton steps of the inverse (it converges in 3-5 from the Pade start).
NEWTON_STEPS = 12


@jit
def _series(b2):
    """``L(b)/b`` from the Taylor series (``|b| < SERIES_LIMIT``)."""
    poly = _C17 + b2 * _C19
    poly = _C15 + b2 * poly
    poly = _C13 + b2 * poly
    poly = _C11 + b2 * poly
    poly = _C9 + b2 * poly
    poly = _C7 + b2 * poly
    poly = _C5 + b2 * poly
    poly = _C3 + b2 * poly
    return _C1 + b2 * poly


@jit
def _series_slope(b2):
    """``L'(b)`` from the Taylor series (``|b| < SERIES_LIMIT``)."""
    poly = 17.0 * _C17 + b2 * 19.0 * _C19
    poly = 15.0 * _C15 + b2 * poly
    poly = 13.0 * _C13 + b2 * poly
    poly = 11.0 * _C11 + b2 * poly
    poly = 9.0 * _C9 + b2 * poly
    poly = 7.0 * _C7 + b2 * poly
    poly = 5.0 * _C5 + b2 * poly
    poly = 3.0 * _C3 + b2 * poly
    return _C1 + b2 * poly


@jit
def _series_curvature(b):
    """``L''(b)`` from the Taylor series (``|b| < SERIES_LIMIT``)."""
    b2 = b * b
    poly = 17.0 * 16.0 * _C17 + b2 * 19.0 * 18.0 * _C19
    poly = 15.0 * 14.0 * _C15 + b2 * poly
    poly = 13.0 * 12.0 * _C13 + b2 * poly
    poly = 11.0 * 10.0 * _C11 + b2 * poly
    poly = 9.0 * 8.0 * _C9 + b2 * poly
    poly = 7.0 * 6.0 * _C7 + b2 * poly
    poly = 5.0 * 4.0 * _C5 + b2 * poly
    poly = 3.0 * 2.0 * _C3 + b2 * poly
    return b * poly


@jit
def _hyperbolic(a):
    """``(coth a, csch^2 a)`` for ``a >= SERIES_LIMIT`` from one ``m = expm1(2a)`` (``m = inf``
    for large ``a`` gives ``1, 0``)."""
    m = math.expm1(2.0 * a)
    inverse = 1.0 / m
    return 1.0 + 2.0 * inverse, 4.0 * inverse * (1.0 + inverse)


@jit
def langevin(b):
    """``L(b) = coth(b) - 1/b`` (0 at 0; odd)."""
    a = abs(b)
    if a < SERIES_LIMIT:
        return b * _series(b * b)
    coth, _csch2 = _hyperbolic(a)
    value = coth - 1.0 / a
    return value if b > 0.0 else -value


@jit
def langevin_slope(b):
    """``L'(b) = 1/b^2 - 1/sinh(b)^2`` (1/3 at 0; even; positive)."""
    a = abs(b)
    if a < SERIES_LIMIT:
        return _series_slope(b * b)
    _coth, csch2 = _hyperbolic(a)
    return 1.0 / (a * a) - csch2


@jit
def inverse_langevin_and_slope(x):
    """``(b, L'(b))`` with ``b = L^-1(x)`` for ``0 <= x < 1`` (Pade start, then Halley steps to
    2 ulp; the slope at the last iterate, within an ulp's step of ``b``).

    ``x >= 1`` (the chains' locking stretch) gives ``(inf, 0)``; NaN gives NaN.
    """
    if not (x < 1.0):
        return (math.inf, 0.0) if x >= 1.0 else (math.nan, math.nan)
    if x == 0.0:
        return 0.0, 1.0 / 3.0
    x2 = x * x
    b = x * (3.0 - x2) / (1.0 - x2)
    slope = 1.0 / 3.0
    for _ in range(NEWTON_STEPS):
        if b < SERIES_LIMIT:
            b2 = b * b
            value = b * _series(b2)
            slope = _series_slope(b2)
            curvature = _series_curvature(b)
        else:
            coth, csch2 = _hyperbolic(b)
            inverse = 1.0 / b
            value = coth - inverse
            slope = inverse * inverse - csch2
            curvature = 2.0 * (coth * csch2 - inverse * inverse * inverse)
        residual = value - x
        newton = residual / slope
        step = newton / (1.0 - 0.5 * newton * curvature / slope)  # Halley
        b -= step
        if abs(step) <= 4.4e-16 * abs(b):
            break
    return b, slope


@jit
def inverse_langevin(x):
    """``b = L^-1(x)`` for ``0 <= x < 1`` (:func:`inverse_langevin_and_slope`).

    ``x >= 1`` (the chains' locking stretch) gives ``inf``; NaN gives NaN.
    """
    return inverse_langevin_and_slope(x)[0]


@jit
def log_sinhc(b):
    """``log(sinh(b) / b)`` (0 at 0), without overflow for large ``b``."""
    a = abs(b)
    if a < SERIES_LIMIT:
        b2 = b * b
        # sinh(b)/b - 1 = b^2/3! + b^4/5! + ... (the terms fall like 1/(2n+1)!: 6 terms to 1e-17)
        t = b2 * (
            1.0 / 6.0
            + b2 * (1.0 / 120.0 + b2 * (1.0 / 5040.0 + b2 * (1.0 / 362880.0 + b2 * (1.0 / 39916800.0 + b2 / 6227020800.0))))
        )
        return math.log1p(t)
    return a + math.log1p(-math.exp(-2.0 * a)) - math.log(2.0 * a)
