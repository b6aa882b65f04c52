"""Optics of the computed lens: focal power, tuning range, aberrations (issue 14).

The lens is the symmetric biconvex lens of the model: two caps of the computed membrane profile
``z(r)`` (one per layer, mirror images in the middle plane) around a liquid of refractive index
``n`` in a medium of index ``n_m`` (1 unless given). Modules, one idea each:

- :mod:`~delens.optics.surface`: the surface ``z(r)`` from the lens ODE's own nodes, a quintic
  Hermite interpolant in ``r`` using ``z``, the slope ``-tan(theta)`` and the curvature from the
  ODE's right-hand side at every node (numba).
- :mod:`~delens.optics.paraxial`: thick-lens power, focal lengths, f-number; third-order
  (Seidel) spherical aberration of the paraxial marginal ray.
- :mod:`~delens.optics.raytrace`: exact meridional ray trace through both surfaces (numba).
- :mod:`~delens.optics.wavefront`: optical path difference against a reference sphere, best
  focus, RMS, rotationally symmetric Zernike terms, the Marechal approximation (numba).
- :mod:`~delens.optics.pupil`: the pupil function ``exp(2 pi i W)``: the wavefront's series in
  ``rho^2``, the exact Strehl ratio, its largest value over the focus (numba).
- :mod:`~delens.optics.bessel`: ``J0`` and ``J1`` for the kernels (numba has none).
- :mod:`~delens.optics.image`: the diffraction image of the pupil: OTF (MTF), PSF, encircled
  energy (numba).
- :mod:`~delens.optics.liquids`: named lens liquids, their indices at the d, F, C lines from
  published dispersion formulas.
- :mod:`~delens.optics.kernel`: one state's optics as a vector of numbers (the sweep's path),
  with the continuous-pupil peak-to-valley (interior extremes root-found).
- :mod:`~delens.optics.result`: :class:`OpticalPerformance` and the status names.
- :mod:`~delens.optics.performance`: :func:`optical_performance`, the typed entry point.
- :mod:`~delens.optics.columns`: the optical columns of a sweep's table.
- :mod:`~delens.optics.compiled`: the kernels' decorator (the core's, with numpy's error model).

Units and conventions: ``docs/optics.md``.

The kernels here call the core's kernels (``delens._core``). numba freezes what a cached kernel
calls into its cache entry, so, as in the core, the cache of these kernels lives in a directory
named after the hash of the core's AND this package's sources.
"""

from __future__ import annotations

import hashlib
import importlib
from pathlib import Path

import delens._core as _core

_HERE = Path(__file__).resolve().parent
#: The kernel modules, in import order.
KERNEL_MODULES = ("surface", "paraxial", "raytrace", "wavefront", "pupil", "bessel", "image", "kernel")


def source_hash() -> str:
    """SHA-256 over the core's source hash and every ``.py`` file of this package."""
    digest = hashlib.sha256(_core.SOURCE_HASH.encode())
    for path in sorted(_HERE.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _import_kernels() -> None:
    digest = source_hash()
    with _core.kernel_cache(_HERE, _core.cache_base() / f"optics-{digest[:16]}", digest):
        for name in KERNEL_MODULES:
            importlib.import_module(f"{__name__}.{name}")


_import_kernels()
#: The entry kernels of the optics' cold compile (the first of :func:`optical_performance`, of a
#: state with or without its profile, of a sweep's optical columns, of a given surface) and its CPU
#: seconds on the idle machine (``benchmarks/compile_cost.py``, docs/speed.md): the compile notice's.
_core.COMPILE_ESTIMATES.update(
    {
        name: ("the optics kernels", 9, "after a sweep")
        for name in ("surface_from_unknowns", "profile_sag", "table_kernel", "optics_kernel")
    }
)

from delens.optics.liquids import LIQUID_NAMES, Liquid, liquid  # noqa: E402
from delens.optics.performance import optical_performance  # noqa: E402
from delens.optics.result import STATUS_NAMES, OpticalPerformance  # noqa: E402

__all__ = ["LIQUID_NAMES", "STATUS_NAMES", "Liquid", "OpticalPerformance", "liquid", "optical_performance"]
