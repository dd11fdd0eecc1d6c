"""An independent, certified reference optimum of a QP, for conformance tests and benchmarks.

:func:`reference_solution` solves a QP with solvers reached through qpsolvers (never through
mpcbench's backends) and keeps an answer only when its own multipliers certify it
(:mod:`mpcbench.core.certificate`), so that a test's or a benchmark's yardstick is itself an
optimum, not a claim.
"""

from __future__ import annotations

import warnings

import numpy as np

from mpcbench.core.certificate import certify
from mpcbench.core.conversions import qpsolvers_multipliers, to_qpsolvers_problem
from mpcbench.core.qp import QP
from mpcbench.core.tolerance import Tolerance

__all__ = ["REFERENCE_TOLERANCE", "reference_solution"]


#: what a reference solution's certificate must meet (its multipliers the solver's own)
REFERENCE_TOLERANCE = Tolerance(1e-10, 1e-8)


def reference_solution(qp: QP) -> np.ndarray:
    """A high-accuracy optimum of ``qp``, computed independently of mpcbench's backends and
    certified by its optimality conditions.

    Tries quadprog (an exact dual active-set method) through qpsolvers when installed, then
    Clarabel through qpsolvers with tolerances of 1e-11, and returns the first answer whose
    certificate (:func:`mpcbench.core.certificate.certify`, with the solver's multipliers) holds
    at :data:`REFERENCE_TOLERANCE`; if none does, the answer with the smallest largest relative
    residual (quadprog's, for one, loses digits on QPs whose cost is scaled by 1e6: relative
    dual residuals of 1e-2 where Clarabel's are 1e-12).

    Raises
    ------
    RuntimeError
        If no reference solver finds a solution (e.g. the QP is infeasible).
    """
    import qpsolvers

    problem = to_qpsolvers_problem(qp)
    found: list[tuple[float, np.ndarray]] = []
    attempts: list[tuple[str, dict]] = \
        [("quadprog", {})] if "quadprog" in qpsolvers.available_solvers else []
    attempts.append(("clarabel", {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11,
                                  "max_iter": 500}))
    for solver, settings in attempts:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                sol = qpsolvers.solve_problem(problem, solver=solver, **settings)
            except Exception:  # noqa: BLE001 - a failing reference solver: try the next one
                continue
        if not sol.found or sol.x is None:
            continue
        x = np.asarray(sol.x, dtype=np.float64)
        cert = certify(qp, x, qpsolvers_multipliers(qp, sol))
        if cert.holds(REFERENCE_TOLERANCE):
            return x
        found.append((max(cert.primal_rel, cert.dual_rel, cert.gap_rel), x))
    if not found:
        raise RuntimeError(f"no reference solution found for {qp!r}")
    return min(found, key=lambda t: t[0])[1]
