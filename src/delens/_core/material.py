"""The membrane's hyperelastic models and the ideal dielectric (eqs 11, 14-16), as numba kernels.

All stresses are nominal stresses over the small-strain shear modulus ``mu``, every stretch
function is of the plane-stress incompressible membrane (``l3 = 1/(l1 l2)``). Gent (eq 16) is
the paper's model; the Gent limit enters as ``inverse_jlim = 1/J_lim`` so that
``inverse_jlim = 0`` is exactly neo-Hookean. The other models (Mooney-Rivlin, Arruda-Boyce
8-chain, Ogden) and the one dispatch point, :func:`membrane_stresses`, follow the Gent kernels;
a material reaches a kernel as a :class:`MaterialParameters` (model code and parameter array).

For ``W = -(J_lim/2) log(1 - I/J_lim)`` with ``I = l1^2 + l2^2 + (l1 l2)^-2 - 3``::

    g  = 1 / (1 - I/J_lim)
    s1 = g (l1 - l1^-3 l2^-2),    s2 = g (l2 - l1^-2 l2^-3)                    (eq 5)

In the actuator the voltage subtracts the Maxwell terms (eq 11 with eqs 14, 15; true field
``e = phi l1 l2``)::

    s1 -= phi^2 l1 l2^2,          s2 -= phi^2 l1^2 l2
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba

from delens._core.codes import Model, Status
from delens._core.langevin import inverse_langevin, inverse_langevin_and_slope, log_sinhc
from delens._core.linking import plain, separate

#: The decorator of every kernel: cached, GIL released, and ``error_model="numpy"`` so that a
#: division by zero gives inf/NaN (then a ``non_finite`` status) instead of raising
#: ZeroDivisionError out of compiled code (extreme designs, e.g. B/A = 1e20).
#: ``no_cfunc_wrapper``: no C-callable wrapper (one per kernel, for passing a kernel as a
#: first-class function, which delens never does: docs/speed.md, the cold compile). Compiled
#: for plain argument types (:func:`delens._core.linking.plain`: no copy per integer literal or
#: IntEnum class).
jit = plain(cache=True, fastmath=False, nogil=True, error_model="numpy", no_cfunc_wrapper=True)
#: The same, compiled once into a library of its own and called by symbol
#: (:mod:`delens._core.linking`): for the kernels that do much work per call (a shot, a Newton
#: solve, a search), whose code numba would otherwise link into, and re-optimise in, every
#: kernel above them.
jit_separate = separate(cache=True, fastmath=False, nogil=True, error_model="numpy", no_cfunc_wrapper=True)
#: The same, inlined by numba into every caller (before LLVM sees it), for the few small kernels
#: on the RHS's path (the stress dispatch, the RHS themselves): a call LLVM does not inline keeps
#: the caller's array arguments' reference counts around it (an atomic increment and decrement
#: each, per RHS evaluation) and keeps the caller from being inlined in turn (docs/speed.md).
jit_inline = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", no_cfunc_wrapper=True, inline="always")


@jit
def gent_invariant(l1, l2):
    """``I = l1^2 + l2^2 + (l1 l2)^-2 - 3`` (eq 16)."""
    return l1 * l1 + l2 * l2 + 1.0 / (l1 * l1 * l2 * l2) - 3.0


@jit
def gent_energy(l1, l2, inverse_jlim):
    """Gent free energy over ``mu`` (eq 16); ``inf`` beyond the limit ``I >= J_lim``."""
    invariant = gent_invariant(l1, l2)
    if inverse_jlim == 0.0:
        return 0.5 * invariant
    if invariant * inverse_jlim >= 1.0:
        return math.inf
    return -0.5 * math.log1p(-invariant * inverse_jlim) / inverse_jlim


@jit
def gent_stresses(l1, l2, inverse_jlim):
    """Gent nominal stresses and their stretch derivatives.

    Returns ``(s1, s2, ds1/dl1, ds1/dl2, ds2/dl2, q)`` where ``q = 1 - I/J_lim``; a finite
    ``q <= 0`` means the stretch is beyond the Gent limit (status ``gent_limit``) and the stresses
    are meaningless there. ``q`` NaN (a NaN stretch, or ``I = inf`` times ``1/J_lim = 0``) or
    ``-inf`` (an overflowed ``I``) is not a Gent limit: the callers report ``non_finite``.
    ``ds2/dl1 = ds1/dl2`` (the stresses derive from one energy).
    """
    inv_l1 = 1.0 / l1
    inv_l2 = 1.0 / l2
    c = inv_l1 * inv_l1 * inv_l2 * inv_l2  # (l1 l2)^-2
    q = 1.0 - (l1 * l1 + l2 * l2 + c - 3.0) * inverse_jlim
    g = 1.0 / q
    a1 = l1 - c * inv_l1
    a2 = l2 - c * inv_l2
    s1 = g * a1
    s2 = g * a2
    two_g2_over_j = 2.0 * g * g * inverse_jlim
    ds1_dl1 = g * (1.0 + 3.0 * c * inv_l1 * inv_l1) + two_g2_over_j * a1 * a1
    ds1_dl2 = g * (2.0 * c * inv_l1 * inv_l2) + two_g2_over_j * a1 * a2
    ds2_dl2 = g * (1.0 + 3.0 * c * inv_l2 * inv_l2) + two_g2_over_j * a2 * a2
    return s1, s2, ds1_dl1, ds1_dl2, ds2_dl2, q


@jit
def actuator_stresses(l1, l2, phi, inverse_jlim):
    """Actuator stresses: Gent minus the Maxwell terms of the ideal dielectric (eq 11).

    Returns ``(s1, s2, ds1/dl1, ds1/dl2, ds2/dl2, q)`` at voltage ``phi`` (over
    ``H sqrt(mu/eps)``). Derivatives are at fixed voltage; ``ds2/dl1 = ds1/dl2``.
    """
    s1, s2, s11, s12, s22, q = gent_stresses(l1, l2, inverse_jlim)
    phi2 = phi * phi
    s1 -= phi2 * l1 * l2 * l2
    s2 -= phi2 * l1 * l1 * l2
    s11 -= phi2 * l2 * l2
    s12 -= 2.0 * phi2 * l1 * l2
    s22 -= phi2 * l1 * l1
    return s1, s2, s11, s12, s22, q


@jit
def actuator_energy(l1, l2, phi, inverse_jlim):
    """Free energy of the actuator at fixed voltage over ``mu``: ``W - phi^2 (l1 l2)^2 / 2``.

    Its stretch derivatives are the stresses of :func:`actuator_stresses` (eqs 11, 15).
    """
    return gent_energy(l1, l2, inverse_jlim) - 0.5 * phi * phi * (l1 * l2) ** 2


# --- The models beyond Gent, and the dispatch ------------------------------------------------
#
# Each model is one stress function ``(l1, l2, parameters) -> (s1, s2, ds1/dl1, ds1/dl2,
# ds2/dl2, q)`` and one energy function ``(l1, l2, parameters) -> W / mu``, plus one row of
# :data:`delens.materials.MODELS` (its name and how its constants become ``parameters``). ``q``
# is the margin to the model's locking limit (Gent ``1 - I/J_lim``, Arruda-Boyce
# ``1 - lambda_bar/lambda_L``; 1 for the models without one): a finite ``q <= 0`` is a locked
# state, a NaN or -inf ``q`` a non-finite one (as for Gent).

#: Length of a material's parameter array (Ogden's three terms take 7).
MATERIAL_PARAMETERS = 8  # record_material spells the eight out
#: Most Ogden terms.
MAX_OGDEN_TERMS = 3

#: A material as the kernels take it: the model code and its parameters (dimensionless, moduli
#: over ``mu``; :data:`delens.materials.MODELS` says what each entry is), a tuple of
#: :data:`MATERIAL_PARAMETERS` floats. A tuple, not an array: an array carries a reference count,
#: which every call the record passes through (each RHS evaluation, each stage) would raise and
#: lower by atomic operations (issue 21: 2.5x the Gent path's time). Build one with
#: :func:`material_parameters` (Python) or :func:`record_material` (a ``MATERIAL_DTYPE`` record).
MaterialParameters = namedtuple("MaterialParameters", ("model", "parameters"))


def material_parameters(model, parameters) -> MaterialParameters:
    """The kernels' :class:`MaterialParameters` of a model code and up to
    :data:`MATERIAL_PARAMETERS` parameters (the rest zero), from Python."""
    values = tuple(float(p) for p in parameters)
    if len(values) > MATERIAL_PARAMETERS:
        raise ValueError(f"a material takes at most {MATERIAL_PARAMETERS} parameters, got {len(values)}")
    return MaterialParameters(int(model), values + (0.0,) * (MATERIAL_PARAMETERS - len(values)))


@jit
def record_material(record):
    """The :class:`MaterialParameters` of a ``MATERIAL_DTYPE`` record (inside a kernel)."""
    p = record.parameters
    return MaterialParameters(record.model, (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]))


@jit
def mooney_rivlin_energy(l1, l2, parameters):
    """``W/mu = c1 (I1 - 3) + c2 (I2 - 3)``, ``I2 = l1^-2 + l2^-2 + (l1 l2)^2``; ``c1 + c2 = 1/2``."""
    c1 = parameters[0]
    c2 = parameters[1]
    i1 = l1 * l1 + l2 * l2 + 1.0 / (l1 * l1 * l2 * l2)
    i2 = 1.0 / (l1 * l1) + 1.0 / (l2 * l2) + l1 * l1 * l2 * l2
    return c1 * (i1 - 3.0) + c2 * (i2 - 3.0)


@jit
def mooney_rivlin_stresses(l1, l2, parameters):
    """Mooney-Rivlin stresses: ``s1 = 2 c1 (l1 - l1^-3 l2^-2) + 2 c2 (l1 l2^2 - l1^-3)`` (and
    ``1 <-> 2``), with their derivatives; ``q = 1`` (no locking), NaN for a non-finite state."""
    c1 = parameters[0]
    c2 = parameters[1]
    inv_l1 = 1.0 / l1
    inv_l2 = 1.0 / l2
    c = inv_l1 * inv_l1 * inv_l2 * inv_l2  # (l1 l2)^-2
    inv_l1_3 = inv_l1 * inv_l1 * inv_l1
    inv_l2_3 = inv_l2 * inv_l2 * inv_l2
    s1 = 2.0 * c1 * (l1 - c * inv_l1) + 2.0 * c2 * (l1 * l2 * l2 - inv_l1_3)
    s2 = 2.0 * c1 * (l2 - c * inv_l2) + 2.0 * c2 * (l2 * l1 * l1 - inv_l2_3)
    ds1_dl1 = 2.0 * c1 * (1.0 + 3.0 * c * inv_l1 * inv_l1) + 2.0 * c2 * (l2 * l2 + 3.0 * inv_l1_3 * inv_l1)
    ds1_dl2 = 2.0 * c1 * (2.0 * c * inv_l1 * inv_l2) + 2.0 * c2 * (2.0 * l1 * l2)
    ds2_dl2 = 2.0 * c1 * (1.0 + 3.0 * c * inv_l2 * inv_l2) + 2.0 * c2 * (l1 * l1 + 3.0 * inv_l2_3 * inv_l2)
    q = 1.0 - 0.0 * (s1 + s2)
    return s1, s2, ds1_dl1, ds1_dl2, ds2_dl2, q


@jit
def arruda_boyce_modulus_factor(locking_stretch):
    """``zeta(1) = (lambda_L / 3) L^-1(1 / lambda_L)``: the small-strain shear modulus over the
    Stewart-Anand ``G_eq`` (1.0168 at ``lambda_L = 5.99``)."""
    return locking_stretch / 3.0 * inverse_langevin(1.0 / locking_stretch)


@jit
def arruda_boyce_energy(l1, l2, parameters):
    """8-chain energy over ``mu``: ``g lambda_L^2 [x b - log(sinh(b)/b)]`` less its value at rest,
    ``x = lambda_bar / lambda_L``, ``lambda_bar = sqrt(I1/3)``, ``b = L^-1(x)``,
    ``g = G_eq / mu``; ``inf`` at and beyond the locking stretch."""
    locking = parameters[0]
    g = parameters[1]
    i1 = l1 * l1 + l2 * l2 + 1.0 / (l1 * l1 * l2 * l2)
    x = math.sqrt(i1 / 3.0) / locking
    if not (x < 1.0):
        return math.inf if x >= 1.0 else math.nan
    x0 = 1.0 / locking
    b = inverse_langevin(x)
    b0 = inverse_langevin(x0)
    return g * locking * locking * ((x * b - log_sinhc(b)) - (x0 * b0 - log_sinhc(b0)))


@jit
def arruda_boyce_stresses(l1, l2, parameters):
    """Arruda-Boyce 8-chain stresses in the Stewart-Anand form: ``W'(I1) = (g/2) zeta``,
    ``zeta = (lambda_L / (3 lambda_bar)) L^-1(lambda_bar / lambda_L)``, so ``s_i = g zeta
    (l_i - l_i^-1 (l1 l2)^-2)`` (the Gent form with ``zeta`` for the Gent factor), with their
    derivatives; ``q = 1 - lambda_bar/lambda_L`` (``q <= 0``: locked)."""
    locking = parameters[0]
    g = parameters[1]
    inv_l1 = 1.0 / l1
    inv_l2 = 1.0 / l2
    c = inv_l1 * inv_l1 * inv_l2 * inv_l2
    i1 = l1 * l1 + l2 * l2 + c
    x = math.sqrt(i1 / 3.0) / locking
    q = 1.0 - x
    if not (q > 0.0):
        return math.nan, math.nan, math.nan, math.nan, math.nan, q
    b, slope = inverse_langevin_and_slope(x)
    zeta = b / (3.0 * x)
    # d zeta / d I1 = (b'(x) x - b) / (3 x^2) * dx/dI1, b'(x) = 1/L'(b), dx/dI1 = 1/(6 x lambda_L^2)
    dzeta = (x / slope - b) / (3.0 * x * x) / (6.0 * x * locking * locking)
    a1 = l1 - c * inv_l1
    a2 = l2 - c * inv_l2
    s1 = g * zeta * a1
    s2 = g * zeta * a2
    ds1_dl1 = g * (zeta * (1.0 + 3.0 * c * inv_l1 * inv_l1) + 2.0 * dzeta * a1 * a1)
    ds1_dl2 = g * (zeta * (2.0 * c * inv_l1 * inv_l2) + 2.0 * dzeta * a1 * a2)
    ds2_dl2 = g * (zeta * (1.0 + 3.0 * c * inv_l2 * inv_l2) + 2.0 * dzeta * a2 * a2)
    return s1, s2, ds1_dl1, ds1_dl2, ds2_dl2, q


@jit
def ogden_energy(l1, l2, parameters):
    """``W/mu = sum_p (mu_p/alpha_p) (l1^a_p + l2^a_p + l3^a_p - 3)``, ``l3 = 1/(l1 l2)``,
    ``parameters = (terms, mu_1, alpha_1, ...)``; ``sum_p mu_p alpha_p / 2 = 1``."""
    terms = int(parameters[0])
    l3 = 1.0 / (l1 * l2)
    total = 0.0
    for p in range(terms):
        modulus = parameters[1 + 2 * p]
        alpha = parameters[2 + 2 * p]
        total += modulus / alpha * (l1**alpha + l2**alpha + l3**alpha - 3.0)
    return total


@jit
def ogden_stresses(l1, l2, parameters):
    """Ogden stresses ``s1 = sum_p mu_p (l1^(a-1) - l1^(-a-1) l2^(-a))`` (and ``1 <-> 2``), with
    their derivatives; ``q = 1`` (no locking), NaN for a non-finite state."""
    terms = int(parameters[0])
    s1 = 0.0
    s2 = 0.0
    ds1_dl1 = 0.0
    ds1_dl2 = 0.0
    ds2_dl2 = 0.0
    for p in range(terms):
        modulus = parameters[1 + 2 * p]
        alpha = parameters[2 + 2 * p]
        l1_a = l1**alpha
        l2_a = l2**alpha
        l3_a = 1.0 / (l1_a * l2_a)  # (l1 l2)^-alpha
        s1 += modulus * (l1_a - l3_a) / l1
        s2 += modulus * (l2_a - l3_a) / l2
        ds1_dl1 += modulus * ((alpha - 1.0) * l1_a + (alpha + 1.0) * l3_a) / (l1 * l1)
        ds1_dl2 += modulus * alpha * l3_a / (l1 * l2)
        ds2_dl2 += modulus * ((alpha - 1.0) * l2_a + (alpha + 1.0) * l3_a) / (l2 * l2)
    q = 1.0 - 0.0 * (s1 + s2)
    return s1, s2, ds1_dl1, ds1_dl2, ds2_dl2, q


@jit_inline
def membrane_stresses(l1, l2, material):
    """The one dispatch point: the stresses of ``material`` (a :class:`MaterialParameters`),
    ``(s1, s2, ds1/dl1, ds1/dl2, ds2/dl2, q)`` as :func:`gent_stresses` returns them.

    Inlined into its callers (:data:`jit_inline`), Gent first and the other models behind one
    call (:func:`other_model_stresses`), so that the Gent path of an RHS is straight-line code."""
    if material.model == Model.GENT:
        return gent_stresses(l1, l2, material.parameters[0])
    return other_model_stresses(l1, l2, material)


@jit
def other_model_stresses(l1, l2, material):
    """:func:`membrane_stresses` of the models other than Gent (a new model: one branch here)."""
    model = material.model
    parameters = material.parameters
    if model == Model.MOONEY_RIVLIN:
        return mooney_rivlin_stresses(l1, l2, parameters)
    if model == Model.ARRUDA_BOYCE:
        return arruda_boyce_stresses(l1, l2, parameters)
    if model == Model.OGDEN:
        return ogden_stresses(l1, l2, parameters)
    return math.nan, math.nan, math.nan, math.nan, math.nan, math.nan


@jit
def locking_status(material):
    """The status of a locked state (a finite ``q <= 0``): ``GENT_LIMIT`` for Gent,
    ``LOCKING_STRETCH`` for Arruda-Boyce (the chains' locking stretch)."""
    if material.model == Model.GENT:
        return Status.GENT_LIMIT
    return Status.LOCKING_STRETCH


@jit
def is_neo_hookean(material):
    """Gent with ``1/J_lim = 0``: the model of the frame's runaway (``_core/branch.py``)."""
    return material.model == Model.GENT and material.parameters[0] == 0.0


@jit
def membrane_energy(l1, l2, material):
    """The free energy over ``mu`` of ``material`` (0 in the reference state)."""
    model = material.model
    parameters = material.parameters
    if model == Model.GENT:
        return gent_energy(l1, l2, parameters[0])
    if model == Model.MOONEY_RIVLIN:
        return mooney_rivlin_energy(l1, l2, parameters)
    if model == Model.ARRUDA_BOYCE:
        return arruda_boyce_energy(l1, l2, parameters)
    if model == Model.OGDEN:
        return ogden_energy(l1, l2, parameters)
    return math.nan


@jit_inline
def material_actuator_stresses(l1, l2, phi, material):
    """:func:`actuator_stresses` for any model: its stresses minus the Maxwell terms (eq 11)."""
    s1, s2, s11, s12, s22, q = membrane_stresses(l1, l2, material)
    phi2 = phi * phi
    s1 -= phi2 * l1 * l2 * l2
    s2 -= phi2 * l1 * l1 * l2
    s11 -= phi2 * l2 * l2
    s12 -= 2.0 * phi2 * l1 * l2
    s22 -= phi2 * l1 * l1
    return s1, s2, s11, s12, s22, q


@jit
def material_actuator_energy(l1, l2, phi, material):
    """:func:`actuator_energy` for any model: ``W - phi^2 (l1 l2)^2 / 2``."""
    return membrane_energy(l1, l2, material) - 0.5 * phi * phi * (l1 * l2) ** 2
