"""Backend ``nmpc-rti``: a hand-rolled real-time iteration on the NMPC's NLP.

One Gauss-Newton SQP step per controller step. The QP of the linearisation (Hessian
``2 J_r' J_r``, gradient ``2 J_r' r``, constraint Jacobian and residuals) is one CasADi
Function built once, compiled to C and cached by default (``codegen``,
:mod:`mpcbench.control.nmpc.codegen`: about 5 times faster than CasADi's SX virtual machine at
N = 20, which it falls back to without a C compiler); the QP is solved by one persistent
CasADi ``conic`` (``qrqp``, a sparse active-set method, by default; ``osqp`` optional). Its
first call without a warm start (the start of a run) iterates the same SQP to convergence.
The multipliers of each QP are returned in ``extras`` for the controller's dual warm start.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpcbench.backends.base import RawSolution, Status
from mpcbench.control.nmpc import NMPCBackend, NMPCOptions, NMPCProblem

__all__ = ["NMPCRTI", "NMPCRTIOptions"]


@dataclass(frozen=True)
class NMPCRTIOptions(NMPCOptions):
    """Real-time iteration: one Gauss-Newton SQP step per call."""

    qpsol: str = "qrqp"
    """CasADi conic plugin for the QP: "qrqp" (active set) or "osqp"."""
    init_iterations: int = 50
    """SQP iterations of a call without a warm start (the start of a run)."""
    init_tol: float = 1e-6
    """Stop those iterations when the step's infinity norm is below this."""
    codegen: bool = True
    """Evaluate the linearisation with generated C code, compiled once and cached (the first
    build of a formulation on a machine compiles: tens of seconds at N = 20); False, or no C
    compiler, or ``MPCBENCH_NMPC_CODEGEN=0``: CasADi's SX virtual machine (the same numbers)."""

    def __post_init__(self):
        super().__post_init__()
        if self.qpsol not in ("qrqp", "osqp"):
            raise ValueError(f"qpsol must be 'qrqp' or 'osqp', got {self.qpsol!r}")
        if self.init_iterations < 1:
            raise ValueError(f"init_iterations must be at least 1, got {self.init_iterations}")


class NMPCRTI(NMPCBackend):
    """Real-time iteration: one Gauss-Newton SQP step per call, QP by a persistent CasADi conic."""

    name = "nmpc-rti"
    Options = NMPCRTIOptions

    def _build(self, formulation):
        import casadi as ca

        from mpcbench.control.nmpc.codegen import compiled

        lin = formulation.gauss_newton_qp()
        self.engine: str
        self._lin, self.engine = compiled(lin) if self.options.codegen else (lin, "sx-vm: off")
        H, A = lin.sparsity_out(0), lin.sparsity_out(2)
        opts: dict[str, Any]
        if self.options.qpsol == "qrqp":
            opts = {"print_iter": False, "print_header": False, "print_info": False}
        else:
            opts = {"osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": True,
                             "max_iter": 20000}, "warm_start_primal": True, "warm_start_dual": True}
        opts.update(error_on_fail=False, print_time=False)
        self._qp = ca.conic("nmpc_rti_qp", self.options.qpsol, {"h": H, "a": A}, opts)

    def _solve(self, problem: NMPCProblem, warm_start):
        f = problem.formulation
        setup = self._ensure(f)
        o = self.options
        cold = warm_start is None
        w = problem.initial_guess() if cold else warm_start.copy()
        lam_x = problem.lam_x0 if problem.lam_x0 is not None else np.zeros(f.n)
        lam_g = problem.lam_g0 if problem.lam_g0 is not None else np.zeros(f.ng)
        n_iter = o.init_iterations if cold else 1
        t_lin = t_qp = 0.0
        step = math.inf
        qp_iters = 0
        status = Status.ITERATION_LIMIT if cold else Status.OPTIMAL
        raw = ""
        t0 = time.perf_counter()
        it = 0
        for it in range(1, n_iter + 1):  # noqa: B007 - the count is read after the loop
            ta = time.perf_counter()
            H, grad, A, c = self._lin(w, problem.p)
            c = np.asarray(c).reshape(-1)
            tb = time.perf_counter()
            sol = self._qp(h=H, g=grad, a=A, lba=-c, uba=-c, lbx=f.lbw - w, ubx=f.ubw - w,
                           x0=np.zeros(f.n), lam_x0=lam_x, lam_a0=lam_g)
            tc = time.perf_counter()
            t_lin += tb - ta
            t_qp += tc - tb
            st = self._qp.stats()
            raw = str(st.get("return_status", ""))
            qp_iters += int(st.get("iter_count", 0) or 0)
            dw = np.asarray(sol["x"]).reshape(-1)
            if not st.get("success", False) or not np.all(np.isfinite(dw)):
                status = Status.ERROR
                if st.get("success", False):  # the QP solver's word is not why it failed
                    raw = f"non-finite step from the QP solver (which reported '{raw}')"
                break
            w = w + dw
            lam_x = np.asarray(sol["lam_x"]).reshape(-1)
            lam_g = np.asarray(sol["lam_a"]).reshape(-1)
            step = float(np.max(np.abs(dw)))
            if cold and step < o.init_tol:
                status = Status.OPTIMAL
                break
        t1 = time.perf_counter()
        return RawSolution(w if status is not Status.ERROR else None, status, it, setup, t1 - t0,
                           extras={"raw_status": raw, "step_norm": step, "qp_iterations": qp_iters,
                                   "linearise_time": t_lin, "qp_time": t_qp, "cold": cold,
                                   "engine": self.engine,
                                   "lam_x": lam_x, "lam_g": lam_g})
