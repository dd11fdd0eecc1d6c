"""Optimality certificates: how far a primal-dual pair is from satisfying a QP's KKT conditions,
computed from the QP itself, whatever the solver claims.

For ``min 1/2 x'Hx + g'x + offset  s.t.  lb <= A x <= ub`` the multipliers ``y`` (one per row)
follow one sign convention, OSQP's: stationarity is ``H x + g + A'y = 0``, ``y_i > 0`` only on a
row at its upper side, ``y_i < 0`` only on a row at its lower side (an equality row's ``y_i`` has
either sign). A variable bound is an ordinary row with one nonzero, so its multiplier is that
row's (``docs/backends.md``, section 4). Before anything is measured the multipliers are projected
onto the dual cone: the part of ``y_i`` that would push against an infinite side (``y_i > 0``
with ``ub_i = +inf``, ``y_i < 0`` with ``lb_i = -inf``) is dropped, so every residual below is
that of a dual-feasible pair. The three residuals, each absolute and with the size of the terms
it sums (its *scale*; the relative residual is residual / scale, 0 when both are 0):

``primal``
    ``max(0, max(lb - A x), max(A x - ub))``; scale ``max(||A x||, ||clip(A x, lb, ub)||)``.
``dual``
    ``||H x + g + A'y||``; scale ``max(||H x||, ||g||, ||A'y||)``.
``gap``
    ``|x'Hx + g'x + sum_i (ub_i y_i^+ + lb_i y_i^-)|`` (primal minus dual objective; the sum
    over finite sides only, which is where the projected ``y`` lives); scale
    ``max(|x'Hx|, |g'x|, sum_i |ub_i y_i^+| + |lb_i y_i^-|)``.

Norms are infinity norms. These are qpsolvers' ``Solution.primal_residual``, ``dual_residual``
and ``duality_gap`` (which qpbenchmark checks) for mpcbench's two-sided rows. A residual passes
a :class:`Tolerance` ``(eps_abs, eps_rel)`` when ``residual <= eps_abs + eps_rel * scale``
(OSQP's and PIQP's form; qpbenchmark's settings have ``eps_rel = 0``).

Where a solver gives no multipliers (the metaheuristics, a plugin that gives none),
:func:`estimate_duals` fits them to ``x``: the rows within ``1e-6 (1 + |side|)`` of a side (or
of the tolerance's ``eps_abs``, if larger) are taken as active and ``y`` on them minimises
``||H x + g + A'y||_2`` with the signs of the sides they touch (a non-negative least-squares
problem, ``scipy.optimize.nnls``); every other row gets ``y_i = 0``. The certificate then says
``duals = "estimated"``.

Cost: the residuals are one compiled pass over H and A (:func:`_dense_residuals`,
:func:`_csc_residuals`; written by hand because three separate NumPy products and their norms
cost about 15 us on the seed's 30 x 60 QP, over the 5 us budget of a certificate): about 1.2 us
there, about 3 us with the call around it, shown by ``mpcbench bench-qp`` (its "Certificate"
line). The kernels' sums may be reassociated (numba's ``fastmath={"reassoc"}``: vectorised
reductions, 2.1 -> 1.2 us), so the residuals' last bits depend on the CPU's vector width, as the
solvers' own do; ``mpcbench --portable`` fixes that too (``docs/reproducibility.md``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
import scipy.sparse as sp

from mpcbench.core.tolerance import Tolerance

__all__ = ["DUALS", "Certificate", "Tolerance", "certify", "estimate_duals"]

#: where a certificate's multipliers come from
DUALS = ("solver", "estimated")
#: rows this close to a side, relative to ``1 + |side|``, count as active when duals are
#: estimated
ACTIVE_TOL = 1e-6


def _rel(r: float, s: float) -> float:
    if s > 0.0:
        return r / s
    return 0.0 if r == 0.0 else math.inf


class Certificate(NamedTuple):
    """The three KKT residuals of a primal-dual pair, absolute, with their scales (see the module
    doc). ``inf`` everywhere for a missing or non-finite point. (A named tuple: built on every
    certified solve, in a fraction of a frozen dataclass's time.)"""

    primal: float
    """Largest constraint violation (row units)."""
    dual: float
    """Largest stationarity residual ``|H x + g + A'y|``."""
    gap: float
    """Duality gap ``|x'Hx + g'x + support(y)|``."""
    primal_scale: float
    """The size of the terms of the primal residual."""
    dual_scale: float
    """The size of the terms of the dual residual."""
    gap_scale: float
    """The size of the terms of the gap."""
    duals: str
    """``"solver"`` (the backend's multipliers) or ``"estimated"`` (:func:`estimate_duals`)."""

    @property
    def primal_rel(self) -> float:
        """``primal / primal_scale``."""
        return _rel(self.primal, self.primal_scale)

    @property
    def dual_rel(self) -> float:
        """``dual / dual_scale``."""
        return _rel(self.dual, self.dual_scale)

    @property
    def gap_rel(self) -> float:
        """``gap / gap_scale``."""
        return _rel(self.gap, self.gap_scale)

    def failing(self, tol: Tolerance) -> tuple[str, ...]:
        """The residuals (``"primal"``, ``"dual"``, ``"gap"``) that ``tol`` does not admit."""
        return tuple(name for name, r, s in (("primal", self.primal, self.primal_scale),
                                             ("dual", self.dual, self.dual_scale),
                                             ("gap", self.gap, self.gap_scale))
                     if not tol.admits(r, s))

    def holds(self, tol: Tolerance) -> bool:
        """Whether every residual is within ``tol``."""
        a, r = tol.eps_abs, tol.eps_rel
        return (self.primal <= a + r * self.primal_scale and self.dual <= a + r * self.dual_scale
                and self.gap <= a + r * self.gap_scale)


_INF = math.inf
_MISSING = (_INF, _INF, _INF, _INF, _INF, _INF)


@numba.njit(cache=True, inline="always")
def _row(a, lo, hi, v):  # pragma: no cover - compiled
    """One row ``lo <= a <= hi`` with multiplier ``v`` (already projected onto the dual cone):
    its primal violation, the size of its terms and its support term (``v`` times the side it
    pushes against)."""
    c = a
    viol = 0.0
    if a < lo:
        viol = lo - a
        c = lo
    elif a > hi:
        viol = a - hi
        c = hi
    t = hi * v if v > 0.0 else (lo * v if v < 0.0 else 0.0)
    return viol, max(abs(a), abs(c)), t


@numba.njit(cache=True, inline="always", fastmath={"reassoc"})
def _close(Hx, g, ATy, x, rp, sp_, supp, ssupp, chk):  # pragma: no cover - compiled
    """The stationarity residual and the gap from the gradients, and the six numbers of a
    certificate (``chk``: a sum of the row products so far, so that a NaN anywhere shows;
    max() drops a NaN argument)."""
    rd = 0.0
    sd = 0.0
    xhx = 0.0
    gx = 0.0
    for j in range(Hx.shape[0]):
        r = Hx[j] + g[j] + ATy[j]
        chk += r
        rd = max(rd, abs(r))
        sd = max(sd, abs(Hx[j]), abs(g[j]), abs(ATy[j]))
        xhx += x[j] * Hx[j]
        gx += g[j] * x[j]
    if not np.isfinite(chk):  # a non-finite x or y: no certificate (the caller decides)
        rd = np.inf
    return rp, rd, abs(xhx + gx + supp), sp_, sd, max(abs(xhx), abs(gx), ssupp)


@numba.njit(cache=True, boundscheck=False, fastmath={"reassoc"})
def _finish(Ax, lb, ub, y, Hx, g, ATy, x):  # pragma: no cover - compiled
    """The residuals and scales from the products ``A x``, ``H x`` and ``A'y`` (``y`` already
    projected onto the dual cone)."""
    rp = 0.0
    sp_ = 0.0
    supp = 0.0
    ssupp = 0.0
    chk = 0.0
    for i in range(Ax.shape[0]):
        viol, size, t = _row(Ax[i], lb[i], ub[i], y[i])
        rp = max(rp, viol)
        sp_ = max(sp_, size)
        supp += t
        ssupp += abs(t)
        chk += Ax[i]
    return _close(Hx, g, ATy, x, rp, sp_, supp, ssupp, chk)


@numba.njit(cache=True, boundscheck=False)
def _project(y, lb, ub):  # pragma: no cover - compiled
    """``y`` without the parts that push against an infinite side (a copy)."""
    out = np.empty(y.shape[0])
    for i in range(y.shape[0]):
        out[i] = _cone(y[i], lb[i], ub[i])
    return out


@numba.njit(cache=True, inline="always")
def _cone(v, lo, hi):  # pragma: no cover - compiled
    """A row's multiplier projected onto the dual cone: 0 where it pushes an infinite side."""
    return 0.0 if (v > 0.0 and hi == np.inf) or (v < 0.0 and lo == -np.inf) else v


@numba.njit(cache=True, boundscheck=False, fastmath={"reassoc"})
def _dense_residuals(H, g, A, lb, ub, x, y):  # pragma: no cover - compiled
    """:func:`_finish`'s residuals for dense ``H`` (n, n) and ``A`` (m, n) in one pass over each
    (the projection of ``y`` inline: no temporary but the two gradients)."""
    n = x.shape[0]
    m = y.shape[0]
    Hx = np.empty(n)
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += H[i, j] * x[j]
        Hx[i] = s
    ATy = np.zeros(n)
    rp = 0.0
    sp_ = 0.0
    supp = 0.0
    ssupp = 0.0
    chk = 0.0
    for i in range(m):
        lo = lb[i]
        hi = ub[i]
        v = _cone(y[i], lo, hi)
        a = 0.0
        for j in range(n):
            aij = A[i, j]
            a += aij * x[j]
            ATy[j] += aij * v
        chk += a
        viol, size, t = _row(a, lo, hi, v)
        rp = max(rp, viol)
        sp_ = max(sp_, size)
        supp += t
        ssupp += abs(t)
    return _close(Hx, g, ATy, x, rp, sp_, supp, ssupp, chk)


@numba.njit(cache=True, boundscheck=False, fastmath={"reassoc"})
def _csc_residuals(hp, hi, hd, g, ap, ai, ad, lb, ub, x, y):  # pragma: no cover - compiled
    """:func:`_finish` for CSC ``H`` (every stored entry, both triangles) and CSC ``A``."""
    n = x.shape[0]
    m = y.shape[0]
    yp = _project(y, lb, ub)
    Hx = np.zeros(n)
    for j in range(n):
        xj = x[j]
        for k in range(hp[j], hp[j + 1]):
            Hx[np.uintp(hi[k])] += hd[k] * xj  # unsigned: no negative-index wraparound test
    Ax = np.zeros(m)
    ATy = np.zeros(n)
    for j in range(n):
        xj = x[j]
        s = 0.0
        for k in range(ap[j], ap[j + 1]):
            i = np.uintp(ai[k])
            a = ad[k]
            Ax[i] += a * xj
            s += a * yp[i]
        ATy[j] = s
    return _finish(Ax, lb, ub, yp, Hx, g, ATy, x)


def _residuals(qp, x: np.ndarray, y: np.ndarray) -> tuple[float, ...]:
    if qp.is_sparse:
        H, A = qp.H_csc, qp.A_csc
        return _csc_residuals(H.indptr, H.indices, H.data, qp.g, A.indptr, A.indices, A.data,
                              qp.lb, qp.ub, x, y)
    return _dense_residuals(qp.H, qp.g, qp.A, qp.lb, qp.ub, x, y)


def estimate_duals(qp, x: np.ndarray, active_tol: float = ACTIVE_TOL) -> np.ndarray:
    """Multipliers fitted to ``x`` (see the module doc): ``y`` on the rows within
    ``active_tol (1 + |side|)`` of a side minimises ``||H x + g + A'y||_2`` with the signs of the
    sides they touch; 0 elsewhere."""
    from scipy.optimize import nnls

    y = np.zeros(qp.m)
    if qp.m == 0:
        return y
    Ax = np.asarray(qp.A @ x).reshape(-1)
    lb, ub = qp.lb, qp.ub
    with np.errstate(invalid="ignore"):  # inf - inf never arises: a side is finite or skipped
        at_ub = np.isfinite(ub) & (np.abs(Ax - ub) <= active_tol * (1.0 + np.abs(ub)))
        at_lb = np.isfinite(lb) & (np.abs(Ax - lb) <= active_tol * (1.0 + np.abs(lb)))
    up, lo = np.flatnonzero(at_ub), np.flatnonzero(at_lb)
    if up.size + lo.size == 0:
        return y
    A = qp.A_csc if qp.is_sparse else qp.A
    cols = sp.vstack([A[up], -A[lo]]).T.toarray() if qp.is_sparse \
        else np.vstack([A[up], -A[lo]]).T
    rhs = -(np.asarray(qp.H @ x).reshape(-1) + qp.g)
    w, _ = nnls(cols, rhs, maxiter=50 * max(cols.shape[1], 1))
    np.add.at(y, up, w[:up.size])
    np.subtract.at(y, lo, w[up.size:])
    return y


def _usable_duals(y, m: int) -> np.ndarray | None:
    """``y`` as a float64 vector of length ``m`` with finite entries, else None."""
    if y is None:
        return None
    if type(y) is not np.ndarray or y.dtype != _F64:
        try:
            y = np.asarray(y, dtype=np.float64)
        except (TypeError, ValueError):
            return None
    y = y.reshape(-1)
    if y.shape != (m,) or not math.isfinite(y.dot(y)):
        return None
    return y


_F64 = np.dtype(np.float64)


def certify(qp, x, y=None, *, active_tol: float = ACTIVE_TOL) -> Certificate:
    """The :class:`Certificate` of the point ``x`` with the multipliers ``y`` on the QP ``qp``.

    ``y`` is the solver's (see the module doc for the sign convention); ``None``, or one of
    another length or with a non-finite entry, is replaced by :func:`estimate_duals`
    (``duals = "estimated"``). A missing or non-finite ``x`` gives residuals of ``inf``.
    """
    if x is None:
        return Certificate(*_MISSING, "solver" if y is not None else "estimated")
    if type(x) is not np.ndarray or x.dtype is not _F64 or x.shape != (qp.n,):
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        if x.shape != (qp.n,):
            return Certificate(*_MISSING, "solver" if y is not None else "estimated")
    source = "solver"
    if type(y) is not np.ndarray or y.dtype is not _F64 or y.shape != (qp.m,):
        y = _usable_duals(y, qp.m)
        if y is None:  # none given, or unusable: fitted to a finite x
            if not math.isfinite(x.dot(x)):
                return Certificate(*_MISSING, "estimated")
            y, source = estimate_duals(qp, x, active_tol), "estimated"
    rp, rd, rg, sp_, sd, sg = _residuals(qp, x, y)
    if not math.isfinite(rp + rd + rg):  # a non-finite x or y (the fast path checks neither)
        if not math.isfinite(x.dot(x)):
            return Certificate(*_MISSING, source)
        y, source = estimate_duals(qp, x, active_tol), "estimated"
        rp, rd, rg, sp_, sd, sg = _residuals(qp, x, y)
    return Certificate(rp, rd, rg, sp_, sd, sg, source)
