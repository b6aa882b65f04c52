"""Named elastomers: a hyperelastic model with its constants, the permittivity and the breakdown
field, each number with its source (``docs/model.md``, Material).

A material is one constructor call::

    Material("my film", "mooney_rivlin", {"c1_pa": 120e3, "c2_pa": 10e3},
             relative_permittivity=2.8, breakdown_field_v_per_m=80e6,
             sources={"constants": "my uniaxial test, 2026"})

Moduli are in Pa in each source's own convention (:data:`MODELS` says which), and the record
derives the small-strain shear modulus ``mu`` that scales every dimensionless stress and the
voltage, ``phi = Phi / (H sqrt(mu/eps))``. The kernels take :meth:`Material.kernel_parameters`
(a model code and a parameter array over ``mu``, :mod:`delens._core.material`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from delens._core import material as kernels
from delens._core.codes import Model as ModelCode

#: Vacuum permittivity, F/m (CODATA 2018).
VACUUM_PERMITTIVITY = 8.8541878128e-12


@dataclass(frozen=True)
class Model:
    """One row of the model table: the kernel code, the constants a material gives (in order)
    and the convention of its modulus."""

    code: int
    constants: tuple[str, ...]
    convention: str


#: The models: name -> row. Adding a model is one kernel function (``_core/material.py``), one
#: branch of its dispatch and one row here with its parameter builder in :func:`_parameters`.
MODELS = {
    "gent": Model(
        ModelCode.GENT,
        ("shear_modulus_pa", "jlim"),
        "W = -(mu J_lim / 2) log(1 - I/J_lim), I = I1 - 3 (paper eq 16); mu is the small-strain shear modulus",
    ),
    "neo_hookean": Model(ModelCode.GENT, ("shear_modulus_pa",), "W = (mu/2)(I1 - 3): Gent with J_lim = inf"),
    "mooney_rivlin": Model(
        ModelCode.MOONEY_RIVLIN,
        ("c1_pa", "c2_pa"),
        "W = C1 (I1 - 3) + C2 (I2 - 3); mu = 2 (C1 + C2)",
    ),
    "arruda_boyce": Model(
        ModelCode.ARRUDA_BOYCE,
        ("g_eq_pa", "locking_stretch"),
        "8-chain, Stewart-Anand form: Cauchy stress G_eq zeta dev(B), zeta = (lambda_L/(3 lambda_bar)) "
        "L^-1(lambda_bar/lambda_L), lambda_bar = sqrt(I1/3); mu = G_eq zeta(1) (1.0172 G_eq at lambda_L 5.99)",
    ),
    "ogden": Model(
        ModelCode.OGDEN,
        ("mu_1_pa", "alpha_1", "mu_2_pa", "alpha_2", "mu_3_pa", "alpha_3"),
        "W = sum_p (mu_p/alpha_p)(l1^a_p + l2^a_p + l3^a_p - 3), 1 to 3 terms (give pairs); mu = sum_p mu_p alpha_p / 2",
    ),
}


def _parameters(model: str, constants: dict, *, check_only: bool = False) -> tuple[float, np.ndarray]:
    """``(mu in Pa, kernel parameter array)`` of a model's constants (checked). ``check_only``:
    the checks alone, calling no kernel (a material defined at import compiles nothing); the
    values returned are then not the material's."""
    p = np.zeros(kernels.MATERIAL_PARAMETERS)
    if model in ("gent", "neo_hookean"):
        mu = constants["shear_modulus_pa"]
        jlim = constants.get("jlim", math.inf)
        if not (jlim > 0.0):
            raise ValueError(f"jlim must be in (0, inf], got {jlim}")
        p[0] = 0.0 if math.isinf(jlim) else 1.0 / jlim
    elif model == "mooney_rivlin":
        c1, c2 = constants["c1_pa"], constants["c2_pa"]
        if not (c1 > 0.0 and c2 >= 0.0):
            raise ValueError(f"mooney_rivlin needs c1_pa > 0 and c2_pa >= 0, got {c1}, {c2}")
        mu = 2.0 * (c1 + c2)
        p[0], p[1] = c1 / mu, c2 / mu
    elif model == "arruda_boyce":
        g_eq, locking = constants["g_eq_pa"], constants["locking_stretch"]
        if not (g_eq > 0.0 and 1.0 < locking < math.inf):
            raise ValueError(f"arruda_boyce needs g_eq_pa > 0 and locking_stretch in (1, inf), got {g_eq}, {locking}")
        # zeta(1) >= 1 and finite for a locking stretch in (1, inf): nothing left to check
        factor = 1.0 if check_only else float(kernels.arruda_boyce_modulus_factor(locking))
        mu = g_eq * factor
        p[0], p[1] = locking, 1.0 / factor
    elif model == "ogden":
        pairs = []
        for term in range(1, kernels.MAX_OGDEN_TERMS + 1):
            modulus, alpha = constants.get(f"mu_{term}_pa"), constants.get(f"alpha_{term}")
            if modulus is None and alpha is None:
                continue
            if modulus is None or alpha is None or alpha == 0.0:
                raise ValueError(f"ogden term {term} needs mu_{term}_pa and a nonzero alpha_{term}")
            pairs.append((float(modulus), float(alpha)))
        if not pairs:
            raise ValueError("ogden needs at least one term (mu_1_pa, alpha_1)")
        mu = 0.5 * sum(m * a for m, a in pairs)
        if not (mu > 0.0):
            raise ValueError(f"ogden: the small-strain shear modulus sum(mu_p alpha_p)/2 must be > 0, got {mu}")
        p[0] = len(pairs)
        for k, (modulus, alpha) in enumerate(pairs):
            p[1 + 2 * k], p[2 + 2 * k] = modulus / mu, alpha
    else:
        raise ValueError(f"model must be one of {sorted(MODELS)}, got {model!r}")
    if not (0.0 < mu < math.inf):
        raise ValueError(f"the shear modulus of a {model} material must be in (0, inf) Pa, got {mu}")
    return float(mu), p


@dataclass(frozen=True)
class Material:
    """A dielectric elastomer: ``model`` (a key of :data:`MODELS`), its ``constants`` (Pa for
    moduli, the source's convention), ``relative_permittivity``, ``breakdown_field_v_per_m``
    (None: not known; then no electrical breakdown is checked, say so where it is used), and
    ``sources``: a citation per number (keys: the constants' names, ``relative_permittivity``,
    ``breakdown_field_v_per_m``; ``constants`` covers all constants). ``notes``: e.g. where a
    source's breakdown field depends on stretch (the solver keeps it constant, as the paper does).
    """

    name: str
    model: str
    constants: dict
    relative_permittivity: float
    breakdown_field_v_per_m: float | None = None
    sources: dict = field(default_factory=dict)
    notes: str = ""

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {sorted(MODELS)}, got {self.model!r}")
        known = set(MODELS[self.model].constants)
        constants = {}
        for key, value in dict(self.constants).items():
            if key not in known:
                raise ValueError(f"{self.model} takes the constants {sorted(known)}, got {key!r}")
            value = float(value)
            if not (math.isfinite(value) or (key == "jlim" and value == math.inf)):
                raise ValueError(f"constant {key} must be a finite number, got {value}")
            constants[key] = value
        object.__setattr__(self, "constants", MappingProxyType(constants))
        try:
            _parameters(self.model, constants, check_only=True)
        except KeyError as missing:
            raise ValueError(f"{self.model} needs the constant {missing.args[0]}") from None
        eps_r = float(self.relative_permittivity)
        if not (1.0 <= eps_r < 1e6):
            raise ValueError(f"relative_permittivity must be in [1, 1e6), got {eps_r}")
        object.__setattr__(self, "relative_permittivity", eps_r)
        if self.breakdown_field_v_per_m is not None:
            breakdown = float(self.breakdown_field_v_per_m)
            if not (0.0 < breakdown <= math.inf):
                raise ValueError(f"breakdown_field_v_per_m must be in (0, inf] or None, got {breakdown}")
            object.__setattr__(self, "breakdown_field_v_per_m", breakdown)
        object.__setattr__(self, "sources", MappingProxyType(dict(self.sources)))

    def __hash__(self) -> int:
        return hash((self.name, self.model, tuple(sorted(self.constants.items())), self.relative_permittivity))

    def __reduce__(self):
        """Pickled by its fields (the read-only mappings are not picklable): worker processes
        (the scipy baseline's, ``--mechanism process``) receive designs with a material."""
        fields = (self.name, self.model, dict(self.constants), self.relative_permittivity, self.breakdown_field_v_per_m)
        return (Material, (*fields, dict(self.sources), self.notes))

    @property
    def shear_modulus_pa(self) -> float:
        """The small-strain shear modulus ``mu`` (Pa): the stress scale of the dimensionless model."""
        return _parameters(self.model, dict(self.constants))[0]

    @property
    def permittivity_f_per_m(self) -> float:
        return self.relative_permittivity * VACUUM_PERMITTIVITY

    @property
    def field_scale_v_per_m(self) -> float:
        """``sqrt(mu/eps)``: the field of dimensionless 1 (the paper's fit: 2.84e7 V/m)."""
        return math.sqrt(self.shear_modulus_pa / self.permittivity_f_per_m)

    def kilovolts_per_voltage(self, layer_thickness_mm: float) -> float:
        """kV of a dimensionless voltage of 1 in a membrane of two layers of
        ``layer_thickness_mm`` each before prestretch: ``phi = Phi / (H sqrt(mu/eps))``, ``H``
        both layers (the one rule of :class:`delens.Device` and a scene's ``[device]``)."""
        return 2.0 * layer_thickness_mm * 1e-3 * self.field_scale_v_per_m * 1e-3

    @property
    def dimensionless_breakdown_field(self) -> float:
        """The breakdown field over ``sqrt(mu/eps)`` (``inf`` if none is known)."""
        if self.breakdown_field_v_per_m is None:
            return math.inf
        return self.breakdown_field_v_per_m / self.field_scale_v_per_m

    @property
    def jlim(self) -> float:
        """The Gent limit of a Gent or neo-Hookean material (``inf`` for neo-Hookean)."""
        if self.model not in ("gent", "neo_hookean"):
            raise ValueError(f"jlim is a Gent constant; {self.name} is {self.model}")
        return self.constants.get("jlim", math.inf)

    def kernel_parameters(self) -> kernels.MaterialParameters:
        """The model code and the parameter array the kernels take (moduli over ``mu``)."""
        model = MODELS[self.model]
        return kernels.material_parameters(model.code, _parameters(self.model, dict(self.constants))[1])

    def with_breakdown(self, breakdown_field_v_per_m: float, source: str) -> Material:
        """This material with a breakdown field (and its source)."""
        from dataclasses import replace

        sources = dict(self.sources, breakdown_field_v_per_m=source)
        return replace(self, breakdown_field_v_per_m=breakdown_field_v_per_m, sources=sources)

    def describe(self) -> str:
        """A few lines: model, constants, mu, permittivity, breakdown, with the sources."""
        lines = [f"{self.name}: {self.model} ({MODELS[self.model].convention})"]
        for key, value in self.constants.items():
            lines.append(f"  {key} = {value:.6g}  [{self.sources.get(key, self.sources.get('constants', 'no source given'))}]")
        lines.append(f"  small-strain shear modulus mu = {self.shear_modulus_pa:.6g} Pa (derived)")
        lines.append(
            f"  relative permittivity = {self.relative_permittivity:.4g}  [{self.sources.get('relative_permittivity', 'no source given')}]"
        )
        if self.breakdown_field_v_per_m is None:
            lines.append("  breakdown field: not known (no electrical breakdown is checked)")
        else:
            lines.append(
                f"  breakdown field = {self.breakdown_field_v_per_m / 1e6:.4g} MV/m  "
                f"[{self.sources.get('breakdown_field_v_per_m', 'no source given')}]"
            )
        if self.notes:
            lines.append(f"  note: {self.notes}")
        return "\n".join(lines)


PAPER = "J. Appl. Phys. 114, 104104 (2013), Sec. V"
_STEWART_ANAND = (
    "Wang et al., J. Mech. Phys. Solids (2016), as used by E. M. Stewart and L. Anand's FEniCS examples "
    "(github.com/SolidMechanicsCoupledTheories/example_codes, 08_dielectric_viscoelastomers/DV06_AXI_preStretch_membrane.py: "
    "Geq_0 = 15.36 kPa, lambdaL = 5.99, vareps_r = 4.8)"
)
_AKBARI = (
    "Akbari, Rosset and Shea, 'Improved electromechanical behavior in castable dielectric elastomer actuators', "
    "Appl. Phys. Lett. 102, 071906 (2013), Gent fit of Sylgard 186, as quoted in a public DEA model's configuration "
    "(found by code search; not checked against the paper)"
)

#: The paper's fit: sqrt(mu/eps) = 2.84e7 V/m with eps = 3.98e-11 F/m, so mu = 32.1 kPa (the paper
#: rounds it to 32 kPa); E_EB = 200 MV/m, J_lim = 120.
_PAPER_EPS = 3.98e-11
_PAPER_FIELD_SCALE = 2.84e7
PAPER_VHB = Material(
    name="paper_vhb4905",
    model="gent",
    constants={"shear_modulus_pa": _PAPER_FIELD_SCALE**2 * _PAPER_EPS, "jlim": 120.0},
    relative_permittivity=_PAPER_EPS / VACUUM_PERMITTIVITY,
    breakdown_field_v_per_m=200e6,
    sources={
        "shear_modulus_pa": f"{PAPER}: fitted sqrt(mu/eps) = 2.84e7 V/m with eps = 3.98e-11 F/m (mu = 32.1 kPa; the paper rounds to 32 kPa)",
        "jlim": f"{PAPER}: 'a representative value J_lim = 120'",
        "relative_permittivity": f"{PAPER}: eps = 3.98e-11 F/m (eps_r = 4.495)",
        "breakdown_field_v_per_m": f"{PAPER}: 'a constant electrical breakdown strength E_EB = 200 MV/m'",
    },
    notes="VHB 4905 (3M acrylic), the paper's fit to Ref. 1's lens; its mu is lower than the literature's 'due to viscous effects' (paper)."
    " The measured breakdown field of a prestretched film depends on the prestretch (Wang, Tahir, Zhang and Zhao,"
    " Soft Matter 7, 6583 (2011)); the paper and delens keep it constant.",
)

VHB4910_ARRUDA_BOYCE = Material(
    name="vhb4910_arruda_boyce",
    model="arruda_boyce",
    constants={"g_eq_pa": 15.36e3, "locking_stretch": 5.99},
    relative_permittivity=4.8,
    breakdown_field_v_per_m=200e6,
    sources={
        "constants": _STEWART_ANAND + "; G_eq is the equilibrium network only (the viscous branches are left out)",
        "relative_permittivity": _STEWART_ANAND,
        "breakdown_field_v_per_m": f"{PAPER} (its value for VHB 4905, taken for VHB 4910 by assumption: the source of the other constants gives none)",
    },
    notes="Equilibrium (fully relaxed) network of VHB 4910; the Stewart-Anand G_eq multiplies zeta, so mu = 1.0172 G_eq = 15.62 kPa."
    " The breakdown field of prestretched VHB depends on the prestretch (Wang, Tahir, Zhang and Zhao, Soft Matter 7, 6583 (2011));"
    " kept constant here.",
)

SYLGARD186_GENT = Material(
    name="sylgard186_gent",
    model="gent",
    constants={"shear_modulus_pa": 0.59e6, "jlim": 30.04},
    relative_permittivity=2.8,
    breakdown_field_v_per_m=None,
    sources={
        "constants": _AKBARI,
        "relative_permittivity": "the same configuration: 'Relative permittivity, 10:1 mix, 175% biaxially prestrained' = 2.8",
    },
    notes="Cast silicone (Dow Sylgard 186) film. No breakdown field with a source was found: none is checked (give one with"
    " with_breakdown). The breakdown strength of silicone elastomers depends on how the film is compressed/stretched"
    " (Ziegmann, Berner and Schubert, Mater. Sci. Eng. B 243, 65 (2019)). J_lim = 30.04 allows prestretches below 4.06.",
)

#: The shipped materials by name.
LIBRARY = MappingProxyType({m.name: m for m in (PAPER_VHB, VHB4910_ARRUDA_BOYCE, SYLGARD186_GENT)})


def get(name: str) -> Material:
    """A shipped material by name (:data:`LIBRARY`)."""
    try:
        return LIBRARY[name]
    except KeyError:
        raise ValueError(f"material must be one of {sorted(LIBRARY)}, got {name!r}") from None
