"""The design parameters of a dielectric-elastomer lens and their validation.

Dimensionless form (see ``docs/model.md``): lengths over the reference lens radius ``A``,
stresses over the shear modulus ``mu``, voltage ``phi = Phi / (H sqrt(mu/eps))``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import MISSING, dataclass, fields
from typing import Any

from delens._core.codes import Model
from delens._core.material import MaterialParameters, material_parameters, membrane_stresses

#: Breakdown strength of the paper, 200 MV/m, over its fitted sqrt(mu/eps) = 2.84e7 V/m.
DEFAULT_BREAKDOWN_FIELD = 200e6 / 2.84e7
#: The paper's representative Gent limit (Sec. V).
DEFAULT_JLIM = 120.0


def prestretch_invariant(prestretch: float) -> float:
    """Gent invariant ``I = 2 l^2 + l^-4 - 3`` of the equibiaxial prestretch (eq 16)."""
    return 2.0 * prestretch**2 + prestretch**-4 - 3.0


#: Largest magnitude of the breakdown field and of a voltage: the model forms their squares times
#: fourth powers of stretches (the Maxwell stress), which overflow a float beyond ``2**256``.
MAX_RATIO = 2.0**256
#: The domain of a design (``docs/model.md``, "Domain", has the measurements behind each bound).
#: Largest prestretch b/B: a Gent invariant of 2e4 from the prestretch alone, far past any
#: elastomer (a finite ``jlim`` allows less: the check on ``jlim``).
MAX_PRESTRETCH = 100.0
#: Largest cap volume v/a^3 (a hemisphere is 2 pi/3): the neo-Hookean apex stretch there is
#: beyond the Gent limit of real elastomers; larger caps made the solve end non_finite.
MAX_VOLUME = 100.0
#: Largest frame size B/A: the actuator mesh is uniform over [1, B/A]; beyond it the solve at
#: the refinement cap no longer resolves R ~ 1 (no convergence, non-finite values, or a
#: "converged" state on steps of 3e48 at B/A = 1e50).
MAX_SIZE = 1000.0


def _require_finite(name: str, value: float) -> float:
    """A real scalar (int or float, numpy's too) as a float; strings, bools, arrays and NaN
    are a ValueError naming the parameter."""
    if isinstance(value, (bool, str, bytes)) or not isinstance(value, numbers.Real) or (hasattr(value, "ndim") and value.ndim):
        raise ValueError(f"{name} must be a real number (int or float), got {type(value).__name__} {value!r}")
    value = float(value)
    if math.isnan(value):
        raise ValueError(f"{name} must be a finite number, got nan")
    return value


@dataclass(frozen=True)
class Design:
    """One lens design.

    Parameters
    ----------
    prestretch:
        ``b/B``, the equibiaxial prestretch of the membrane; valid range ``(1, 100]``
        (:data:`MAX_PRESTRETCH`; a finite ``jlim`` allows less, see there).
    volume:
        ``v/a^3``, the liquid volume of ONE cap over the cube of the prestretched lens radius
        ``a = (b/B) A``; valid range ``(0, 100]`` (:data:`MAX_VOLUME`).
    size:
        ``B/A``, outer radius of the actuator over the lens radius; valid range ``(1, 1000]``
        (:data:`MAX_SIZE`).
    jlim:
        Gent limit ``J_lim`` (eq 16); ``inf`` gives the neo-Hookean model. Must exceed the
        invariant of the prestretch, ``2 (b/B)^2 + (b/B)^-4 - 3``.
    breakdown_field:
        Electrical breakdown strength over ``sqrt(mu/eps)``; valid range ``(0, 2**256)``, or
        ``inf``: no electrical breakdown (only LT and EMI end the voltage search).
        Default: 200 MV/m / 2.84e7 V/m = 7.042 (paper, Sec. V).
    material:
        The membrane's model: None (the paper's Gent model with ``jlim``) or a
        :class:`delens.materials.Material` of any model (its dimensionless form is what the
        kernels take; its permittivity and breakdown field do not enter, ``breakdown_field``
        does). With a Gent material ``jlim`` is the material's; with another model ``jlim`` is
        ``inf`` (no Gent limit) and the prestretch must be below the model's locking stretch.
        Not a grid axis (:data:`PARAMETERS`): a scene gives it once (``[material]``).
    """

    prestretch: float
    volume: float
    size: float
    jlim: float = DEFAULT_JLIM
    breakdown_field: float = DEFAULT_BREAKDOWN_FIELD
    material: Any = None

    def __post_init__(self) -> None:
        if self.material is not None:
            from delens.materials import Material

            if not isinstance(self.material, Material):
                raise ValueError(f"material must be None or a delens.materials.Material, got {type(self.material).__name__}")
            given = _require_finite("jlim", self.jlim)
            own = self.material.jlim if self.material.model in ("gent", "neo_hookean") else math.inf
            if given not in (DEFAULT_JLIM, own):
                raise ValueError(f"jlim is the material's ({own}) for material {self.material.name!r}, got {given}")
            object.__setattr__(self, "jlim", own)
        prestretch = _require_finite("prestretch", self.prestretch)
        volume = _require_finite("volume", self.volume)
        size = _require_finite("size", self.size)
        jlim = _require_finite("jlim", self.jlim)
        breakdown = _require_finite("breakdown_field", self.breakdown_field)
        if not (1.0 < prestretch <= MAX_PRESTRETCH):
            raise ValueError(f"prestretch (b/B) must be in (1, {MAX_PRESTRETCH:g}] (docs/model.md, Domain), got {prestretch}")
        if not (0.0 < volume <= MAX_VOLUME):
            raise ValueError(f"volume (v/a^3) must be in (0, {MAX_VOLUME:g}] (docs/model.md, Domain), got {volume}")
        if not (1.0 < size <= MAX_SIZE):
            raise ValueError(f"size (B/A) must be in (1, {MAX_SIZE:g}] (docs/model.md, Domain), got {size}")
        invariant = prestretch_invariant(prestretch)
        if not (jlim > invariant):
            raise ValueError(
                f"jlim must be in ({invariant:.6g}, inf] for prestretch {prestretch} "
                f"(the prestretched state has Gent invariant I = {invariant:.6g}), got {jlim}"
            )
        if self.material is not None and self.material.model not in ("gent", "neo_hookean"):
            q = membrane_stresses(prestretch, prestretch, self.material.kernel_parameters())[5]
            if not (q > 0.0):
                raise ValueError(
                    f"prestretch {prestretch} is at or beyond the locking stretch of material {self.material.name!r} "
                    f"({dict(self.material.constants)})"
                )
        if not (0.0 < breakdown < MAX_RATIO or breakdown == math.inf):
            raise ValueError(f"breakdown_field must be in (0, {MAX_RATIO:.3g}) or inf (no breakdown), got {breakdown}")
        for name, value in (
            ("prestretch", prestretch),
            ("volume", volume),
            ("size", size),
            ("jlim", jlim),
            ("breakdown_field", breakdown),
        ):
            object.__setattr__(self, name, value)

    @property
    def inverse_jlim(self) -> float:
        """``1/J_lim`` of a Gent design (0 for neo-Hookean); NaN for the other models (the
        Gent-only kernels then give non-finite results)."""
        if self.material is not None and self.material.model not in ("gent", "neo_hookean"):
            return math.nan
        return 0.0 if math.isinf(self.jlim) else 1.0 / self.jlim

    @property
    def kernel_material(self) -> MaterialParameters:
        """The membrane as the kernels take it (model code, parameter array over ``mu``)."""
        if self.material is None:
            return material_parameters(Model.GENT, (self.inverse_jlim,))
        return self.material.kernel_parameters()

    @property
    def model(self) -> str:
        """The membrane model's name ("gent" for the paper's)."""
        return "gent" if self.material is None else self.material.model

    @property
    def cap_volume(self) -> float:
        """Volume of one cap over ``A^3``: ``(v/a^3) (b/B)^3``."""
        return self.volume * self.prestretch**3


#: The design parameters in order: the fields of :class:`Design`, the grid axes of a scene (in
#: design-id order, the last varies fastest) and the parameter columns of every result frame.
PARAMETERS = tuple(f.name for f in fields(Design) if f.name != "material")
#: The optional parameters and their defaults.
PARAMETER_DEFAULTS = {f.name: f.default for f in fields(Design) if f.default is not MISSING and f.name in PARAMETERS}


def check_voltage(phi: float) -> float:
    """Validate a dimensionless voltage ``phi = Phi/(H sqrt(mu/eps))``; valid range ``[0, inf)``."""
    phi = _require_finite("voltage", phi)
    if not (0.0 <= phi < MAX_RATIO):
        raise ValueError(f"voltage (phi) must be in [0, {MAX_RATIO:.3g}), got {phi}")
    return phi
