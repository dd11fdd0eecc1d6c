"""Backend for `HPIPM <https://github.com/giaf/hpipm>`__, through CasADi's ``conic("hpipm")``.

HPIPM is the structure-exploiting interior-point QP solver behind acados: it solves the
optimal-control QP stage by stage with a Riccati recursion, so its cost grows linearly with
the horizon. It ships inside the casadi wheel as a conic plugin (``casadi.has_conic("hpipm")``).

**The OCP structure.** A QP that carries :attr:`mpcbench.QP.stages` (the MPC's sparse
formulation, ``formulation = "sparse"``) is passed as HPIPM's OCP QP: variables
``[x_0 u_0 x_1 u_1 ... x_N]``, its dynamics rows (``A_k x_k + B_k u_k - x_{k+1}``, equality
rows, in stage order) as HPIPM's dynamics, and every row that touches one variable as a bound
on that variable. Any other QP is passed as a one-stage OCP (``N = 1``, no state, every
variable an input, every row a general constraint of stage 0): HPIPM then works as a dense
interior-point solver, which it is not made for, but every QP can be scored.

**Cost of the call.** Each solve is one call of the CasADi function through its
``FunctionBuffer`` (the arrays read in place: about 10-15 us instead of the ~200 us of a plain
call with ``casadi.DM`` arguments): ``extras["library_time"]`` is HPIPM's own wall time as
CasADi measures it (``t_wall_solver``), ``solve_time - library_time`` the CasADi overhead;
``mpcbench bench-qp`` reports both (``library_median_us``).

**State and warm start.** The CasADi function is built once per structure (its construction,
which sizes HPIPM's workspace, is the setup time); later calls pass the new data. HPIPM's
interior-point iteration does not use a starting point here (``warm_starts = False``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.accuracy import field_tolerance
from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.backends.results import HPIPM_STATUS
from mpcbench.core.conversions import BoundRows, row_gather

_MODES = ("speed_abs", "speed", "balance", "robust")


@dataclass(frozen=True)
class HPIPMOptions:
    """HPIPM settings (through CasADi's ``hpipm`` options)."""

    mode: str = "balance"
    """HPIPM's preset: ``"speed_abs"``, ``"speed"``, ``"balance"`` or ``"robust"``."""
    res_g_max: float = 1e-8
    """Tolerance on the stationarity residual."""
    res_b_max: float = 1e-8
    """Tolerance on the equality (dynamics) residual."""
    res_d_max: float = 1e-8
    """Tolerance on the inequality residual."""
    res_m_max: float = 1e-8
    """Tolerance on complementarity."""
    iter_max: int = 100
    """Interior-point iteration budget."""
    inf: float = 1e4
    """The value an infinite bound is passed as. CasADi's interface makes every variable a boxed
    one, infinite sides replaced by +-``inf`` (CasADi's default 1e8); at 1e8 HPIPM's
    complementarity stalls on the MPC's sparse QPs (100 iterations at N_p = 100 instead of 8).
    A point within half of it of a replaced bound is refused (``Status.ERROR``)."""

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise ValueError(f"option 'mode' must be one of {', '.join(_MODES)}, got "
                             f"{self.mode!r}")
        check_ranges(self, non_negative=("res_g_max", "res_b_max", "res_d_max", "res_m_max"),
                     at_least_one=("iter_max",), positive=("inf",))


def _casadi_sparsity(M: sp.csc_matrix):
    import casadi as ca

    return ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist())


class HPIPMBackend(Backend):
    name = "hpipm"
    kind = Kind.EXACT_QP
    warm_starts = False
    takes_stages = True
    warm_start_note = "none (interior point); uses a sparse QP's stage structure (Riccati)"
    requires = ("casadi",)
    distribution = "casadi"
    extra = None
    Options = HPIPMOptions

    _solver: Any
    _key: tuple | None
    _brows: BoundRows | None  # the one-variable rows of a sparse QP (None: a dense one)
    _amap: np.ndarray | None  # where the general rows' entries sit in A_csc.data (None: dense)
    _h: Any  # H's values in the setup's sparsity, or None

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        """Every residual tolerance (stationarity, equalities, inequalities, complementarity;
        HPIPM's are absolute) at the profile's; the ``robust`` mode at ``high``."""
        eps = field_tolerance(profile)
        if eps is None:
            return super().accuracy_options(profile)
        return {"res_g_max": eps, "res_b_max": eps, "res_d_max": eps, "res_m_max": eps,
                **({"mode": "robust"} if profile == "high" else {})}

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self.reset()

    def reset(self) -> None:
        self._solver = None
        self._key = None
        self._H = None
        self._h = None

    def _setup(self, qp) -> None:
        """Split the rows, build the CasADi function (the setup), keep the gather maps."""
        import casadi as ca

        n, m = qp.n, qp.m
        if qp.is_sparse:
            self._brows = BoundRows(qp.A_csc)
            general = self._brows.general
            self._amap, tag = row_gather(qp.A_csc, general)
            self._Asp = _casadi_sparsity(tag)
            Hc = sp.csc_matrix(qp.H_csc)
            Hc.sort_indices()
            self._Hsp = _casadi_sparsity(Hc)
        else:  # a dense QP's zeros may move from one QP to the next (same structure key)
            self._brows = None
            general = np.arange(m)
            self._amap = None
            self._Asp, self._Hsp = ca.Sparsity.dense(m, n), ca.Sparsity.dense(n, n)
        self._general = general
        if qp.stages is not None:
            nx, nu = (list(v) for v in qp.stages)
            N = len(nu)
            if general.size != sum(nx[1:]) or not np.array_equal(qp.lb[general], qp.ub[general]):
                raise ValueError(f"the QP's stage structure does not match its rows: "
                                 f"{general.size} rows touch more than one variable, "
                                 f"{sum(nx[1:])} dynamics rows expected (all equalities)")
            ng = [0] * (N + 1)
            nu = [*nu, 0]
        else:
            N, nx, nu, ng = 1, [0, 0], [n, 0], [int(general.size), 0]
        o = self.options
        opts = {"N": N, "nx": nx, "nu": nu, "ng": ng, "print_problem": False,
                "error_on_fail": False, "inf": o.inf,
                "hpipm": {"mode": o.mode, "res_g_max": o.res_g_max, "res_b_max": o.res_b_max,
                          "res_d_max": o.res_d_max, "res_m_max": o.res_m_max,
                          "iter_max": o.iter_max}}
        self._solver = ca.conic("hpipm", "hpipm", {"h": self._Hsp, "a": self._Asp}, opts)

    def _data(self, qp) -> None:
        """H's and A's values in the setup's sparsity (casadi's column-major order), kept as
        contiguous arrays the function buffer reads (H's while it is the same object)."""
        if qp.H is not self._H:
            if qp.is_sparse:
                Hc = sp.csc_matrix(qp.H_csc)
                Hc.sort_indices()
                self._h = np.ascontiguousarray(Hc.data)
            else:
                self._h = np.ravel(qp.H_dense, order="F")
            self._H = qp.H
        if self._amap is not None:
            self._a = np.ascontiguousarray(qp.A_csc.data[self._amap])
        else:
            self._a = np.ravel(qp.A_dense, order="F")

    def _bounds(self, qp) -> tuple[np.ndarray, np.ndarray]:
        if self._brows is None:
            return np.full(qp.n, -np.inf), np.full(qp.n, np.inf)
        return self._brows.bounds(qp.lb, qp.ub, qp.n)

    def _solve(self, qp, warm_start):
        t0 = time.perf_counter()
        if self._solver is None or qp.structure_key != self._key:
            self.reset()  # a failing setup must not leave half of the new state
            self._setup(qp)
            self._buf, self._trigger = self._solver.buffer()
            # x0, lam_x0, lam_a0: read by the interface, unused by HPIPM (no warm start)
            self._zeros = (np.zeros(qp.n), np.zeros(qp.n), np.zeros(self._general.size))
            for i, arr in enumerate(self._zeros, start=7):
                self._buf.set_arg(i, arr.data)
            self._t_solver = 0.0
            self._key = qp.structure_key
        self._data(qp)
        lbx, ubx = self._bounds(qp)
        g = self._general
        args = (self._h, np.ascontiguousarray(qp.g), self._a,
                np.ascontiguousarray(qp.lb[g]), np.ascontiguousarray(qp.ub[g]), lbx, ubx)
        for i, arr in enumerate(args):  # casadi reads the arrays in place (FunctionBuffer)
            self._buf.set_arg(i, arr.data)
        # fresh output memory for every call: with the previous call's output arrays given again
        # (whether refilled with zeros or not) HPIPM returned wrong optima reported as success
        self._x = np.zeros(qp.n)
        self._out = (self._x, np.zeros(1), np.zeros(g.size), np.zeros(qp.n))
        for i, arr in enumerate(self._out):
            self._buf.set_res(i, arr.data)
        t1 = time.perf_counter()
        self._trigger()
        t2 = time.perf_counter()
        stats = self._buf.stats()
        library = float(stats.get("t_wall_solver", np.nan)) - self._t_solver
        self._t_solver = float(stats.get("t_wall_solver", np.nan))
        raw = stats.get("return_status", "")
        iters = int(stats.get("iter_count", 0) or 0)
        if stats.get("success"):
            status = Status.OPTIMAL
        elif raw == 1 or str(raw).lower().startswith("max"):
            status = Status.ITERATION_LIMIT
        else:
            status = Status.ERROR
        x = self._x if status.has_solution else None
        extras = {}
        y = None
        if x is not None and np.any(np.abs(x) >= 0.5 * self.options.inf):
            x, status = None, Status.ERROR
            extras["error"] = (f"a variable reached half of the value infinite bounds are passed "
                               f"as (inf = {self.options.inf:g})")
        elif x is not None:  # CasADi's multipliers: grad + A'lam_a + lam_x = 0
            y = np.zeros(qp.m)
            y[g] = self._out[2]
            if self._brows is not None and self._brows.rows.size:
                y[self._brows.rows] = self._brows.row_multipliers(self._out[3], qp.lb, qp.ub)
        return RawSolution(x, status, iters, t1 - t0, t2 - t1,
                           extras={**extras, "raw_status": f"{raw} ({HPIPM_STATUS[raw]})"
                                   if raw in HPIPM_STATUS else str(raw), "library_time": library},
                           y=y)
