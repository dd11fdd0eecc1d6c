"""The linear optimal-control problem of any system's MPC step, :class:`LinearOCP`, and its two
QP formulations.

A system (:mod:`mpcbench.systems`) poses, at every controller step, the (linearised) problem::

    minimise    sum_{k=0..N-1} ||x_k - xr_k||_Q^2 + ||u_k - ur_k||_R^2  +  ||x_N - xr_N||_P^2
    subject to  x_{k+1} = A_k x_k + B_k u_k + c_k,        x_0 given,
                u_lo <= u_k <= u_hi                        (k = 0 .. N-1),
                x_lo <= x_k <= x_hi                        (k = 1 .. N; +/-inf: no bound)

(``||v||_M^2 = v' M v``; ``A_k``, ``B_k``, ``c_k`` one per stage, or one for all for a
time-invariant model). :func:`pose` hands it to a backend as a :class:`~mpcbench.QP` in one of
:data:`FORMULATIONS`:

* ``"condensed"``: the states eliminated; ``N nu`` variables (the inputs ``u_0 .. u_{N-1}``), one
  row per input bound and per finite state bound, dense. The form the metaheuristics search (a box
  of inputs; see :mod:`mpcbench.control.mpc.ocp` for why not the sparse one).
* ``"sparse"``: multiple shooting, ``z = [u_0, x_1, u_1, x_2, ..., u_{N-1}, x_N]``, the dynamics as
  ``N nx`` equality rows ``A_k x_k + B_k u_k - x_{k+1} = -c_k`` (``= -A_0 x_0 - c_0`` at ``k = 0``),
  each bound a one-variable row, CSC, with :attr:`mpcbench.QP.stages` (no state variable at stage
  0) for the structure-exploiting backends.

Both carry the constant part of J as ``offset``, so that ``cost()`` is J itself in both and the
first move ``x[:nu]`` agrees at the optimum (``tests/test_systems.py``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mpcbench.core.qp import QP
from mpcbench.errors import ParameterError

__all__ = ["FORMULATIONS", "LinearOCP", "Poser", "pose"]

#: how a :class:`LinearOCP` is handed to a QP backend
FORMULATIONS = ("condensed", "sparse")


def _stack(name: str, M, N: int, shape: tuple[int, ...]) -> np.ndarray:
    """``M`` as an ``(N, *shape)`` float array (one given for all stages is repeated)."""
    a = np.asarray(M, dtype=np.float64)
    if a.shape == shape:
        return np.broadcast_to(a, (N, *shape))
    if a.shape != (N, *shape):
        raise ParameterError(f"LinearOCP: {name} must have shape {shape} or {(N, *shape)}, got "
                             f"{a.shape}")
    return a


def _matrix(name: str, M, shape: tuple[int, int]) -> np.ndarray:
    a = np.asarray(M, dtype=np.float64)
    if a.shape != shape:
        raise ParameterError(f"LinearOCP: {name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"LinearOCP: {name} must be finite")
    return a


def _bounds(name: str, lo, hi, n: int) -> tuple[np.ndarray, np.ndarray]:
    lo = np.full(n, -np.inf) if lo is None else np.asarray(lo, dtype=np.float64).reshape(-1)
    hi = np.full(n, np.inf) if hi is None else np.asarray(hi, dtype=np.float64).reshape(-1)
    if lo.shape != (n,) or hi.shape != (n,):
        raise ParameterError(f"LinearOCP: {name} bounds must have shape ({n},), got {lo.shape} "
                             f"and {hi.shape}")
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
        raise ParameterError(f"LinearOCP: {name} bounds must satisfy lo <= hi (no NaN)")
    return lo, hi


class LinearOCP:
    """One step's linear optimal-control problem (see the module docstring).

    Parameters
    ----------
    A, B : array_like
        ``(nx, nx)`` and ``(nx, nu)``, or one per stage ``(N, nx, nx)`` and ``(N, nx, nu)``.
    x0 : (nx,) array_like
        The measured state.
    Q, R, P : array_like
        ``(nx, nx)``, ``(nu, nu)`` and ``(nx, nx)`` symmetric positive semi-definite weights
        (``R`` positive definite). ``P`` defaults to ``Q``.
    N : int
        Horizon (stages), >= 1.
    c : array_like, optional
        The affine term ``(nx,)`` or ``(N, nx)`` of a linearised model (default 0).
    x_ref, u_ref : array_like, optional
        References ``(nx,)`` or ``(N + 1, nx)``, and ``(nu,)`` or ``(N, nu)`` (default 0).
    u_lo, u_hi, x_lo, x_hi : array_like, optional
        Bounds (default none; ``+/-inf`` entries: that component is free).
    time_invariant : bool
        Whether ``A``, ``B``, the weights and the bounds are the same at every step of a run (a
        poser then keeps everything that depends on them only; default: ``A`` given as one
        matrix).
    """

    def __init__(self, A, B, x0, Q, R, N: int, *, P=None, c=None, x_ref=None, u_ref=None,
                 u_lo=None, u_hi=None, x_lo=None, x_hi=None,
                 time_invariant: bool | None = None) -> None:
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
            raise ParameterError(f"LinearOCP: N must be an integer >= 1, got {N!r}")
        self.N = N = int(N)
        A0 = np.asarray(A, dtype=np.float64)
        B0 = np.asarray(B, dtype=np.float64)
        if A0.ndim not in (2, 3) or A0.shape[-1] != A0.shape[-2]:
            raise ParameterError(f"LinearOCP: A must be square (nx, nx) or (N, nx, nx), got "
                                 f"shape {A0.shape}")
        self.nx = nx = A0.shape[-1]
        if B0.ndim not in (2, 3) or B0.shape[-2] != nx:
            raise ParameterError(f"LinearOCP: B must have {nx} rows (nx), got shape {B0.shape}")
        self.nu = nu = B0.shape[-1]
        self.A = _stack("A", A0, N, (nx, nx))
        self.B = _stack("B", B0, N, (nx, nu))
        self.c = _stack("c", np.zeros(nx) if c is None else c, N, (nx,))
        if not (np.all(np.isfinite(self.A)) and np.all(np.isfinite(self.B))
                and np.all(np.isfinite(self.c))):
            raise ParameterError("LinearOCP: A, B and c must be finite")
        self.x0 = np.asarray(x0, dtype=np.float64).reshape(-1)
        if self.x0.shape != (nx,) or not np.all(np.isfinite(self.x0)):
            raise ParameterError(f"LinearOCP: x0 must have shape ({nx},) and be finite, got "
                                 f"shape {np.shape(x0)}")
        self.Q = _matrix("Q", Q, (nx, nx))
        self.R = _matrix("R", R, (nu, nu))
        self.P = self.Q if P is None else _matrix("P", P, (nx, nx))
        self.x_ref = _stack("x_ref", np.zeros(nx) if x_ref is None else x_ref, N + 1, (nx,))
        self.u_ref = _stack("u_ref", np.zeros(nu) if u_ref is None else u_ref, N, (nu,))
        self.u_lo, self.u_hi = _bounds("input", u_lo, u_hi, nu)
        self.x_lo, self.x_hi = _bounds("state", x_lo, x_hi, nx)
        self.time_invariant = A0.ndim == 2 and B0.ndim == 2 if time_invariant is None \
            else bool(time_invariant)

    def rollout(self, u) -> np.ndarray:
        """States ``x_0 .. x_N`` (``(N + 1, nx)``) of the model under the inputs ``u``
        (``N nu``)."""
        u = np.asarray(u, dtype=np.float64).reshape(self.N, self.nu)
        xs = np.empty((self.N + 1, self.nx))
        xs[0] = self.x0
        for k in range(self.N):
            xs[k + 1] = self.A[k] @ xs[k] + self.B[k] @ u[k] + self.c[k]
        return xs

    def cost(self, u) -> float:
        """J of the inputs ``u`` (``N nu``) by simulation of the model: the reference the QPs'
        ``cost`` is tested against."""
        u = np.asarray(u, dtype=np.float64).reshape(self.N, self.nu)
        e = self.rollout(u) - self.x_ref
        du = u - self.u_ref
        J = float(np.einsum("ki,ij,kj->", e[:-1], self.Q, e[:-1]))
        J += float(e[-1] @ self.P @ e[-1])
        return J + float(np.einsum("ki,ij,kj->", du, self.R, du))


class Poser:
    """Poses the :class:`LinearOCP` of every step of a run as a QP in one formulation; keeps what
    does not change between steps of a time-invariant OCP (the condensed prediction matrices and
    Hessian, the sparse pattern), so a step costs matrix-vector products only.

    ``build(ocp)`` returns the QP; ``shift(x)`` a warm start from the previous step's answer (one
    stage on, the last input and state repeated); ``first_move`` the slice of ``x`` that is
    ``u_0``; ``inputs(x)`` the ``(N, nu)`` inputs of an answer.
    """

    def __init__(self, formulation: str = "condensed") -> None:
        if formulation not in FORMULATIONS:
            raise ParameterError(f"formulation must be one of {', '.join(FORMULATIONS)}, got "
                                 f"{formulation!r}")
        self.formulation = formulation
        self._key: tuple | None = None
        self._cache: dict = {}
        self.first_move = slice(0, 0)
        self._dims = (0, 0, 0)
        self._validated = False
        self._patterns: dict[tuple, dict] = {}

    def reset(self) -> None:
        """Start a new run: its first QP goes through the validating constructor again."""
        self._key = None
        self._cache = {}
        self._validated = False  # the sparse patterns are kept: they depend on sizes only

    # ------------------------------------------------------------- public
    def build(self, ocp: LinearOCP) -> QP:
        key = (ocp.nx, ocp.nu, ocp.N, self.formulation)
        if key != self._key:
            self._validated = False
        if key != self._key or not ocp.time_invariant:
            self._cache = {}
            self._key = key
        self._dims = (ocp.nx, ocp.nu, ocp.N)
        self.first_move = slice(0, ocp.nu)
        if self.formulation == "condensed":
            return self._condensed(ocp)
        return self._sparse(ocp)

    def inputs(self, x: np.ndarray) -> np.ndarray:
        nx, nu, N = self._dims
        x = np.asarray(x, dtype=np.float64)
        if self.formulation == "condensed":
            return x.reshape(N, nu)
        return np.stack([x[k * (nu + nx):k * (nu + nx) + nu] for k in range(N)])

    def shift(self, x: np.ndarray) -> np.ndarray:
        nx, nu, N = self._dims
        x = np.asarray(x, dtype=np.float64)
        if self.formulation == "condensed":
            u = x.reshape(N, nu)
            return np.concatenate([u[1:], u[-1:]]).reshape(-1)
        s = nu + nx
        stages = x.reshape(N, s)
        return np.concatenate([stages[1:], stages[-1:]]).reshape(-1)

    # ---------------------------------------------------------- condensed
    def _prediction(self, ocp: LinearOCP):
        """``(Phi, Gamma)``: ``X = Phi x_0 + Gamma U + w`` with ``X = [x_1 .. x_N]``."""
        nx, nu, N = ocp.nx, ocp.nu, ocp.N
        Phi = np.empty((N * nx, nx))
        Gam = np.zeros((N * nx, N * nu))
        M = np.eye(nx)
        for k in range(N):
            M = ocp.A[k] @ M
            Phi[k * nx:(k + 1) * nx] = M
            Gam[k * nx:(k + 1) * nx, k * nu:(k + 1) * nu] = ocp.B[k]
            if k:
                Gam[k * nx:(k + 1) * nx, :k * nu] = ocp.A[k] @ Gam[(k - 1) * nx:k * nx, :k * nu]
        return Phi, Gam

    def _condensed_constant(self, ocp: LinearOCP) -> dict:
        c = self._cache
        if c:
            return c
        nx, nu, N = ocp.nx, ocp.nu, ocp.N
        Phi, Gam = self._prediction(ocp)
        Qbar = np.zeros((N * nx, N * nx))
        for k in range(N):
            Qbar[k * nx:(k + 1) * nx, k * nx:(k + 1) * nx] = ocp.Q if k < N - 1 else ocp.P
        Rbar = np.kron(np.eye(N), ocp.R)
        QG = Qbar @ Gam
        H = 2.0 * (Gam.T @ QG + Rbar)
        H = 0.5 * (H + H.T)
        rows = [np.eye(N * nu)]
        lo = [np.tile(ocp.u_lo, N)]
        hi = [np.tile(ocp.u_hi, N)]
        finite = np.isfinite(ocp.x_lo) | np.isfinite(ocp.x_hi)
        sel = np.flatnonzero(np.tile(finite, N))
        if sel.size:
            rows.append(Gam[sel])
        c.update(Phi=Phi, Gam=Gam, Qbar=Qbar, Rbar=Rbar, QG=QG, H=H, A=np.vstack(rows),
                 u_lo=np.concatenate(lo), u_hi=np.concatenate(hi), sel=sel,
                 x_lo=np.tile(ocp.x_lo, N)[sel], x_hi=np.tile(ocp.x_hi, N)[sel])
        return c

    def _free_response(self, ocp: LinearOCP, Phi: np.ndarray) -> np.ndarray:
        """``Phi x_0 + w``: the predicted states under zero inputs, with the affine terms."""
        nx, N = ocp.nx, ocp.N
        free = Phi @ ocp.x0
        if np.any(ocp.c):
            w = np.zeros(nx)
            for k in range(N):
                w = ocp.A[k] @ w + ocp.c[k]
                free[k * nx:(k + 1) * nx] += w
        return free

    def _condensed(self, ocp: LinearOCP) -> QP:
        c = self._condensed_constant(ocp)
        free = self._free_response(ocp, c["Phi"])
        e = free - ocp.x_ref[1:].reshape(-1)
        ur = ocp.u_ref.reshape(-1)
        g = 2.0 * (c["QG"].T @ e - c["Rbar"] @ ur)
        e0 = ocp.x0 - ocp.x_ref[0]
        offset = float(e @ c["Qbar"] @ e + ur @ c["Rbar"] @ ur + e0 @ ocp.Q @ e0)
        fs = free[c["sel"]]
        lb = np.concatenate([c["u_lo"], c["x_lo"] - fs])
        ub = np.concatenate([c["u_hi"], c["x_hi"] - fs])
        return self._qp(c["H"], g, c["A"], lb, ub, offset, None)

    # ------------------------------------------------------------- sparse
    def _sparse_pattern(self, ocp: LinearOCP) -> dict:
        """The sparse QP's fixed structure (kept across the steps of a run, also of a
        time-varying OCP, whose pattern does not change): the CSC pattern of its rows with the
        position of every model entry in it, the bound templates and the stage sizes."""
        finite = np.flatnonzero(np.isfinite(ocp.x_lo) | np.isfinite(ocp.x_hi))
        key = (ocp.nx, ocp.nu, ocp.N, tuple(finite))
        pat = self._patterns.get(key)
        if pat is not None:
            return pat
        nx, nu, N = ocp.nx, ocp.nu, ocp.N
        n = N * (nu + nx)
        ou = np.arange(N) * (nu + nx)  # offset of u_k
        ox = ou + nu                   # offset of x_{k+1}
        r, col, src, const = [], [], [], []
        dyn = []
        row = 0
        nA = nx * nx

        def put(rows, cols, source, value=0.0):
            r.append(rows)
            col.append(cols)
            src.append(np.broadcast_to(source, rows.shape))
            const.append(np.broadcast_to(value, rows.shape))

        ii, jj = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(nx), indexing="ij"))
        iu, ju = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(nu), indexing="ij"))
        for k in range(N):
            # dynamics: A_k x_k + B_k u_k - x_{k+1} = -c_k; sources index [A_1..A_{N-1}, B_0..]
            if k:
                put(row + ii, ox[k - 1] + jj, (k - 1) * nA + np.arange(nA))
            put(row + iu, ou[k] + ju, (N - 1) * nA + k * nx * nu + np.arange(nx * nu))
            put(row + np.arange(nx), ox[k] + np.arange(nx), -1, -1.0)
            dyn.append(row + np.arange(nx))
            row += nx
            put(row + np.arange(nu), ou[k] + np.arange(nu), -1, 1.0)
            row += nu
            put(row + np.arange(finite.size), ox[k] + finite, -1, 1.0)
            row += finite.size
        R, C = np.concatenate(r), np.concatenate(col)
        S, V = np.concatenate(src), np.concatenate(const)
        # the CSC position of every entry: convert the entries' numbers and read them back
        ids = sp.csc_matrix((np.arange(1, R.size + 1, dtype=np.float64), (R, C)), shape=(row, n))
        order = ids.data.astype(np.int64) - 1
        var = np.flatnonzero(S[order] >= 0)
        m = row
        lb, ub = np.zeros(m), np.zeros(m)
        u_rows = np.concatenate([k * (nx + nu + finite.size) + nx + np.arange(nu)
                                 for k in range(N)])
        x_rows = np.concatenate([k * (nx + nu + finite.size) + nx + nu + np.arange(finite.size)
                                 for k in range(N)])
        pat = {"indices": ids.indices, "indptr": ids.indptr, "template": V[order].copy(),
               "var_pos": var, "var_src": S[order][var], "shape": (m, n), "dyn":
               np.concatenate(dyn), "u_rows": u_rows, "x_rows": x_rows, "finite": finite,
               "lb": lb, "ub": ub, "ou": ou, "ox": ox, "n": n,
               "stages": (tuple([0] + [nx] * N), tuple([nu] * N))}
        self._patterns[key] = pat
        return pat

    def _sparse_constant(self, ocp: LinearOCP) -> dict:
        """The sparse QP's data that a time-invariant OCP keeps (everything but ``g``, the first
        stage's right-hand side and the affine terms), rebuilt at every step of a time-varying
        one from the kept pattern (the model's entries scattered into it)."""
        c = self._cache
        if c:
            return c
        pat = self._sparse_pattern(ocp)
        N = ocp.N
        blocks = []
        for k in range(N):
            blocks += [ocp.R, ocp.Q if k < N - 1 else ocp.P]
        H = sp.block_diag(blocks, format="csc") * 2.0
        data = pat["template"].copy()
        vals = np.concatenate([ocp.A[1:].reshape(-1), ocp.B.reshape(-1)])
        data[pat["var_pos"]] = vals[pat["var_src"]]
        A = sp.csc_matrix((data, pat["indices"], pat["indptr"]), shape=pat["shape"])
        lb, ub = pat["lb"].copy(), pat["ub"].copy()
        lb[pat["u_rows"]], ub[pat["u_rows"]] = np.tile(ocp.u_lo, N), np.tile(ocp.u_hi, N)
        lb[pat["x_rows"]] = np.tile(ocp.x_lo[pat["finite"]], N)
        ub[pat["x_rows"]] = np.tile(ocp.x_hi[pat["finite"]], N)
        c.update(H=H, A=A, lb=lb, ub=ub, dyn=pat["dyn"], ou=pat["ou"], ox=pat["ox"], n=pat["n"],
                 stages=pat["stages"])
        return c

    def _sparse(self, ocp: LinearOCP) -> QP:
        c = self._sparse_constant(ocp)
        nx, nu, N = ocp.nx, ocp.nu, ocp.N
        Rur = ocp.u_ref @ ocp.R.T                      # (N, nu): R ur_k
        Wxr = ocp.x_ref[1:] @ ocp.Q.T                  # (N, nx): Q xr_k, P at the last stage
        Wxr[-1] = ocp.P @ ocp.x_ref[N]
        g = np.empty((N, nu + nx))
        g[:, :nu] = -2.0 * Rur
        g[:, nu:] = -2.0 * Wxr
        g = g.reshape(-1)
        offset = float(np.vdot(ocp.u_ref, Rur) + np.vdot(ocp.x_ref[1:], Wxr))
        e0 = ocp.x0 - ocp.x_ref[0]
        offset += float(e0 @ ocp.Q @ e0)
        lb, ub = c["lb"].copy(), c["ub"].copy()
        rhs = -ocp.c.reshape(-1)
        rhs[:nx] -= ocp.A[0] @ ocp.x0
        lb[c["dyn"]] = rhs
        ub[c["dyn"]] = rhs
        return self._qp(c["H"], g, c["A"], lb, ub, offset, c["stages"])

    def _qp(self, H, g, A, lb, ub, offset: float, stages) -> QP:
        """The QP: validated the first time in a run, then by the trusted path (every later QP
        is convex and has lb <= ub by construction; its data is checked finite here)."""
        if self._validated and np.isfinite(g).all() and np.isfinite(offset) \
                and not (np.isnan(lb).any() or np.isnan(ub).any()):
            return QP.trusted(H, g, A, lb, ub, offset, stages)
        qp = QP(H, g, A, lb, ub, offset=offset, stages=stages)
        self._validated = True
        return qp


def pose(ocp: LinearOCP, formulation: str = "condensed") -> QP:
    """``ocp`` as a QP in ``formulation`` (a one-off :class:`Poser`)."""
    return Poser(formulation).build(ocp)
