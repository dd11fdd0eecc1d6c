"""Backend for `OSQP <https://osqp.org>`__ (native ``osqp.OSQP`` object, osqp >= 1.0).

OSQP is an operator-splitting (ADMM) method for convex QPs ``min 1/2 x'Px + q'x``
s.t. ``l <= A x <= u``, mpcbench's own form, so no conversion is needed. It
assumes ``P`` positive semi-definite and factorises one quasi-definite KKT
matrix at setup; the iterations are cheap but converge linearly, so high
accuracy comes from solution polishing (an active-set refinement at the end).

**State and warm start.** The solver object is set up on the first call. While
:attr:`QP.structure_key` stays the same, later calls use the native
``update(q, l, u, Px, Ax)`` (``Px``/``Ax`` only when ``H``/``A`` are other
objects than last time, since a matrix update refactorises) and OSQP warm-starts
from its previous primal-dual solution; ``solve(qp, warm_start=x)`` overrides
the primal part with ``x``. Dense QPs are passed as CSC matrices of their
nonzero pattern (upper triangle for ``P``; :class:`mpcbench.core.conversions.DensePattern`):
storing the zeros of the MPC constraint matrix would slow the factorisation. A
matrix update whose nonzeros leave the pattern sets the solver up again.

OSQP's C code prints "Polishing not needed" whatever ``verbose`` says; with
polishing on and ``verbose`` off, the process-level stdout is silenced around
the solve call (about 5 us).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

from mpcbench.backends.accuracy import field_tolerance
from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.backends.silence import silenced_stdout
from mpcbench.core.conversions import DensePattern, canonical_csc


@dataclass(frozen=True)
class OSQPOptions:
    """OSQP settings (the defaults favour accuracy: 1e-6 agreement with an exact solver)."""

    eps_abs: float = 1e-9
    """Absolute tolerance on the primal and dual residuals."""
    eps_rel: float = 1e-9
    """Relative tolerance on the primal and dual residuals."""
    max_iter: int = 100_000
    """Iteration budget (ADMM iterations)."""
    polishing: bool = True
    """Refine the ADMM solution on its guessed active set."""
    rho: float = 0.1
    """Initial ADMM step size (adapted during the run)."""
    adaptive_rho: bool = True
    """Adapt ``rho`` during the run."""
    time_limit: float = 0.0
    """Seconds per solve; 0 means none."""
    verbose: bool = False
    """Print OSQP's log."""

    def __post_init__(self) -> None:
        check_ranges(self,
                     positive=("rho",),
                     non_negative=("eps_abs", "eps_rel", "time_limit"),
                     at_least_one=("max_iter",))


class OSQPBackend(Backend):
    name = "osqp"
    kind = Kind.EXACT_QP
    warm_starts = True
    requires = ("osqp",)
    distribution = "osqp"
    extra = None
    Options = OSQPOptions

    # osqp.SolverStatus values: solved, solved inaccurate, primal infeasible (inaccurate),
    # dual infeasible (inaccurate), max iter reached, time limit reached; others are errors
    _STATUS: ClassVar[dict[int, Status]] = {
        1: Status.OPTIMAL, 2: Status.INACCURATE, 3: Status.INFEASIBLE, 4: Status.INFEASIBLE,
        5: Status.INFEASIBLE, 6: Status.INFEASIBLE, 7: Status.ITERATION_LIMIT, 8: Status.TIME_LIMIT}

    _solver: Any  # an osqp.OSQP, or None
    _pat: tuple[DensePattern, DensePattern] | None

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        """qpbenchmark's mapping (eps_abs = the profile's tolerance, eps_rel = 0); polishing
        on except at ``low``."""
        eps = field_tolerance(profile)
        if eps is None:
            return super().accuracy_options(profile)
        return {"eps_abs": eps, "eps_rel": 0.0, "polishing": profile != "low"}

    @classmethod
    def time_limit_options(cls, seconds: float) -> dict[str, Any]:
        return {"time_limit": float(seconds)}

    def __init__(self, **options) -> None:
        super().__init__(**options)
        o = self.options
        self._settings = {"eps_abs": o.eps_abs, "eps_rel": o.eps_rel, "max_iter": o.max_iter,
                          "polishing": o.polishing, "rho": o.rho, "adaptive_rho": o.adaptive_rho,
                          "time_limit": o.time_limit if o.time_limit > 0 else 1e10,
                          "verbose": o.verbose, "warm_starting": True}
        self._quiet = o.polishing and not o.verbose
        self.reset()

    def reset(self) -> None:
        self._solver = None
        self._key = self._H = self._A = self._pat = None

    def _matrices(self, qp):
        """P (upper) and A as CSC for setup, and functions giving their values for an update."""
        if qp.is_sparse:  # copies: OSQP's Python layer may sort them and re-points their data
            self._pat = None
            P, A = canonical_csc(qp.H_upper_csc).copy(), canonical_csc(qp.A_csc).copy()
            return (P, A, lambda q: canonical_csc(q.H_upper_csc).data,
                    lambda q: canonical_csc(q.A_csc).data)
        pP, pA = DensePattern(qp.H, upper=True), DensePattern(qp.A)
        self._pat = (pP, pA)
        return pP.csc(qp.H), pA.csc(qp.A), (lambda q: pP.values(q.H)), (lambda q: pA.values(q.A))

    def _fits(self, qp) -> bool:
        """Whether a dense QP's new matrices keep the nonzero pattern of the setup."""
        if self._pat is None:
            return True
        pP, pA = self._pat
        return (qp.H is self._H or pP.fits(qp.H)) and (qp.A is self._A or pA.fits(qp.A))

    def _solve(self, qp, warm_start):
        t0 = time.perf_counter()
        if self._solver is None or qp.structure_key != self._key or not self._fits(qp):
            import osqp

            self.reset()  # a failing setup must not leave half of the new state
            P, A, self._px, self._ax = self._matrices(qp)
            self._solver = osqp.OSQP()
            self._solver.setup(P, qp.g, A, qp.lb, qp.ub, **self._settings)
            self._key = qp.structure_key
        else:
            kw = {}
            if qp.H is not self._H:
                kw["Px"] = self._px(qp)
            if qp.A is not self._A:
                kw["Ax"] = self._ax(qp)
            self._solver.update(q=qp.g, l=qp.lb, u=qp.ub, **kw)
        self._H, self._A = qp.H, qp.A
        if warm_start is not None:
            self._solver.warm_start(x=warm_start)
        t1 = time.perf_counter()
        if self._quiet:
            with silenced_stdout():
                res = self._solver.solve(raise_error=False)
        else:
            res = self._solver.solve(raise_error=False)
        t2 = time.perf_counter()
        info = res.info
        status = self._STATUS.get(int(info.status_val), Status.ERROR)
        x = res.x if status.has_solution else None  # a fresh array on every access
        # OSQP's y is mpcbench's convention (P x + q + A'y = 0, y > 0 at an upper side)
        return RawSolution(x, status, int(info.iter), t1 - t0, t2 - t1,
                           extras={"raw_status": info.status},
                           y=res.y if x is not None else None)
