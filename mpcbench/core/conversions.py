"""Conversions of a :class:`~mpcbench.core.qp.QP` into the forms solver libraries take.

Row kinds
    mpcbench's rows are two-sided, ``lb <= a'x <= ub``. :func:`row_kinds` splits them
    into equality rows (``lb == ub``, finite), rows with a finite upper side and rows
    with a finite lower side (both for a two-sided row); a row with both sides
    infinite is free and belongs to none.
qpsolvers form
    :func:`to_qpsolvers_problem` gives the ``qpsolvers.Problem``
    ``min 1/2 x'Px + q'x`` s.t. ``G x <= h``, ``A x = b``: the upper sides as
    ``a'x <= ub``, the lower sides as ``-a'x <= -lb`` (upper rows first), the
    equality rows as ``A x = b``. It is what the ``qpsolvers:<solver>`` backends
    solve, what ``bench-qp --export`` writes and what the independent reference
    solver (:func:`mpcbench.core.problems.reference_solution`) takes;
    :func:`qpsolvers_multipliers` maps a qpsolvers solution's multipliers back to the rows.
Bound rows
    Solvers with variable bounds (HPIPM, qpOASES, the ``riccati`` backend) and the
    metaheuristics' search box take a row with one nonzero ``a x_j`` as a bound on ``x_j``:
    :class:`BoundRows` finds those rows of ``A`` once, turns every QP's ``lb``, ``ub`` into
    per-variable bounds (several rows on one variable intersected) and maps the variable
    bounds' multipliers back to the rows (:meth:`BoundRows.row_multipliers`).
CSC positions
    :func:`csc_positions` and :func:`row_gather` map the entries of a part of a CSC matrix
    to their places in its data, so that a backend gathers new values into its library's
    layout without searching.
Canonical CSC, dense nonzero patterns
    The solver libraries read CSC data positionally: :func:`canonical_csc` sorts the
    indices and sums duplicates (a copy only when needed). A dense QP is handed to a
    sparse solver with its *nonzero* pattern, not every entry: the MPC constraint
    matrix (cumulative sums and an identity) is about two thirds zeros, and storing
    those zeros makes the KKT factorisation several times slower (Clarabel: 4x on the
    seed's QP). An update must keep the pattern, so :meth:`DensePattern.fits` checks
    that a new matrix has no nonzero outside it (a cheap gather over the zero
    positions, skipped when there are none, as for the fully dense MPC Hessian); if
    it has, the backend sets up again.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

if TYPE_CHECKING:  # pragma: no cover
    from mpcbench.core.qp import QP

__all__ = ["BoundRows", "DensePattern", "canonical_csc", "csc_positions", "qpsolvers_multipliers",
           "row_gather", "row_kinds", "to_qpsolvers_problem"]


def row_kinds(lb: np.ndarray, ub: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boolean masks ``(eq, up, lo)``: equality rows, rows with a finite upper side and rows
    with a finite lower side that are not equality rows (see the module docstring)."""
    finite_lb = np.isfinite(lb)
    eq = (lb == ub) & finite_lb
    other = ~eq
    return eq, np.isfinite(ub) & other, finite_lb & other


class BoundRows:
    """The rows of ``A`` with one nonzero entry, as bounds on their variable.

    ``A`` is a dense array or a sparse matrix (its *stored* entries count, explicit zeros
    included; a dense array's zeros never do). Attributes: ``rows`` (those rows), ``general``
    (the rows with more than one entry), ``cols`` and ``coef`` (each bound row's variable and
    coefficient). Rows with no entry are in neither.
    """

    def __init__(self, A) -> None:
        if sp.issparse(A):
            A = sp.csr_matrix(A)
            A.sort_indices()
            count = np.diff(A.indptr)
            self.rows = np.flatnonzero(count == 1)
            self.cols = A.indices[A.indptr[self.rows]]
            self.coef = A.data[A.indptr[self.rows]]
        else:
            A = np.asarray(A)
            nz = A != 0
            count = nz.sum(axis=1) if A.size else np.zeros(A.shape[0], dtype=np.int64)
            self.rows = np.flatnonzero(count == 1)
            self.cols = np.argmax(nz[self.rows], axis=1) if self.rows.size \
                else np.zeros(0, dtype=np.int64)
            self.coef = A[self.rows, self.cols]
        self.general = np.flatnonzero(count > 1)
        self._neg = self.coef < 0
        # the bound rows grouped by variable, for one reduction per group (``np.maximum.at``
        # took 100 us for the 2400 bound rows of a sparse N_p = 100 QP; this, 10 us)
        self._order = np.argsort(self.cols, kind="stable")
        c = self.cols[self._order]
        first = np.ones(c.size, dtype=bool)
        first[1:] = c[1:] != c[:-1]
        self._starts = np.flatnonzero(first)
        self._vars = c[self._starts]
        self.single = self._starts.size == c.size

    def _sides(self, lb: np.ndarray, ub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each bound row's bounds on its variable: ``lb/a``, ``ub/a``, swapped for ``a < 0``."""
        lo = lb[self.rows] / self.coef
        hi = ub[self.rows] / self.coef
        neg = self._neg
        lo[neg], hi[neg] = hi[neg], lo[neg]
        return lo, hi

    def bounds(self, lb: np.ndarray, ub: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(lbx, ubx)`` of the ``n`` variables: ``lb <= a x_j <= ub`` divided by ``a`` (sides
        swapped for ``a < 0``), intersected per variable; ``-inf``/``+inf`` where none."""
        lbx = np.full(n, -np.inf)
        ubx = np.full(n, np.inf)
        if self.rows.size:
            lo, hi = self._sides(lb, ub)
            lo, hi = lo[self._order], hi[self._order]
            if not self.single:
                lo = np.maximum.reduceat(lo, self._starts)
                hi = np.minimum.reduceat(hi, self._starts)
            lbx[self._vars] = lo
            ubx[self._vars] = hi
        return lbx, ubx

    def row_multipliers(self, zx: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        """The multipliers of the bound rows (``rows`` order) from those of the variable bounds
        ``zx`` (n,; stationarity ``... + zx = 0``, ``zx_j > 0`` at the upper bound): each
        variable's multiplier goes to the row that makes its active bound (the tightest one,
        the first of equal ones), divided by that row's coefficient; the other rows get 0."""
        y = np.zeros(self.rows.size)
        if not self.rows.size:
            return y
        z = zx[self.cols]
        if self.single:
            return z / self.coef
        lo, hi = self._sides(lb, ub)
        lbx, ubx = self.bounds(lb, ub, zx.size)
        # the first row of each variable that makes the side its multiplier acts on
        side = np.where(z > 0, hi == ubx[self.cols], lo == lbx[self.cols]) & (z != 0)
        keyed = np.flatnonzero(side)
        _, first = np.unique(self.cols[keyed], return_index=True)
        chosen = keyed[first]
        y[chosen] = z[chosen] / self.coef[chosen]
        return y


def csc_positions(M: sp.csc_matrix) -> sp.csc_matrix:
    """``M``'s pattern (canonical CSC: sorted, no duplicates) with each entry's *position in*
    ``M.data`` plus one as its value: slice or reorder it like ``M`` and read the positions back
    (``.data.astype(int64) - 1``; a dense block of it is 0 where ``M`` has no entry) to gather
    ``M``'s values into another layout without searching. The one map behind every backend
    that passes a part of H or A to its library (PIQP's and Clarabel's row subsets, HPIPM's
    general rows, qpOASES's symmetric H, ``riccati``'s stage blocks)."""
    return sp.csc_matrix((np.arange(1.0, M.nnz + 1), M.indices, M.indptr), shape=M.shape)


def row_gather(M: sp.csc_matrix, rows: np.ndarray) -> tuple[np.ndarray, sp.csc_matrix]:
    """The rows ``rows`` of a canonical CSC ``M``: for each entry of that submatrix (CSC order)
    its position in ``M.data``, and the submatrix's pattern (:func:`csc_positions`)."""
    tag = csc_positions(M).tocsr()[rows].tocsc()
    tag.sort_indices()
    return tag.data.astype(np.int64) - 1, tag


def to_qpsolvers_problem(qp: QP, *, sparse: bool = False, dense: bool = True) -> Any:
    """``qp`` as a ``qpsolvers.Problem`` (see the module docstring).

    Parameters
    ----------
    qp : QP
    sparse : bool
        Give ``P``, ``G`` and ``A`` as CSC matrices when ``qp`` is stored sparse.
    dense : bool
        With ``False``, give CSC matrices even for a dense ``qp`` (for solvers that take
        sparse matrices only).
    """
    import qpsolvers

    eq, up, lo = row_kinds(qp.lb, qp.ub)
    has_g, has_eq = bool(up.any() or lo.any()), bool(eq.any())
    if (sparse and qp.is_sparse) or not dense:
        A: Any = qp.A_csc.tocsr()
        G = sp.vstack([A[up], -A[lo]], format="csc") if has_g else None
        A_eq = sp.csc_matrix(A[eq]) if has_eq else None
        P: Any = qp.H_csc
    else:
        A = qp.A_dense
        G = np.vstack([A[up], -A[lo]]) if has_g else None
        A_eq = A[eq] if has_eq else None
        P = qp.H_dense
    h = np.concatenate([qp.ub[up], -qp.lb[lo]]) if has_g else None
    return qpsolvers.Problem(P, qp.g, G, h, A_eq, qp.lb[eq] if has_eq else None)


def qpsolvers_multipliers(qp: QP, sol: Any) -> np.ndarray | None:
    """mpcbench's row multipliers (:mod:`mpcbench.core.certificate`) from the ``qpsolvers``
    ``Solution`` ``sol`` of :func:`to_qpsolvers_problem` ``(qp)`` (``P x + q + G'z + A'y = 0``,
    ``z >= 0``; the rows of ``G`` are the upper sides, then the negated lower sides): ``y`` on
    the equality rows, ``z`` on the upper sides, ``-z`` on the lower ones. None when the
    interface gives none (or of the wrong size)."""
    eq, up, lo = row_kinds(qp.lb, qp.ub)
    n_up, n_lo, n_eq = int(up.sum()), int(lo.sum()), int(eq.sum())
    z = sol.z if n_up + n_lo else None
    yeq = sol.y if n_eq else None
    if (n_up + n_lo and (z is None or np.size(z) != n_up + n_lo)) \
            or (n_eq and (yeq is None or np.size(yeq) != n_eq)):
        return None
    y = np.zeros(qp.m)
    if n_up + n_lo:
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        y[up] += z[:n_up]
        y[lo] -= z[n_up:]
    if n_eq:
        y[eq] = np.asarray(yeq, dtype=np.float64).reshape(-1)
    return y


def canonical_csc(M: sp.csc_matrix) -> sp.csc_matrix:
    """``M`` with sorted indices and no duplicate entries (a copy only when needed)."""
    if M.has_canonical_format:
        return M
    M = M.copy()
    M.sum_duplicates()
    return M


class DensePattern:
    """The nonzero pattern of a dense matrix as CSC (``upper=True``: upper triangle only,
    diagonal always kept), with gathers for the values and the positions that must stay zero."""

    def __init__(self, M: np.ndarray, *, upper: bool = False) -> None:
        M = np.asarray(M)
        r, c = M.shape
        scope = np.ones((r, c), dtype=bool)
        if upper:
            scope = np.triu(scope)
        mask = (M != 0) & scope
        if upper:
            mask |= np.eye(r, c, dtype=bool)
        cols, rows = np.nonzero(mask.T)  # column-major order, rows sorted within each column
        self.shape = (r, c)
        self.rows = rows.astype(np.int64)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=c))]
                                     ).astype(np.int64)
        self.flat = rows * c + cols
        self.outside = np.flatnonzero((scope & ~mask).ravel())

    def values(self, M: np.ndarray) -> np.ndarray:
        """The entries of ``M`` on the pattern, in CSC order."""
        return np.take(M, self.flat)

    def csc(self, M: np.ndarray) -> sp.csc_matrix:
        """``M`` on the pattern as a CSC matrix."""
        return sp.csc_matrix((self.values(M), self.rows, self.indptr), shape=self.shape)

    def fits(self, M: np.ndarray) -> bool:
        """Whether ``M`` is zero everywhere off the pattern (so a value update is enough)."""
        return self.outside.size == 0 or not np.any(np.take(M, self.outside))
