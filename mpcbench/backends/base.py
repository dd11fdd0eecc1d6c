"""The solver interface: one base class and one result type for every backend.

A backend is a class deriving from :class:`Backend`. It declares its options as a
frozen dataclass ``Options`` (defaults and a docstring per field), its ``kind``,
the problem type it solves (``problem_type``, :class:`~mpcbench.QP` unless it is a
nonlinear-program backend), whether it warm-starts, and the import names of the
library it needs. It implements ``_solve(problem, warm_start) -> RawSolution``; the
public :meth:`Backend.solve` wraps that call, times it, converts exceptions and
non-finite answers into an ``error`` status, and scores the answer with the
problem's own ``cost`` and ``violation``.

Stateful backends set up on their first call and use their solver's native
update API on later calls whose :attr:`QP.structure_key` is unchanged;
:meth:`Backend.reset` drops that state. The whole contract, written for plugin
authors, is ``docs/backends.md``.
"""

from __future__ import annotations

import abc
import dataclasses
import functools
import importlib
import importlib.metadata
import math
import time
from typing import Any, ClassVar

import numpy as np

from mpcbench.backends.accuracy import PROFILES, check_profile
from mpcbench.backends.options import NoOptions, parse_options
from mpcbench.backends.results import Kind, RawSolution, SolveResult, Status
from mpcbench.core.qp import QP, Problem
from mpcbench.errors import ProblemError, SolverNotInstalled

__all__ = ["Backend", "BackendFamily", "Kind", "NoOptions", "RawSolution", "SolveResult", "Status",
           "provider_of_module"]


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
    #: the problem class ``solve`` accepts (:class:`~mpcbench.QP`; NLP backends: ``NMPCProblem``)
    problem_type: ClassVar[type] = QP
    #: whether ``solve(problem, warm_start=x0)`` (or internal state) is used to warm-start
    warm_starts: ClassVar[bool] = False
    #: one line on what the warm start does (measured), shown by ``mpcbench solvers``
    warm_start_note: ClassVar[str] = ""
    #: whether results depend on a random seed (then ``Options`` must have a ``seed`` field)
    stochastic: ClassVar[bool] = False
    #: whether it reads :attr:`mpcbench.QP.stages` (a structure-exploiting backend); the stage
    #: QPs of the conformance suite run on every backend, and the stage paths of these are checked
    takes_stages: ClassVar[bool] = False
    #: import names of the libraries the backend needs
    requires: ClassVar[tuple[str, ...]] = ()
    #: distribution of the solver library whose version is reported (default: first of ``requires``)
    distribution: ClassVar[str | None] = None
    #: the pip extra, of the package that provides the backend, that installs ``requires``
    extra: ClassVar[str | None] = None
    #: frozen dataclass declaring the options
    Options: ClassVar[type] = NoOptions
    #: (distribution, version) of the package that provides the class, set by the registry
    #: when it loads an entry point (see :meth:`provider`)
    _provider: ClassVar[tuple[str, str] | None] = None

    def __init__(self, accuracy: str = "default", **options: Any) -> None:
        self.check_installed()
        #: the accuracy profile the backend was asked for (:mod:`mpcbench.backends.accuracy`)
        self.accuracy = check_profile(accuracy, f"backend '{self.name}': option 'accuracy'")
        #: whether the backend maps the profile to its own options (else it runs its defaults)
        self.accuracy_mapped = self.accuracy_options(accuracy) is not None
        self.options = self.parse_options({**options, "accuracy": accuracy})
        #: what the certificate of every answer must meet (the profile's tolerance)
        self.tolerance = PROFILES[accuracy]

    # --------------------------------------------------------------- metadata
    @classmethod
    def option_names(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls.Options)]

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        """The options that ask this backend for the accuracy ``profile`` (``"default"``,
        ``"low"``, ``"mid"``, ``"high"``; :mod:`mpcbench.backends.accuracy`): ``{}`` when there is
        nothing to set, ``None`` when the backend has no mapping (it then runs its defaults,
        and reports say so). The base class maps ``"default"`` to ``{}`` and nothing else."""
        return {} if profile == "default" else None

    @classmethod
    def accuracy_knobs(cls, profile: str) -> dict[str, Any] | None:
        """The library settings the profile comes to, as the accuracy table shows them: by
        default :meth:`accuracy_options`; an adapter whose option stands for several library
        settings (``qpsolvers:<solver>``) shows those."""
        return cls.accuracy_options(profile)

    @classmethod
    def time_limit_options(cls, seconds: float) -> dict[str, Any] | None:
        """The options that limit one solve to ``seconds`` with the library's own limit, or
        ``None`` when it has none (a benchmark then judges the time after the solve)."""
        return None

    @classmethod
    def parse_options(cls, options: dict[str, Any]):
        """Validate ``options`` against :attr:`Options`; unknown names are rejected. An entry
        ``accuracy`` names an accuracy profile (the keyword of the constructor; in a study, an
        option like any other): its mapping (:meth:`accuracy_options`) applies beneath the
        options given."""
        options = dict(options)
        profile = check_profile(options.pop("accuracy", "default"),
                                f"backend '{cls.name}': option 'accuracy'")
        return parse_options(cls.name, cls.Options,
                             {**(cls.accuracy_options(profile) or {}), **options})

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
    def provider(cls) -> tuple[str, str] | None:
        """``(distribution, version)`` of the installed package that provides this backend
        class (``mpcbench`` for the built-in ones, a plugin's own package otherwise), or
        ``None`` for a class defined outside any installed package (a script, a test)."""
        if cls._provider is not None:
            return cls._provider
        return provider_of_module(cls.__module__)

    @classmethod
    def install_hint(cls, missing: str) -> str:
        """What to run to install the missing library ``missing``: the providing package's
        extra when the backend declares one, else the library's own distribution."""
        prov = cls.provider()
        if cls.extra and prov is not None:
            return f"pip install '{prov[0]}[{cls.extra}]'"
        primary = cls.requires[0] if cls.requires else None
        dist = cls.distribution if cls.distribution and missing == primary else missing
        return f"pip install {dist}"

    @classmethod
    def check_installed(cls) -> None:
        missing = cls.missing_requirements()
        if missing:
            raise SolverNotInstalled(
                f"backend '{cls.name}' needs the Python package '{missing[0]}', which is not "
                f"installed: {cls.install_hint(missing[0])}")

    @classmethod
    def version(cls) -> str:
        """Version of the underlying solver library ("-" if it is missing); for a backend
        without a library the providing package's version ("-" if no installed package
        provides the class)."""
        dist = cls.distribution or (cls.requires[0] if cls.requires else None)
        if dist is None:
            prov = cls.provider()
            return prov[1] if prov is not None else "-"
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            return "-"

    # -------------------------------------------------------------- protocol
    @abc.abstractmethod
    def _solve(self, qp: Any, warm_start: np.ndarray | None) -> RawSolution:
        """Solve ``qp`` (a :attr:`problem_type`); return the raw answer and the backend's own
        timings."""

    def reset(self) -> None:  # noqa: B027 - an optional hook, not abstract: a no-op by default
        """Forget any state kept between calls (stateless backends: nothing to do)."""

    def solve(self, qp: Problem, warm_start: np.ndarray | None = None) -> SolveResult:
        """Solve ``qp`` and return a :class:`SolveResult` scored by ``qp`` itself. Never raises for
        solver failures: an exception, a non-finite or mis-shaped point becomes ``Status.ERROR``.

        The timed region (``wall_time``) is the whole call after the problem-type check: the
        warm-start check, the backend's ``_solve`` (its conversions, setup or update, the native
        solve and the packing of its answer), the checks of the answer and the building of the
        result. Scoring (``cost``, ``violation``) is lazy and outside it.

        Raises
        ------
        ProblemError
            If ``qp`` is not a :attr:`problem_type` (a programming error, not a solver failure).
        """
        if not isinstance(qp, self.problem_type):
            raise ProblemError(f"backend '{self.name}' solves {self.problem_type.__name__} "
                               f"problems, got {type(qp).__name__}")
        t0 = _clock()
        if warm_start is not None:
            warm_start = _checked_warm_start(warm_start, qp.n)
        try:
            raw = self._solve(qp, warm_start)
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - a failing solver is a result:
            # a library's sys.exit() too (a KeyboardInterrupt is left to the runner to judge)
            return _failure(qp, t0, f"{type(exc).__name__}: {exc}", self.tolerance)
        if type(raw) is not RawSolution or type(raw.status) is not Status:
            return _failure(qp, t0, f"_solve returned {type(raw).__name__} with status "
                                    f"{getattr(raw, 'status', None)!r}, not a RawSolution with a "
                                    f"Status", self.tolerance)
        x, status, extras = raw.x, raw.status, raw.extras
        # the common case in four cheap tests: a float64 vector of length n whose x'x is finite
        # (exactly when every entry is, short of entries beyond 1e154, treated as non-finite: no
        # QP answer is that large; one BLAS call, no temporary); anything else takes _checked_point
        if x is None:
            if status._usable:
                extras = {**extras, "error": f"status {status.value} without a point"}
                status = Status.ERROR
        elif type(x) is not np.ndarray or x.dtype is not _F64 or x.shape != (qp.n,) \
                or not _isfinite(x.dot(x)):
            x, status, extras = _checked_point(x, qp.n, status, extras)
        result = _from_raw(raw, x, status, extras, qp, self.tolerance)
        result.wall_time = _clock() - t0
        return result

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.options})"


_clock = time.perf_counter
_isfinite = math.isfinite
_from_raw = SolveResult.from_raw
_F64 = np.dtype(np.float64)


def _checked_warm_start(warm_start, n: int) -> np.ndarray | None:
    """``warm_start`` as a float64 array of shape ``(n,)`` with finite entries, else None."""
    if type(warm_start) is not np.ndarray or warm_start.dtype != np.float64:
        warm_start = np.asarray(warm_start, dtype=np.float64)
    if warm_start.shape != (n,) or not math.isfinite(warm_start.sum()):
        return None
    return warm_start


def _checked_point(x, n: int, status: Status, extras: dict):
    """The slow path of the answer check: ``x`` converted to a 1-D float64 array, and kept if it
    has ``n`` finite entries; otherwise no point, ``Status.ERROR`` and the reason in extras."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if x.shape == (n,) and math.isfinite(x.dot(x)):
        return x, status, extras
    return None, Status.ERROR, {
        **extras, "error": f"returned a non-finite or mis-shaped point (shape {x.shape})"}


def _failure(qp, t0: float, error: str, tolerance=None) -> SolveResult:
    """The result of a ``_solve`` that raised or returned something else than a RawSolution:
    no point, ``Status.ERROR``, the whole time since ``t0`` as ``solve_time``."""
    wall = _clock() - t0
    return SolveResult(None, Status.ERROR, None, None, 0, 0.0, wall, wall, problem=qp,
                       extras={"error": error}, tolerance=tolerance)


@functools.cache
def provider_of_module(module: str) -> tuple[str, str] | None:
    """``(distribution, version)`` of the installed package holding the top-level package of
    ``module``, or None (looked up once per top-level name)."""
    top = module.partition(".")[0]
    names = importlib.metadata.packages_distributions().get(top)
    if not names:
        return None
    try:
        return names[0], importlib.metadata.version(names[0])
    except importlib.metadata.PackageNotFoundError:
        return None


class BackendFamily:
    """A group of backends registered under one entry point as ``prefix:member``.

    Used for adapters such as ``qpsolvers:<solver>`` and ``mealpy:<algorithm>``.
    Subclasses implement :meth:`members` (the members installed now) and
    :meth:`backend_class` (the Backend subclass for one member).
    """

    #: the entry point's name, e.g. ``"qpsolvers"``
    prefix: ClassVar[str] = ""
    #: the kind of every member
    kind: ClassVar[Kind] = Kind.OTHER
    #: import names of the library the family needs to list its members
    requires: ClassVar[tuple[str, ...]] = ()
    #: the pip extra, of the package that provides the family, that installs ``requires``
    extra: ClassVar[str | None] = None
    #: ``(distribution, version)`` of the providing package, set by the registry
    _provider: ClassVar[tuple[str, str] | None] = None

    def members(self) -> list[str]:  # pragma: no cover - interface
        """The member names installed now (an ImportError if the family's library is missing)."""
        raise NotImplementedError

    def backend_class(self, member: str) -> type[Backend]:  # pragma: no cover - interface
        """The Backend subclass of one member."""
        raise NotImplementedError

    def install_hint(self) -> str:
        """What to run to install the family's library (see :meth:`Backend.install_hint`)."""
        prov = self._provider or provider_of_module(type(self).__module__)
        if self.extra and prov is not None:
            return f"pip install '{prov[0]}[{self.extra}]'"
        return f"pip install {self.requires[0]}" if self.requires else ""
