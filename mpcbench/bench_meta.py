"""Benchmark of the metaheuristic backends on MPC QPs, side by side in one run.

:func:`bench_metaheuristics` solves a list of QPs with each backend and reports time per
solve and solution quality against an exact reference; :func:`synthetic_mpc_qps` makes
MPC-like QPs of the seed's size (30 variables, 60 rows) until recorded ones are used.
Times are ``SolveResult.wall_time`` (the whole ``solve`` call, wrapper included), after
one warm-up call per backend (numba compilation or cache load, imports) that is not
counted. Ratios between backends measured in the same run are what carries over between
machines.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from .backend import Backend
from .errors import MpcbenchError
from .qp import QP
from .registry import get_solver
from .scoring import score

__all__ = ["bench_metaheuristics", "synthetic_mpc_qps", "reference_solutions"]

DEFAULT_NAMES = ("ssa", "ga", "pso", "mealpy:originalssa", "mealpy:originalpso", "mealpy:basega")


# ----------------------------------------------------------------------------- problems
def synthetic_mpc_qps(n_qps: int = 30, seed: int = 0, *, n_inputs: int = 6, n_moves: int = 5,
                      n_predict: int = 10, ts: float = 0.05, far_fraction: float = 0.5) -> list[QP]:
    """MPC-like QPs in the increment form of the seed (``x = Delta U``).

    Each QP is one MPC step of a random stable, integrator-like system
    ``e(k+1) = A e(k) + B u(k)`` with ``A = I + ts S`` (``S`` small random, spectral
    radius of ``A`` scaled to <= 1), ``B = ts (I + 0.1 N)``, the input
    ``u(k) = u_prev + sum_{j <= min(k, n_moves-1)} Delta u_j`` held after the control
    horizon, and the seed's cost
    ``J = sum_{k=1..n_predict} ||e(k)||_Q^2 + sum_j ||Delta u_j||_R^2`` with random
    ``Q = diag(U[1, 10])`` and ``R = r I``, ``r`` log-uniform in [0.01, 1]. Then
    ``H = 2 (Theta' Qbar Theta + Rbar)``, ``g = 2 Theta' Qbar f`` and ``offset = f' Qbar f``
    (``f`` the free response), so ``qp.cost(x) = J >= 0``.

    Rows (``m = 2 n_moves n_inputs``): first the cumulative sums
    ``kron(tril(ones), I) Delta U`` bounded to ``[-u_max - u_prev, u_max - u_prev]``
    (input bounds), then the identity bounded to ``[-du_max, du_max]`` (increment
    bounds); ``u_max ~ U[2, 6]``, ``du_max ~ U[0.3, 1]``, ``u_prev ~ U(-u_max/2, u_max/2)``.
    A fraction ``far_fraction`` of the QPs start far from the origin (``|e| ~ 2..5``,
    so input and increment bounds are active and the optimum is far from 0), the
    others near it (``|e| ~ 0.05..0.3``).
    """
    rng = np.random.default_rng(seed)
    nu, nc, npred = n_inputs, n_moves, n_predict
    n = nu * nc
    cum = np.kron(np.tril(np.ones((nc, nc))), np.eye(nu))
    A_rows = np.vstack([cum, np.eye(n)])
    qps = []
    for k in range(n_qps):
        S = 0.3 * rng.normal(size=(nu, nu))
        A = np.eye(nu) + ts * S
        rho = max(abs(np.linalg.eigvals(A)))
        if rho > 1.0:
            A = A / rho
        B = ts * (np.eye(nu) + 0.1 * rng.normal(size=(nu, nu)))
        far = k < round(far_fraction * n_qps)
        e0 = rng.uniform(2.0, 5.0, nu) if far else rng.uniform(0.05, 0.3, nu)
        e0 *= rng.choice([-1.0, 1.0], nu)
        u_max = rng.uniform(2.0, 6.0)
        du_max = rng.uniform(0.3, 1.0)
        u_prev = rng.uniform(-0.5 * u_max, 0.5 * u_max, nu)
        q = rng.uniform(1.0, 10.0, nu)
        r = 10.0 ** rng.uniform(-2.0, 0.0)
        # free response f (Delta U = 0) and the response Theta to each increment
        f = np.empty((npred, nu))
        theta = np.zeros((npred, nu, n))
        e = e0.copy()
        resp = np.zeros((nu, n))           # d e(k) / d Delta U
        for i in range(npred):
            e = A @ e + B @ u_prev
            du_sel = np.zeros((nu, n))     # d u(i) / d Delta U
            for j in range(min(i, nc - 1) + 1):
                du_sel[:, j * nu:(j + 1) * nu] = np.eye(nu)
            resp = A @ resp + B @ du_sel
            f[i] = e
            theta[i] = resp
        Th = theta.reshape(npred * nu, n)
        fv = f.reshape(-1)
        Qbar = np.tile(q, npred)
        H = 2.0 * (Th.T @ (Qbar[:, None] * Th) + r * np.eye(n))
        H = 0.5 * (H + H.T)
        g = 2.0 * Th.T @ (Qbar * fv)
        offset = float(fv @ (Qbar * fv))
        lb = np.r_[np.tile(-u_max - u_prev, nc), -du_max * np.ones(n)]
        ub = np.r_[np.tile(u_max - u_prev, nc), du_max * np.ones(n)]
        qps.append(QP(H, g, A_rows, lb, ub, offset=offset))
    return qps


# ----------------------------------------------------------------------------- reference
def _qpsolvers_reference(qp: QP) -> np.ndarray:
    import qpsolvers

    A, lb, ub = qp.A_dense, qp.lb, qp.ub
    up, lo = np.isfinite(ub), np.isfinite(lb)
    G = np.vstack([A[up], -A[lo]])
    h = np.r_[ub[up], -lb[lo]]
    for solver in ("daqp", "quadprog", "clarabel"):
        if solver in qpsolvers.available_solvers:
            x = qpsolvers.solve_qp(qp.H_dense, qp.g, G if G.size else None, h if h.size else None,
                                   solver=solver)
            if x is not None:
                return np.asarray(x, dtype=np.float64)
    raise RuntimeError("no exact QP solver available for the reference (install daqp or clarabel)")


def reference_solutions(qps: Sequence[QP], reference: str | Backend | None = None) -> tuple[list[np.ndarray], str]:
    """Exact solutions of ``qps`` and the name of the solver used.

    ``reference`` is a backend name or instance; ``None`` tries mpcbench's ``daqp``, then
    ``clarabel``, then qpsolvers directly (daqp, quadprog, clarabel).
    """
    candidates: list[Any] = [reference] if reference is not None else ["daqp", "clarabel"]
    for cand in candidates:
        try:
            solver = get_solver(cand) if isinstance(cand, str) else cand
        except MpcbenchError:  # not registered or not installed: try the next one
            continue
        xs = []
        for qp in qps:
            res = solver.solve(qp)
            if not res.ok or res.status.value != "optimal":
                break
            xs.append(res.x)
        else:
            return xs, getattr(solver, "name", str(cand))
        if reference is not None:
            raise RuntimeError(f"reference solver {cand!r} failed on a QP: {res.status.value} {res.extras}")
    return [_qpsolvers_reference(qp) for qp in qps], "qpsolvers"


# ----------------------------------------------------------------------------- benchmark
def bench_metaheuristics(qps: Sequence[QP], names: Sequence[str] = DEFAULT_NAMES, population: int = 20,
                         iterations: int = 50, seed: int = 0, reference: str | Backend | None = None, *,
                         n_first: int = 6, max_qps: Mapping[str, int] | None = None,
                         options: Mapping[str, Mapping[str, Any]] | None = None) -> pd.DataFrame:
    """Solve every QP with each backend and summarise time and quality per backend.

    Parameters
    ----------
    qps : list of QP
        The problems (e.g. a recorded MPC sequence, or :func:`synthetic_mpc_qps`).
    names : sequence of str
        Backend names; each gets ``seed``, ``population`` and ``iterations``.
    population, iterations, seed : int
        The common budget and seed.
    reference : str or Backend, optional
        Exact solver for ``x*`` (default: see :func:`reference_solutions`).
    n_first : int, optional
        Length of the first move for ``first_move_error`` (the number of inputs).
    max_qps : mapping, optional
        Per backend, solve only the first ``k`` QPs (for slow ones such as mealpy's).
    options : mapping, optional
        Extra options per backend name.

    Returns
    -------
    pandas.DataFrame
        One row per backend (index ``backend``): ``n_qps``, ``median_ms``, ``p95_ms``
        (wall time per solve), ``time_vs_ssa`` (median time over ssa's median time on the
        same QPs, when ssa is among ``names``), ``median_gap``, ``mean_gap``, ``max_gap``
        (relative cost gap to the reference, :func:`mpcbench.scoring.score`),
        ``max_violation``, ``median_first_move_err``, ``evaluations`` (median per solve),
        and ``reference`` (the exact solver used).
    """
    qps = list(qps)
    if not qps:
        raise ValueError("bench_metaheuristics needs at least one QP")
    x_stars, ref_name = reference_solutions(qps, reference)
    max_qps = dict(max_qps or {})
    options = dict(options or {})
    times: dict[str, np.ndarray] = {}
    rows = []
    for name in names:
        backend = get_solver(name, seed=seed, population=population, iterations=iterations,
                             **dict(options.get(name, {})))
        k = min(len(qps), max_qps.get(name, len(qps)))
        backend.solve(qps[0])  # warm-up: compilation / cache load, imports
        backend.reset()
        wall, gaps, viols, fmes, evals = [], [], [], [], []
        for qp, x_star in zip(qps[:k], x_stars[:k]):
            res = backend.solve(qp)
            s = score(qp, res.x, x_star, n_first)
            wall.append(res.wall_time)
            gaps.append(s.cost_gap)
            viols.append(s.violation)
            fmes.append(s.first_move_error)
            evals.append(res.evaluations)
        times[name] = np.asarray(wall)
        rows.append({"backend": name, "n_qps": k,
                     "median_ms": 1e3 * float(np.median(wall)), "p95_ms": 1e3 * float(np.percentile(wall, 95)),
                     "median_gap": float(np.median(gaps)), "mean_gap": float(np.mean(gaps)),
                     "max_gap": float(np.max(gaps)), "max_violation": float(np.max(viols)),
                     "median_first_move_err": float(np.median(fmes)),
                     "evaluations": int(np.median(evals)), "reference": ref_name})
    df = pd.DataFrame(rows).set_index("backend")
    if "ssa" in times:
        ssa = times["ssa"]
        df.insert(3, "time_vs_ssa", [float(np.median(times[nm]) / np.median(ssa[:len(times[nm])]))
                                     for nm in df.index])
    return df
