"""The viscous branches of a material and a homogeneous membrane point's creep (typed API).

:class:`ViscousBranches` holds Maxwell branches in physical units with their source;
:data:`WANG_2016_VHB4910` are VHB 4910's. :func:`membrane_point_creep` runs the compiled point
(:mod:`delens._core.viscous_point`) over a voltage program and returns a DataFrame. The model
and its time integration are in docs/model.md, "Viscoelastic creep".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from delens._core.codes import Model, Status
from delens._core.material import MaterialParameters, material_parameters, membrane_stresses
from delens._core.viscous import branch_energy, dissipation_rate, viscous_stresses
from delens._core.viscous_point import point_creep


@dataclass(frozen=True)
class ViscousBranches:
    """Maxwell branches over an equilibrium network: shear moduli (Pa), relaxation times (s).

    ``source`` cites where the numbers come from. No branches (empty tuples) is an elastic
    material.
    """

    moduli_pa: tuple[float, ...]
    relaxation_times_s: tuple[float, ...]
    source: str = ""

    def __post_init__(self):
        moduli = tuple(float(g) for g in self.moduli_pa)
        times = tuple(float(t) for t in self.relaxation_times_s)
        if len(moduli) != len(times):
            raise ValueError(f"moduli_pa and relaxation_times_s must have the same length (got {len(moduli)} and {len(times)})")
        if not all(math.isfinite(g) and g >= 0.0 for g in moduli):
            raise ValueError(f"moduli_pa must be finite and >= 0 (got {moduli})")
        if not all(t > 0.0 and not math.isnan(t) for t in times):
            raise ValueError(f"relaxation_times_s must be > 0 (inf: a branch that never relaxes) (got {times})")
        object.__setattr__(self, "moduli_pa", moduli)
        object.__setattr__(self, "relaxation_times_s", times)

    def array(self, modulus_pa: float, time_unit_s: float = 1.0) -> np.ndarray:
        """The kernels' ``(n, 2)`` array: moduli over ``modulus_pa``, times over ``time_unit_s``."""
        if not (math.isfinite(modulus_pa) and modulus_pa > 0.0):
            raise ValueError(f"modulus_pa must be a finite number > 0 (got {modulus_pa})")
        rows = [(g / modulus_pa, t / time_unit_s) for g, t in zip(self.moduli_pa, self.relaxation_times_s)]
        return np.array(rows, dtype=np.float64).reshape(len(rows), 2)

    def scaled(self, factor: float) -> ViscousBranches:
        """The same relaxation times with every modulus times ``factor`` (0: elastic)."""
        return ViscousBranches(tuple(g * factor for g in self.moduli_pa), self.relaxation_times_s, self.source)


#: VHB 4910: three Maxwell branches over an Arruda-Boyce equilibrium network (G = 15.36 kPa,
#: lambda_L = 5.99, eps_r = 4.8), as used in Stewart and Anand's electro-viscoelastic FEniCS
#: examples. (One comment there gives branch 1's time as 0.6704 s; every code line uses 0.6074 s.)
WANG_2016_VHB4910 = ViscousBranches(
    moduli_pa=(26.06e3, 26.53e3, 10.83e3),
    relaxation_times_s=(0.6074, 6.56, 61.25),
    source=(
        "S. Wang, M. Decker, D. L. Henann, S. A. Chester, J. Mech. Phys. Solids 95, 213 (2016), VHB 4910; "
        "as used in E. M. Stewart and L. Anand, example codes for coupled theories in solid mechanics "
        "(2023), 08_dielectric_viscoelastomers"
    ),
)

#: The equilibrium shear modulus those branch moduli go with (Pa), Wang et al. 2016.
WANG_2016_VHB4910_EQUILIBRIUM_PA = 15.36e3


def point_material(material=None, jlim: float = math.inf) -> MaterialParameters:
    """The kernels' material record: ``material`` (a :class:`delens.materials.Material` or a
    record as it is), else Gent with ``jlim`` (``inf``: neo-Hookean)."""
    if isinstance(material, MaterialParameters):
        return material
    if material is not None:
        return material.kernel_parameters()
    if not (jlim > 0.0):
        raise ValueError(f"jlim must be in (0, inf], got {jlim}")
    return material_parameters(Model.GENT, (0.0 if math.isinf(jlim) else 1.0 / jlim,))


def membrane_point_creep(
    times,
    voltages,
    branches: np.ndarray,
    prestretch: float,
    hoop_stretch: float | None = None,
    jlim: float = math.inf,
    tolerance: float = 1e-14,
    max_iterations: int = 200,
    material=None,
):
    """A homogeneous actuator point, relaxed at ``prestretch``, over the program ``(times, voltages)``.

    ``branches`` is the kernels' ``(n, 2)`` array (moduli over mu, times in the program's
    unit); the equilibrium network is ``material`` (a :class:`delens.materials.Material` of any
    model, or the kernels' :class:`delens._core.material.MaterialParameters`), by default Gent
    with ``jlim`` (``inf``: neo-Hookean).
    ``hoop_stretch=None``: equibiaxial under the dead load of the prestretch; else ``l2`` is
    held there and the load acts radially. Returns a DataFrame: ``t``, ``voltage``, ``l1``,
    ``l2``, ``s2`` (hoop stress with the Maxwell term), ``field`` (``phi l1 l2``),
    ``branch_energy``, ``dissipation_rate``, ``status``, and the internal state as ``a<k><i>``.
    """
    import pandas as pd

    times = np.ascontiguousarray(times, dtype=np.float64)
    voltages = np.ascontiguousarray(voltages, dtype=np.float64)
    branches = np.ascontiguousarray(branches, dtype=np.float64).reshape(-1, 2)
    if times.shape != voltages.shape or times.ndim != 1 or len(times) < 1:
        raise ValueError("times and voltages must be 1-d arrays of the same length")
    if np.any(np.diff(times) < 0.0):
        raise ValueError("times must be non-decreasing")
    if not (prestretch > 0.0 and math.isfinite(prestretch)):
        raise ValueError(f"prestretch must be a finite number > 0 (got {prestretch})")
    if hoop_stretch is not None and not (hoop_stretch > 0.0 and math.isfinite(hoop_stretch)):
        raise ValueError(f"hoop_stretch must be a finite number > 0 or None (got {hoop_stretch})")
    record = point_material(material, jlim)
    hoop = -1.0 if hoop_stretch is None else float(hoop_stretch)
    n = len(times)
    stretch = np.empty(n)
    state = np.empty((n, branches.shape[0], 3))
    codes = np.empty(n, dtype=np.int64)
    point_creep(times, voltages, float(prestretch), hoop, record, branches, tolerance, max_iterations, stretch, state, codes)
    l2 = stretch if hoop_stretch is None else np.where(np.isfinite(stretch), hoop_stretch, np.nan)
    s2 = np.full(n, np.nan)
    energy = np.full(n, np.nan)
    dissipation = np.full(n, np.nan)
    for i in range(n):
        if codes[i] == Status.CONVERGED:
            s2[i] = viscous_stresses(stretch[i], l2[i], voltages[i], record, state[i], branches)[1]
            energy[i] = branch_energy(stretch[i], l2[i], state[i], branches)
            dissipation[i] = dissipation_rate(stretch[i], l2[i], state[i], branches)
    columns = {
        "t": times,
        "voltage": voltages,
        "l1": stretch,
        "l2": l2,
        "s2": s2,
        "field": voltages * stretch * l2,
        "branch_energy": energy,
        "dissipation_rate": dissipation,
        "status": [Status.text_of(c) for c in codes],
    }
    for k in range(branches.shape[0]):
        for i in range(3):
            columns[f"a{k + 1}{i + 1}"] = state[:, k, i]
    frame = pd.DataFrame(columns)
    frame.attrs["load"] = float(membrane_stresses(prestretch, prestretch if hoop_stretch is None else hoop_stretch, record)[0])
    return frame
