"""SciPy's SLSQP as an mpcbench backend: an example plugin in a separate package.

SLSQP (sequential least squares programming, Kraft 1988) solves the QP as a
general smooth NLP; it is cold-started from ``warm_start`` when given, else from 0.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mpcbench import Backend, Kind, RawSolution, Status


@dataclass(frozen=True)
class SLSQPOptions:
    #: iteration limit
    maxiter: int = 500
    #: stopping tolerance on the objective
    ftol: float = 1e-12

    def __post_init__(self):
        if self.maxiter < 1:
            raise ValueError(f"maxiter must be >= 1, got {self.maxiter}")


class SLSQPBackend(Backend):
    name = "slsqp"
    kind = Kind.EXACT_QP
    warm_starts = True
    requires = ("scipy",)
    Options = SLSQPOptions

    def _solve(self, qp, warm_start):
        from scipy.optimize import LinearConstraint, minimize

        H, g = qp.H_dense, qp.g
        x0 = np.zeros(qp.n) if warm_start is None else warm_start
        cons = [LinearConstraint(qp.A_dense, qp.lb, qp.ub)] if qp.m else []
        t0 = time.perf_counter()
        res = minimize(lambda x: 0.5 * x @ H @ x + g @ x, x0, jac=lambda x: H @ x + g,
                       method="SLSQP", constraints=cons,
                       options={"maxiter": self.options.maxiter, "ftol": self.options.ftol})
        solve_time = time.perf_counter() - t0
        if res.success:
            status = Status.OPTIMAL
        elif res.status == 9:
            status = Status.ITERATION_LIMIT
        elif res.status in (4, 8):
            status = Status.INFEASIBLE
        else:
            status = Status.ERROR
        return RawSolution(res.x, status, iterations=int(res.nit), solve_time=solve_time,
                           extras={"raw_status": str(res.message)})
