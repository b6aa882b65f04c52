"""The Langevin function ``L(b) = coth(b) - 1/b`` and its inverse (numba), for the
Arruda-Boyce 8-chain model (:mod:`delens._core.material`).

``L`` is evaluated from its Taylor series (Bernoulli numbers, ten terms) for ``|b| < 1/2`` and
above from ``coth b = 1 + 2/m``, ``csch^2 b = 4 (1 + m)/m^2`` with ``m = expm1(2|b|)``: one
exponential gives ``L``, ``L'`` and ``L''``. The inverse starts from a piecewise Chebyshev
approximation of ``g = L^-1(x) (1 - x^2) / x`` in ``u = x^2`` (four pieces of degree 8 on
``x < 0.9``; above, ``b0 = 1/(1 - x)``, whose error ``~2 b e^(-2b)/(1 - x)`` is below 5e-8
there), within 1.2e-9 relative of ``L^-1`` (fitted and checked against 40-digit values), and takes
one Halley step on ``L(b) = x`` (cubic convergence: the step leaves an error far below an ulp);
from ``x = 0.95`` (b = 20) on, ``1/(1 - x)`` is exact to an ulp and is returned as it is;
``L'`` at the root is the start's slope moved by the step (``L' + L'' db``, second order in the
step). ``docs/model.md`` (Material) has the measured accuracy.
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
#: The start of the inverse: Chebyshev coefficients (degree 8) of ``g(u) = L^-1(x) (1 - u) / x``,
#: ``u = x^2``, on the :data:`START_PIECES` equal pieces of ``[0, START_U_MAX]`` (piece after
#: piece; fitted to 40-digit values of ``L^-1`` at the Chebyshev points of each piece).
#: From here on ``1/(1 - x)`` is ``L^-1(x)`` to an ulp (its error ``2 b e^(-2b)`` is below 1.7e-16
#: at b = 20) and is returned without a step.
EXACT_START = 0.95
START_PIECES = 4
START_U_MAX = 0.81
START_DEGREE = 8
_START = (
    2.8771430275008476,
    -0.12326444197890125,
    -0.00037729766154366465,
    3.267005777605334e-05,
    2.6381275367548636e-06,
    1.4615302442640992e-07,
    6.46369117435665e-09,
    1.9880038884856418e-10,
    -4.202282501101296e-13,
    2.62952910874082,
    -0.1237130274942626,
    0.0003954882634632586,
    0.00010788726081865235,
    7.3122461179824646e-06,
    3.008715379478526e-07,
    -1.3149306707530423e-09,
    -1.7570781785047172e-09,
    -2.0908660025558576e-10,
    2.390966171545853,
    -0.11310005311361915,
    0.0024903054896723465,
    0.00023364509154550608,
    2.813975669177856e-06,
    -1.5564736249646707e-06,
    -1.9667552125563175e-07,
    -6.463182613571441e-09,
    1.5551998527254775e-09,
    2.191822665216182,
    -0.08467237223399078,
    0.004055624638426219,
    -7.035135002938348e-05,
    -2.7726608606375744e-05,
    2.7428163187902944e-06,
    5.282499989749621e-07,
    -7.104474443389865e-08,
    -1.8019437177093332e-08,
)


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
def _start(x):
    """``L^-1(x)`` within 1.2e-9 relative for ``0 < x < 1`` (the module docstring)."""
    if x >= 0.9:
        return 1.0 / (1.0 - x)
    u = x * x
    width = START_U_MAX / START_PIECES
    piece = min(int(u / width), START_PIECES - 1)
    t = (2.0 * u - (2 * piece + 1) * width) / width
    first = piece * (START_DEGREE + 1)
    b1 = 0.0
    b2 = 0.0
    for k in range(START_DEGREE, 0, -1):  # Clenshaw
        b1, b2 = 2.0 * t * b1 - b2 + _START[first + k], b1
    return x * (t * b1 - b2 + _START[first]) / (1.0 - u)


@jit
def inverse_langevin_and_slope(x):
    """``(b, L'(b))`` with ``b = L^-1(x)`` for ``0 <= x < 1`` (the start, then one Halley step;
    the slope at the root to second order in the step).

    ``x >= 1`` (the chains' locking stretch) gives ``(inf, 0)``; NaN gives NaN.
    """
    if not (x < 1.0):
        return (math.inf, 0.0) if x >= 1.0 else (math.nan, math.nan)
    if x == 0.0:
        return 0.0, 1.0 / 3.0
    b = _start(x)
    if x >= EXACT_START:  # 1/(1 - x) to an ulp: a step would only add the rounding of L(b) - x
        return b, langevin_slope(b)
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
    newton = (value - x) / slope
    step = newton / (1.0 - 0.5 * newton * curvature / slope)  # Halley
    return b - step, slope - curvature * step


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
