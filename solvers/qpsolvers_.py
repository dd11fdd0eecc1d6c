"""Backends ``qpsolvers:<solver>``: every solver of `qpsolvers <https://qpsolvers.github.io>`__.

qpsolvers puts many QP solvers behind one function, ``solve_problem``, for QPs
``min 1/2 x'Px + q'x`` s.t. ``G x <= h``, ``A x = b``, ``lb <= x <= ub``. Each
call sets the solver up from scratch (a *cold* solve), which is how general QP
benchmarks call solvers; compare with the native backends (``osqp``, ``daqp``,
...) to see what persistent state and warm starts buy in MPC.

mpcbench's two-sided rows become ``G x <= h`` rows (``a'x <= ub`` and
``-a'x <= -lb``, infinite sides dropped) and equality rows (``lb == ub``) rows of
``A x = b`` (:func:`mpcbench.core.conversions.to_qpsolvers_problem`). Sparse QPs go to
solvers that accept sparse matrices as CSC, dense QPs to sparse-only solvers as CSC,
everything else dense. Solvers whose
defaults are loose get high-accuracy settings (see ``_ACCURATE``). No warm
start is used. The whole call counts as solve time (setup time 0).

qpsolvers reports only ``found``: the status is ``OPTIMAL`` when found, else
``INFEASIBLE`` if the solver's raw status (kept in ``extras["raw_status"]``) says
so, or for quadprog (which fails only on inconsistent constraints), else
``ERROR``. qpsolvers does not pass on DAQP's exit flag, so for ``qpsolvers:daqp``
an infeasible QP comes back as ``ERROR``.
"""

from __future__ import annotations

import time
import warnings
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpcbench.backends.accuracy import field_tolerance
from mpcbench.backends.base import Backend, BackendFamily, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.backends.silence import silenced_stdout
from mpcbench.core.conversions import qpsolvers_multipliers, to_qpsolvers_problem

# High-accuracy settings for solvers whose defaults are loose (1e-6 agreement with an exact
# solver): the `default` accuracy profile.
_ACCURATE: dict[str, dict[str, Any]] = {
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 100_000},
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "check_duality_gap": True,
               "eps_duality_gap_abs": 1e-9, "eps_duality_gap_rel": 0.0},
    "daqp": {"primal_tol": 1e-9},
    "qpalm": {"eps_abs": 1e-9, "eps_rel": 1e-9},
    # cvxopt (installed with rotorpy) stops at 1e-7 gaps by default: 3e-5 relative cost on the
    # tuned QPs
    "cvxopt": {"abstol": 1e-10, "reltol": 1e-10, "feastol": 1e-10},
}
# The knobs an absolute tolerance eps (the profiles low, mid, high) sets, per solver: qpbenchmark's
# mapping (its SolverSettings.set_eps_abs and set_eps_rel(0)), plus CVXOPT's gap tolerances abstol
# (= eps) and reltol (= 0), which qpbenchmark leaves at 1e-7 and 1e-6: its CVXOPT then stops on a
# relative gap of 1e-6 and fails the absolute 1e-6 and 1e-9 gaps on most MPC QPs (measured on the
# 62 exported seed QPs: mid 40 %, high 0 %, against 100 % with these), and OSQP's polishing off at
# low. Members not listed have no mapping.
_TOLERANCE: dict[str, Any] = {
    "clarabel": lambda e: {"tol_feas": e, "tol_gap_abs": e, "tol_gap_rel": 0.0},
    "cvxopt": lambda e: {"feastol": e, "abstol": e, "reltol": 0.0},
    "daqp": lambda e: {"primal_tol": e, "dual_tol": e},
    "highs": lambda e: {"primal_feasibility_tolerance": e, "dual_feasibility_tolerance": e},
    "osqp": lambda e: {"eps_abs": e, "eps_rel": 0.0, "polishing": e < 1e-3},
    "piqp": lambda e: {"eps_abs": e, "eps_rel": 0.0, "check_duality_gap": True,
                       "eps_duality_gap_abs": e, "eps_duality_gap_rel": 0.0},
    "proxqp": lambda e: {"eps_abs": e, "eps_rel": 0.0, "check_duality_gap": True,
                         "eps_duality_gap_abs": e, "eps_duality_gap_rel": 0.0},
    "qpalm": lambda e: {"eps_abs": e, "eps_rel": 0.0},
    "quadprog": lambda e: {},  # an exact dual active-set method: no tolerance to set
}
# the solvers whose time limit qpsolvers passes on, and its name
_TIME_LIMIT = {"clarabel": "time_limit", "daqp": "time_limit", "highs": "time_limit",
               "osqp": "time_limit", "qpalm": "time_limit"}
# member -> distribution whose version is reported, where it differs from the member's name
_DISTRIBUTIONS = {"proxqp": "proxsuite", "gurobi": "gurobipy", "highs": "highspy",
                  "hpipm": "hpipm_python", "jaxopt_osqp": "jaxopt", "qpswift": "qpSWIFT"}
_EXTRA_QP = {"piqp", "quadprog", "qpalm", "highs"}  # installed by mpcbench[qp]


@dataclass(frozen=True)
class QpsolversOptions:
    """Options of a ``qpsolvers:<solver>`` backend."""

    tolerance: float = 0.0
    """An absolute tolerance set on the solver's own knobs (its primal, dual and gap
    tolerances, relative ones 0: the accuracy profiles' mapping, ``docs/backends.md``); 0 keeps
    mpcbench's accurate defaults."""
    time_limit: float = 0.0
    """Seconds per solve for the solvers whose limit qpsolvers passes on; 0 means none."""
    verbose: bool = False
    """Let the solver print its log."""

    def __post_init__(self) -> None:
        check_ranges(self, non_negative=("tolerance", "time_limit"))


class _QpsolversBackend(Backend):
    """One qpsolvers solver, called cold through ``qpsolvers.solve_problem``."""

    kind = Kind.EXACT_QP
    warm_starts = False
    Options = QpsolversOptions
    solver: str = ""

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        eps = field_tolerance(profile)
        if eps is None:
            return super().accuracy_options(profile)
        return {"tolerance": eps} if cls.solver in _TOLERANCE else None

    @classmethod
    def time_limit_options(cls, seconds: float) -> dict[str, Any] | None:
        return {"time_limit": float(seconds)} if cls.solver in _TIME_LIMIT else None

    @classmethod
    def accuracy_knobs(cls, profile: str) -> dict[str, Any] | None:
        eps = field_tolerance(profile)
        if eps is None or cls.solver not in _TOLERANCE:
            return cls.accuracy_options(profile)
        return dict(_TOLERANCE[cls.solver](eps))

    def _settings(self) -> dict[str, Any]:
        """The keyword arguments of ``solve_problem``: the tolerance's knobs (or the accurate
        defaults) and the time limit."""
        o = self.options
        kw = dict(_TOLERANCE[self.solver](o.tolerance)) if o.tolerance > 0 \
            and self.solver in _TOLERANCE else dict(_ACCURATE.get(self.solver, {}))
        if o.time_limit > 0 and self.solver in _TIME_LIMIT:
            kw[_TIME_LIMIT[self.solver]] = o.time_limit
        return kw

    @classmethod
    def version(cls) -> str:
        import importlib.metadata

        try:
            qv = importlib.metadata.version("qpsolvers")
        except importlib.metadata.PackageNotFoundError:
            return "-"
        return f"{super().version()} (qpsolvers {qv})"

    def _solve(self, qp, warm_start):
        import qpsolvers

        t0 = time.perf_counter()
        # OSQP's C code prints its polishing note whatever `verbose` says
        # (see mpcbench.backends.silence)
        quiet = silenced_stdout() if self.solver == "osqp" and not self.options.verbose \
            else nullcontext()
        with warnings.catch_warnings(), quiet:
            warnings.simplefilter("ignore")
            problem = to_qpsolvers_problem(qp, sparse=self.solver in qpsolvers.sparse_solvers,
                                           dense=self.solver in qpsolvers.dense_solvers)
            sol = qpsolvers.solve_problem(problem, solver=self.solver,
                                          verbose=self.options.verbose, **self._settings())
        t1 = time.perf_counter()
        extras = sol.extras or {}
        info = extras.get("info")
        raw = extras.get("status", getattr(info, "status", None))
        raw = None if raw is None else getattr(raw, "name", str(raw))
        iters = getattr(info, "iter", None)
        if iters is None:  # quadprog: [iterations, ...]
            iters = np.ravel(extras.get("iterations", 0))[0]
        if sol.found:
            status, raw = Status.OPTIMAL, raw or "found"
        else:
            raw = raw or "not found"
            # quadprog fails only on inconsistent constraints (a non-PD H raises)
            infeasible = "infeas" in raw.lower() or self.solver == "quadprog"
            status = Status.INFEASIBLE if infeasible else Status.ERROR
        x = sol.x if sol.found else None
        y = qpsolvers_multipliers(qp, sol) if x is not None else None
        return RawSolution(x, status, int(iters), 0.0, t1 - t0, extras={"raw_status": raw}, y=y)


class QpsolversFamily(BackendFamily):
    """The ``qpsolvers:<solver>`` backends, one per solver qpsolvers finds installed."""

    prefix = "qpsolvers"
    kind = Kind.EXACT_QP
    requires = ("qpsolvers",)
    extra = None

    def __init__(self) -> None:
        self._classes: dict[str, type[Backend]] = {}

    def members(self) -> list[str]:
        import qpsolvers

        return sorted(qpsolvers.available_solvers)

    def backend_class(self, member: str) -> type[Backend]:
        cls = self._classes.get(member)
        if cls is None:
            cls = type(f"Qpsolvers_{member}", (_QpsolversBackend,), {
                "__doc__": f"{member} called cold through qpsolvers.solve_problem.",
                "__module__": __name__,
                "name": f"qpsolvers:{member}", "solver": member, "requires": ("qpsolvers",),
                "distribution": _DISTRIBUTIONS.get(member, member),
                "extra": "qp" if member in _EXTRA_QP else None,
            })
            self._classes[member] = cls
        return cls
