"""Primal-only scoring of a returned point against an exact reference solution.

Metaheuristics return no duals, so they are judged by what a controller feels:

``cost_gap``
    ``(J(x) - J(x*)) / max(|J(x*)|, tiny)`` with ``J = qp.cost``, which includes
    ``qp.offset``. For MPC QPs built by mpcbench ``J`` is the seed's cost, a sum of
    squares, so ``J >= 0`` and the gap is the relative excess cost. A point that
    violates constraints can have a *negative* gap: read it together with
    ``violation``.
``hold_gap``
    ``(J(x) - J(x*)) / max(J(0) - J(x*), tiny * max(1, |J(x*)|))``: the cost gap on the scale of
    what optimising buys over the point ``x = 0``, which in the MPC's increment form holds the
    previous command (the ``hold`` backend). 0 is optimal, 1 no better than holding, above 1
    worse. Unlike ``cost_gap`` it does not blow up on steps whose optimal cost is tiny (steady
    tracking, where ``J(x*)`` is near 0 and any excess is a huge multiple of it); on a step where
    holding is optimal to within the floor, any excess shows as a large number.
``violation``
    ``qp.violation(x)``: the largest violation of ``lb <= A x <= ub`` (in row units).
``first_move_error``
    ``||x[:n_first] - x*[:n_first]||_inf``: the error of the part of the solution
    that is applied to the plant (the first control increment, ``n_first`` = number
    of inputs).

A missing or non-finite ``x`` scores ``inf`` on all three.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpcbench.core.qp import QP

__all__ = ["TINY", "Score", "score"]

#: floor of the denominator of the relative cost gap
TINY = 1e-12


@dataclass(frozen=True)
class Score:
    """Primal scores of a point ``x`` against the reference ``x*`` (see the module doc)."""

    cost: float
    """``J(x)`` (``qp.cost``, offset included)."""
    cost_ref: float
    """``J(x*)``."""
    cost_gap: float
    """``(J(x) - J(x*)) / max(|J(x*)|, tiny)``."""
    hold_gap: float
    """``(J(x) - J(x*)) / max(J(0) - J(x*), tiny * max(1, |J(x*)|))``."""
    violation: float
    """``qp.violation(x)``."""
    first_move_error: float
    """``max_i |x_i - x*_i|`` over the first ``n_first`` entries."""


def score(qp: QP, x, x_star, n_first: int, *, tiny: float = TINY) -> Score:
    """Score ``x`` on ``qp`` against the reference solution ``x_star``.

    Parameters
    ----------
    qp : QP
        The problem both points refer to.
    x : (n,) array_like or None
        The point to score.
    x_star : (n,) array_like
        An exact (high-accuracy) solution of ``qp``.
    n_first : int
        Length of the first move (number of inputs), ``0 <= n_first <= n``.
    tiny : float, optional
        Floor of ``|J(x*)|`` in the denominator of the gap.

    Returns
    -------
    Score
    """
    if not 0 <= n_first <= qp.n:
        raise ValueError(f"n_first must be in [0, {qp.n}], got {n_first}")
    x_star = np.asarray(x_star, dtype=np.float64).reshape(-1)
    j_star = qp.cost(x_star)
    if x is None:
        return Score(float("nan"), j_star, float("inf"), float("inf"), float("inf"),
                     float("inf"))
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if x.shape != (qp.n,) or not np.all(np.isfinite(x)):
        return Score(float("nan"), j_star, float("inf"), float("inf"), float("inf"),
                     float("inf"))
    j = qp.cost(x)
    gap = (j - j_star) / max(abs(j_star), tiny)
    hold = (j - j_star) / max(qp.offset - j_star, tiny * max(1.0, abs(j_star)))  # J(0) = offset
    fme = float(np.max(np.abs(x[:n_first] - x_star[:n_first]))) if n_first > 0 else 0.0
    return Score(j, j_star, float(gap), float(hold), qp.violation(x), fme)
