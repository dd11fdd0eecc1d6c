"""The same libraries called directly, for the overhead measurement of ``bench-qp``.

Each update-API class solves dense MPC QPs the way a user writing against the library would:
set up once, then update the values that change (H, g, bounds; A is one fixed
object in MPC) and solve, with the settings of the mpcbench backend it is
compared with. No scoring, no status mapping, no copies: the floor under
mpcbench's call. The library is imported once, at setup, as a user imports it once.
For DAQP there is also the plainest call of all, :class:`PlainDAQP`:
``daqp.solve(H, f, A, bupper, blower, sense)`` on every QP, no workspace kept.

:func:`measure_overhead` times mpcbench's call against these references on one QP
sequence, interleaved; its result is the wrapper cost ``bench-qp`` reports.
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.silence import silenced_stdout

__all__ = ["PlainDAQP", "certificate_cost", "make_plain", "make_raw", "measure_overhead"]


def _upper_pattern(n: int):
    """Row indices, column pointers and flat dense indices of a full upper-triangular CSC."""
    cols: list[int] = []
    rows: list[int] = []
    for j in range(n):
        rows.extend(range(j + 1))
        cols.extend([j] * (j + 1))
    r, c = np.array(rows), np.array(cols)
    indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
    return r, indptr, r * n + c


class _Raw:
    def __init__(self, options):
        self.o = options
        self.reset()

    def reset(self):
        self.s = None


class RawOSQP(_Raw):
    def solve(self, qp):
        if self.s is None:
            import osqp

            n = qp.n
            rows, indptr, self.flat = _upper_pattern(n)  # the MPC Hessian is dense
            P = sp.csc_matrix((np.take(qp.H, self.flat), rows, indptr), shape=(n, n))
            A = sp.csc_matrix(qp.A)  # its nonzeros; A is one fixed object in MPC
            o = self.o
            self.s = osqp.OSQP()
            self.s.setup(P, qp.g, A, qp.lb, qp.ub, eps_abs=o.eps_abs, eps_rel=o.eps_rel,
                         max_iter=o.max_iter, polishing=o.polishing, rho=o.rho,
                         adaptive_rho=o.adaptive_rho, verbose=False, warm_starting=True)
        else:
            self.s.update(q=qp.g, l=qp.lb, u=qp.ub, Px=np.take(qp.H, self.flat))
        # its C code prints a note on polishing whatever `verbose` says, as the backend
        if self.o.polishing:
            with silenced_stdout():
                return self.s.solve(raise_error=False).x
        return self.s.solve(raise_error=False).x


def _daqp_settings(o) -> dict:
    return {"primal_tol": o.primal_tol, "dual_tol": o.dual_tol, "iter_limit": o.iter_limit,
            "time_limit": o.time_limit}


class RawDAQP(_Raw):
    """``daqp.Model``: setup once, then ``update(H, f, bupper, blower)`` and ``solve()``.
    DAQP reads infinite bounds itself (the same bits as bounds clipped to its 1e30)."""

    def solve(self, qp):
        if self.s is None:
            import daqp

            self.s = daqp.Model()
            self.s.settings = _daqp_settings(self.o)
            self.s.setup(qp.H, qp.g, qp.A, qp.ub, qp.lb, np.zeros(qp.m, dtype=np.intc))
        else:
            self.s.update(H=qp.H, f=qp.g, bupper=qp.ub, blower=qp.lb)
        return self.s.solve()[0]


class PlainDAQP:
    """The plainest call: ``daqp.solve(H, f, A, bupper, blower, sense)`` on every QP, with the
    backend's settings as keywords and no workspace kept (a fresh setup, cold active set).
    ``sense`` is made once from the first QP's equality rows (an MPC keeps its row kinds);
    ``daqp.solve`` is looked up on the module at every call, as a user's code does."""

    def __init__(self, options):
        import daqp

        self.daqp = daqp
        self.settings = _daqp_settings(options)
        self.sense: np.ndarray | None = None

    def reset(self) -> None:
        """Nothing is kept between calls but ``sense``, made for the QP's rows."""

    def solve(self, qp):
        sense = self.sense
        if sense is None or sense.size != qp.m:
            sense = self.sense = np.where(qp.lb == qp.ub, 5, 0).astype(np.intc)
        return self.daqp.solve(qp.H, qp.g, qp.A, qp.ub, qp.lb, sense, **self.settings)[0]


class RawProxQP(_Raw):
    def solve(self, qp):
        if self.s is None:
            from proxsuite import proxqp

            self.warm = getattr(proxqp.InitialGuess, self.o.previous_result.upper())
            self.s = proxqp.dense.QP(qp.n, 0, qp.m)
            st, o = self.s.settings, self.o
            st.eps_abs, st.eps_rel, st.max_iter, st.verbose = \
                o.eps_abs, o.eps_rel, o.max_iter, False
            st.check_duality_gap = o.check_duality_gap
            st.eps_duality_gap_abs, st.eps_duality_gap_rel = \
                o.eps_duality_gap_abs, o.eps_duality_gap_rel
            self.s.init(qp.H, qp.g, None, None, qp.A, qp.lb, qp.ub)
            self.s.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        else:
            self.s.update(H=qp.H, g=qp.g, l=qp.lb, u=qp.ub)
            self.s.settings.initial_guess = self.warm
        self.s.solve()
        return self.s.results.x


class RawPIQP(_Raw):
    def solve(self, qp):
        if self.s is None:
            import piqp

            self.s = piqp.DenseSolver()
            st, o = self.s.settings, self.o
            st.eps_abs, st.eps_rel, st.max_iter, st.verbose = \
                o.eps_abs, o.eps_rel, o.max_iter, False
            self.s.setup(qp.H.T, qp.g, None, None, np.asfortranarray(qp.A), qp.lb, qp.ub)
        else:
            self.s.update(P=qp.H.T, c=qp.g, h_l=qp.lb, h_u=qp.ub)
        self.s.solve()
        return self.s.result.x


class RawClarabel(_Raw):
    def solve(self, qp):
        b = np.concatenate([qp.ub, -qp.lb])
        if self.s is None:
            import clarabel

            n = qp.n
            cols_u, rows_u = np.tril_indices(n)
            self.pflat = rows_u * n + cols_u
            P = sp.csc_matrix((np.take(qp.H, self.pflat), rows_u,
                               np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])), shape=(n, n))
            A = sp.csc_matrix(np.vstack([qp.A, -qp.A]))
            s, o = clarabel.DefaultSettings(), self.o
            s.tol_gap_abs, s.tol_gap_rel, s.tol_feas, s.max_iter = \
                o.tol_gap_abs, o.tol_gap_rel, o.tol_feas, o.max_iter
            s.equilibrate_enable, s.verbose, s.presolve_enable = o.equilibrate_enable, False, False
            s.input_sparse_dropzeros = False
            self.s = clarabel.DefaultSolver(P, qp.g, A, b, [clarabel.NonnegativeConeT(2 * qp.m)], s)
        else:
            self.s.update(P=np.take(qp.H, self.pflat), q=qp.g, b=b)
        return self.s.solve().x


_RAW = {"osqp": RawOSQP, "daqp": RawDAQP, "proxqp": RawProxQP, "piqp": RawPIQP,
        "clarabel": RawClarabel}


def make_raw(name: str, options):
    """A raw runner for backend ``name`` with the backend's ``options``, or None (no native
    counterpart).

    It solves one QP with the library called directly, mirroring the backend's own use of it
    (same settings, persistent objects and updates)."""
    cls = _RAW.get(name)
    return None if cls is None else cls(options)


_PLAIN = {"daqp": PlainDAQP}


def make_plain(name: str, options):
    """The plainest one-call runner for backend ``name`` (a fresh solve per QP, no workspace),
    or None where the library has none measured here."""
    cls = _PLAIN.get(name)
    return None if cls is None else cls(options)


def _median_us(times) -> float:
    return 1e6 * float(np.median(times))


def measure_overhead(name: str, backend, qps, *, repeats: int = 5, warmup: int = 20) -> dict | None:
    """The wrapper cost of mpcbench's call ``backend.solve(qp)`` (warm: the backend's own state,
    no warm-start point) against the raw update-API call and, where there is one, the plainest
    call, on the QP sequence ``qps``; None if ``name`` has no raw counterpart.

    Each call is timed alone with ``perf_counter``, from before the call to after it returns.
    The calls are interleaved QP by QP so that machine noise hits all alike, in an order that
    runs through every permutation from one QP to the next: whichever call comes first after
    another solver's workspace was touched pays for the cache misses (about 15 % for DAQP here),
    so a fixed order would bias the ratio. The sequence is solved ``repeats`` times (every
    runner reset before each pass, after ``warmup`` untimed QPs); per pass the median over the
    QPs is taken, and the row reports the median over the passes of each call's median, the
    wrapper cost as the difference of those medians (us) and as their ratio, and the worst pass.
    """
    refs = [(label, r) for label, r in (("update_api", make_raw(name, backend.options)),
                                        ("plain", make_plain(name, backend.options)))
            if r is not None]
    if not refs:
        return None
    runners = [backend, *(r for _, r in refs)]
    for r in runners:
        r.reset()
    for qp in qps[:warmup]:
        for r in runners:
            r.solve(qp)
    calls = [r.solve for r in runners]
    orders = list(itertools.permutations(range(len(calls))))
    medians = np.empty((repeats, len(calls)))
    for rep in range(repeats):
        for r in runners:
            r.reset()
        times: list[list[float]] = [[] for _ in calls]
        for k, qp in enumerate(qps):
            for i in orders[(k + rep) % len(orders)]:
                solve = calls[i]
                t0 = time.perf_counter()
                solve(qp)
                times[i].append(time.perf_counter() - t0)
        medians[rep] = [_median_us(t) for t in times]
    mid = np.median(medians, axis=0)
    row: dict = {"backend": name, "qps": len(qps), "repeats": repeats, "mpcbench_us": mid[0]}
    for j, (label, _) in enumerate(refs, start=1):
        excess = medians[:, 0] - medians[:, j]
        row |= {f"{label}_us": mid[j], f"wrapper_vs_{label}_us": mid[0] - mid[j],
                f"worst_pass_vs_{label}_us": float(excess.max()),
                f"ratio_vs_{label}": mid[0] / mid[j]}
    from mpcbench.bench.targets import verdict

    if name == "daqp":
        row["target"] = "wrapper <= 3 us"
        row["verdict"] = verdict(float(row["wrapper_vs_update_api_us"]), 3.0)
    else:
        row["target"] = "ratio <= 1.15"
        row["verdict"] = verdict(float(row["ratio_vs_update_api"]), 1.15)
    return row


def certificate_cost(seq, repeats: int = 5) -> dict | None:
    """The time of one certificate (:func:`mpcbench.core.certificate.certify`, the backend's
    multipliers) on the answers of the fastest exact backend, DAQP, to the sequence: medians over
    the QPs, median over ``repeats`` passes (None without DAQP)."""
    from mpcbench.backends.registry import available_solvers, get_solver
    from mpcbench.core.certificate import certify

    if "daqp" not in available_solvers():
        return None
    b = get_solver("daqp")
    answers = [(qp, r.x, r.y) for qp in seq.qps for r in (b.solve(qp),) if r.ok]
    for qp, x, y in answers[:20]:  # compiled kernels loaded, caches warm
        certify(qp, x, y)
    passes = []
    for _ in range(repeats):
        t = []
        for qp, x, y in answers:
            t0 = time.perf_counter()
            certify(qp, x, y)
            t.append(time.perf_counter() - t0)
        passes.append(float(np.median(t)))
    return {"backend": "certificate (daqp's answers)",
            "step_median_us": 1e6 * float(np.median(passes)),
            "step_p95_us": math.nan, "build_median_us": math.nan, "target": "<= 5"}
