"""``hold``: keep the previous command, the floor every optimiser must beat.

In the MPC's increment form (``x = Delta U``, the seed's QP) the point ``x = 0`` applies no
increment: the previous command is held. This backend returns that point on every call,
without looking at the objective. It is what a controller gets from an optimiser that does
no work, so a metaheuristic whose cost gap is not well below ``hold``'s has bought nothing
with its evaluations. ``x = 0`` is feasible for the cascade's QPs (the previous command
satisfies the same input bounds), so the cascade applies it like any other answer.

It is a policy, not a search: where the QP is posed to the backends in other coordinates
(``mpcbench.core.transform``: shifted or rotated), the cascade and ``mpcbench bench meta``
give ``hold`` the QP as posed, so that it still holds the previous command (a search method
gets the transformed QP, whose ``x = 0`` is another point).

Status: ``ITERATION_LIMIT`` with 0 iterations and 0 evaluations (a usable point, no
optimality claimed).
"""

from __future__ import annotations

import time

import numpy as np

from mpcbench.backends.base import Backend, Kind, RawSolution, Status

__all__ = ["HoldBackend"]


class HoldBackend(Backend):
    """``x = 0``: the previous command held (see the module doc)."""

    name = "hold"
    kind = Kind.BASELINE

    def _solve(self, qp, warm_start):
        t0 = time.perf_counter()
        x = np.zeros(qp.n)
        return RawSolution(x, Status.ITERATION_LIMIT, iterations=0,
                           solve_time=time.perf_counter() - t0)
