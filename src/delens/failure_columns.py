"""Failure records to result columns: the one path from the failure kernel's output to results.

:func:`failure_columns` turns a batch of ``FAILURE_DTYPE`` records (each at the mesh its design
stopped at, :func:`delens.refine.failure_batch_to_target`) into columns: the status with the
accuracy verdict applied ("inaccurate" where the target ``Settings.rtol`` was not met by
``max_refinement``), the lengths over the prestretched lens radius ``a``, the mesh each row was
solved at and the estimated error. :func:`delens.failure_limit` (the batch of one), the sweep's
table rows (:mod:`delens.sweep.chunk`), the design search and the sensitivity study
(:mod:`delens.studies.design_search`) all read these columns, so they agree on every status.
"""

from __future__ import annotations

import numpy as np

from delens._core.codes import Mode, Search, Status

#: The columns of :func:`failure_columns`, in the order of :class:`delens.FailureLimit`'s fields
#: (``status_code`` and ``mode_code`` are the integer codes behind ``status`` and ``mode``).
COLUMNS = (
    "status",
    "mode",
    "voltage",
    "radius",
    "rho0_over_a",
    "rest_lens_radius_over_a",
    "rho_min_over_a",
    "rho_min_over_rho0",
    "lens_radius_over_a",
    "apex_stretch",
    "pressure",
    "frame_stretch",
    "lt_voltage",
    "lt_radius",
    "eb_voltage",
    "eb_radius",
    "emi_voltage",
    "emi_radius",
    "newton_iterations",
    "lens_shots",
    "actuator_shots",
    "continuation_steps",
    "embedded_error",
    "continuation_end",
    "continuation_end_voltage",
    "steps",
    "actuator_steps",
    "estimated_error",
    "search",
    "status_code",
    "mode_code",
)


def failure_columns(records, prestretch, settings=None, factor=None, estimate=None, accurate=None, valid=None) -> dict:
    """The result columns (:data:`COLUMNS`, arrays over the rows) of failure records.

    ``prestretch`` is each row's b/B (lengths are reported over ``a``); ``settings`` the
    :class:`delens.Settings` the batch was solved with, ``factor``, ``estimate`` and
    ``accurate`` what :func:`delens.refine.failure_batch_to_target` returns with the records.
    A converged row that missed the accuracy target (``accurate`` false, ``settings.rtol`` not
    None) has status "inaccurate" (code ``INACCURATE``; numbers kept). ``estimated_error`` is
    NaN unless the kernel converged; ``steps``/``actuator_steps`` the mesh of the row (0 for
    rows with ``valid`` false). Without ``settings`` (a raw record): no accuracy verdict, mesh
    0 and ``estimated_error`` NaN.
    """
    out = np.atleast_1d(records)
    n = len(out)
    a = np.broadcast_to(np.asarray(prestretch, dtype=np.float64), (n,))
    valid = np.ones(n, dtype=np.bool_) if valid is None else np.asarray(valid, dtype=np.bool_)
    kernel_status = np.asarray(out["status"], dtype=np.int64)
    solved = kernel_status == Status.CONVERGED
    code = kernel_status.copy()
    if settings is not None and settings.rtol is not None and accurate is not None:
        code[solved & ~np.asarray(accurate, dtype=np.bool_)] = Status.INACCURATE
    rho0 = out["rest_rho"] / a
    rho = out["rho"] / a
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(np.isfinite(rho0), rho / rho0, np.nan)
    if settings is None:
        steps = actuator_steps = np.zeros(n, dtype=np.int32)
        estimated = np.full(n, np.nan)
    else:
        levels = np.ones(n, dtype=np.int64) if factor is None else np.asarray(factor, dtype=np.int64)
        lens_mesh, actuator_mesh = settings.mesh_at(levels)
        steps = np.where(valid, lens_mesh, 0).astype(np.int32)
        actuator_steps = np.where(valid, actuator_mesh, 0).astype(np.int32)
        estimated = np.full(n, np.nan) if estimate is None else np.asarray(estimate, dtype=np.float64)
        estimated = np.where(solved & np.isfinite(estimated), estimated, np.nan)
    columns = {
        "status": np.array([Status.text_of(c) for c in code], dtype=object),
        "mode": np.array([Mode.text_of(m) for m in out["mode"]], dtype=object),
        "voltage": np.array(out["voltage"]),
        "radius": np.array(out["radius"]),
        "rho0_over_a": rho0,
        "rest_lens_radius_over_a": out["rest_lens_radius"] / a,
        "rho_min_over_a": rho,
        "rho_min_over_rho0": ratio,
        "lens_radius_over_a": out["lens_radius"] / a,
    }
    for name in ("apex_stretch", "pressure", "frame_stretch", "lt_voltage", "lt_radius", "eb_voltage", "eb_radius"):
        columns[name] = np.array(out[name])
    columns["emi_voltage"] = np.array(out["emi_voltage"])
    columns["emi_radius"] = np.array(out["emi_radius"])
    for name in ("newton_iterations", "lens_shots", "actuator_shots", "continuation_steps"):
        columns[name] = out[name].astype(np.int32)
    columns.update(
        embedded_error=np.array(out["embedded_error"]),
        continuation_end=np.array([Status.text_of(c) for c in out["end_status"]], dtype=object),
        continuation_end_voltage=np.array(out["end_voltage"]),
        steps=steps,
        actuator_steps=actuator_steps,
        estimated_error=estimated,
        search=np.array([Search.text_of(v) for v in out["search"]], dtype=object),
        status_code=code,
        mode_code=np.asarray(out["mode"], dtype=np.int64),
    )
    return columns
