"""Backend ``nmpc-ipopt``: the NMPC's NLP solved to convergence by IPOPT (exact Hessian, MUMPS).

The exact baseline of the NMPC (:mod:`mpcbench.control.nmpc`). Both ``solve`` paths
warm-start from the previous solution shifted by one interval; IPOPT uses a second
solver object, with ``warm_start_init_point`` and a small ``mu_init``, whenever duals are
available, and a cold-start object otherwise.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from mpcbench.backends.base import RawSolution, Status
from mpcbench.control.nmpc import NMPCBackend, NMPCOptions, NMPCProblem

__all__ = ["NMPCIpopt", "NMPCIpoptOptions"]


@dataclass(frozen=True)
class NMPCIpoptOptions(NMPCOptions):
    """IPOPT to convergence (exact Hessian, MUMPS)."""

    tol: float = 1e-6
    """IPOPT's overall convergence tolerance."""
    max_iter: int = 100
    """IPOPT iteration budget per step."""
    mu_init_warm: float = 1e-3
    """Initial barrier parameter when warm-started (cold starts use IPOPT's 0.1)."""
    max_wall_time: float = 0.0
    """Seconds per solve; 0 means none (IPOPT's max_wall_time)."""
    print_level: int = 0
    """IPOPT's print level."""

    def __post_init__(self):
        super().__post_init__()
        if not self.tol > 0:
            raise ValueError(f"tol must be positive, got {self.tol!r}")
        if self.max_iter < 1:
            raise ValueError(f"max_iter must be at least 1, got {self.max_iter}")
        if not self.mu_init_warm > 0:
            raise ValueError(f"mu_init_warm must be positive, got {self.mu_init_warm!r}")


class NMPCIpopt(NMPCBackend):
    """The NMPC's NLP solved to convergence by IPOPT (exact Hessian, MUMPS); the exact baseline."""

    name = "nmpc-ipopt"
    Options = NMPCIpoptOptions

    _STATUS: ClassVar[dict[str, Status]] = {
        "Solve_Succeeded": Status.OPTIMAL, "Solved_To_Acceptable_Level": Status.INACCURATE,
        "Maximum_Iterations_Exceeded": Status.ITERATION_LIMIT,
        "Infeasible_Problem_Detected": Status.INFEASIBLE,
        "Maximum_CpuTime_Exceeded": Status.TIME_LIMIT,
        "Maximum_WallTime_Exceeded": Status.TIME_LIMIT}

    @classmethod
    def map_status(cls, return_status: str) -> Status:
        """IPOPT's ``return_status`` as a :class:`Status` (unknown strings: ERROR)."""
        s = cls._STATUS.get(return_status)
        if s is None:
            s = Status.INFEASIBLE if "Infeasible" in return_status else Status.ERROR
        return s

    def _ipopt_options(self, warm: bool) -> dict:
        o = self.options
        ip = {"print_level": o.print_level, "sb": "yes", "tol": o.tol, "max_iter": o.max_iter,
              "hessian_approximation": "exact", "linear_solver": "mumps"}
        if o.max_wall_time > 0:
            ip["max_wall_time"] = o.max_wall_time
        if warm:
            ip.update(warm_start_init_point="yes", mu_init=o.mu_init_warm,
                      warm_start_bound_push=1e-6, warm_start_bound_frac=1e-6,
                      warm_start_slack_bound_push=1e-6,
                      warm_start_slack_bound_frac=1e-6, warm_start_mult_bound_push=1e-6)
        return {"expand": True, "print_time": False, "error_on_fail": False, "ipopt": ip}

    def _build(self, formulation):
        import casadi as ca

        self._cold = ca.nlpsol("nmpc_ipopt_cold", "ipopt", formulation.nlp,
                               self._ipopt_options(False))
        self._warm = ca.nlpsol("nmpc_ipopt_warm", "ipopt", formulation.nlp,
                               self._ipopt_options(True))

    def _solve(self, problem: NMPCProblem, warm_start):
        f = problem.formulation
        setup = self._ensure(f)
        args: dict[str, Any] = {"p": problem.p, "lbx": f.lbw, "ubx": f.ubw, "lbg": 0.0, "ubg": 0.0}
        if warm_start is not None and problem.lam_g0 is not None:
            solver = self._warm
            args.update(x0=warm_start, lam_g0=problem.lam_g0,
                        lam_x0=problem.lam_x0 if problem.lam_x0 is not None else np.zeros(f.n))
        else:
            solver = self._cold
            args["x0"] = warm_start if warm_start is not None else problem.initial_guess()
        t0 = time.perf_counter()
        sol = solver(**args)
        t1 = time.perf_counter()
        stats = solver.stats()
        raw = str(stats.get("return_status", "unknown"))
        x = np.asarray(sol["x"]).reshape(-1)
        return RawSolution(x, self.map_status(raw), int(stats.get("iter_count", 0)), setup, t1 - t0,
                           extras={"raw_status": raw, "warm": solver is self._warm,
                                   "lam_x": np.asarray(sol["lam_x"]).reshape(-1),
                                   "lam_g": np.asarray(sol["lam_g"]).reshape(-1)})
