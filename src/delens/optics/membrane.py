"""The membrane shells in the optical path, paraxially (issue 23, item 5, in part).

The model's membrane is a surface; the device's is two elastomer layers, one per cap, of
thickness ``H_layer`` before stretching and ``H_layer / (l1 l2)`` after (incompressible), so
``H_layer / l0^2`` at the apex. Taken here: each computed cap is the **mid-surface** of its
shell, so near the axis the shell is bounded by spheres of radius ``rho + h/2`` (outside) and
``rho - h/2`` (inside, against the liquid), concentric with the apex sphere; the liquid's centre
thickness is ``2 w0 - h``. The system (medium, shell, liquid, shell, medium) is traced
paraxially (the ``y``, ``n u`` ray of any optics text, e.g. Hecht, Optics, Sec. 6.2), giving
its power and its back focal point. Only the paraxial part: the shells' effect on the
aberrations (the exact trace through four surfaces) is not computed.
"""

from __future__ import annotations

import math


def shell_lens(apex_radius, half_thickness, shell_thickness, index, shell_index, medium_index):
    """``(power, back focus)`` of the lens with its two shells: power in the inverse length
    unit, the back focal point measured from the lens's middle plane (the no-shell lens has it
    at ``half_thickness + back focal length``); ``(0, inf)`` for a flat membrane."""
    if math.isinf(apex_radius):
        return 0.0, math.inf
    h = shell_thickness
    if not (0.0 <= h < min(2.0 * half_thickness, 2.0 * apex_radius)):
        raise ValueError(
            f"shell thickness must be in [0, min(2 w0, 2 rho)) = [0, {min(2.0 * half_thickness, 2.0 * apex_radius):.6g}), got {h!r}"
        )
    surfaces = (
        (1.0 / (apex_radius + 0.5 * h), shell_index, h),
        (1.0 / (apex_radius - 0.5 * h), index, 2.0 * half_thickness - h),
        (-1.0 / (apex_radius - 0.5 * h), shell_index, h),
        (-1.0 / (apex_radius + 0.5 * h), medium_index, 0.0),
    )
    y, nu, n = 1.0, 0.0, medium_index  # a collimated ray at unit height; nu = n u
    for curvature, n_after, gap in surfaces:
        nu = nu - y * (n_after - n) * curvature
        n = n_after
        y = y + gap * nu / n
    if nu == 0.0:
        return 0.0, math.inf
    power = -nu  # n_m u' / y_0 with y_0 = 1
    back_focus = half_thickness + 0.5 * h - y * medium_index / nu
    return power, back_focus
