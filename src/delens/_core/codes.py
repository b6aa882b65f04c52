"""Every integer code of delens and its name in results and tables: one IntEnum per kind.

numba compiles IntEnum members as integer constants (cached kernels included), so the kernels,
the API, the sweeps and the optics all read the codes here: ``Status.CONVERGED`` in a kernel,
``Status.text_of(record["status"])`` in Python. A member's text (its name in a result, a table
or on the command line) is its name in lower case unless :data:`_TEXTS` says otherwise; the
texts of a kind, in the order its members are defined here, are ``Kind.texts()`` (the
dictionaries of the sweeps' categorical columns).
"""

from __future__ import annotations

from enum import IntEnum

#: The texts that are not the member's name in lower case, by (kind, member).
_TEXTS = {
    ("Status", "NO_FAILURE"): "no_failure_found",
    ("Mode", "LT"): "LT",
    ("Mode", "EB"): "EB",
    ("Mode", "EMI"): "EMI",
}


class Code(IntEnum):
    """An integer code with a text (the base of every kind below; it has no members)."""

    @property
    def text(self) -> str:
        """The code's name in results and tables."""
        return _TEXTS.get((type(self).__name__, self.name), self.name.lower())

    @classmethod
    def text_of(cls, code) -> str:
        """The text of an integer code of this kind (a record field, a float column entry)."""
        return cls(int(code)).text

    @classmethod
    def texts(cls) -> tuple[str, ...]:
        """The texts of every code of this kind, in definition order."""
        return tuple(member.text for member in cls)

    @classmethod
    def from_text(cls, text: str) -> Code:
        """The code of a text; ``ValueError`` naming the valid texts otherwise."""
        for member in cls:
            if member.text == text:
                return member
        raise ValueError(f"{text!r} is not a {cls.__name__} code: one of {', '.join(cls.texts())}")


class Status(Code):
    """How a solve ended: converged (within its stated accuracy) or the reason it did not."""

    CONVERGED = 0
    NO_CONVERGENCE = 1
    GENT_LIMIT = 2
    LOSS_OF_TENSION = 3
    ELECTROMECHANICAL_INSTABILITY = 4
    BAD_INPUT = 5
    NO_FAILURE = 6
    ELECTRICAL_BREAKDOWN = 7
    NON_FINITE = 8
    #: A kernel call spent its work budget (continuation steps or Newton iterations).
    WORK_LIMIT = 9
    #: Solved, but the accuracy target was not met at the finest mesh allowed (delens.refine).
    INACCURATE = 10
    #: Not a kernel code: the sweep's name for a design whose solve raised (delens.sweep.isolate).
    ERROR = 11
    #: A locking model (Arruda-Boyce) at or beyond its locking stretch: the generalisation of GENT_LIMIT.
    LOCKING_STRETCH = 12
    #: A stage of the failure search that did not run (``rest_status``/``end_status`` only).
    NOT_STARTED = -1


#: Every status a result's or a table row's ``status`` can carry (NOT_STARTED is a stage's only).
RESULT_STATUSES = tuple(member for member in Status if member is not Status.NOT_STARTED)
#: Their texts, in code order.
STATUS_TEXTS = tuple(member.text for member in RESULT_STATUSES)


class Mode(Code):
    """The failure mode of a failure-limited state (Sec. V of the paper, eq 19)."""

    LT = 0
    EB = 1
    EMI = 2
    NONE = -1


class Search(Code):
    """The path that solved a design: the bordered solve (``delens._core.direct``), the voltage
    ramp (``delens._core.failure``), or none (bad input)."""

    DIRECT = 1
    RAMP = 2
    NONE = 0


class BranchEnd(Code):
    """How a followed branch ended (``delens._core.branch``): not located, a fold of phi, or the
    neo-Hookean frame's runaway to its limit."""

    NONE = 0
    FOLD = 1
    ASYMPTOTE = 2


class Tension(Code):
    """Where loss of tension is read: anywhere in the actuator, at the frame only, or not at all
    (a membrane allowed to wrinkle: only EB and EMI end the search)."""

    ANYWHERE = 0
    OUTER_EDGE = 1
    IGNORED = 2


class Condition(Code):
    """The fourth equation of the bordered system (``delens._core.bordered``): a failure
    condition's margin, a linear equation ``w . z = c``, or none (fixed voltage)."""

    LOSS_OF_TENSION = 0
    ELECTRICAL_BREAKDOWN = 1
    LINEAR = 2
    FOLD = 3  # a warm start's condition only: the fold of the branch (delens._core.direct.fold_from_start)
    NONE = -1


class System(Code):
    """The ODE system a Runge-Kutta kernel steps (``delens._core.rk45``): the lens (eqs 1, 2,
    17, 18) or the actuator (eqs 19, 20)."""

    LENS = 0
    ACTUATOR = 1


class OpticsStatus(Code):
    """How an optical evaluation ended (``delens.optics``): converged, or why the exact trace
    stopped."""

    CONVERGED = 0
    TOTAL_INTERNAL_REFLECTION = 1
    APERTURE_OUTSIDE_LENS = 2
    RAY_MISSED_SURFACE = 3
    NO_PROFILE = 4
    SURFACE_NOT_SINGLE_VALUED = 5
    LENS_SHOT_FAILED = 6
    BEST_FOCUS_NOT_FOUND = 7
    NON_FINITE = 8


class Ray(Code):
    """How one traced ray ended (``delens.optics.raytrace``)."""

    OK = 0
    TOTAL_INTERNAL_REFLECTION = 1
    MISSED_SURFACE = 2
    OUTSIDE_LENS = 3


class Surface(Code):
    """How a lens surface was built (``delens.optics.surface``)."""

    OK = 0
    NOT_SINGLE_VALUED = 1
    LENS_SHOT_FAILED = 2


class MtfStatus(Code):
    """How the MTF at one frequency ended (``delens.optics.image``; the sweep's ``*_mtf_status``)."""

    COMPUTED = 0
    NOT_REQUESTED = 1  # no frequency asked for (a scene without mtf_cpmm)
    NOT_TRACED = 2  # the optics did not converge (the optics status says why)
    OVER_WORK_LIMIT = 3  # the phase difference changes by more than the OTF rule's work limit
    AFOCAL = 4  # a flat membrane: no image plane


class FocusScan(Code):
    """What the optics kernel's ``scan_focus`` asks for (``delens.optics.kernel``): no largest
    Strehl ratio over the focus, the search (``delens.optics.pupil.max_strehl``), or its
    reference path (``max_strehl_reference``, the check)."""

    NONE = 0
    SEARCH = 1
    REFERENCE = 2


class Model(Code):
    """The membrane's hyperelastic model (``_core/material.py``; ``delens.materials.MODELS``)."""

    GENT = 0  # and neo-Hookean: 1/J_lim = 0
    MOONEY_RIVLIN = 1
    ARRUDA_BOYCE = 2
    OGDEN = 3
