"""What a backend returns: :class:`Status` and :class:`Kind`, the raw answer of a backend's
``_solve`` (:class:`RawSolution`) and the scored result of ``solve`` (:class:`SolveResult`).
Every value and field is explained for plugin authors in ``docs/backends.md``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mpcbench.core.certificate import Certificate
from mpcbench.core.certificate import certify as _certify
from mpcbench.core.qp import QP

__all__ = ["HPIPM_STATUS", "Kind", "RawSolution", "SolveResult", "Status"]

#: HPIPM's return codes (``hpipm_common.h``), for the backends that call it through CasADi
#: (whose statistics give the bare number)
HPIPM_STATUS = {0: "success", 1: "maximum iterations", 2: "minimum step length",
                3: "NaN in the solution", 4: "inconsistent equality constraints"}


_new = object.__new__


class Status(str, enum.Enum):
    """Normalised solver status."""

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"            # solved to reduced accuracy
    INFEASIBLE = "infeasible"            # primal (or dual) infeasibility detected
    ITERATION_LIMIT = "iteration_limit"  # hit the iteration budget (always so for metaheuristics)
    TIME_LIMIT = "time_limit"
    ERROR = "error"                      # the solver failed, raised or returned a non-finite point

    _usable: bool  # not a member: set per member below

    @property
    def has_solution(self) -> bool:
        """Whether a point usable as a control move comes with this status."""
        return self._usable


# precomputed per member: Enum comparisons cost about 0.4 us, and this is asked on every solve
for _s in Status:
    _s._usable = _s in (Status.OPTIMAL, Status.INACCURATE, Status.ITERATION_LIMIT,
                        Status.TIME_LIMIT)
del _s


class Kind(str, enum.Enum):
    """What kind of method a backend is."""

    EXACT_QP = "exact QP"                # solves a QP to optimality (within its tolerances)
    METAHEURISTIC = "metaheuristic"      # a stochastic search on a QP, judged by its cost gap
    NLP = "nonlinear program"            # solves the NMPC's nonlinear program (an NMPCProblem)
    BASELINE = "baseline"                # a fixed answer, no search: the floor to beat
    OTHER = "other"


@dataclass
class RawSolution:
    """What a backend's ``_solve`` returns: the solver's answer, before scoring.

    Times are in seconds and measured by the backend, which alone knows where
    setup ends and solving starts.
    """

    x: np.ndarray | None
    status: Status
    iterations: int = 0
    setup_time: float = 0.0
    solve_time: float = 0.0
    evaluations: int = 0
    extras: dict[str, Any] = field(default_factory=dict)
    y: np.ndarray | None = None
    """The multipliers of the QP's rows as the library gives them, in mpcbench's convention
    (:mod:`mpcbench.core.certificate`: ``H x + g + A'y = 0``, ``y_i > 0`` at an upper side), or
    ``None`` when the backend has none (they are then estimated from ``x`` when a certificate is
    asked for)."""


class SolveResult:
    """The one result type every backend returns.

    Attributes
    ----------
    x : ndarray or None
        The point returned (``None`` if the backend gave none).
    status : Status
        Normalised status, **certified**: a claim of ``OPTIMAL`` from an exact backend whose
        point fails its certificate (:attr:`certificate`) at the tolerance the backend was asked
        for (:attr:`tolerance`, its accuracy profile) reads ``INACCURATE``. Certified on first
        access; :attr:`claimed_status` is the backend's own claim, unchecked.
    claimed_status : Status
        What the backend claimed (after the wrapper's checks of the point).
    y : ndarray or None
        The row multipliers the backend gave (mpcbench's sign convention,
        :mod:`mpcbench.core.certificate`), or ``None``.
    certificate : Certificate or None
        The KKT residuals of ``(x, y)`` computed from the problem (``y`` estimated from ``x``
        when the backend gave none: ``certificate.duals == "estimated"``); ``None`` for a
        problem that is not a QP. Computed on first access.
    certified : bool or None
        Whether the certificate holds at :attr:`tolerance` (``None``: not a QP, or no
        tolerance attached).
    tolerance : Tolerance or None
        What the certificate must meet: the profile the backend was built with.
    cost : float
        ``problem.cost(x)`` computed by mpcbench, never taken from the solver
        (NaN without a point). Computed on first access, so that scoring costs
        nothing on the control path of a loop that does not look at it.
    violation : float
        ``problem.violation(x)`` computed by mpcbench (inf without a point), likewise.
    iterations : int
        Solver iterations (metaheuristics: generations).
    setup_time, solve_time : float
        Seconds spent in the solver's setup/update and in its solve call.
    wall_time : float
        Seconds of the :meth:`Backend.solve` call as it measures itself: everything after the
        problem-type check (the warm-start check, the backend's ``_solve`` with its setup or
        update and solve, the checks of the answer, this object's construction); the lazy
        scoring and certification are outside it.
    evaluations : int
        Objective evaluations (metaheuristics; 0 for exact solvers).
    extras : dict
        Solver-specific information (raw status string, error message...).
    """

    __slots__ = ("_cert", "_certified", "_cost", "_problem", "_status", "_violation",
                 "evaluations", "extras", "iterations", "setup_time", "solve_time", "tolerance",
                 "wall_time", "x", "y")

    def __init__(self, x, status: Status, cost: float | None = None, violation: float | None = None,
                 iterations: int = 0, setup_time: float = 0.0, solve_time: float = 0.0,
                 wall_time: float = 0.0, evaluations: int = 0, extras: dict[str, Any] | None = None,
                 *, problem=None, y=None, tolerance=None) -> None:
        self.x = x
        self._status = status
        self.iterations = iterations
        self.setup_time = setup_time
        self.solve_time = solve_time
        self.wall_time = wall_time
        self.evaluations = evaluations
        self.extras = {} if extras is None else extras
        self._cost = cost
        self._violation = violation
        self._problem = problem
        self.y = y
        self.tolerance = tolerance
        self._cert: Certificate | None = None
        self._certified: bool | None = None

    @classmethod
    def from_raw(cls, raw: RawSolution, x, status: Status, extras: dict[str, Any],
                 problem, tolerance=None) -> SolveResult:
        """The result of a checked ``raw`` answer (``x``, ``status`` and ``extras`` as checked),
        ``wall_time`` 0 until the caller sets it: what :meth:`Backend.solve` builds on every
        call, without the keyword handling of ``__init__`` (0.3 us less)."""
        self = _new(cls)
        self.x = x
        self._status = status
        self.iterations = raw.iterations
        self.setup_time = raw.setup_time
        self.solve_time = raw.solve_time
        self.wall_time = 0.0
        self.evaluations = raw.evaluations
        self.extras = extras
        self._cost = self._violation = None
        self._problem = problem
        self.y = raw.y
        self.tolerance = tolerance
        self._cert = None
        self._certified = None
        return self

    @property
    def claimed_status(self) -> Status:
        return self._status

    @property
    def status(self) -> Status:
        s = self._status
        if s is _OPTIMAL and self.tolerance is not None and self.certified is False:
            return _INACCURATE
        return s

    @property
    def certificate(self) -> Certificate | None:
        c = self._cert
        if c is None:
            p = self._problem
            if not isinstance(p, QP):
                return None
            c = self._cert = _certify(p, self.x, self.y)
        return c

    @property
    def certified(self) -> bool | None:
        c = self._certified
        if c is None and self.tolerance is not None:
            cert = self.certificate
            if cert is not None:
                c = self._certified = cert.holds(self.tolerance)
        return c

    @property
    def cost(self) -> float:
        if self._cost is None:
            self._cost = self._problem.cost(self.x) \
                if (self.x is not None and self._problem is not None) else float("nan")
        return self._cost

    @property
    def violation(self) -> float:
        if self._violation is None:
            self._violation = self._problem.violation(self.x) \
                if (self.x is not None and self._problem is not None) else float("inf")
        return self._violation

    @property
    def ok(self) -> bool:
        """A point usable as a control move: ``x`` with a status that has one (the certified
        status has one whenever the claimed one does, so this costs no certification)."""
        return self.x is not None and self._status._usable

    def __repr__(self) -> str:
        return (f"SolveResult(status={self.status.value}, cost={self.cost:.6g}, "
                f"violation={self.violation:.3g}, iterations={self.iterations}, "
                f"wall_time={self.wall_time:.3g} s)")


_OPTIMAL = Status.OPTIMAL
_INACCURATE = Status.INACCURATE
