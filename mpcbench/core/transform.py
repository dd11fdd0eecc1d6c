"""The same QP in other coordinates: the invariance sets a ranking of optimisers must survive.

A change of the decision variable ``x = M y + d`` (``M`` invertible) turns a QP into another
QP with the same optimal cost and, mapped back, the same optimum::

    H_y = M' H M,   g_y = M' (H d + g),   offset_y = 1/2 d' H d + g' d + offset,
    A_y = A M,      lb_y = lb - A d,      ub_y = ub - A d,

so that ``qp_y.cost(y) == qp.cost(M y + d)`` and ``qp_y.violation(y) == qp.violation(M y + d)``
for every ``y`` (up to rounding). An exact solver is indifferent to it; a search method that
favours some region of its search space (SSA's producer rule contracts towards ``y = 0``,
seed-notes item 8) is not. Two sets are built from a QP, seeded:

``"shifted"``
    ``y = x + c``: every variable shifted by ``c_j = scale * w_j * s_j``, ``s_j = +/-1`` at
    random and ``w_j`` the half-width of the variable's box (its single-nonzero rows; 1 where
    the box is unbounded). Bounds stay bounds, so box-clipping methods see the same box,
    moved. The optimum moves from ``x*`` to ``x* + c``: in the MPC's increment form, where
    ``x*`` is near 0 in steady tracking, to about ``scale`` half-widths from the origin.
``"rotated"``
    ``y = R (x + c)`` with ``R`` a random orthogonal matrix (Haar, ``scipy.stats.ortho_group``)
    and the same ``c``: also the bound rows become general rows (dense), which a
    metaheuristic handles by its penalty instead of clipping: a harder test, reported apart.

``"as-posed"`` is the identity. The origin of the new coordinates is ``x = -c`` in both
transformed sets. :class:`Coordinates` holds one transform (``M``, ``d``) and maps QPs,
points and warm starts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpcbench.core.conversions import BoundRows
from mpcbench.core.qp import QP
from mpcbench.errors import ParameterError

__all__ = ["COORDINATES", "Coordinates", "variable_box"]

#: the coordinate systems a QP can be posed in
COORDINATES = ("as-posed", "shifted", "rotated")


def variable_box(qp: QP) -> tuple[np.ndarray, np.ndarray]:
    """Per-variable bounds ``(lo, hi)`` implied by the rows with a single nonzero entry."""
    return BoundRows(qp.A_dense).bounds(qp.lb, qp.ub, qp.n)  # from dense: stored zeros dropped


@dataclass(frozen=True)
class Coordinates:
    """``x = M y + d``: the coordinates ``y`` a QP is posed in (see the module doc)."""

    kind: str
    """One of :data:`COORDINATES`."""
    M: np.ndarray | None
    """``(n, n)`` orthogonal, or None for the identity."""
    d: np.ndarray
    """``(n,)``."""

    @classmethod
    def make(cls, kind: str, qp: QP, *, seed: int = 0, scale: float = 0.5) -> Coordinates:
        """The ``kind`` coordinates for QPs shaped and bounded like ``qp``, from ``seed``."""
        if kind not in COORDINATES:
            raise ParameterError(f"coordinates must be one of {', '.join(COORDINATES)}, got "
                                 f"{kind!r}")
        if not (np.isfinite(scale) and scale >= 0):
            raise ParameterError(f"coordinate shift scale must be finite and >= 0, got {scale}")
        n = qp.n
        if kind == "as-posed":
            return cls(kind, None, np.zeros(n))
        rng = np.random.default_rng(seed)
        lo, hi = variable_box(qp)
        half = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (hi - lo), 1.0)
        c = scale * half * rng.choice([-1.0, 1.0], n)
        if kind == "shifted":
            return cls(kind, None, -c)
        from scipy.stats import ortho_group

        R = ortho_group.rvs(n, random_state=rng) if n > 1 else np.ones((1, 1))
        return cls(kind, np.ascontiguousarray(R.T), -c)   # x = R' y - c

    @property
    def identity(self) -> bool:
        return self.kind == "as-posed"

    def pose(self, qp: QP) -> QP:
        """``qp`` in the coordinates ``y`` (the same QP object for the identity)."""
        if self.identity:
            return qp
        d = self.d
        H, A = qp.H, qp.A
        Hd = H @ d
        offset = 0.5 * float(d @ Hd) + float(qp.g @ d) + qp.offset
        Ad = A @ d
        lb, ub = qp.lb - Ad, qp.ub - Ad
        if self.M is None:
            return QP(H, Hd + qp.g, A, lb, ub, offset=offset)
        M = self.M
        Hm = qp.H_dense
        Hy = M.T @ Hm @ M
        Hy = 0.5 * (Hy + Hy.T)
        return QP(Hy, M.T @ (Hd + qp.g), qp.A_dense @ M, lb, ub, offset=offset)

    def to_x(self, y: np.ndarray) -> np.ndarray:
        """A point of the posed QP in the original coordinates."""
        if self.identity:
            return y
        return (y if self.M is None else self.M @ y) + self.d

    def to_y(self, x: np.ndarray) -> np.ndarray:
        """A point (e.g. a warm start) of the original QP in the posed coordinates."""
        if self.identity:
            return x
        z = x - self.d
        return z if self.M is None else self.M.T @ z
