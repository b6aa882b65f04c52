"""The pupil function ``exp(2 pi i W)`` of the rotationally symmetric pupil: the wavefront as a
Legendre series in ``u = rho^2`` and the exact Strehl ratio ``|<exp(2 pi i W)>|^2`` (numba).

``W`` (waves) is known at the Gauss-Legendre pupil rays (:func:`delens.optics.wavefront.gauss_pupil`,
nodes in ``u``). Its interpolant there is the Legendre series of degree ``N - 1`` in
``x = 2u - 1``, the coefficients by the discrete projection (exact for a polynomial of degree
below ``N``). The pupil average of ``exp(2 pi i W)`` is a Gauss-Legendre rule in ``u`` whose
order follows the phase's change: from an upper bound ``M`` of the change of ``W`` over (0, 1)
(the slope bound ``|dW/du| <= sum_k |c_k| k (k + 1)``), the lowest order of ``RULE_ORDERS``
whose capacity ``RULE_WAVES`` holds ``M`` waves, or equal panels of the highest order beyond it
(:func:`rule_for`). The capacities (about 3.4 nodes per wave for the high orders, against 8 for
16-point panels of 2 waves) are where a rule integrates ``exp(2 pi i p)`` for random polynomials
``p`` of degree up to 15 whose slope bound is the capacity to ~1e-13 (the high orders) and below
the 16-point panels' error at the same change (the low orders); checked against the 16-point,
2-wave panels (:func:`pupil_mean`, the reference rule) on the pupils of strongly aberrated
lenses (``tests/test_optics_rules.py``, ``docs/optics.md``).

The Strehl ratio defined this way is the scalar one of a uniformly illuminated entrance pupil
(pupil coordinate ``rho = h / h_max``, uniform amplitude; the pupil's distortion and
apodization between entrance and exit pupil are not modelled), the lens-design programs' usual
definition: the peak of the PSF at the reference sphere's centre over the unaberrated peak.
"""

from __future__ import annotations

import math

import numpy as np

from delens._core.material import jit_separate
from delens.optics.compiled import jit
from delens.optics.wavefront import aberrations

#: The reference rule: 16-point Gauss-Legendre panels on (0, 1), weights summing to 1, at most
#: ``PANEL_WAVES`` waves of change per panel, at most ``MAX_PANELS`` panels.
_x, _w = np.polynomial.legendre.leggauss(16)
PANEL_NODES = 0.5 * (_x + 1.0)
PANEL_WEIGHTS = 0.5 * _w
PANEL_WAVES = 2.0
MAX_PANELS = 8192
#: The most change of the wavefront (waves, the slope bound) a pupil integral is computed for.
MAX_WAVES = MAX_PANELS * PANEL_WAVES
#: The rules whose order follows the phase's change: Gauss-Legendre of ``RULE_ORDERS[i]`` points
#: integrates at most ``RULE_WAVES[i]`` waves of change (the lowest keeps the reference panel's
#: 2 waves); beyond the last, equal panels of the last. Nodes on (0, 1), weights summing to 1,
#: concatenated (rule ``i`` from ``RULE_START[i]``).
RULE_ORDERS = np.array([16, 32, 48, 64, 96, 128, 192, 256], dtype=np.int64)
RULE_WAVES = np.array([2.0, 5.0, 9.0, 14.0, 24.0, 36.0, 56.0, 76.0])
RULE_START = np.concatenate(([0], np.cumsum(RULE_ORDERS)))
RULE_NODES = np.concatenate([0.5 * (np.polynomial.legendre.leggauss(int(n))[0] + 1.0) for n in RULE_ORDERS])
RULE_WEIGHTS = np.concatenate([0.5 * np.polynomial.legendre.leggauss(int(n))[1] for n in RULE_ORDERS])


@jit
def rule_for(waves):
    """``(rule, panels)``: the lowest-order rule of the table for a phase change of at most
    ``waves`` waves over the interval, or ``panels`` equal panels of the highest order."""
    last = RULE_ORDERS.shape[0] - 1
    for i in range(last + 1):
        if waves <= RULE_WAVES[i]:
            return i, 1
    return last, int(math.ceil(waves / RULE_WAVES[last]))


@jit_separate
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
    """Panels of the reference rule: at most ``PANEL_WAVES`` of wavefront change per panel; 0
    where that takes more than ``MAX_PANELS`` (a slope bound over ``MAX_WAVES`` waves: the pupil
    integral is not computed)."""
    bound = slope_bound(coefficients)
    if not bound <= MAX_WAVES:
        return 0
    return max(int(math.ceil(bound / PANEL_WAVES)), 1)


@jit
def pupil_mean(coefficients, panels):
    """``(Re, Im)`` of the area average ``<exp(2 pi i W)> = int_0^1 exp(2 pi i W(u)) du`` by the
    reference rule (``panels`` 16-point panels)."""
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
def rule_mean(coefficients, rule, panels):
    """``(Re, Im)`` of ``int_0^1 exp(2 pi i W(u)) du`` by ``panels`` equal panels of the rule
    ``rule`` (:func:`rule_for`)."""
    start = RULE_START[rule]
    nodes = RULE_ORDERS[rule]
    real = 0.0
    imaginary = 0.0
    width = 1.0 / panels
    u = np.empty(nodes)
    w = np.empty(nodes)
    previous = np.empty(nodes)
    current = np.empty(nodes)
    for p in range(panels):
        for j in range(nodes):
            u[j] = (p + RULE_NODES[start + j]) * width
        series_values(coefficients, u, w, previous, current)
        for j in range(nodes):
            phase = 2.0 * math.pi * w[j]
            real += RULE_WEIGHTS[start + j] * math.cos(phase)
            imaginary += RULE_WEIGHTS[start + j] * math.sin(phase)
    return real * width, imaginary * width


@jit_separate
def strehl_ratio(coefficients):
    """The exact Strehl ratio ``|<exp(2 pi i W)>|^2`` of the series (waves), by the rule of the
    slope bound (:func:`rule_for`); NaN where the bound exceeds ``MAX_WAVES`` (not computed)."""
    bound = slope_bound(coefficients)
    if not bound <= MAX_WAVES:
        return math.nan
    rule, panels = rule_for(bound)
    real, imaginary = rule_mean(coefficients, rule, panels)
    return real * real + imaginary * imaginary


@jit
def strehl_ratio_reference(coefficients):
    """The exact Strehl ratio by the reference rule (16-point panels of ``PANEL_WAVES``): the
    check of :func:`strehl_ratio`."""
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
#: a narrow peak between the points can be missed); then golden-section steps and Brent's search
#: (:func:`max_strehl`; the reference: golden-section steps to ``1e-13`` relative).
SCAN_WAVES = 0.5
MAX_SCAN = 65
GOLDEN_ITERATIONS = 50
BRENT_ITERATIONS = 100
#: Brent's focus tolerance in waves of defocus at the pupil edge: near its maximum the Strehl
#: ratio falls as ``(pi^2 / 3) d^2`` for a defocus of ``d`` waves (the unaberrated pupil's
#: ``sinc^2``), so ``1e-8`` waves leave it within ~3e-16 of the maximum: below the rounding of
#: ``S`` as a function of the focus itself (the wavefront from optical paths of ~100 mm, whose
#: ulp is ~2e-11 waves: ``S`` scatters by ~5e-13 RMS, up to ~2e-12, about a quadratic fit near its
#: maximum, ``tests/test_optics_rules.py``).
FOCUS_TOLERANCE_WAVES = 1e-8
#: The bracket width (waves of edge defocus) below which the search leaves golden-section steps
#: for Brent's: ``S`` as a function of the edge defocus ``d`` is ``|int_0^1 P(u) exp(2 pi i d u)
#: du|^2`` to first order, the transform of a pupil on (0, 1) squared, band-limited to 1 cycle
#: per wave of ``d``, so its peaks are about half a wave apart and a bracket of 0.1 waves holds one.
HANDOFF_WAVES = 0.1
_GOLDEN_STEP = 0.5 * (3.0 - math.sqrt(5.0))


@jit
def focus_strehl(
    gauss_rays, chief_path, focus, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, reference
):
    """The exact Strehl ratio against the reference sphere centred at ``focus`` (NaN if a ray
    misses that sphere), by the rule (:func:`strehl_ratio`) or, ``reference``, the reference
    rule; ``values`` and ``coefficients`` are scratch of the pupil's size."""
    aberrations(gauss_rays, chief_path, focus, vertex, medium_index, values)
    for i in range(values.shape[0]):
        values[i] /= wavelength_mm
        if not math.isfinite(values[i]):
            return math.nan
    legendre_series(values, rho, weights, coefficients)
    if reference:
        return strehl_ratio_reference(coefficients)
    return strehl_ratio(coefficients)


@jit
def strehl_at_focus(gauss_rays, chief_path, focus, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients):
    """:func:`focus_strehl` by the rule."""
    return focus_strehl(
        gauss_rays, chief_path, focus, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, False
    )


@jit
def _focus_scan(
    gauss_rays, chief_path, low, high, edge_rate, vertex, medium_index, wavelength_mm, rho, weights, seed, seed_value, reference
):
    """``(S, focus, step, evaluations)``: the best of the scan (and of the seed, whose Strehl
    ratio ``seed_value`` is known)."""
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
        s = focus_strehl(
            gauss_rays, chief_path, focus, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, reference
        )
        if math.isfinite(s) and s > best:
            best = s
            best_focus = focus
    if math.isfinite(seed_value) and seed_value >= best:
        best = seed_value
        best_focus = seed
    return best, best_focus, step, points


@jit
def max_strehl(gauss_rays, chief_path, low, high, edge_rate, vertex, medium_index, wavelength_mm, rho, weights, seed, seed_value):
    """``(S, focus, evaluations)``: the largest exact Strehl ratio over foci in ``[low, high]``,
    where it is, and the pupil integrals it took.

    A scan at ``SCAN_WAVES / edge_rate`` (``edge_rate``: waves of defocus at the pupil edge per
    unit of focus shift) and the focus ``seed`` (whose Strehl ratio ``seed_value`` is known: the
    least-RMS focus, so that the result is never below it); then, within a scan step of the best
    of them, the reference path's golden-section steps (the same brackets: on a coarse scan the
    bracket can hold several peaks, and these steps pick the reference's) until the bracket is
    at most ``HANDOFF_WAVES`` of edge defocus wide, then Brent's search (parabolic steps,
    golden-section ones where they fail) in it to ``FOCUS_TOLERANCE_WAVES``."""
    best, x, step, evaluations = _focus_scan(
        gauss_rays, chief_path, low, high, edge_rate, vertex, medium_index, wavelength_mm, rho, weights, seed, seed_value, False
    )
    if not math.isfinite(x):
        return math.nan, math.nan, evaluations
    scan_focus = x
    count = rho.shape[0]
    values = np.empty(count)
    coefficients = np.empty(count)
    rate = edge_rate if edge_rate > 0.0 and math.isfinite(edge_rate) else 0.0
    tolerance = FOCUS_TOLERANCE_WAVES / rate if rate > 0.0 else 0.0
    handoff = HANDOFF_WAVES / rate if rate > 0.0 else 0.0
    a = max(low, x - step)
    b = min(high, x + step)
    # The reference's golden-section steps (max_strehl_reference) down to the hand-off width.
    golden = 0.5 * (math.sqrt(5.0) - 1.0)
    c = b - golden * (b - a)
    d = a + golden * (b - a)
    fc = focus_strehl(gauss_rays, chief_path, c, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, False)
    fd = focus_strehl(gauss_rays, chief_path, d, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, False)
    evaluations += 2
    for _ in range(GOLDEN_ITERATIONS):
        if not (abs(b - a) > handoff and abs(b - a) > 1e-13 * (abs(a) + abs(b))):
            break
        if fc > fd or not math.isfinite(fd):
            b, d, fd = d, c, fc
            c = b - golden * (b - a)
            fc = focus_strehl(
                gauss_rays, chief_path, c, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, False
            )
        else:
            a, c, fc = c, d, fd
            d = a + golden * (b - a)
            fd = focus_strehl(
                gauss_rays, chief_path, d, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, False
            )
        evaluations += 1
    # Brent's method on -S in [a, b] from the better of c, d (R. P. Brent, Algorithms for
    # Minimization without Derivatives, 1973, ch. 5).
    fc = -fc if math.isfinite(fc) else math.inf
    fd = -fd if math.isfinite(fd) else math.inf
    if fc <= fd:
        x, fx, w, fw = c, fc, d, fd
    else:
        x, fx, w, fw = d, fd, c, fc
    v, fv = w, fw
    e = 0.0
    step_taken = 0.0
    for _ in range(BRENT_ITERATIONS):
        middle = 0.5 * (a + b)
        tol1 = 1e-15 * abs(x) + tolerance
        tol2 = 2.0 * tol1
        if abs(x - middle) <= tol2 - 0.5 * (b - a):
            break
        golden_step = True
        if abs(e) > tol1 and math.isfinite(fx) and math.isfinite(fw) and math.isfinite(fv):
            r = (x - w) * (fx - fv)
            q = (x - v) * (fx - fw)
            p = (x - v) * q - (x - w) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            previous = e
            e = step_taken
            if abs(p) < abs(0.5 * q * previous) and p > q * (a - x) and p < q * (b - x):
                step_taken = p / q
                golden_step = False
                if (x + step_taken) - a < tol2 or b - (x + step_taken) < tol2:
                    step_taken = tol1 if middle >= x else -tol1
        if golden_step:
            e = (a - x) if x >= middle else (b - x)
            step_taken = _GOLDEN_STEP * e
        u = x + step_taken if abs(step_taken) >= tol1 else x + (tol1 if step_taken > 0.0 else -tol1)
        s = focus_strehl(
            gauss_rays, chief_path, u, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, False
        )
        evaluations += 1
        fu = -s if math.isfinite(s) else math.inf
        if fu <= fx:
            if u >= x:
                a = x
            else:
                b = x
            v, fv = w, fw
            w, fw = x, fx
            x, fx = u, fu
        else:
            if u < x:
                a = u
            else:
                b = u
            if fu <= fw or w == x:
                v, fv = w, fw
                w, fw = u, fu
            elif fu <= fv or v == x or v == w:
                v, fv = u, fu
    if math.isfinite(fx) and -fx > best:
        return -fx, x, evaluations
    return best, scan_focus, evaluations


@jit
def max_strehl_reference(
    gauss_rays, chief_path, low, high, edge_rate, vertex, medium_index, wavelength_mm, rho, weights, seed, seed_value
):
    """:func:`max_strehl` by the reference path (the scan, then golden-section search to
    ``1e-13`` relative, every pupil integral by the reference rule): its check."""
    best, best_focus, step, evaluations = _focus_scan(
        gauss_rays, chief_path, low, high, edge_rate, vertex, medium_index, wavelength_mm, rho, weights, seed, seed_value, True
    )
    if not math.isfinite(best_focus):
        return math.nan, math.nan, evaluations
    count = rho.shape[0]
    values = np.empty(count)
    coefficients = np.empty(count)
    golden = 0.5 * (math.sqrt(5.0) - 1.0)
    a = max(low, best_focus - step)
    b = min(high, best_focus + step)
    c = b - golden * (b - a)
    d = a + golden * (b - a)
    fc = focus_strehl(gauss_rays, chief_path, c, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, True)
    fd = focus_strehl(gauss_rays, chief_path, d, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, True)
    evaluations += 2
    for _ in range(GOLDEN_ITERATIONS):
        if not (abs(b - a) > 1e-13 * (abs(a) + abs(b))):
            break
        if fc > fd or not math.isfinite(fd):
            b, d, fd = d, c, fc
            c = b - golden * (b - a)
            fc = focus_strehl(
                gauss_rays, chief_path, c, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, True
            )
        else:
            a, c, fc = c, d, fd
            d = a + golden * (b - a)
            fd = focus_strehl(
                gauss_rays, chief_path, d, vertex, medium_index, wavelength_mm, rho, weights, values, coefficients, True
            )
        evaluations += 1
    for focus, s in ((c, fc), (d, fd)):
        if math.isfinite(s) and s > best:
            best = s
            best_focus = focus
    return best, best_focus, evaluations
