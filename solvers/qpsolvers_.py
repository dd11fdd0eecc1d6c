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

from mpcbench.backends.base import Backend, BackendFamily, Kind, RawSolution, Status
from mpcbench.backends.silence import silenced_stdout
from mpcbench.core.conversions import to_qpsolvers_problem

# High-accuracy settings for solvers whose defaults are loose (1e-6 agreement with an exact solver).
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
# member -> distribution whose version is reported, where it differs from the member's name
_DISTRIBUTIONS = {"proxqp": "proxsuite", "gurobi": "gurobipy", "highs": "highspy",
                  "hpipm": "hpipm_python", "jaxopt_osqp": "jaxopt", "qpswift": "qpSWIFT"}
_EXTRA_QP = {"piqp", "quadprog", "qpalm", "highs"}  # installed by mpcbench[qp]


@dataclass(frozen=True)
class QpsolversOptions:
    """Options of a ``qpsolvers:<solver>`` backend."""

    verbose: bool = False
    """Let the solver print its log."""


class _QpsolversBackend(Backend):
    """One qpsolvers solver, called cold through ``qpsolvers.solve_problem``."""

    kind = Kind.EXACT_QP
    warm_starts = False
    Options = QpsolversOptions
    solver: str = ""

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
                                          verbose=self.options.verbose,
                                          **_ACCURATE.get(self.solver, {}))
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
        return RawSolution(x, status, int(iters), 0.0, t1 - t0, extras={"raw_status": raw})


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
