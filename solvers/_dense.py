"""Matrix helpers shared by the backends: canonical CSC, and sparse views of dense
matrices for the sparse solvers (OSQP, Clarabel).

A dense QP's matrices are handed to a sparse solver with their *nonzero*
pattern, not every entry: the MPC constraint matrix (cumulative sums and an
identity) is about two thirds zeros, and storing those zeros makes the KKT
factorisation several times slower (Clarabel: 4x on the seed's QP). An update
must keep the pattern, so :meth:`DensePattern.fits` checks that a new matrix has
no nonzero outside it (a cheap gather over the zero positions, skipped when there
are none, as for the fully dense MPC Hessian); if it has, the backend sets up
again.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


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
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=c))]).astype(np.int64)
        self.flat = rows * c + cols
        self.outside = np.flatnonzero((scope & ~mask).ravel())

    def values(self, M: np.ndarray) -> np.ndarray:
        """The entries of ``M`` on the pattern, in CSC order."""
        return np.take(M, self.flat)

    def csc(self, M: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((self.values(M), self.rows, self.indptr), shape=self.shape)

    def fits(self, M: np.ndarray) -> bool:
        """Whether ``M`` is zero everywhere off the pattern (so a value update is enough)."""
        return self.outside.size == 0 or not np.any(np.take(M, self.outside))


def canonical(M: sp.csc_matrix) -> sp.csc_matrix:
    """``M`` with sorted indices and no duplicate entries (a copy only when needed):
    the solvers read CSC data positionally."""
    if M.has_canonical_format:
        return M
    M = M.copy()
    M.sum_duplicates()
    return M
