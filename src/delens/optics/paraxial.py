"""Paraxial optics of the symmetric biconvex thick lens, and its third-order spherical aberration.

Surfaces of curvature ``c`` (front, centre of curvature behind it) and ``-c`` (back), centre
thickness ``d = 2 w0``, liquid index ``n``, medium index ``n_m``. Each surface has the power
``(n - n_m) c``; the lens

    power = 2 (n - n_m) c - (d / n) ((n - n_m) c)^2            (Gullstrand)
    f' = n_m / power,   back focal length = f' (1 - d (n - n_m) c / n)

(the matrix method of any optics text, e.g. Hecht, Optics, Sec. 6.2). Lengths in one unit
(mm in delens), power in its inverse; diopters are the power in 1/m.
"""

from __future__ import annotations

import math

from delens.optics.compiled import jit


@jit
def thick_lens(curvature, thickness, index, medium_index):
    """``(power, effective focal length f', back focal length)`` of the symmetric biconvex lens.

    ``power`` is 0 and both lengths ``inf`` for ``curvature == 0`` (a flat membrane).
    """
    surface_power = (index - medium_index) * curvature
    power = 2.0 * surface_power - thickness / index * surface_power * surface_power
    if power == 0.0:
        return 0.0, math.inf, math.inf
    focal_length = medium_index / power
    return power, focal_length, focal_length * (1.0 - thickness * surface_power / index)


@jit
def seidel_spherical(curvature, thickness, index, medium_index, height):
    """Third-order spherical aberration ``S_I`` of a collimated beam at ``height``.

    The paraxial marginal ray through both surfaces and Welford's surface sums
    ``S_I = -sum A^2 y (u'/n' - u/n)``, ``A = n (y c + u)`` (W. T. Welford, Aberrations of
    Optical Systems, 1986, Sec. 8.2). The primary wave aberration at the pupil edge is
    ``W040 = S_I / 8``.
    """
    total = 0.0
    y = height
    u = 0.0
    n = medium_index
    for surface in range(2):
        c = curvature if surface == 0 else -curvature
        n_after = index if surface == 0 else medium_index
        invariant = n * (y * c + u)
        u_after = (n * u - y * (n_after - n) * c) / n_after
        total -= invariant * invariant * y * (u_after / n_after - u / n)
        if surface == 0:
            y = y + thickness * u_after
        u = u_after
        n = n_after
    return total
