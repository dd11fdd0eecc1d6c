"""The one QP type of mpcbench, and the protocol every backend's problem follows.

    minimise    1/2 x' H x + g' x + offset
    subject to  lb <= A x <= ub          (two-sided rows; +/-inf allowed)

Every QP backend, exact or metaheuristic, receives a :class:`QP`. Its ``cost``
and ``violation`` are computed here, never taken from a solver's own claim, so
that all backends are scored by the same yardstick. Backends of other problem
classes (the NMPC's nonlinear programs, :class:`mpcbench.control.nmpc.NMPCProblem`)
receive objects that follow the same :class:`Problem` protocol.
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import Any, Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dpotrf

from mpcbench.errors import ProblemError

__all__ = ["PSD_CHECK_MAX_N", "PSD_RTOL", "QP", "VIOLATION_TOL", "Problem"]

_SYM_RTOL = 1e-9
_F64 = np.dtype(np.float64)
#: ``H`` must be positive semi-definite up to this fraction of its Frobenius norm
PSD_RTOL = 1e-8
#: QPs with more variables are not checked for convexity (the check costs O(n^3))
PSD_CHECK_MAX_N = 1000
#: a point that violates its QP by more than this (:meth:`QP.violation`, row units) is not a
#: solution of it, whatever status it came with: the closed-loop metric ``solver_failures``
#: counts such a step as a failure (``docs/metrics.md``)
VIOLATION_TOL = 1e-3


@runtime_checkable
class Problem(Protocol):
    """What every backend's ``solve`` receives and what its answer is scored by.

    ``n`` is the length of the decision vector; ``structure_key`` is equal for
    problems a stateful backend may solve by updating its previous setup;
    ``cost(x)`` and ``violation(x)`` score a point (NaN and inf for a missing or
    non-finite one). :class:`QP` is the problem of every QP backend.
    """

    @property
    def n(self) -> int: ...

    @property
    def structure_key(self) -> Any: ...

    def cost(self, x: Any) -> float: ...

    def violation(self, x: Any) -> float: ...


def _real(name: str, v) -> np.ndarray:
    """``v`` as a float64 array; ``ProblemError`` naming ``name`` unless it holds real numbers
    (complex, string, object and ragged input is refused, never cast)."""
    if type(v) is np.ndarray and (v.dtype is _F64 or v.dtype == _F64):  # fast path: as given
        return v
    if v is None or isinstance(v, (str, bytes)):
        raise ProblemError(f"{name} must be an array of real numbers, got "
                           f"{'None' if v is None else 'a ' + type(v).__name__}")
    try:
        a = np.asarray(v)
    except (ValueError, TypeError) as exc:
        raise ProblemError(f"{name} must be a rectangular array of real numbers: {exc}") from None
    if a.dtype.kind not in "biuf":
        what = {"c": "complex", "U": "string", "S": "bytes", "O": "object (ragged or mixed)"}
        raise ProblemError(f"{name} must be an array of real numbers, got "
                           f"{what.get(a.dtype.kind, str(a.dtype))} entries")
    return a.astype(np.float64, copy=False)


def _as_matrix(name: str, M, shape: tuple[int, int]):
    """Return ``M`` as a float64 dense array or CSC matrix of the expected shape."""
    if sp.issparse(M):
        if M.dtype.kind not in "biuf":
            raise ProblemError(f"{name} must have real entries, got a sparse matrix of dtype "
                               f"{M.dtype}")
        M = sp.csc_matrix(M, dtype=np.float64)
        data = M.data
    else:
        M = _real(name, M)
        if M.ndim != 2:
            raise ProblemError(f"{name} must be a 2-D array of shape {shape}, got {M.ndim}-D shape "
                               f"{M.shape}")
        data = M
    if M.shape != shape:
        if name == "A":
            raise ProblemError(f"A must have {shape[1]} columns (n = len(g)), got shape "
                               f"{M.shape}")
        why = f" (n = len(g) = {shape[0]})" if name == "H" else ""
        raise ProblemError(f"{name} must have shape {shape}{why}, got {M.shape}")
    if not np.all(np.isfinite(data)):
        raise ProblemError(f"{name} must be finite (found NaN or inf)")
    return M


def _as_vector(name: str, v, n: int, *, allow_inf: bool) -> np.ndarray:
    v = _real(name, v)
    if v.ndim == 2 and 1 in v.shape:
        v = v.reshape(-1)
    if v.shape != (n,):
        raise ProblemError(f"{name} must have shape ({n},), got {v.shape}")
    if allow_inf:
        if np.any(np.isnan(v)):
            raise ProblemError(f"{name} must not contain NaN")
    elif not np.all(np.isfinite(v)):
        raise ProblemError(f"{name} must be finite (found NaN or inf)")
    return v


def _check_stages(stages, n: int) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
    """``stages`` as two tuples of ints, or a ``ProblemError`` saying what is wrong."""
    if stages is None:
        return None
    want = "stages must be a pair (nx, nu) of sequences of non-negative integers"
    try:
        nx, nu = stages
        nx, nu = list(nx), list(nu)
    except (TypeError, ValueError):
        raise ProblemError(f"{want}, got {stages!r}") from None
    for v in (*nx, *nu):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ProblemError(f"{want}, got the entry {v!r}")
    if not nu or len(nx) != len(nu) + 1:
        raise ProblemError(f"stages: nx must have one entry more than nu (N + 1 and N, N >= 1), "
                           f"got {len(nx)} and {len(nu)}")
    if sum(nx) + sum(nu) != n:
        raise ProblemError(f"stages: the stage sizes must sum to n = {n}, got "
                           f"{sum(nx)} states + {sum(nu)} inputs = {sum(nx) + sum(nu)}")
    return tuple(int(v) for v in nx), tuple(int(v) for v in nu)


def _check_convex(H, n: int) -> None:
    """``ProblemError`` unless ``H + PSD_RTOL ||H||_F I`` has a Cholesky factor (``H`` positive
    semi-definite to that tolerance); skipped above :data:`PSD_CHECK_MAX_N` variables."""
    if n == 0 or n > PSD_CHECK_MAX_N:
        return
    K = np.array(H.toarray() if sp.issparse(H) else H, order="C")  # a copy; K.T is Fortran
    flat = K.reshape(-1)  # a view (C order)
    shift = PSD_RTOL * math.sqrt(float(flat @ flat))
    if shift == 0.0:  # H = 0: a linear program
        return
    flat[:: n + 1] += shift
    _, info = dpotrf(K.T, lower=False, clean=False, overwrite_a=True)
    if info > 0:
        low = float(np.linalg.eigvalsh(H.toarray() if sp.issparse(H) else H)[0])
        raise ProblemError(f"H must be positive semi-definite (a convex QP), but its smallest "
                           f"eigenvalue is {low:.3g} (tolerance {-shift:.3g})")


class QP:
    """A convex quadratic program with two-sided linear constraints.

    Parameters
    ----------
    H : (n, n) array_like or sparse matrix
        Symmetric positive semi-definite cost matrix (checked for ``n <=``
        :data:`PSD_CHECK_MAX_N`: ``H + PSD_RTOL ||H||_F I`` must have a Cholesky factor).
    g : (n,) array_like
        Linear cost vector.
    A : (m, n) array_like or sparse matrix, optional
        Constraint matrix; ``None`` means no constraint rows (m = 0).
    lb, ub : (m,) array_like, optional
        Row bounds; ``-inf`` / ``+inf`` mark a one-sided or free row. Default: free.
    offset : float, optional
        Constant added to the objective (keyword only). The MPC builder puts the
        part of the seed's cost J that does not depend on the decision here, so
        that ``cost(x)`` equals J and relative cost gaps are meaningful.
    stages : (nx, nu), optional
        The stage structure of an optimal-control QP (keyword only; :attr:`stages`): ``nx``
        the ``N + 1`` state counts and ``nu`` the ``N`` input counts of the stages, non-negative
        integers summing to ``n``. Default None: a plain QP.

    Raises
    ------
    ProblemError
        On a wrong shape, entries that are not real numbers (complex, strings, a ragged
        array), a non-finite entry, an asymmetric or indefinite ``H``, ``lb > ub``, a
        row that can never hold (``lb = ub = +inf`` or ``-inf``), or ``stages`` that are not
        two sequences of non-negative integers of lengths ``N + 1`` and ``N`` summing to ``n``.
        The message names the array, the expected and the found shape.

    Notes
    -----
    The arrays are stored as given (dense stays dense, sparse becomes CSC) and
    must not be modified afterwards; backends never modify them either.
    """

    __slots__ = ("A", "H", "__dict__", "g", "lb", "m", "n", "offset", "stages", "ub")

    #: The stage structure of an optimal-control QP, or None (a plain QP).
    #:
    #: ``(nx, nu)``: the variables are ordered ``[x_0, u_0, x_1, u_1, ..., x_N]`` with
    #: ``nx[k]`` states (``N + 1`` entries) and ``nu[k]`` inputs (``N`` entries) per stage, and
    #: every row is either one of stage ``k``'s ``nx[k+1]`` dynamics rows
    #: ``A_k x_k + B_k u_k - x_{k+1}`` (in stage order) or touches one variable (a bound). Given
    #: by the MPC's sparse formulation (:mod:`mpcbench.control.mpc.sparse`) for
    #: structure-exploiting backends, which check the rows themselves; every other backend
    #: ignores it.
    stages: tuple[tuple[int, ...], tuple[int, ...]] | None

    def __init__(self, H, g, A=None, lb=None, ub=None, *, offset: float = 0.0,
                 stages=None):
        g_arr = _real("g", g)
        n = g_arr.reshape(-1).shape[0] if g_arr.ndim <= 2 else -1
        if g_arr.ndim > 2 or (g_arr.ndim == 2 and 1 not in g_arr.shape):
            raise ProblemError(f"g must be a vector of shape (n,), got {g_arr.shape}")
        self.n = n
        self.H = _as_matrix("H", H, (n, n))
        self.g = _as_vector("g", g_arr, n, allow_inf=False)
        if A is None:
            if lb is not None or ub is not None:
                raise ProblemError("lb/ub given without A: bounds need constraint rows A of shape "
                                   "(m, n)")
            A = np.zeros((0, n))
        elif not sp.issparse(A):
            A = _real("A", A)
        self.m = int(A.shape[0]) if A.ndim >= 1 else 0
        self.A = _as_matrix("A", A, (self.m, n))
        self.lb = _as_vector("lb", -np.inf * np.ones(self.m) if lb is None else lb, self.m,
                             allow_inf=True)
        self.ub = _as_vector("ub", np.inf * np.ones(self.m) if ub is None else ub, self.m,
                             allow_inf=True)
        bad = np.flatnonzero(self.lb > self.ub)
        if bad.size:
            i = int(bad[0])
            raise ProblemError(f"lb must be <= ub, but lb[{i}] = {self.lb[i]:g} > ub[{i}] = "
                               f"{self.ub[i]:g}")
        if self.m and (self.lb.max() == math.inf or self.ub.min() == -math.inf):
            self._never_holds()
        self._check_symmetric()
        _check_convex(self.H, n)
        if isinstance(offset, (str, bytes, complex, np.complexfloating)):
            raise ProblemError(f"offset must be a real number, got {offset!r}")
        self.offset = float(offset)
        if not np.isfinite(self.offset):
            raise ProblemError(f"offset must be finite, got {offset!r}")
        self.stages = _check_stages(stages, n)

    @classmethod
    def trusted(cls, H, g, A, lb, ub, offset: float = 0.0, stages=None, **views) -> QP:
        """A QP from arrays a builder made valid by construction, without any check: exactly
        the attributes :meth:`__init__` sets (``tests/test_mpc.py`` holds both paths to the
        same attributes), and ``views``, values of the cached views (``is_sparse``,
        ``H_csc``, ``structure_key``, ...) the builder already knows. The MPC builders' path for
        every QP of a run after the first, which they validate."""
        qp = cls.__new__(cls)
        qp.n = g.shape[0]
        qp.H = H
        qp.g = g
        qp.m = A.shape[0]
        qp.A = A
        qp.lb = lb
        qp.ub = ub
        qp.offset = offset
        qp.stages = stages
        if views:
            qp.__dict__.update(views)
        return qp

    def _never_holds(self) -> None:
        for name, v, inf in (("lb", self.lb, math.inf), ("ub", self.ub, -math.inf)):
            bad = np.flatnonzero(v == inf)
            if bad.size:
                i = int(bad[0])
                raise ProblemError(f"{name}[{i}] = {inf:+g}: row {i} can never hold (lb = ub = "
                                   f"{inf:+g}); a free row has lb = -inf and ub = +inf")

    def _check_symmetric(self) -> None:
        H = self.H
        if sp.issparse(H):
            asym = abs(H - H.T).max() if H.nnz else 0.0
            scale = abs(H).max() if H.nnz else 0.0
        else:
            asym = float(np.max(np.abs(H - H.T))) if H.size else 0.0
            scale = float(np.max(np.abs(H))) if H.size else 0.0
        if asym > _SYM_RTOL * max(scale, 1.0):
            raise ProblemError(f"H must be symmetric, max |H - H'| = {asym:.3g}")

    # ------------------------------------------------------------------ views
    @cached_property
    def is_sparse(self) -> bool:
        """Whether ``H`` or ``A`` is stored sparse (cached: backends ask on every call)."""
        return sp.issparse(self.H) or sp.issparse(self.A)

    @cached_property
    def H_dense(self) -> np.ndarray:
        """``H`` as a dense array (cached)."""
        return self.H.toarray() if sp.issparse(self.H) else self.H

    @cached_property
    def A_dense(self) -> np.ndarray:
        """``A`` as a dense array (cached)."""
        return self.A.toarray() if sp.issparse(self.A) else self.A

    @cached_property
    def H_csc(self) -> sp.csc_matrix:
        """``H`` as a CSC matrix (cached)."""
        return self.H if sp.issparse(self.H) else sp.csc_matrix(self.H)

    @cached_property
    def H_upper_csc(self) -> sp.csc_matrix:
        """The upper triangle of ``H`` as a CSC matrix (OSQP's convention, cached)."""
        return sp.triu(self.H_csc, format="csc")

    @cached_property
    def A_csc(self) -> sp.csc_matrix:
        """``A`` as a CSC matrix (cached)."""
        return self.A if sp.issparse(self.A) else sp.csc_matrix(self.A)

    @cached_property
    def structure_key(self) -> tuple:
        """A key equal for QPs that share dimensions and sparsity pattern.

        Stateful backends set up once and call their native update while the
        key stays the same; dense QPs of equal shape share a key.
        """
        if not self.is_sparse:
            return ("dense", self.n, self.m)
        Hu, A = self.H_upper_csc, self.A_csc
        return ("csc", self.n, self.m, Hu.indptr.tobytes(), Hu.indices.tobytes(),
                A.indptr.tobytes(), A.indices.tobytes())

    # ---------------------------------------------------------------- scoring
    def cost(self, x) -> float:
        """Objective ``1/2 x' H x + g' x + offset`` at ``x`` (NaN if ``x`` is not finite)."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (self.n,) or not np.all(np.isfinite(x)):
            return float("nan")
        return float(0.5 * x @ (self.H @ x) + self.g @ x) + self.offset

    def violation(self, x) -> float:
        """Largest constraint violation ``max(lb - A x, A x - ub, 0)`` (inf if ``x`` is not
        finite)."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (self.n,) or not np.all(np.isfinite(x)):
            return float("inf")
        if self.m == 0:
            return 0.0
        Ax = self.A @ x
        return float(max(0.0, np.max(self.lb - Ax), np.max(Ax - self.ub)))

    def unconstrained_minimiser(self) -> np.ndarray:
        """``-H^{-1} g`` (requires ``H`` positive definite)."""
        return -np.linalg.solve(self.H_dense, self.g)

    def __repr__(self) -> str:
        kind = "sparse" if self.is_sparse else "dense"
        return f"QP(n={self.n}, m={self.m}, {kind})"
