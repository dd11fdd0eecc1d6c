"""The NMPC's NLP in stage-structured form: the state augmented with the previous input.

The thrust-rate term ``|(u_k - u_{k-1}) / h|^2`` of :class:`NMPCFormulation` couples two
consecutive inputs, so its Hessian is not block-diagonal per stage and the structure-exploiting
solvers (HPIPM's Riccati recursion, fatrop) refuse it. Augmenting the state with the previous
input, ``z_k = [x_k; v_k]`` with ``v_k = u_{k-1}`` (16 states), makes every term a function of
one stage's ``(z_k, u_k)``::

    y = [z_0, u_0, z_1, u_1, ..., z_{N-1}, u_{N-1}, z_N]          (n = 20 N + 16)
    min  sum_{k<N} |r_k(z_k, u_k)|^2 + |r_N(z_N)|^2
    s.t. z_0 = [x_measured; u_{-1}],   z_{k+1} = [F(x_k, u_k, d_hat); u_k],   bounds on u_k

with ``r_k = [l_x residual (h); sqrt(h w_thrust) (u_k - u_target); sqrt(h w_thrust_rate) / h
(u_k - v_k)]``: the same residuals, the same optimum (``v_k`` is the copy of ``u_{k-1}``; the
initial state and the copies are equality constraints), the same parameter vector ``p``.

:meth:`StagedOCP.to_stages` and :meth:`StagedOCP.from_stages` map a decision vector between the
two layouts. :meth:`StagedOCP.gauss_newton_qp` is the Gauss-Newton QP of this form in the layout
CasADi's ``hpipm`` conic takes (``[gap_0, gap_1, ...]`` rows, ``A_k B_k -I``), built from *one*
stage Function mapped over the horizon: its generated C code is the size of one stage, whatever
``N`` (a whole-horizon Jacobian at N = 20 is 140 000 lines of C, at N = 100 minutes of
compiling). :attr:`StagedOCP.nlp` is the whole NLP in this form (the initial state and the
dynamics as ``g``, ``[init, gap_0, ..., gap_{N-1}]``), for fatrop.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mpcbench.control.nmpc.formulation import NMPCFormulation, state_residual, torque_offsets
from mpcbench.control.nmpc.model import ND, NREF, NU, NX

__all__ = ["NZ", "StagedOCP"]

#: augmented state: the model's 12 states and the previous input
NZ = NX + NU
#: one stage's variables (z_k, u_k)
NY = NZ + NU


class StagedOCP:
    """The stage-structured (input-augmented) form of a :class:`NMPCFormulation`'s NLP.

    Parameters
    ----------
    formulation : NMPCFormulation
        The problem (options, believed parameters, model, parameter layout).
    """

    def __init__(self, formulation: NMPCFormulation) -> None:
        import casadi as ca

        f = formulation
        o, P = f.options, f.params
        N, h = f.N, f.h
        self.formulation, self.N = f, N
        self.n = NY * N + NZ
        self.ng = NZ * N
        #: rows of :attr:`nlp`'s ``g`` (the initial state, then the gaps)
        self.n_g_nlp = NZ * (N + 1)
        su, sd = math.sqrt(h * o.w_thrust), math.sqrt(h * o.w_thrust_rate) / h

        y = ca.SX.sym("y", NY)
        x, v, u = y[:NX], y[NX:NZ], y[NZ:]
        r, d = ca.SX.sym("r", NREF), ca.SX.sym("d", ND)
        res = ca.vertcat(state_residual(o, x, r, h), su * (u - r[12] - torque_offsets(P, d)),
                         sd * (u - v))
        fz = ca.vertcat(f.Fd(x, u, d), u)
        self.stage_fn = ca.Function("nmpc_stage", [y, r, d], [res, fz], ["y", "r", "d"],
                                    ["res", "f"])
        Jr = ca.jacobian(res, y)
        self.stage_lin = ca.Function(
            "nmpc_stage_lin", [y, r, d],
            [2 * ca.mtimes(Jr.T, Jr), 2 * ca.mtimes(Jr.T, res), ca.jacobian(fz, y), fz],
            ["y", "r", "d"], ["H", "g", "A", "f"])
        zN = ca.SX.sym("zN", NZ)
        resN = state_residual(o, zN[:NX], r, h * o.terminal_factor)
        self.terminal_fn = ca.Function("nmpc_terminal", [zN, r], [resN], ["z", "r"], ["res"])
        JN = ca.jacobian(resN, zN)
        self.terminal_lin = ca.Function(
            "nmpc_terminal_lin", [zN, r], [2 * ca.mtimes(JN.T, JN), 2 * ca.mtimes(JN.T, resN)],
            ["z", "r"], ["H", "g"])

        # index maps between the layouts: y[k] <- w[src[k]], and the v_0 slot <- u_prev
        ix, iu = f.x_index, f.u_index
        src = np.empty(self.n, dtype=np.int64)
        for k in range(N + 1):
            src[k * NY:k * NY + NX] = ix[k]
            if k < N:
                src[k * NY + NZ:k * NY + NY] = iu[k]
            if k >= 1:
                src[k * NY + NX:k * NY + NZ] = iu[k - 1]
        src[NX:NZ] = -1
        self._src = src
        self._v0 = np.arange(NX, NZ)
        self._copy = np.flatnonzero(src >= 0)
        back = np.empty(f.n, dtype=np.int64)
        for k in range(N + 1):
            back[ix[k]] = np.arange(k * NY, k * NY + NX)
            if k < N:
                back[iu[k]] = np.arange(k * NY + NZ, k * NY + NY)
        self._back = back
        self.z0_index = np.arange(NZ)
        self.u_index = np.array([np.arange(k * NY + NZ, k * NY + NY) for k in range(N)])
        lb, ub = np.full(self.n, -np.inf), np.full(self.n, np.inf)
        lb[self.u_index], ub[self.u_index] = P.thrust_min, P.thrust_max
        self.lby, self.uby = lb, ub
        self._qp: Any = None
        self._nlp: dict | None = None

    # ------------------------------------------------------------ layouts
    def to_stages(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The original decision vector ``w`` in this layout (``v_0`` is ``u_{-1}`` of ``p``)."""
        y = np.empty(self.n)
        y[self._copy] = np.asarray(w, dtype=np.float64)[self._src[self._copy]]
        y[self._v0] = p[NX:NZ]
        return y

    def from_stages(self, y: np.ndarray) -> np.ndarray:
        """This layout's decision vector in the original one (the copies ``v_k`` dropped)."""
        return np.asarray(y, dtype=np.float64)[self._back]

    def z0(self, p: np.ndarray) -> np.ndarray:
        """The fixed initial augmented state ``[x_measured; u_{-1}]`` of a parameter vector."""
        return np.asarray(p[:NZ], dtype=np.float64)

    def duals_from_stages(self, lam_y: np.ndarray, lam_gap: np.ndarray) -> tuple[np.ndarray,
                                                                                 np.ndarray]:
        """Multipliers of this form (bounds on ``y`` with the initial state as bounds on
        ``z_0``; the gaps) in the original layout: ``lam_x`` (bounds) and ``lam_g`` (initial
        state, then the 12 model rows of each gap; the copies' rows have no counterpart)."""
        f = self.formulation
        lam_x = np.asarray(lam_y, dtype=np.float64)[self._back].copy()
        lam_x[f.x_index[0]] = 0.0
        lam_g = np.empty(f.ng)
        lam_g[:NX] = lam_y[:NX]
        gaps = np.asarray(lam_gap, dtype=np.float64).reshape(self.N, NZ)
        lam_g[NX:] = gaps[:, :NX].ravel()
        return lam_x, lam_g

    # ------------------------------------------------------------ the QP
    def gauss_newton_qp(self, stage_lin=None, terminal_lin=None):
        """MX Function ``(y, p) -> (H, g, A, c)``: the Gauss-Newton QP in ``dy`` of this form at
        ``y`` (``min dy' H dy / 2 + g' dy`` s.t. ``A dy = -c``, rows the gaps ``[A_k B_k -I]``),
        the stage Functions (``stage_lin``, ``terminal_lin``: default the SX ones; pass compiled
        ones) mapped over the horizon."""
        import casadi as ca

        N = self.N
        yv, p, Y, zN, Hs, gs, As, fs, HN, gN = self._mapped_stages(stage_lin, terminal_lin)
        H = ca.diagcat(*ca.horzsplit(Hs, NY), HN)
        g = ca.vertcat(ca.vec(gs), gN)
        A = ca.horzcat(ca.diagcat(*ca.horzsplit(As, NY)), ca.MX(NZ * N, NZ))
        E = ca.DM(ca.Sparsity(NZ * N, self.n, *self._minus_identity()), -1.0)
        A = A + E
        nxt = ca.vertcat(ca.vec(Y[:NZ, 1:]), zN) if N > 1 else zN
        c = ca.vec(fs) - nxt
        return ca.Function("nmpc_staged_qp", [yv, p], [H, g, A, c], ["y", "p"],
                           ["H", "g", "A", "c"])

    def stage_blocks(self, stage_lin=None, terminal_lin=None):
        """MX Function ``(y, p) -> (H, g, J, b, HN, gN)``: the same QP as dense stage blocks,
        side by side (``H`` 20 x 20 N, ``g`` 20 x N, ``J = [A_k B_k]`` 16 x 20 N, ``b`` 16 x N
        with ``dz_{k+1} = J_k dy_k + b_k``, the terminal ``HN`` 16 x 16 and ``gN``), what
        :func:`mpcbench.backends.riccati.solve_lq` takes."""
        import casadi as ca

        N = self.N
        yv, p, Y, zN, Hs, gs, As, fs, HN, gN = self._mapped_stages(stage_lin, terminal_lin)
        nxt = ca.horzcat(Y[:NZ, 1:], zN) if N > 1 else zN
        return ca.Function("nmpc_staged_blocks", [yv, p],
                           [ca.densify(Hs), ca.densify(gs), ca.densify(As), fs - nxt,
                            ca.densify(HN), ca.densify(gN)],
                           ["y", "p"], ["H", "g", "J", "b", "HN", "gN"])

    def _mapped_stages(self, stage_lin, terminal_lin):
        """The symbols ``(y, p)``, the stage inputs ``Y``, the terminal state ``zN`` and the
        stage Functions' outputs mapped over the horizon, ``(Hs, gs, As, fs, HN, gN)``: what both
        QP Functions are assembled from."""
        import casadi as ca

        N = self.N
        stage_lin = stage_lin or self.stage_lin
        terminal_lin = terminal_lin or self.terminal_lin
        yv, p = ca.MX.sym("y", self.n), ca.MX.sym("p", self.formulation.n_par)
        Y = ca.reshape(yv[:NY * N], NY, N)
        zN = yv[NY * N:]
        R = ca.reshape(p[NZ + ND:], NREF, N + 1)
        d = p[NZ:NZ + ND]
        Hs, gs, As, fs = stage_lin.map(N)(Y, R[:, :N], ca.repmat(d, 1, N))
        HN, gN = terminal_lin(zN, R[:, N])
        return yv, p, Y, zN, Hs, gs, As, fs, HN, gN

    def _minus_identity(self) -> tuple[list[int], list[int]]:
        """Column pointers and row indices (CCS) of the ``-I`` blocks of the gap rows."""
        colind, row = [0], []
        for j in range(self.n):
            k, i = divmod(j, NY)
            if k >= 1 and i < NZ:
                row.append((k - 1) * NZ + i)
            colind.append(len(row))
        return colind, row

    def hpipm_options(self) -> dict[str, Any]:
        """The stage dimensions CasADi's ``hpipm`` conic takes (no general constraints)."""
        N = self.N
        return {"N": N, "nx": [NZ] * (N + 1), "nu": [NU] * N + [0], "ng": [0] * (N + 1)}

    # ------------------------------------------------------------ the NLP
    @property
    def nlp(self) -> dict:
        """The NLP in this form as ``nlpsol`` takes it (SX): ``g = [z_0 - z_meas, gap_0, ...,
        gap_{N-1}]`` in stage order with ``gap_k = z_{k+1} - F_z(z_k, u_k)`` (the sign fatrop
        requires; its structure detection reads the initial state as the dynamics of an empty
        stage 0: :meth:`fatrop_structure`)."""
        if self._nlp is None:
            import casadi as ca

            f, N = self.formulation, self.N
            yv, p = ca.SX.sym("y", self.n), ca.SX.sym("p", f.n_par)
            R = ca.reshape(p[NZ + ND:], NREF, N + 1)
            d = p[NZ:NZ + ND]
            J: Any = 0
            g = [yv[:NZ] - p[:NZ]]
            for k in range(N):
                res, fz = self.stage_fn(yv[k * NY:(k + 1) * NY], R[:, k], d)
                J += ca.sumsqr(res)
                g.append(yv[(k + 1) * NY:(k + 1) * NY + NZ] - fz)
            J += ca.sumsqr(self.terminal_fn(yv[N * NY:], R[:, N]))
            self._nlp = {"x": yv, "p": p, "f": J, "g": ca.vertcat(*g)}
        return self._nlp

    def fatrop_structure(self) -> dict[str, Any]:
        """:attr:`nlp`'s stages as fatrop's ``structure_detection = "manual"`` takes them (what
        ``"auto"`` detects): an empty stage 0 whose dynamics are ``z_0 = z_meas``, then the N
        stages ``(z_k, u_k)`` and the terminal ``z_N``; no path constraints."""
        N = self.N
        return {"N": N + 1, "nx": [0] + [NZ] * (N + 1), "nu": [0] + [NU] * N + [0],
                "ng": [0] * (N + 2)}

    def nlp_duals_to_stages(self, y: np.ndarray, lam_x: np.ndarray,
                            lam_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The original NLP's multipliers (``lam_x``, ``lam_g`` of ``NMPCFormulation.nlp``) as
        :attr:`nlp`'s, at this layout's point ``y``: the model rows of the gaps change sign
        (``z_{k+1} - F`` against ``F - x_{k+1}``); the rows of ``v_0 = u_{-1}`` and of the
        copies ``v_{k+1} = u_k`` have no counterpart and get what stationarity in ``v`` gives,
        ``2 w_thrust_rate / h (u_k - v_k)`` at stage ``k`` (0 for ``v_N``, which has no cost)."""
        f, N = self.formulation, self.N
        lam_y = np.zeros(self.n)
        lam_y[self._back] = lam_x                                # the copies v: no bounds
        lam_s = np.zeros(NZ * (N + 1))
        rate = 2.0 * f.options.w_thrust_rate / f.h
        Y = np.asarray(y, dtype=np.float64)[:NY * N].reshape(N, NY)
        vrow = rate * (Y[:, NZ:] - Y[:, NX:NZ])                  # (N, NU): stages 0..N-1
        rows = lam_s.reshape(N + 1, NZ)
        rows[0, :NX] = lam_g[:NX]
        rows[1:, :NX] = -np.asarray(lam_g[NX:], dtype=np.float64).reshape(N, NX)
        rows[:, NX:] = np.vstack([vrow, np.zeros((1, NU))])
        return lam_y, lam_s

    def nlp_duals_from_stages(self, lam_y: np.ndarray,
                              lam_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:attr:`nlp`'s multipliers in the original NLP's layout (``lam_x``, ``lam_g``; the
        copies' rows dropped, the gaps' model rows with the original sign)."""
        f, N = self.formulation, self.N
        lam_x = np.asarray(lam_y, dtype=np.float64)[self._back].copy()
        rows = np.asarray(lam_s, dtype=np.float64).reshape(N + 1, NZ)
        lam_g = np.empty(f.ng)
        lam_g[:NX] = rows[0, :NX]
        lam_g[NX:] = -rows[1:, :NX].ravel()
        return lam_x, lam_g
