"""Three defects of the last closing note, each pinned by a test that failed before its fix:

1. a NaN (or -inf) Gent factor ``q = 1 - I/J_lim`` was reported as ``gent_limit``; it is
   ``non_finite`` now, and only a real ``q <= 0`` (``I >= J_lim``) is ``gent_limit``;
2. v/a^3 between 1e10 and 2e229 was accepted by :class:`delens.Design` and ended ``non_finite``;
3. at B/A >= 1e50 with a tiny volume the rest state said "converged" on an unresolved mesh.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from delens._core import status
from delens._core.actuator import actuator_rhs
from delens._core.lens import lens_rhs
from delens._core.newton import actuator_part, lens_part, make_workspace
from delens._core.records import DesignParameters
from delens._core.rk45 import MAX_STATE, STAGES
from delens._core.shots import actuator_shot, lens_shot
from delens.solver import DEFAULT_SETTINGS

NEO_HOOKEAN = 0.0
GENT_120 = 1.0 / 120.0

# ---------------------------------------------------------------------------------------------
# 1. A NaN Gent term is non_finite, a real one beyond the limit gent_limit.


def lens_status(l1, r, inverse_jlim, radius=0.5):
    y = np.array([l1, r, 0.1, 0.0, 0.0])
    return lens_rhs(radius, y, 0.5, inverse_jlim, np.zeros(MAX_STATE))


def actuator_status(l1, l2, inverse_jlim, radius=2.0):
    return actuator_rhs(radius, np.array([l1, l2]), 0.1, inverse_jlim, np.zeros(MAX_STATE))


@pytest.mark.parametrize("inverse_jlim", [NEO_HOOKEAN, GENT_120])
@pytest.mark.parametrize(
    "l1, l2",
    [
        (math.nan, 4.0),  # a NaN stretch: q is NaN
        (4.0, math.nan),
        (math.inf, 4.0),  # an infinite stretch: I = inf, q = NaN (neo-Hookean, inf * 0) or -inf
        (1e200, 4.0),  # a finite stretch whose invariant overflows: the same
    ],
)
def test_a_non_finite_gent_term_is_non_finite_in_the_right_hand_sides(l1, l2, inverse_jlim):
    assert lens_status(l1, l2 * 0.5, inverse_jlim) == status.NON_FINITE
    assert actuator_status(l1, l2, inverse_jlim) == status.NON_FINITE


def test_a_real_gent_limit_stays_gent_limit():
    # l1 = 12, l2 = 4: I = 144 + 16 + 1/2304 - 3 = 157 > 120, q = -0.31 (finite, <= 0)
    assert lens_status(12.0, 2.0, GENT_120) == status.GENT_LIMIT
    assert actuator_status(12.0, 4.0, GENT_120) == status.GENT_LIMIT
    # just inside the limit (2 l^2 + l^-4 - 3 = 120 at l = 7.842): I(7.8, 7.8) = 118.7
    stretch = 7.8
    assert lens_status(stretch, stretch * 0.5, GENT_120) == status.CONVERGED
    assert actuator_status(stretch, stretch, GENT_120) == status.CONVERGED
    # and the neo-Hookean material has no limit at all
    assert lens_status(12.0, 2.0, NEO_HOOKEAN) == status.CONVERGED
    assert actuator_status(12.0, 4.0, NEO_HOOKEAN) == status.CONVERGED


def shot_arrays():
    return np.zeros((STAGES, MAX_STATE)), np.zeros(MAX_STATE), np.zeros(MAX_STATE), np.zeros((0, MAX_STATE + 1))


@pytest.mark.parametrize("inverse_jlim", [NEO_HOOKEAN, GENT_120])
@pytest.mark.parametrize("apex_stretch", [math.nan, math.inf, 1e200])
def test_a_lens_shot_from_a_non_finite_apex_is_non_finite(apex_stretch, inverse_jlim):
    k, y_stage, y, nodes = shot_arrays()
    code, error = lens_shot(apex_stretch, 0.5, inverse_jlim, 20, 3.0, k, y_stage, y, nodes)
    assert code == status.NON_FINITE and error == math.inf


def test_a_lens_shot_beyond_the_gent_limit_is_gent_limit():
    k, y_stage, y, nodes = shot_arrays()
    code, _ = lens_shot(8.0, 0.5, GENT_120, 20, 3.0, k, y_stage, y, nodes)  # I(8, 8) = 125 > 120
    assert code == status.GENT_LIMIT
    code, _ = lens_shot(4.0, 0.5, GENT_120, 20, 3.0, k, y_stage, y, nodes)
    assert code == status.CONVERGED


@pytest.mark.parametrize("inverse_jlim", [NEO_HOOKEAN, GENT_120])
@pytest.mark.parametrize("frame_stretch", [math.inf, 1e200])
def test_an_actuator_shot_from_a_non_finite_frame_is_non_finite(frame_stretch, inverse_jlim):
    k, y_stage, y, nodes = shot_arrays()
    code, _ = actuator_shot(frame_stretch, 4.0, 2.76, 0.1, inverse_jlim, 32, k, y_stage, y, nodes)
    assert code == status.NON_FINITE


@pytest.mark.parametrize("inverse_jlim", [NEO_HOOKEAN, GENT_120])
def test_the_newton_parts_pass_non_finite_through(inverse_jlim):
    design = DesignParameters(4.0, 0.16 * 64.0, 2.76, inverse_jlim, 7.0)
    settings = DEFAULT_SETTINGS.kernel_settings()
    work = make_workspace(settings.actuator_steps)
    assert lens_part(math.nan, 0.5, design, settings, work)[0] == status.NON_FINITE
    assert lens_part(1e200, 0.5, design, settings, work)[0] == status.NON_FINITE
    assert actuator_part(math.inf, 0.1, design, settings, work, work.no_nodes)[0] == status.NON_FINITE
    assert lens_part(4.0, 0.5, design, settings, work)[0] == status.CONVERGED
    if inverse_jlim:
        assert lens_part(8.0, 0.5, design, settings, work)[0] == status.GENT_LIMIT
