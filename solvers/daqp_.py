"""Backend for `DAQP <https://github.com/darnstrom/daqp>`__ (native ``daqp.Model`` workspace).

DAQP is a dual active-set method for strictly convex dense QPs
``min 1/2 x'Hx + f'x`` s.t. ``blower <= A x <= bupper``: mpcbench's form, with
equality rows flagged by ``sense = 5``. It assumes ``H`` positive definite
(it factorises ``H = R'R`` and solves the dual least-distance problem) and
works on dense matrices, so sparse QPs are densified. It is exact up to its
primal tolerance and very fast on small problems such as MPC's.

**State and warm start.** A persistent ``daqp.Model`` workspace is set up on the
first call; while :attr:`QP.structure_key` and the equality rows stay the same,
later calls use ``Model.update(...)`` (``H``/``A`` only when they are other objects
than last time, which skips the Cholesky factorisation) and DAQP starts from the
previous active set. With ``solve(qp, warm_start=x)`` the initial active set is
the rows nearly active at ``x`` instead (``primal_start=x`` at setup, the same
set as ``sense`` flags on an update). If a warm-started solve fails (e.g. an
overdetermined initial set), it is repeated cold.

**The call.** Bounds go to DAQP as they are: it reads an infinite side itself, with the same
bits as a side clipped to its 1e30 (``tests/test_wrapper.py``). On the MPC step's path (no warm
start, same structure and ``A``) the backend adds to the library's ``update`` and ``solve`` only
its identity checks, three clock reads and the packing of the answer, about 1 us; the warm
start's working set comes from the flags the workspace was set up with (equality rows), not
recomputed from the bounds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from mpcbench.backends.accuracy import field_tolerance
from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges

_clock = time.perf_counter


@dataclass(frozen=True)
class DAQPOptions:
    """DAQP settings."""

    primal_tol: float = 1e-9
    """Tolerance on constraint violation (DAQP's default is 1e-6)."""
    dual_tol: float = 1e-12
    """Tolerance on negative multipliers."""
    iter_limit: int = 10_000
    """Active-set iteration budget."""
    time_limit: float = 0.0
    """Seconds per solve; 0 means none."""

    def __post_init__(self) -> None:
        check_ranges(self,
                     positive=("primal_tol", "dual_tol"),
                     non_negative=("time_limit",),
                     at_least_one=("iter_limit",))


class DAQPBackend(Backend):
    name = "daqp"
    kind = Kind.EXACT_QP
    warm_starts = True
    requires = ("daqp",)
    distribution = "daqp"
    extra = None
    Options = DAQPOptions

    _EXIT: ClassVar[dict[int, tuple[str, Status]]] = {
        1: ("optimal", Status.OPTIMAL), 2: ("soft optimal", Status.OPTIMAL),
        -1: ("infeasible", Status.INFEASIBLE), -2: ("cycling", Status.ERROR),
        -3: ("unbounded", Status.INFEASIBLE), -4: ("iteration limit", Status.ITERATION_LIMIT),
        -5: ("nonconvex", Status.ERROR), -6: ("overdetermined initial active set", Status.ERROR),
        -7: ("time limit", Status.TIME_LIMIT)}
    # exit flag -> (raw status string, Status, has a solution), built once
    _EXITS: ClassVar[dict[int, tuple[str, Status, bool]]] = {
        f: (f"{r} ({f})", st, st.has_solution) for f, (r, st) in _EXIT.items()}

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        """qpbenchmark's mapping: primal and dual tolerances at the profile's."""
        eps = field_tolerance(profile)
        if eps is None:
            return super().accuracy_options(profile)
        return {"primal_tol": eps, "dual_tol": eps}

    @classmethod
    def time_limit_options(cls, seconds: float) -> dict[str, Any]:
        return {"time_limit": float(seconds)}

    def __init__(self, **options) -> None:
        super().__init__(**options)
        o = self.options
        self._settings = {"primal_tol": o.primal_tol, "dual_tol": o.dual_tol,
                          "iter_limit": o.iter_limit, "time_limit": o.time_limit}
        self.reset()

    _eq_free = False
    _model: Any  # a daqp.Model, or None
    _sense0: Any  # the workspace's constraint flags (5 on equality rows, else 0), or None
    _free: Any  # rows that are not equality rows, or None when none is

    def reset(self) -> None:
        self._model = None
        self._key = self._eq = self._H = self._A = self._sense0 = self._free = None

    def _raw(self, flag, iterations, setup, solve, lam=None, x=None) -> RawSolution:
        raw, status, has_x = self._EXITS.get(flag) or (f"exit flag {flag}", Status.ERROR, False)
        return RawSolution(x if has_x else None, status, iterations, setup, solve, 0,
                           {"raw_status": raw}, lam if has_x else None)

    def _sense_at(self, x, A, lb, ub, tol=1e-7):
        """DAQP's constraint flags with the rows (nearly) active at ``x`` as working set: the
        workspace's flags (5 on equality rows, else 0) with 1 on the free rows within
        ``tol (1 + |a'x|)`` of their upper side, else 3 on those as near their lower side."""
        Ax = A @ x
        scale = np.abs(Ax)
        scale += 1.0
        scale *= tol  # tol (1 + |Ax|), not |b|: infinite bounds must never count as active
        d = Ax - ub
        at_ub = np.abs(d, out=d) <= scale
        d = np.subtract(Ax, lb, out=Ax)
        at_lb = np.abs(d, out=d) <= scale
        if self._free is not None:  # equality rows keep their flag
            at_ub &= self._free
            at_lb &= self._free
        sense = self._sense0.copy()
        sense[at_lb] = 3  # active at the lower bound
        sense[at_ub] = 1  # active (the upper side first, as one flag per row)
        return sense

    def _solve(self, qp, warm_start):
        t0 = _clock()
        model = self._model
        if warm_start is None and model is not None and qp.A is self._A and self._eq_free \
                and qp.structure_key == self._key:
            # The MPC step: same structure and constraint matrix, new H, g and bounds. The
            # workspace was set up without equality rows (every sense 0), so a row whose bounds
            # meet now is solved as a two-sided inequality with equal sides: still exact (DAQP
            # activates it at either side), only without the equality shortcut. The opposite
            # case, a row flagged equality whose bounds part, cannot reach this path. DAQP reads
            # infinite bounds itself (the same bits as bounds clipped to its 1e30).
            H = qp.H
            if H is self._H:
                flag = model.update(f=qp.g, bupper=qp.ub, blower=qp.lb)
            else:
                flag = model.update(H=H, f=qp.g, bupper=qp.ub, blower=qp.lb)
            if flag >= 0:
                self._H = H
                t1 = _clock()
                x, _, flag, info = model.solve()
                t2 = _clock()
                exit_ = self._EXITS.get(flag)
                if exit_ is not None and exit_[2]:  # _raw, inlined on the MPC step's path
                    return RawSolution(x, exit_[1], info["iterations"], t1 - t0, t2 - t1, 0,
                                       {"raw_status": exit_[0]}, info["lam"])
                return self._raw(flag, info["iterations"], t1 - t0, t2 - t1, info["lam"], x)
            self.reset()
            return self._raw(flag, 0, _clock() - t0, 0.0)
        lb, ub = qp.lb, qp.ub
        eq = (lb == ub).tobytes()
        key = qp.structure_key
        H, A = (qp.H, qp.A) if key[0] == "dense" else (qp.H_dense, qp.A_dense)
        if model is None or key != self._key or eq != self._eq:
            import daqp

            self.reset()
            model = daqp.Model()
            model.settings = self._settings
            sense0 = np.where(lb == ub, 5, 0).astype(np.intc)
            # the workspace keeps (and marks) the array it is given: a copy, the template intact
            flag, _ = model.setup(H, qp.g, A, ub, lb, sense0.copy(), primal_start=warm_start)
            if flag < 0:
                return self._raw(flag, 0, _clock() - t0, 0.0)
            has_eq = bool(sense0.any())
            self._model, self._key, self._eq, self._sense0 = model, key, eq, sense0
            self._free = (sense0 == 0) if has_eq else None
            self._eq_free = key[0] == "dense" and qp.m > 0 and not has_eq
        else:
            if warm_start is None and qp.H is self._H and qp.A is self._A and qp.m:
                flag = model.update(f=qp.g, bupper=ub, blower=lb)  # the MPC case
            else:
                kw = {"bupper": ub, "blower": lb} if qp.m else {}
                if warm_start is not None and qp.m:
                    kw["sense"] = self._sense_at(warm_start, A, lb, ub)
                if qp.H is not self._H:
                    kw["H"] = H
                if qp.A is not self._A:
                    kw["A"] = A
                flag = model.update(f=qp.g, **kw)
            if flag < 0:
                self.reset()
                return self._raw(flag, 0, _clock() - t0, 0.0)
        self._H, self._A = qp.H, qp.A
        t1 = _clock()
        x, _, flag, info = model.solve()
        t2 = _clock()
        result = self._raw(flag, info["iterations"], t1 - t0, t2 - t1, info["lam"], x)
        if warm_start is not None and result.status in (Status.ERROR, Status.ITERATION_LIMIT):
            self.reset()  # a poor initial active set must not cost the answer: retry cold
            retry = self._solve(qp, None)
            retry.setup_time += t1 - t0
            retry.solve_time += t2 - t1
            retry.extras["warm_start_failed"] = result.extras["raw_status"]
            return retry
        return result
