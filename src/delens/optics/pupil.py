"""The pupil function ``exp(2 pi i W)`` of the rotationally symmetric pupil: the wavefront as a
Legendre series in ``u = rho^2`` and the exact Strehl ratio ``|<exp(2 pi i W)>|^2`` (numba).

``W`` (waves) is known at the Gauss-Legendre pupil rays (:func:`delens.optics.wavefront.gauss_pupil`,
nodes in ``u``). Its interpolant there is the Legendre series of degree ``N - 1`` in
``x = 2u - 1``, the coefficients by the discrete projection (exact for a polynomial of degree
below ``N``). The pupil average of ``exp(2 pi i W)`` is a composite 16-point Gauss-Legendre rule
in ``u`` over ``K`` equal panels, ``K`` chosen from an upper bound of the slope
``|dW/du| <= sum_k |c_k| k (k + 1)`` so that the phase changes by at most ``PANEL_WAVES`` waves
over a panel; a 16-point rule integrates ``exp(2 pi i a u)`` over a panel with a 2-wave change to
~5e-16 (4 waves: 6e-11), so the quadrature error is at rounding and the error of the Strehl
ratio is that of the interpolant (:func:`strehl_error_bound`).

The Strehl ratio defined this way is the scalar one of a uniformly illuminated entrance pupil
(pupil coordinate ``rho = h / h_max``, uniform amplitude; the pupil's distortion and
apodization between entrance and exit pupil are not modelled), the lens-design programs' usual
definition: the peak of the PSF at the reference sphere's centre over the unaberrated peak.
"""

from __future__ import annotations

import math

import numpy as np

from delens.optics.compiled import jit
from delens.optics.wavefront import aberrations

#: The panel rule: 16-point Gauss-Legendre on (0, 1), weights summing to 1.
_x, _w = np.polynomial.legendre.leggauss(16)
PANEL_NODES = 0.5 * (_x + 1.0)
PANEL_WEIGHTS = 0.5 * _w
#: Largest change of the wavefront (waves) over one panel, and the most panels.
PANEL_WAVES = 2.0
MAX_PANELS = 8192


@jit
def legendre_series(values, rho, weights, out):
    """Fill ``out[k]`` with the Legendre coefficients (in ``x = 2 rho^2 - 1``) of ``values`` at
    the Gauss pupil nodes ``rho`` (weights summing to 1)."""
    n = values.shape[0]
    for k in range(n):
        out[k] = 0.0
    for j in range(n):
        x = 2.0 * rho[j] * rho[j] - 1.0
        w = weights[j] * values[j]
        previous = 1.0
        current = x
        out[0] += w
        if n > 1:
            out[1] += 3.0 * w * x
        for k in range(2, n):
            following = ((2.0 * k - 1.0) * x * current - (k - 1.0) * previous) / k
            previous = current
            current = following
            out[k] += (2.0 * k + 1.0) * w * current


#: The three-term recurrence ``P_k = A_k x P_{k-1} - B_k P_{k-2}`` (``A_k = (2k - 1)/k``,
#: ``B_k = (k - 1)/k``) as tables: no division in the evaluation loops.
RECURRENCE_SIZE = 513
_k = np.arange(RECURRENCE_SIZE, dtype=np.float64)
_k[0] = 1.0
RECURRENCE_A = (2.0 * _k - 1.0) / _k
RECURRENCE_B = (_k - 1.0) / _k


@jit
def series_value(coefficients, u):
    """The Legendre series at ``u = rho^2`` (forward three-term recurrence)."""
    x = 2.0 * u - 1.0
    n = coefficients.shape[0]
    total = coefficients[0]
    if n == 1:
        return total
    previous = 1.0
    current = x
    total += coefficients[1] * x
    for k in range(2, n):
        following = RECURRENCE_A[k] * x * current - RECURRENCE_B[k] * previous
        previous = current
        current = following
        total += coefficients[k] * current
    return total


@jit
def series_values(coefficients, u, out, previous, current):
    """``out[j]``: the Legendre series at ``u[j]`` (the recurrence of :func:`series_value`,
    the points in the inner loop so that it vectorises); ``previous``, ``current``: scratch of
    ``u``'s size."""
    n = coefficients.shape[0]
    m = u.shape[0]
    for j in range(m):
        x = 2.0 * u[j] - 1.0
        previous[j] = 1.0
        current[j] = x
        out[j] = coefficients[0] + (coefficients[1] * x if n > 1 else 0.0)
    for k in range(2, n):
        a = RECURRENCE_A[k]
        b = RECURRENCE_B[k]
        c = coefficients[k]
        for j in range(m):
            following = a * (2.0 * u[j] - 1.0) * current[j] - b * previous[j]
            previous[j] = current[j]
            current[j] = following
            out[j] += c * following


@jit
def slope_bound(coefficients):
    """An upper bound of ``|dW/du|`` on [0, 1]: ``|P_k'| <= k (k + 1) / 2`` and ``dx/du = 2``."""
    bound = 0.0
    for k in range(1, coefficients.shape[0]):
        bound += abs(coefficients[k]) * k * (k + 1.0)
    return bound


@jit
def panel_count(coefficients):
    """Panels of the pupil rule: at most ``PANEL_WAVES`` of wavefront change per panel; 0 where
    that takes more than ``MAX_PANELS`` (a slope bound over ``MAX_PANELS * PANEL_WAVES`` waves)."""
    bound = slope_bound(coefficients)
    if not bound <= MAX_PANELS * PANEL_WAVES:
        return 0
    return max(int(math.ceil(bound / PANEL_WAVES)), 1)


@jit
def pupil_mean(coefficients, panels):
    """``(Re, Im)`` of the area average ``<exp(2 pi i W)> = int_0^1 exp(2 pi i W(u)) du``."""
    real = 0.0
    imaginary = 0.0
    width = 1.0 / panels
    nodes = PANEL_NODES.shape[0]
    u = np.empty(nodes)
    w = np.empty(nodes)
    previous = np.empty(nodes)
    current = np.empty(nodes)
    for p in range(panels):
        for j in range(nodes):
            u[j] = (p + PANEL_NODES[j]) * width
        series_values(coefficients, u, w, previous, current)
        for j in range(nodes):
            phase = 2.0 * math.pi * w[j]
            real += PANEL_WEIGHTS[j] * math.cos(phase)
            imaginary += PANEL_WEIGHTS[j] * math.sin(phase)
    return real * width, imaginary * width


@jit
def strehl_ratio(coefficients):
    """The exact Strehl ratio ``|<exp(2 pi i W)>|^2`` of the series (waves); NaN where the rule
    would need more than ``MAX_PANELS`` panels (not computed)."""
    panels = panel_count(coefficients)
    if panels == 0:
        return math.nan
    real, imaginary = pupil_mean(coefficients, panels)
    return real * real + imaginary * imaginary


@jit
def strehl_error_bound(strehl, wavefront_error):
    """Error of the Strehl ratio from a wavefront error of at most ``wavefront_error`` waves:
    ``|A - A'| <= 2 pi delta`` for the pupil means, so ``|S - S'| <= 2 pi delta (2 sqrt(S) + 2 pi delta)``."""
    d = 2.0 * math.pi * wavefront_error
    return d * (2.0 * math.sqrt(max(strehl, 0.0)) + d)


#: Steps of the focus scan for the largest Strehl ratio: at most ``SCAN_WAVES`` of defocus at the
#: pupil edge between scan points, but at most ``MAX_SCAN`` points (a bracket of more than 32
#: waves of edge defocus, a lens with several waves of aberration, is scanned more coarsely and
#: a narrow peak between the points can be missed); then golden-section iterations.
SCAN_WAVES = 0.5
MAX_SCAN = 65
GOLDEN_ITERATIONS = 50


@jit
def strehl_at_focus(gauss_rays, chief_path, focus, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients):
    """The exact Strehl ratio against the reference sphere centred at ``focus`` (NaN if a ray
    misses that sphere); ``values`` and ``coefficients`` are scratch of the pupil's size."""
    aberrations(gauss_rays, chief_path, focus, vertex, medium_index, values)
    for i in range(values.shape[0]):
        values[i] /= wavelength_mm
        if not math.isfinite(values[i]):
            return math.nan
    legendre_series(values, rho, weights, coefficients)
    return strehl_ratio(coefficients)


@jit
def max_strehl(gauss_rays, chief_path, low, high, edge_rate, vertex, medium_index, wavelength_mm, rho, weights, seed, seed_value):
    """``(S, focus)``: the largest exact Strehl ratio over foci in ``[low, high]`` and where it is.

    A scan at ``SCAN_WAVES / edge_rate`` (``edge_rate``: waves of defocus at the pupil edge per
    unit of focus shift) and the focus ``seed`` (whose Strehl ratio ``seed_value`` is known: the
    least-RMS focus, so that the result is never below it), then golden-section search within a
    scan step of the best of them (the Strehl ratio is flat at its maximum: its value is found
    to rounding, its focus to about ``sqrt(eps)`` relative)."""
    count = rho.shape[0]
    values = np.empty(count)
    coefficients = np.empty(count)
    points = MAX_SCAN
    if edge_rate > 0.0 and math.isfinite(edge_rate):
        points = min(MAX_SCAN, max(3, int(math.ceil((high - low) * edge_rate / SCAN_WAVES)) + 1))
    step = (high - low) / (points - 1)
    best = -1.0
    best_focus = math.nan
    for j in range(points):
        focus = low + j * step
        s = strehl_at_focus(
            gauss_rays, chief_path, focus, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients
        )
        if math.isfinite(s) and s > best:
            best = s
            best_focus = focus
    if math.isfinite(seed_value) and seed_value >= best:
        best = seed_value
        best_focus = seed
    if not math.isfinite(best_focus):
        return math.nan, math.nan
    golden = 0.5 * (math.sqrt(5.0) - 1.0)
    a = max(low, best_focus - step)
    b = min(high, best_focus + step)
    c = b - golden * (b - a)
    d = a + golden * (b - a)
    fc = strehl_at_focus(gauss_rays, chief_path, c, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients)
    fd = strehl_at_focus(gauss_rays, chief_path, d, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients)
    for _ in range(GOLDEN_ITERATIONS):
        if not (abs(b - a) > 1e-13 * (abs(a) + abs(b))):
            break
        if fc > fd or not math.isfinite(fd):
            b, d, fd = d, c, fc
            c = b - golden * (b - a)
            fc = strehl_at_focus(
                gauss_rays, chief_path, c, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients
            )
        else:
            a, c, fc = c, d, fd
            d = a + golden * (b - a)
            fd = strehl_at_focus(
                gauss_rays, chief_path, d, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients
            )
    for focus, s in ((c, fc), (d, fd)):
        if math.isfinite(s) and s > best:
            best = s
            best_focus = focus
    return best, best_focus
