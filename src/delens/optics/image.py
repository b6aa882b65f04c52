"""The diffraction image of the rotationally symmetric pupil ``P = exp(2 pi i W(rho^2))``: the
OTF (MTF), the PSF and its encircled energy (numba).

Units: the pupil radius is 1, the normalised frequency ``nu = f / f_c`` with the cut-off
``f_c = 2 NA / lambda``, the image radius ``r`` in ``lambda / NA``, ``NA`` the image-space
numerical aperture. ``W`` is the Legendre series of :mod:`delens.optics.pupil`.

**OTF**: the autocorrelation of the pupil over the overlap of two unit disks centred at
``(-nu, 0)`` and ``(nu, 0)``, over the disk's area ``pi``; by the two mirror symmetries it is
real and

    OTF(nu) = (4 / pi) Re int_0^{arccos nu} int_0^1 sin^2(phi) P(rho_1) conj(P(rho_2)) ds dphi,

with ``x + nu = cos(phi)``, ``y = s sin(phi)``, ``rho_1^2 = cos^2 phi + s^2 sin^2 phi`` and
``rho_2^2 = (cos phi - 2 nu)^2 + s^2 sin^2 phi`` (the lens-shaped overlap mapped onto a
rectangle; the integrand is smooth, no edge singularity). For ``W = 0`` it is
``(2/pi)(arccos nu - nu sqrt(1 - nu^2))``. The phase ``2 pi (W(rho_1^2) - W(rho_2^2))``
changes by at most ``G`` waves per unit pupil length, ``G = 2 nu max ||Hessian of W||`` (the
Hessian of ``W(x^2 + y^2)`` has the eigenvalues ``2 W'`` and ``2 W' + 4 u W''``): by at most
``G arccos(nu)`` over ``phi`` and, at a given ``phi``, by ``G sin(phi)`` over ``s``. A tensor
Gauss-Legendre rule, each factor's order following its change
(:func:`delens.optics.pupil.rule_for`; the ``s`` rule chosen per ``phi`` node). The reference
rule (:func:`otf_reference`, the check): 16-point panels of at most ``PANEL_WAVES``,
``ceil(G / PANEL_WAVES)`` in ``s`` by ``ceil(G arccos(nu) / PANEL_WAVES)`` in ``phi``. The
derivatives' maxima are sampled at ``DERIVATIVE_SAMPLES`` points of ``u`` (with a margin).

**PSF**: the amplitude ``U(r) = 2 int_0^1 P(rho) J0(2 pi r rho) rho d rho`` (Hankel transform;
``U(0) = 1`` unaberrated, ``|U(0)|^2`` the Strehl ratio), a composite Gauss rule in ``rho``
whose panels hold at most ``PANEL_WAVES`` cycles of ``P`` and of ``J0`` together. By Parseval
the total energy is ``int |U|^2 2 pi r dr = 1 / pi``, so the encircled energy is
``EE(r) = pi int_0^r |U|^2 2 pi r' dr'`` (Airy: ``1 - J0(2 pi r)^2 - J1(2 pi r)^2``). ``|U|^2``
is band-limited (no frequency above 2 in ``r``): it is integrated outward with 8-point Gauss
rules over steps of ``EE_STEP`` and the radius of a given energy is root-found (Newton on the
energy, whose derivative is ``2 pi^2 r |U|^2``, safeguarded by bisection) inside the step where
it is reached.
"""

from __future__ import annotations

import math

import numpy as np

from delens.optics.bessel import bessel_j0
from delens.optics.compiled import jit
from delens.optics.pupil import (
    MAX_PANELS,
    PANEL_NODES,
    PANEL_WAVES,
    PANEL_WEIGHTS,
    RULE_NODES,
    RULE_ORDERS,
    RULE_START,
    RULE_WEIGHTS,
    rule_for,
    series_value,
    series_values,
)

#: The OTF rule's work limit: where the phase difference changes by more than ``OTF_MAX_WAVES``
#: waves across the pupil (a lens tens of waves from the diffraction limit) the OTF is NaN, not
#: computed (``MtfStatus.OVER_WORK_LIMIT``), rather than computed with an error that is not
#: controlled or at a cost of seconds; the work is then at most 512 x 512 points (two 256-point
#: panels for the ``OTF_MAX_WAVES`` in ``s``, two for ``pi/2`` times that in ``phi``; ``rule_for``).
OTF_MAX_WAVES = 96.0
#: Samples of u for the maxima of W' and W'', and the margin on them.
DERIVATIVE_SAMPLES = 129
DERIVATIVE_MARGIN = 1.25
#: Steps of the encircled-energy integration (in lambda/NA) and its 8-point Gauss rule.
EE_STEP = 0.25
_x, _w = np.polynomial.legendre.leggauss(8)
EE_NODES = 0.5 * (_x + 1.0)
EE_WEIGHTS = 0.5 * _w
ROOT_ITERATIONS = 60

#: What each MTF status means, in words.
MTF_STATUS_MESSAGES = {
    "computed": "computed",
    "not_requested": "not computed: no MTF frequency was asked for (mtf_cpmm in a scene, mtf_frequencies_cpmm in the API)",
    "not_traced": "not computed: the optics did not converge (see the optics status)",
    "over_work_limit": (
        f"not computed: the pupil's phase difference at this frequency changes by more than {OTF_MAX_WAVES:g} "
        "waves across the pupil (the OTF rule's work limit; a lens tens of waves from the diffraction limit)"
    ),
    "afocal": "not computed: a flat membrane has no image plane",
}


@jit
def series_derivatives(coefficients, u):
    """``(W, dW/du, d2W/du2)`` of the Legendre series at ``u`` (recurrences for ``P_k``,
    ``P_k' `` and ``P_k''``, in ``x = 2u - 1``)."""
    x = 2.0 * u - 1.0
    n = coefficients.shape[0]
    p0, p1 = 1.0, x
    d0, d1 = 0.0, 1.0
    s0, s1 = 0.0, 0.0
    value = coefficients[0]
    slope = 0.0
    curvature = 0.0
    if n > 1:
        value += coefficients[1] * p1
        slope += coefficients[1] * d1
    for k in range(1, n - 1):
        p2 = ((2.0 * k + 1.0) * x * p1 - k * p0) / (k + 1.0)
        d2 = d0 + (2.0 * k + 1.0) * p1
        s2 = s0 + (2.0 * k + 1.0) * d1
        value += coefficients[k + 1] * p2
        slope += coefficients[k + 1] * d2
        curvature += coefficients[k + 1] * s2
        p0, p1 = p1, p2
        d0, d1 = d1, d2
        s0, s1 = s1, s2
    return value, 2.0 * slope, 4.0 * curvature


@jit
def derivative_maxima(coefficients):
    """``(max |W'(u)|, max Hessian norm)`` over the pupil, sampled, with ``DERIVATIVE_MARGIN``."""
    slope = 0.0
    hessian = 0.0
    for i in range(DERIVATIVE_SAMPLES):
        u = i / (DERIVATIVE_SAMPLES - 1.0)
        _w, d1, d2 = series_derivatives(coefficients, u)
        slope = max(slope, abs(d1))
        hessian = max(hessian, abs(2.0 * d1), abs(2.0 * d1 + 4.0 * u * d2))
    return DERIVATIVE_MARGIN * slope, DERIVATIVE_MARGIN * hessian


@jit
def _panels(waves):
    return min(max(int(math.ceil(waves / PANEL_WAVES)), 1), MAX_PANELS)


@jit
def otf(coefficients, nu, hessian):
    """The OTF at the normalised frequency ``0 <= nu <= 1`` (``hessian``: from
    :func:`derivative_maxima`); 0 at and above the cut-off; NaN where it would need more than
    ``OTF_MAX_WAVES`` (the work limit).

    The phase difference changes by at most ``G = 2 nu hessian`` waves per unit pupil length:
    by at most ``G arccos(nu)`` over ``phi`` (``|d(x, y)/d phi| <= 1``) and, at a node ``phi``,
    by at most ``G sin(phi)`` over ``s`` (``y = s sin(phi)``); each of the two rules is the one
    of :func:`delens.optics.pupil.rule_for` for its change (the ``s`` rule chosen per ``phi``
    node)."""
    if nu >= 1.0:
        return 0.0
    if nu <= 0.0:
        return 1.0
    top = math.acos(nu)
    gradient = 2.0 * nu * hessian
    if gradient > OTF_MAX_WAVES:
        return math.nan  # beyond the work limit: not computed (see OTF_MAX_WAVES)
    rule_phi, panels_phi = rule_for(gradient * top)
    nodes_phi = RULE_ORDERS[rule_phi]
    start_phi = RULE_START[rule_phi]
    width_phi = top / panels_phi
    widest, _panels = rule_for(gradient)
    size = 2 * RULE_ORDERS[widest]
    # One s-panel's two pupil points per node, evaluated together (series_values vectorises).
    u = np.empty(size)
    w = np.empty(size)
    previous = np.empty(size)
    current = np.empty(size)
    total = 0.0
    for a in range(panels_phi):
        for i in range(nodes_phi):
            phi = (a + RULE_NODES[start_phi + i]) * width_phi
            c = math.cos(phi)
            s_phi = math.sin(phi)
            weight_phi = RULE_WEIGHTS[start_phi + i] * width_phi * s_phi * s_phi
            rule_s, panels_s = rule_for(gradient * s_phi)
            nodes = RULE_ORDERS[rule_s]
            start = RULE_START[rule_s]
            inner = 0.0
            for b in range(panels_s):
                for j in range(nodes):
                    s = (b + RULE_NODES[start + j]) / panels_s
                    y2 = (s * s_phi) ** 2
                    u[j] = c * c + y2
                    u[nodes + j] = (c - 2.0 * nu) ** 2 + y2
                series_values(coefficients, u[: 2 * nodes], w[: 2 * nodes], previous[: 2 * nodes], current[: 2 * nodes])
                for j in range(nodes):
                    inner += RULE_WEIGHTS[start + j] * math.cos(2.0 * math.pi * (w[j] - w[nodes + j]))
            total += weight_phi * inner / panels_s
    return 4.0 / math.pi * total


@jit
def otf_reference(coefficients, nu, hessian):
    """:func:`otf` by the reference rule: 16-point panels of at most ``PANEL_WAVES`` of change of
    the phase difference, ``ceil(G / PANEL_WAVES)`` in ``s`` and ``ceil(G arccos(nu) / PANEL_WAVES)``
    in ``phi`` (``G`` its gradient bound); the check of :func:`otf`."""
    if nu >= 1.0:
        return 0.0
    if nu <= 0.0:
        return 1.0
    top = math.acos(nu)
    gradient = 2.0 * nu * hessian
    if gradient > OTF_MAX_WAVES:
        return math.nan  # beyond the work limit: not computed (see OTF_MAX_WAVES)
    panels_s = _panels(gradient)
    panels_phi = _panels(gradient * top)
    total = 0.0
    nodes = PANEL_NODES.shape[0]
    # One s-panel's two pupil points per node, evaluated together (series_values vectorises).
    u = np.empty(2 * nodes)
    w = np.empty(2 * nodes)
    previous = np.empty(2 * nodes)
    current = np.empty(2 * nodes)
    for a in range(panels_phi):
        for i in range(nodes):
            phi = (a + PANEL_NODES[i]) * top / panels_phi
            c = math.cos(phi)
            s_phi = math.sin(phi)
            weight_phi = PANEL_WEIGHTS[i] * top / panels_phi * s_phi * s_phi
            inner = 0.0
            for b in range(panels_s):
                for j in range(nodes):
                    s = (b + PANEL_NODES[j]) / panels_s
                    y2 = (s * s_phi) ** 2
                    u[j] = c * c + y2
                    u[nodes + j] = (c - 2.0 * nu) ** 2 + y2
                series_values(coefficients, u, w, previous, current)
                for j in range(nodes):
                    inner += PANEL_WEIGHTS[j] * math.cos(2.0 * math.pi * (w[j] - w[nodes + j]))
            total += weight_phi * inner / panels_s
    return 4.0 / math.pi * total


@jit
def pupil_table(coefficients, panels, rho, weights, real, imaginary):
    """The pupil function at the nodes of a composite Gauss rule in ``rho`` on (0, 1):
    ``rho``, ``weights`` (times ``2 rho``, so that ``sum weights P J0`` is ``U``), ``Re P``,
    ``Im P``; arrays of ``16 panels`` entries."""
    nodes = PANEL_NODES.shape[0]
    for p in range(panels):
        for j in range(nodes):
            k = p * nodes + j
            x = (p + PANEL_NODES[j]) / panels
            rho[k] = x
            weights[k] = 2.0 * x * PANEL_WEIGHTS[j] / panels
            phase = 2.0 * math.pi * series_value(coefficients, x * x)
            real[k] = math.cos(phase)
            imaginary[k] = math.sin(phase)


@jit
def psf_intensity(r, rho, weights, real, imaginary):
    """``|U(r)|^2`` from a pupil table (``U(0) = 1`` for the unaberrated pupil)."""
    a = 0.0
    b = 0.0
    for k in range(rho.shape[0]):
        j = weights[k] * bessel_j0(2.0 * math.pi * r * rho[k])
        a += j * real[k]
        b += j * imaginary[k]
    return a * a + b * b


@jit
def _ring_energy(low, high, rho, weights, real, imaginary):
    """``pi int_low^high |U|^2 2 pi r dr`` by the 8-point Gauss rule."""
    total = 0.0
    for i in range(EE_NODES.shape[0]):
        r = low + (high - low) * EE_NODES[i]
        total += EE_WEIGHTS[i] * psf_intensity(r, rho, weights, real, imaginary) * 2.0 * math.pi * r
    return math.pi * (high - low) * total


@jit
def pupil_for_radius(coefficients, radius_limit):
    """A pupil table (:func:`pupil_table`) fine enough for the PSF out to ``radius_limit``."""
    slope, _hessian = derivative_maxima(coefficients)
    panels = _panels(2.0 * slope + radius_limit)
    size = panels * PANEL_NODES.shape[0]
    rho = np.empty(size)
    weights = np.empty(size)
    real = np.empty(size)
    imaginary = np.empty(size)
    pupil_table(coefficients, panels, rho, weights, real, imaginary)
    return rho, weights, real, imaginary


@jit
def encircled_energy(coefficients, radius):
    """The fraction of the energy within ``radius`` (``lambda / NA``)."""
    rho, weights, real, imaginary = pupil_for_radius(coefficients, radius)
    energy = 0.0
    low = 0.0
    while low < radius:
        high = min(low + EE_STEP, radius)
        energy += _ring_energy(low, high, rho, weights, real, imaginary)
        low = high
    return energy


@jit
def encircled_energy_radii(coefficients, fractions, radius_limit, out):
    """``out[i]``: the radius (``lambda / NA``) holding ``fractions[i]`` of the energy
    (increasing fractions); NaN where it is not reached within ``radius_limit``."""
    for i in range(fractions.shape[0]):
        out[i] = math.nan
    rho, weights, real, imaginary = pupil_for_radius(coefficients, radius_limit)
    energy = 0.0
    low = 0.0
    target = 0
    while low < radius_limit and target < fractions.shape[0]:
        high = min(low + EE_STEP, radius_limit)
        ring = _ring_energy(low, high, rho, weights, real, imaginary)
        while target < fractions.shape[0] and energy + ring >= fractions[target]:
            # Newton on E(r) - fraction (E' = 2 pi^2 r |U|^2), kept inside the bracket [a, b]
            # (a bisection step where Newton leaves it).
            a, b = low, high
            r = low + (fractions[target] - energy) / ring * (high - low) if ring > 0.0 else high
            for _ in range(ROOT_ITERATIONS):
                excess = energy + _ring_energy(low, r, rho, weights, real, imaginary) - fractions[target]
                if excess > 0.0:
                    b = r
                else:
                    a = r
                rate = 2.0 * math.pi * math.pi * r * psf_intensity(r, rho, weights, real, imaginary)
                following = r - excess / rate if rate > 0.0 else 0.5 * (a + b)
                if not (a < following < b):
                    following = 0.5 * (a + b)
                if abs(following - r) <= 1e-12 * r or b - a <= 1e-12 * b:
                    r = following
                    break
                r = following
            out[target] = r
            target += 1
        energy += ring
        low = high
