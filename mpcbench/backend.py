"""The solver interface: one protocol and one result type for every backend.

A backend is a class deriving from :class:`Backend`. It declares its options as a
frozen dataclass ``Options`` (defaults and a docstring per field), its ``kind``,
whether it warm-starts, and the import names of the library it needs. It
implements ``_solve(qp, warm_start) -> RawSolution``; the public
:meth:`Backend.solve` wraps that call, times it, converts exceptions and
non-finite answers into an ``error`` status, and scores the answer with the
QP's own :meth:`~mpcbench.QP.cost` and :meth:`~mpcbench.QP.violation`.

Stateful backends set up on their first call and use their solver's native
update API on later calls whose :attr:`QP.structure_key` is unchanged;
:meth:`Backend.reset` drops that state.
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import importlib
import importlib.metadata
import math
import time
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .errors import OptionError, SolverNotInstalled
from .qp import QP

__all__ = ["Status", "Kind", "RawSolution", "SolveResult", "Backend", "BackendFamily", "NoOptions"]


class Status(str, enum.Enum):
    """Normalised solver status."""

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"            # solved to reduced accuracy
    INFEASIBLE = "infeasible"            # primal (or dual) infeasibility detected
    ITERATION_LIMIT = "iteration_limit"  # stopped at the iteration budget (always so for metaheuristics)
    TIME_LIMIT = "time_limit"
    ERROR = "error"                      # the solver failed, raised or returned a non-finite point

    @property
    def has_solution(self) -> bool:
        """Whether a point usable as a control move comes with this status."""
        return self._usable


# precomputed per member: Enum comparisons cost about 0.4 us, and this is asked on every solve
for _s in Status:
    _s._usable = _s in (Status.OPTIMAL, Status.INACCURATE, Status.ITERATION_LIMIT, Status.TIME_LIMIT)
del _s


class Kind(str, enum.Enum):
    """What kind of method a backend is."""

    EXACT_QP = "exact QP"
    METAHEURISTIC = "metaheuristic"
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


class SolveResult:
    """The one result type every backend returns.

    Attributes
    ----------
    x : ndarray or None
        The point returned (``None`` if the backend gave none).
    status : Status
        Normalised status.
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
        Seconds for the whole :meth:`Backend.solve` call, wrapper included.
    evaluations : int
        Objective evaluations (metaheuristics; 0 for exact solvers).
    extras : dict
        Solver-specific information (raw status string, duals, error message...).
    """

    __slots__ = ("x", "status", "iterations", "setup_time", "solve_time", "wall_time", "evaluations", "extras",
                 "_cost", "_violation", "_problem")

    def __init__(self, x, status: Status, cost: float | None = None, violation: float | None = None,
                 iterations: int = 0, setup_time: float = 0.0, solve_time: float = 0.0, wall_time: float = 0.0,
                 evaluations: int = 0, extras: dict[str, Any] | None = None, *, problem=None) -> None:
        self.x = x
        self.status = status
        self.iterations = iterations
        self.setup_time = setup_time
        self.solve_time = solve_time
        self.wall_time = wall_time
        self.evaluations = evaluations
        self.extras = {} if extras is None else extras
        self._cost = cost
        self._violation = violation
        self._problem = problem

    @property
    def cost(self) -> float:
        if self._cost is None:
            self._cost = self._problem.cost(self.x) if (self.x is not None and self._problem is not None) \
                else float("nan")
        return self._cost

    @property
    def violation(self) -> float:
        if self._violation is None:
            self._violation = self._problem.violation(self.x) if (self.x is not None and self._problem is not None) \
                else float("inf")
        return self._violation

    @property
    def ok(self) -> bool:
        return self.x is not None and self.status._usable

    def __repr__(self) -> str:
        return (f"SolveResult(status={self.status.value}, cost={self.cost:.6g}, violation={self.violation:.3g}, "
                f"iterations={self.iterations}, wall_time={self.wall_time:.3g} s)")


@dataclass(frozen=True)
class NoOptions:
    """A backend without options."""


def _check_option_type(backend: str, f: dataclasses.Field, value: Any, hints: dict) -> Any:
    """Check (and lightly coerce) one option value against its declared type."""
    tp = hints.get(f.name, f.type)
    origin = typing.get_origin(tp)
    allowed = typing.get_args(tp) if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)) else (tp,)
    for a in allowed:
        if a is type(None) and value is None:
            return value
        if a is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if a is int and isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            return int(value)
        if a is bool and isinstance(value, (bool, np.bool_)):
            return bool(value)
        if a is str and isinstance(value, str):
            return value
        if a not in (float, int, bool, str, type(None)) and not isinstance(a, str):
            try:
                if isinstance(value, a):
                    return value
            except TypeError:  # parametrised generics: accept
                return value
    names = " or ".join(getattr(a, "__name__", str(a)) for a in allowed)
    raise OptionError(f"backend '{backend}': option '{f.name}' must be {names}, got {type(value).__name__} {value!r}")


class Backend(abc.ABC):
    """Base class of every solver backend.

    Subclasses set the class attributes below and implement :meth:`_solve`
    (and :meth:`reset` if they keep state). Construct through
    :func:`mpcbench.get_solver` or directly with keyword options.
    """

    #: registered name (lower case), e.g. ``"osqp"``
    name: ClassVar[str] = ""
    #: what kind of method it is
    kind: ClassVar[Kind] = Kind.OTHER
    #: whether ``solve(qp, warm_start=x0)`` (or internal state) is used to warm-start
    warm_starts: ClassVar[bool] = False
    #: whether results depend on a random seed
    stochastic: ClassVar[bool] = False
    #: import names of the libraries the backend needs
    requires: ClassVar[tuple[str, ...]] = ()
    #: distribution whose version is reported (default: first of ``requires``)
    distribution: ClassVar[str | None] = None
    #: the pip extra of mpcbench that installs ``requires``
    extra: ClassVar[str | None] = None
    #: frozen dataclass declaring the options
    Options: ClassVar[type] = NoOptions

    def __init__(self, **options: Any) -> None:
        self.check_installed()
        self.options = self.parse_options(options)

    # --------------------------------------------------------------- metadata
    @classmethod
    def option_names(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls.Options)]

    @classmethod
    def parse_options(cls, options: dict[str, Any]):
        """Validate ``options`` against :attr:`Options`; unknown names are rejected."""
        fields = {f.name: f for f in dataclasses.fields(cls.Options)}
        unknown = sorted(set(options) - set(fields))
        if unknown:
            known = ", ".join(fields) or "none"
            raise OptionError(f"backend '{cls.name}' has no option '{unknown[0]}' (options: {known})")
        hints = typing.get_type_hints(cls.Options)
        checked = {k: _check_option_type(cls.name, fields[k], v, hints) for k, v in options.items()}
        try:
            return cls.Options(**checked)
        except (ValueError, TypeError) as exc:
            raise OptionError(f"backend '{cls.name}': {exc}") from None

    @classmethod
    def missing_requirements(cls) -> list[str]:
        missing = []
        for mod in cls.requires:
            try:
                importlib.import_module(mod)
            except ImportError:
                missing.append(mod)
        return missing

    @classmethod
    def is_installed(cls) -> bool:
        return not cls.missing_requirements()

    @classmethod
    def check_installed(cls) -> None:
        missing = cls.missing_requirements()
        if missing:
            hint = f"pip install 'mpcbench[{cls.extra}]'" if cls.extra else f"pip install {missing[0]}"
            raise SolverNotInstalled(
                f"backend '{cls.name}' needs the Python package '{missing[0]}', which is not installed: {hint}")

    @classmethod
    def version(cls) -> str:
        """Version of the underlying library ("-" if it has none or is missing)."""
        dist = cls.distribution or (cls.requires[0] if cls.requires else None)
        if dist is None:
            from . import __version__
            return __version__
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            return "-"

    # -------------------------------------------------------------- protocol
    @abc.abstractmethod
    def _solve(self, qp: QP, warm_start: np.ndarray | None) -> RawSolution:
        """Solve ``qp``; return the raw answer and the backend's own timings."""

    def reset(self) -> None:
        """Forget any state kept between calls (stateless backends: nothing to do)."""

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> SolveResult:
        """Solve ``qp`` and return a :class:`SolveResult` scored by ``qp`` itself. Never raises for
        solver failures: an exception, a non-finite or mis-shaped point becomes ``Status.ERROR``."""
        n = qp.n
        if warm_start is not None:
            if type(warm_start) is not np.ndarray or warm_start.dtype != np.float64:
                warm_start = np.asarray(warm_start, dtype=np.float64)
            if warm_start.shape != (n,) or not math.isfinite(warm_start.sum()):
                warm_start = None
        t0 = time.perf_counter()
        try:
            raw = self._solve(qp, warm_start)
        except Exception as exc:  # a failing solver is a result, not a crash
            wall = time.perf_counter() - t0
            return SolveResult(None, Status.ERROR, None, None, 0, 0.0, wall, wall, problem=qp,
                               extras={"error": f"{type(exc).__name__}: {exc}"})
        wall = time.perf_counter() - t0
        x, status, extras = raw.x, raw.status, raw.extras
        if x is not None:
            if type(x) is not np.ndarray or x.dtype != np.float64 or x.ndim != 1:
                x = np.asarray(x, dtype=np.float64).reshape(-1)
            # x'x is finite exactly when every entry is, short of entries beyond 1e154 (treated as
            # non-finite: no QP answer is that large): one BLAS call, no temporary, 0.3 us
            if x.shape != (n,) or not math.isfinite(x.dot(x)):
                extras = {**extras, "error": f"returned a non-finite or mis-shaped point (shape {x.shape})"}
                x, status = None, Status.ERROR
        if x is None and status._usable:
            status = Status.ERROR
        return SolveResult(x, status, None, None, raw.iterations, raw.setup_time, raw.solve_time, wall,
                           raw.evaluations, extras, problem=qp)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.options})"


class BackendFamily:
    """A group of backends registered under one entry point as ``prefix:member``.

    Used for adapters such as ``qpsolvers:<solver>`` and ``mealpy:<algorithm>``.
    Subclasses implement :meth:`members` (the members installed now) and
    :meth:`backend_class` (the Backend subclass for one member).
    """

    prefix: ClassVar[str] = ""
    kind: ClassVar[Kind] = Kind.OTHER
    requires: ClassVar[tuple[str, ...]] = ()
    extra: ClassVar[str | None] = None

    def members(self) -> list[str]:  # pragma: no cover - interface
        raise NotImplementedError

    def backend_class(self, member: str) -> type[Backend]:  # pragma: no cover - interface
        raise NotImplementedError
