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
    solver (:func:`mpcbench.core.problems.reference_solution`) takes.
Bound rows
    Solvers with variable bounds (HPIPM, the ``riccati`` backend) take a row with one nonzero
    ``a x_j`` as a bound on ``x_j``: :class:`BoundRows` finds those rows of a sparse ``A`` once
    and turns every QP's ``lb``, ``ub`` into per-variable bounds (several rows on one variable
    intersected).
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

__all__ = ["BoundRows", "DensePattern", "canonical_csc", "row_kinds", "to_qpsolvers_problem"]


def row_kinds(lb: np.ndarray, ub: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boolean masks ``(eq, up, lo)``: equality rows, rows with a finite upper side and rows
    with a finite lower side that are not equality rows (see the module docstring)."""
    finite_lb = np.isfinite(lb)
    eq = (lb == ub) & finite_lb
    other = ~eq
    return eq, np.isfinite(ub) & other, finite_lb & other


class BoundRows:
    """The rows of a sparse ``A`` with one stored entry, as bounds on their variable.

    Attributes: ``rows`` (those rows), ``general`` (the rows with more than one entry), ``cols``
    and ``coef`` (each bound row's variable and coefficient). Rows with no entry are in neither.
    """

    def __init__(self, A) -> None:
        A = sp.csr_matrix(A)
        A.sort_indices()
        count = np.diff(A.indptr)
        self.rows = np.flatnonzero(count == 1)
        self.general = np.flatnonzero(count > 1)
        self.cols = A.indices[A.indptr[self.rows]]
        self.coef = A.data[A.indptr[self.rows]]
        self._neg = self.coef < 0
        # the bound rows grouped by variable, for one reduction per group (``np.maximum.at``
        # took 100 us for the 2400 bound rows of a sparse N_p = 100 QP; this, 10 us)
        self._order = np.argsort(self.cols, kind="stable")
        c = self.cols[self._order]
        first = np.ones(c.size, dtype=bool)
        first[1:] = c[1:] != c[:-1]
        self._starts = np.flatnonzero(first)
        self._vars = c[self._starts]
        self._single = self._starts.size == c.size

    def bounds(self, lb: np.ndarray, ub: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(lbx, ubx)`` of the ``n`` variables: ``lb <= a x_j <= ub`` divided by ``a`` (sides
        swapped for ``a < 0``), intersected per variable; ``-inf``/``+inf`` where none."""
        lbx = np.full(n, -np.inf)
        ubx = np.full(n, np.inf)
        lo = lb[self.rows] / self.coef
        hi = ub[self.rows] / self.coef
        neg = self._neg
        lo[neg], hi[neg] = hi[neg], lo[neg]
        if self.rows.size:
            lo, hi = lo[self._order], hi[self._order]
            if not self._single:
                lo = np.maximum.reduceat(lo, self._starts)
                hi = np.minimum.reduceat(hi, self._starts)
            lbx[self._vars] = lo
            ubx[self._vars] = hi
        return lbx, ubx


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
