"""Backend ``nmpc-fatrop``: the NMPC's NLP solved to convergence by fatrop (exact Hessian).

fatrop (Vanroye et al., KU Leuven) is an interior-point NLP solver for optimal-control problems
whose linear algebra is a Riccati recursion over the stages, shipped in the casadi wheel as an
``nlpsol`` plugin. It needs the NLP in stage form: the stage-structured NLP of
:mod:`mpcbench.control.nmpc.structured` (:attr:`StagedOCP.nlp`, the state augmented with the
previous input; the original form's thrust-rate term couples two stages), whose stages fatrop
detects (``structure = "auto"``) or is given (``"manual"``: :meth:`StagedOCP.fatrop_structure`).
The solver object is built once per formulation (the controller's constructor). Each solve
starts from the warm start (the previous solution shifted by one interval, mapped into the
stage form) with its multipliers (:meth:`StagedOCP.nlp_duals_to_stages`), and returns the
solution and multipliers in the original layout, as ``nmpc-ipopt`` does.

Measured by ``mpcbench bench-nmpc`` (20 s helix, N = 20, 2-core machine): 10.4 ms per solve
median against IPOPT's 6.6 ms (ratio 1.58; 3.1 iterations per step against 1.3), the same
closed loop (RMSE ratio 1.000, 1.6e-9 m from IPOPT's trajectory). fatrop's Riccati recursion
does not pay at N = 20: its cost per iteration is close to IPOPT's with MUMPS, and the
warm start saves it fewer iterations (it has no ``warm_start_init_point`` option).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpcbench.backends.base import RawSolution, Status
from mpcbench.control.nmpc import NMPCBackend, NMPCOptions, NMPCProblem
from mpcbench.control.nmpc.structured import StagedOCP

__all__ = ["NMPCFatrop", "NMPCFatropOptions"]


@dataclass(frozen=True)
class NMPCFatropOptions(NMPCOptions):
    """fatrop to convergence on the stage-structured NLP (exact Hessian)."""

    tol: float = 1e-6
    """fatrop's overall convergence tolerance (its ``tolerance``)."""
    max_iter: int = 100
    """fatrop's iteration budget per step."""
    mu_init_warm: float = 1e-3
    """Initial barrier parameter when warm-started with multipliers (cold starts use fatrop's
    0.1): 3.7 iterations per step on the helix against 5.0 with 0.1."""
    structure: str = "auto"
    """How fatrop learns the stages: "auto" (its structure detection on the sparsity of the
    stage-ordered NLP) or "manual" (the dimensions of :meth:`StagedOCP.fatrop_structure`)."""
    print_level: int = 0
    """fatrop's print level (0: silent; its banner is printed once per process at the first
    solve whatever the level)."""

    def __post_init__(self):
        super().__post_init__()
        if not self.tol > 0:
            raise ValueError(f"tol must be positive, got {self.tol!r}")
        if self.max_iter < 1:
            raise ValueError(f"max_iter must be at least 1, got {self.max_iter}")
        if not self.mu_init_warm > 0:
            raise ValueError(f"mu_init_warm must be positive, got {self.mu_init_warm!r}")
        if self.structure not in ("auto", "manual"):
            raise ValueError(f"structure must be 'auto' or 'manual', got {self.structure!r}")
        if self.print_level < 0:
            raise ValueError(f"print_level must be non-negative, got {self.print_level}")


class NMPCFatrop(NMPCBackend):
    """The NMPC's NLP solved to convergence by fatrop on its stage-structured form."""

    name = "nmpc-fatrop"
    Options = NMPCFatropOptions

    def _options(self, ocp: StagedOCP, warm: bool) -> dict[str, Any]:
        o = self.options
        fo: dict[str, Any] = {"print_level": o.print_level, "tolerance": o.tol,
                              "max_iter": o.max_iter}
        if warm:
            fo["mu_init"] = o.mu_init_warm
        opts: dict[str, Any] = {"expand": True, "print_time": False, "error_on_fail": False,
                                "equality": [True] * ocp.n_g_nlp, "fatrop": fo}
        if o.structure == "auto":
            opts["structure_detection"] = "auto"
        else:
            opts.update(structure_detection="manual", **ocp.fatrop_structure())
        return opts

    def _build(self, formulation):
        import casadi as ca

        ocp = self._ocp = StagedOCP(formulation)
        self._cold = ca.nlpsol("nmpc_fatrop_cold", "fatrop", ocp.nlp, self._options(ocp, False))
        self._warm = ca.nlpsol("nmpc_fatrop_warm", "fatrop", ocp.nlp, self._options(ocp, True))

    def _solve(self, problem: NMPCProblem, warm_start):
        f = problem.formulation
        setup = self._ensure(f)
        ocp = self._ocp
        p = problem.p
        w0 = warm_start if warm_start is not None else problem.initial_guess()
        y0 = ocp.to_stages(w0, p)
        args: dict[str, Any] = {"x0": y0, "p": p, "lbx": ocp.lby, "ubx": ocp.uby,
                                "lbg": 0.0, "ubg": 0.0}
        lam_g0 = problem.lam_g0
        warm = warm_start is not None and lam_g0 is not None
        if warm_start is not None and lam_g0 is not None:
            lam_x = problem.lam_x0 if problem.lam_x0 is not None else np.zeros(f.n)
            args["lam_x0"], args["lam_g0"] = ocp.nlp_duals_to_stages(y0, lam_x, lam_g0)
        solver = self._warm if warm else self._cold
        t0 = time.perf_counter()
        sol = solver(**args)
        t1 = time.perf_counter()
        stats = solver.stats()
        raw = str(stats.get("unified_return_status", "unknown"))
        if stats.get("success", False):
            status = Status.OPTIMAL
        elif raw == "SOLVER_RET_LIMITED":
            status = Status.ITERATION_LIMIT
        else:
            status = Status.ERROR
        y = np.asarray(sol["x"]).reshape(-1)
        lam_x, lam_g = ocp.nlp_duals_from_stages(np.asarray(sol["lam_x"]).reshape(-1),
                                                 np.asarray(sol["lam_g"]).reshape(-1))
        return RawSolution(ocp.from_stages(y), status, int(stats.get("iter_count", 0)), setup,
                           t1 - t0, extras={"raw_status": raw, "warm": warm,
                                            "fatrop_status": int(stats.get("return_status", -1)),
                                            "lam_x": lam_x, "lam_g": lam_g})
