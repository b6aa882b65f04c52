"""Status codes shared by the kernels and their names in results and tables."""

from __future__ import annotations

CONVERGED = 0
NO_CONVERGENCE = 1
GENT_LIMIT = 2
LOSS_OF_TENSION = 3
ELECTROMECHANICAL_INSTABILITY = 4
BAD_INPUT = 5
NO_FAILURE = 6
ELECTRICAL_BREAKDOWN = 7
NON_FINITE = 8
WORK_LIMIT = 9  # a kernel call spent its work budget (continuation steps or Newton iterations)
#: Solved, but the accuracy target was not met at the finest mesh allowed (delens.refine).
INACCURATE = 10
#: Not a kernel code: the sweep's name for a design whose solve raised (delens.sweep.isolate).
ERROR = 11

NAMES = {
    CONVERGED: "converged",
    NO_CONVERGENCE: "no_convergence",
    GENT_LIMIT: "gent_limit",
    LOSS_OF_TENSION: "loss_of_tension",
    ELECTROMECHANICAL_INSTABILITY: "electromechanical_instability",
    BAD_INPUT: "bad_input",
    NO_FAILURE: "no_failure_found",
    ELECTRICAL_BREAKDOWN: "electrical_breakdown",
    NON_FINITE: "non_finite",
    WORK_LIMIT: "work_limit",
    INACCURATE: "inaccurate",
    ERROR: "error",
}

#: Every status name a result or a table row can carry.
ALL_NAMES = tuple(NAMES.values())


def name(code: int) -> str:
    return NAMES[int(code)]
