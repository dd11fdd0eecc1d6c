"""Backend ``nmpc-rti``: a hand-rolled real-time iteration on the NMPC's NLP.

One Gauss-Newton SQP step per controller step. By default (``qpsol="hpipm"``) on the
stage-structured form of the NLP (:mod:`mpcbench.control.nmpc.structured`: the state augmented
with the previous input), whose linearisation is one stage Function mapped over the horizon,
compiled to C once and cached (``codegen``, :mod:`mpcbench.control.nmpc.codegen`; CasADi's SX
virtual machine without a C compiler), evaluated through a ``FunctionBuffer`` into
preallocated arrays; each QP is solved first by a Riccati recursion without the thrust bounds
(:mod:`mpcbench.backends.riccati`: the QP's solution whenever it keeps within them) and by
HPIPM (CasADi's ``hpipm`` conic) when it does not. ``qpsol="qrqp"`` (CasADi's sparse active
set) or ``"osqp"`` solve the original form's QP (one whole-horizon linearisation, whose C code
takes tens of seconds to compile at N = 20). Measured by ``mpcbench bench-nmpc`` at N = 20:
0.23 ms per step median against 1.68 ms with qrqp, the same closed loop to 1e-9 m. The first
call without a warm start (the start of a run) iterates the same SQP to convergence. The
multipliers of each QP are returned in ``extras`` for the controller's dual warm start.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpcbench.backends.base import RawSolution, Status
from mpcbench.backends.results import HPIPM_STATUS
from mpcbench.backends.riccati import solve_lq
from mpcbench.control.nmpc import NMPCBackend, NMPCOptions, NMPCProblem
from mpcbench.control.nmpc.structured import NZ, StagedOCP

__all__ = ["NMPCRTI", "NMPCRTIOptions"]


def _view(a: np.ndarray) -> memoryview:
    """A writable view of a contiguous array, as CasADi's ``FunctionBuffer`` takes it."""
    return memoryview(a)  # type: ignore[arg-type]


@dataclass(frozen=True)
class NMPCRTIOptions(NMPCOptions):
    """Real-time iteration: one Gauss-Newton SQP step per call."""

    qpsol: str = "hpipm"
    """CasADi conic plugin for the QP: "hpipm" (HPIPM's interior point with a Riccati
    recursion, on the stage-structured form of :mod:`mpcbench.control.nmpc.structured`, whose
    linearisation is one stage Function mapped over the horizon), or, on the original form
    (one whole-horizon linearisation), "qrqp" (CasADi's sparse active set) or "osqp".
    HPIPM's cost grows linearly in N, qrqp's and the whole-horizon code's faster."""
    riccati: bool = True
    """With ``qpsol="hpipm"``: solve each QP first without the thrust bounds by a Riccati
    recursion (:mod:`mpcbench.backends.riccati`), which is the QP's solution whenever it
    keeps within them; HPIPM only when it does not."""
    hpipm_mode: str = "speed"
    """HPIPM's preset ("speed_abs", "speed", "balance", "robust"), with ``qpsol="hpipm"``."""
    hpipm_iter_max: int = 50
    """HPIPM's iteration budget per QP."""
    hpipm_inf: float = 1e3
    """HPIPM receives every variable as box-constrained; an infinite bound on a step becomes
    this (CasADi's 1e8 makes HPIPM take 15 or more iterations instead of 6)."""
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
        if self.qpsol not in ("hpipm", "qrqp", "osqp"):
            raise ValueError(f"qpsol must be 'hpipm', 'qrqp' or 'osqp', got {self.qpsol!r}")
        if self.hpipm_mode not in ("speed_abs", "speed", "balance", "robust"):
            raise ValueError(f"hpipm_mode must be 'speed_abs', 'speed', 'balance' or 'robust', "
                             f"got {self.hpipm_mode!r}")
        if self.hpipm_iter_max < 1:
            raise ValueError(f"hpipm_iter_max must be at least 1, got {self.hpipm_iter_max}")
        if not (self.hpipm_inf > 0 and math.isfinite(self.hpipm_inf)):
            raise ValueError(f"hpipm_inf must be positive and finite, got {self.hpipm_inf!r}")
        if self.init_iterations < 1:
            raise ValueError(f"init_iterations must be at least 1, got {self.init_iterations}")


class NMPCRTI(NMPCBackend):
    """Real-time iteration: one Gauss-Newton SQP step per call, QP by a persistent CasADi conic."""

    name = "nmpc-rti"
    Options = NMPCRTIOptions

    def _build(self, formulation):
        import casadi as ca

        from mpcbench.control.nmpc.codegen import compiled

        o = self.options
        self.engine: str
        self._staged: StagedOCP | None = None
        if o.qpsol == "hpipm":
            ocp = self._staged = StagedOCP(formulation)
            lin = ocp.gauss_newton_qp()
            blocks = ocp.stage_blocks()
            self._blocks = compiled(blocks)[0] if o.codegen else blocks
            self._prepare_buffers(ocp)
        else:
            lin = formulation.gauss_newton_qp()
        self._lin, self.engine = compiled(lin) if o.codegen else (lin, "sx-vm: off")
        H, A = lin.sparsity_out(0), lin.sparsity_out(2)
        opts: dict[str, Any]
        if o.qpsol == "hpipm":
            assert self._staged is not None
            opts = {**self._staged.hpipm_options(), "inf": o.hpipm_inf,
                    "hpipm": {"mode": o.hpipm_mode, "iter_max": o.hpipm_iter_max}}
        elif o.qpsol == "qrqp":
            opts = {"print_iter": False, "print_header": False, "print_info": False}
        else:
            opts = {"osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": True,
                             "max_iter": 20000}, "warm_start_primal": True, "warm_start_dual": True}
        opts.update(error_on_fail=False, print_time=False)
        self._qp = ca.conic("nmpc_rti_qp", o.qpsol, {"h": H, "a": A}, opts)

    def _prepare_buffers(self, ocp: StagedOCP) -> None:
        """Preallocated inputs and outputs of the stage-block Function, evaluated through
        CasADi's ``FunctionBuffer`` (no conversion to and from ``DM``: 40 us instead of 700 at
        N = 20), and the Riccati kernel compiled (numba, cached) here rather than in a step."""
        fn = self._blocks
        self._buf, self._trigger = fn.buffer()
        self._y_in, self._p_in = np.zeros(ocp.n), np.zeros(ocp.formulation.n_par)
        self._buf.set_arg(0, _view(self._y_in))
        self._buf.set_arg(1, _view(self._p_in))
        outs = []
        for i in range(fn.n_out()):
            out = np.zeros(fn.sparsity_out(i).shape, order="F")
            self._buf.set_res(i, _view(out.reshape(-1, order="F")))
            outs.append(out)
        N, nz = ocp.N, NZ
        ny = nz + 4
        Hs, gs, Js, bs, HN, gN = outs
        self._lq_args = (Hs.reshape((ny, ny, N), order="F").transpose(2, 0, 1), gs.T,
                         Js.reshape((nz, ny, N), order="F").transpose(2, 0, 1), bs.T, HN,
                         gN.reshape(-1))
        self._dz_index = np.array([np.arange(k * ny, k * ny + nz) for k in range(N + 1)])
        solve_lq(*self._lq_args, np.zeros(nz), np.zeros((N, 4)), np.zeros((N, 4)), 0.0)

    def _qp_step(self, f, w, p, lam_x, lam_g):
        """One Gauss-Newton QP at ``w``: ``(dw, lam_x, lam_g, stats, t_lin, t_qp)`` in the
        original layout (``dw`` None when the QP solver failed)."""
        ocp = self._staged
        ta = time.perf_counter()
        if ocp is None:
            H, grad, A, c = self._lin(w, p)
            c = np.asarray(c).reshape(-1)
            tb = time.perf_counter()
            sol = self._qp(h=H, g=grad, a=A, lba=-c, uba=-c, lbx=f.lbw - w, ubx=f.ubw - w,
                           x0=np.zeros(f.n), lam_x0=lam_x, lam_a0=lam_g)
            tc = time.perf_counter()
            dw = np.asarray(sol["x"]).reshape(-1)
            lx, lg = np.asarray(sol["lam_x"]).reshape(-1), np.asarray(sol["lam_a"]).reshape(-1)
        else:
            y = ocp.to_stages(w, p)
            if self.options.riccati:
                out = self._riccati_step(ocp, w, y, p, ta)
                if out is not None:
                    return out
            ta = time.perf_counter()
            H, grad, A, c = self._lin(y, p)
            c = np.asarray(c).reshape(-1)
            lb, ub = ocp.lby - y, ocp.uby - y
            lb[ocp.z0_index] = ub[ocp.z0_index] = ocp.z0(p) - y[ocp.z0_index]
            tb = time.perf_counter()
            sol = self._qp(h=H, g=grad, a=A, lba=-c, uba=-c, lbx=lb, ubx=ub)
            tc = time.perf_counter()
            dy = np.asarray(sol["x"]).reshape(-1)
            dw = ocp.from_stages(y + dy) - w
            lx, lg = ocp.duals_from_stages(np.asarray(sol["lam_x"]).reshape(-1),
                                           np.asarray(sol["lam_a"]).reshape(-1))
        st = self._qp.stats()
        ok = bool(st.get("success", False))
        return (dw if ok else None), lx, lg, st, tb - ta, tc - tb

    def _riccati_step(self, ocp: StagedOCP, w, y, p, ta: float):
        """The QP by the Riccati recursion, or None when a thrust bound is violated (or a
        reduced Hessian is not positive definite): HPIPM then solves it."""
        self._y_in[:] = y
        self._p_in[:] = p
        self._trigger()
        tb = time.perf_counter()
        lb = (ocp.lby - y)[ocp.u_index]
        ub = (ocp.uby - y)[ocp.u_index]
        status, dz, du, lam, lam0 = solve_lq(*self._lq_args, ocp.z0(p) - y[:NZ], lb, ub, 1e-10)
        tc = time.perf_counter()
        if status != 0:
            return None
        y_new = y.copy()
        y_new[self._dz_index] += dz
        y_new[ocp.u_index] += du
        lam_y = np.zeros(ocp.n)
        lam_y[:NZ] = lam0
        lx, lg = ocp.duals_from_stages(lam_y, lam.reshape(-1))
        return (ocp.from_stages(y_new) - w, lx, lg,
                {"success": True, "return_status": "riccati", "iter_count": 0}, tb - ta, tc - tb)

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
        qp_iters = riccati_qps = 0
        status = Status.ITERATION_LIMIT if cold else Status.OPTIMAL
        raw = ""
        t0 = time.perf_counter()
        it = 0
        for it in range(1, n_iter + 1):  # noqa: B007 - the count is read after the loop
            dw, lx, lg, st, tl, tq = self._qp_step(f, w, problem.p, lam_x, lam_g)
            t_lin += tl
            t_qp += tq
            code = st.get("return_status", "")
            raw = f"HPIPM {code}: {HPIPM_STATUS[code]}" if code in HPIPM_STATUS else str(code)
            qp_iters += int(st.get("iter_count", 0) or 0)
            riccati_qps += raw == "riccati"
            if dw is None or not np.all(np.isfinite(dw)):
                status = Status.ERROR
                if dw is not None:  # the QP solver's word is not why it failed
                    raw = f"non-finite step from the QP solver (which reported '{raw}')"
                break
            w = w + dw
            lam_x, lam_g = lx, lg
            step = float(np.max(np.abs(dw)))
            if cold and step < o.init_tol:
                status = Status.OPTIMAL
                break
        t1 = time.perf_counter()
        return RawSolution(w if status is not Status.ERROR else None, status, it, setup, t1 - t0,
                           extras={"raw_status": raw, "step_norm": step, "qp_iterations": qp_iters,
                                   "riccati_qps": riccati_qps, "qps": it,
                                   "linearise_time": t_lin, "qp_time": t_qp, "cold": cold,
                                   "engine": self.engine, "qpsol": o.qpsol,
                                   "lam_x": lam_x, "lam_g": lam_g})
