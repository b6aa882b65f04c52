"""The kernels' typed inputs and outputs: numpy record dtypes and namedtuples, by field name.

Inside the kernels a design, the solver settings and the scratch workspace are namedtuples; a
kernel's result is a record (``out.voltage = ...``) of one of the dtypes below, and a batch of
results a record array, read in Python by column (``out["voltage"]``). Counters and status codes
are integer fields. A change of a layout is a change of a type: numba compiles anew.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from delens._core.material import MATERIAL_PARAMETERS

#: A design as the kernels take it: b/B, v/A^3 (the volume over the frame-free radius A, that is
#: ``volume * prestretch^3``), B/A, 1/J_lim (0 = neo-Hookean) and the breakdown field.
#: ``material`` is the membrane's :class:`delens._core.material.MaterialParameters` (model code and
#: parameters, a tuple): every solver kernel reads the material from it. ``inverse_jlim`` is kept for
#: the Gent-only kernels: NaN for the other models.
DesignParameters = namedtuple(
    "DesignParameters", ("prestretch", "cap_volume", "size", "inverse_jlim", "breakdown_field", "material")
)
#: The kernels' breakdown field of a design without breakdown (``Design.breakdown_field = inf``):
#: finite, so that scaled EB margins stay numbers (about 1, never reached).
NO_BREAKDOWN = 2.0**255
#: A batch of designs (one record per design, the fields of :class:`DesignParameters`).
#: A material as a record (model code, parameter array).
MATERIAL_DTYPE = np.dtype([("model", np.int64), ("parameters", np.float64, (MATERIAL_PARAMETERS,))])
DESIGN_DTYPE = np.dtype([(name, np.float64) for name in DesignParameters._fields[:-1]] + [("material", MATERIAL_DTYPE)])

#: The fixed-step solver's settings (see :class:`delens.solver.Settings`); ``warm_block`` is
#: the block size of the warm starts in the failure batches (0: cold, :mod:`delens._core.batch`);
#: ``step_budget`` the integrator steps one kernel call may spend (``newton.iteration_budget``:
#: ``newton.STEP_BUDGET``, less for a refinement level of designs that have not converged yet,
#: :mod:`delens.refine`).
SolverSettings = namedtuple(
    "SolverSettings", ("steps", "actuator_steps", "grading", "tolerance", "max_iterations", "warm_block", "step_budget")
)

#: The workspace of one solve, made once (per design, or per warm-start block of a batch) and
#: passed down every call: Dormand-Prince stages, state vectors, recorded actuator nodes
#: (``actuator_steps + 1`` rows), the empty node table of an unrecorded shot, and the work
#: counters (a one-record array of COUNTERS_DTYPE, see :func:`delens._core.newton.make_counters`).
Workspace = namedtuple("Workspace", ("k", "y_stage", "y", "y_start", "y_try", "dy", "nodes", "no_nodes", "counters"))

#: A solve of the bordered system (:mod:`delens._core.bordered`) at its solution: the 4x4
#: Jacobian and the 2x2 partials of both scaled margins over ``(l1(B), phi)`` of the last
#: computed Jacobian, the lens shot ``(r(1), s1 cos(theta)(1), V, error)``, the actuator shot
#: ``(l2(1), s1(1), error)`` and its scan (a one-record SCAN_DTYPE array).
BorderedSolution = namedtuple("BorderedSolution", ("jacobian", "partials", "lens", "actuator", "scan"))

#: The LT (0) and EB (1) crossings found along a voltage ramp or a branch: whether found, the
#: voltage, R/A where the margin vanished, and the state ``(l0, P, l1(B))`` there.
Crossings = namedtuple("Crossings", ("found", "voltage", "radius", "state"))

#: What the first-failure checks of a bordered failure solve compare against
#: (:mod:`delens._core.direct`): the scaled margins and their branch slopes at the rest state,
#: and the determinant of the shooting Jacobian there.
RestReference = namedtuple("RestReference", ("margins", "slopes", "determinant"))

#: Work done in one kernel call (accumulated over every Newton solve of the call), with the
#: determinant of the last Jacobian and the error estimate of the last converged solve. Of the
#: shots, ``jacobian_lens_shots`` and ``jacobian_actuator_shots`` are the forward-difference
#: columns of the ``jacobians`` Jacobians computed (benchmarks/jacobian_share.py).
COUNTERS_DTYPE = np.dtype(
    [
        ("newton_iterations", np.int64),
        ("lens_shots", np.int64),
        ("actuator_shots", np.int64),
        ("determinant", np.float64),
        ("embedded_error", np.float64),
        ("jacobians", np.int64),
        ("jacobian_lens_shots", np.int64),
        ("jacobian_actuator_shots", np.int64),
    ]
)

#: Extremes over the actuator at a solved state (:func:`delens._core.shots.scan_actuator`):
#: the minimum hoop stress s2 and its R/A, s2 at the frame, the maximum true field e and its
#: R/A, e at the frame, the minimum ds1/dl1 (the EMI margin of eq 19), the maximum I/J_lim.
SCAN_FIELDS = (
    "min_hoop_stress",
    "min_hoop_stress_radius",
    "frame_hoop_stress",
    "max_field",
    "max_field_radius",
    "frame_field",
    "min_stiffness",
    "max_gent_ratio",
)
SCAN_DTYPE = np.dtype([(name, np.float64) for name in SCAN_FIELDS])

#: An equilibrium at one voltage (equilibrium_kernel, curve_kernel): status code, unknowns
#: ``(apex_stretch, pressure, frame_stretch)``, apex radius of curvature ``rho`` and lens radius
#: ``r(A)`` (both over A), work counters, error estimate, Jacobian determinant, then the scan.
EQUILIBRIUM_DTYPE = np.dtype(
    [
        ("status", np.int64),
        ("apex_stretch", np.float64),
        ("pressure", np.float64),
        ("frame_stretch", np.float64),
        ("rho", np.float64),
        ("lens_radius", np.float64),
        ("newton_iterations", np.int64),
        ("lens_shots", np.int64),
        ("actuator_shots", np.int64),
        ("continuation_steps", np.int64),
        ("embedded_error", np.float64),
        ("determinant", np.float64),
    ]
    + [(name, np.float64) for name in SCAN_FIELDS]
)

#: The failure-limited state of a design (failure_kernel). ``mode`` is a
#: :class:`delens._core.codes.Mode`; ``rest_*`` is the rest state, the unprefixed state fields the
#: failure state (rho, lens radius over A); ``lt_*``/``eb_*`` each condition's root where found;
#: ``end_status``/``end_voltage`` how and where the voltage ramp stopped (``Status.NOT_STARTED``
#: in ``rest_status``/``end_status`` when the stage did not run); ``emi_voltage``/``emi_radius``
#: the electromechanical instability where the branch was followed to it (:mod:`delens._core.branch`;
#: NaN elsewhere); ``search`` the path that solved
#: it (a :class:`delens._core.codes.Search`: the bordered solve or the voltage ramp).
FAILURE_DTYPE = np.dtype(
    [
        ("status", np.int64),
        ("mode", np.int64),
        ("voltage", np.float64),
        ("radius", np.float64),
        ("rest_apex_stretch", np.float64),
        ("rest_pressure", np.float64),
        ("rest_frame_stretch", np.float64),
        ("rest_rho", np.float64),
        ("rest_lens_radius", np.float64),
        ("apex_stretch", np.float64),
        ("pressure", np.float64),
        ("frame_stretch", np.float64),
        ("rho", np.float64),
        ("lens_radius", np.float64),
        ("lt_voltage", np.float64),
        ("lt_radius", np.float64),
        ("eb_voltage", np.float64),
        ("eb_radius", np.float64),
        ("newton_iterations", np.int64),
        ("lens_shots", np.int64),
        ("actuator_shots", np.int64),
        ("continuation_steps", np.int64),
        ("embedded_error", np.float64),
        ("rest_status", np.int64),
        ("end_status", np.int64),
        ("end_voltage", np.float64),
        ("emi_voltage", np.float64),
        ("emi_radius", np.float64),
        ("search", np.int64),
    ]
)

#: The end of a followed branch (:func:`delens._core.branch.follow_branch`): its kind (a
#: :class:`delens._core.codes.BranchEnd`), the voltage and R/A of the EMI there, and the state
#: ``(l0, P, l1(B))`` at it; NaN where there is none.
BRANCH_END_DTYPE = np.dtype(
    [
        ("kind", np.int64),
        ("voltage", np.float64),
        ("radius", np.float64),
        ("apex_stretch", np.float64),
        ("pressure", np.float64),
        ("frame_stretch", np.float64),
    ]
)

#: A solved design as the warm start of a neighbour's solve (:func:`delens._core.direct.direct_failure`'s
#: ``start`` and ``solution``): the rest state, the failure point ``(l0, P, l1(B), phi)``, its
#: condition (a :class:`delens._core.codes.Condition`; ``NONE``: no solution, a cold start) and
#: the failure point this design's rest state predicted for that condition (the first prediction
#: of a cold solve; NaN where there is none).
WARM_START_DTYPE = np.dtype(
    [
        ("rest_apex_stretch", np.float64),
        ("rest_pressure", np.float64),
        ("rest_frame_stretch", np.float64),
        ("apex_stretch", np.float64),
        ("pressure", np.float64),
        ("frame_stretch", np.float64),
        ("voltage", np.float64),
        ("condition", np.int64),
        ("predicted_apex_stretch", np.float64),
        ("predicted_pressure", np.float64),
        ("predicted_frame_stretch", np.float64),
        ("predicted_voltage", np.float64),
    ]
)

#: One row of the lens profile: material radius R/A, stretches, slope theta, position r, z
#: (z(A) = 0), nominal stresses.
LENS_ROW_DTYPE = np.dtype([(name, np.float64) for name in ("R", "l1", "l2", "theta", "r", "z", "s1", "s2")])
#: One row of the actuator profile; ``e`` is the true field ``phi l1 l2`` over sqrt(mu/eps).
ACTUATOR_ROW_DTYPE = np.dtype([(name, np.float64) for name in ("R", "l1", "l2", "r", "s1", "s2", "e")])


def nan_records(shape, dtype: np.dtype) -> np.ndarray:
    """A record array of ``shape`` with NaN in every float field (a nested material: model 0,
    NaN parameters)."""
    records = np.empty(shape, dtype)
    for name in dtype.names:
        if dtype[name].names:
            records[name] = nan_records(shape, dtype[name])
        elif dtype[name].kind in "iu":
            records[name] = 0
        else:
            records[name] = np.nan
    return records


def columns(records: np.ndarray) -> dict:
    """A record array as a dict of (copied) column arrays, in field order."""
    return {name: np.array(records[name]) for name in records.dtype.names}
