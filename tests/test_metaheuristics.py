"""Tests of the metaheuristic backends and of their scoring: the contract tests run on every
metaheuristic in the registry (a plugin's included), the rest on the built-in ssa, ga and pso.

No wall-clock thresholds: speed is measured by :mod:`mpcbench.bench.meta`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from mpcbench import QP, Kind, OptionError, Status, get_solver
from mpcbench.backends.population import (
    DEFAULT_EVALUATIONS,
    PopulationBackend,
    PopulationOptions,
    penalised_fitness,
    prepare,
)
from mpcbench.backends.registry import available_solvers, solver_class
from mpcbench.bench.meta import bench_metaheuristics, reference_solutions
from mpcbench.core.problems import synthetic_mpc_qps
from mpcbench.core.scoring import Score, score
from mpcbench_solvers.ga import GABackend
from mpcbench_solvers.pso import PSOBackend
from mpcbench_solvers.ssa import SSABackend

OURS = ["ssa", "ga", "pso"]
#: every registered metaheuristic, plugins included: the contract tests run on each
METAHEURISTICS = [n for n in available_solvers() if solver_class(n).kind is Kind.METAHEURISTIC]
#: the large-budget convergence tests: every metaheuristic but mealpy's members, reference
#: implementations in Python whose cost per evaluation (about 0.1 ms, some 250 times ours)
#: would make them take minutes; mealpy is cross-checked in
#: test_mealpy_backends_run_on_a_small_problem and by ``mpcbench bench meta``
CONVERGENCE = [n for n in METAHEURISTICS if not n.startswith("mealpy:")]


def _population_based(name: str) -> None:
    """Skip a test of the PopulationBackend machinery (box, penalty, search radius) for a plugin
    metaheuristic built otherwise."""
    if not issubclass(solver_class(name), PopulationBackend):
        pytest.skip(f"{name} does not derive from PopulationBackend")


def shifted_qp(n: int, rng: np.random.Generator, spd: bool) -> QP:
    """min 1/2 (x - xc)' H (x - xc) on [-10, 10]^n with |xc_i| in [3, 5]: J* = 0, far from 0."""
    if spd:
        M = rng.normal(size=(n, n))
        H = M @ M.T / n + 0.5 * np.eye(n)
    else:
        H = np.eye(n)
    xc = rng.uniform(3.0, 5.0, n) * rng.choice([-1.0, 1.0], n)
    return QP(H, -H @ xc, np.eye(n), -10 * np.ones(n), 10 * np.ones(n), offset=0.5 * xc @ H @ xc)


@pytest.fixture(scope="module")
def mpc_problems():
    qps = synthetic_mpc_qps(6, seed=1)
    x_stars, _ = reference_solutions(qps)
    return qps, x_stars


# ----------------------------------------------------------------------------- convergence
@pytest.mark.parametrize("name", CONVERGENCE)
@pytest.mark.parametrize("spd", [False, True], ids=["identity", "random-spd"])
def test_converges_on_shifted_problems(name, spd):
    rng = np.random.default_rng(42)
    qps = [shifted_qp(10, rng, spd) for _ in range(3)]
    mean_cost = {}
    for iters in (5, 50, 400):
        costs = []
        for seed in (0, 1):
            backend = get_solver(name, seed=seed, iterations=iters)
            costs += [backend.solve(qp).cost for qp in qps]
        mean_cost[iters] = float(np.mean(costs))
    at_origin = float(np.mean([qp.cost(np.zeros(qp.n)) for qp in qps]))
    assert mean_cost[5] > mean_cost[50] > mean_cost[400], mean_cost
    # the optimum is far from the origin: the search must leave it (J(0) ~ 40-100, J* = 0)
    assert mean_cost[400] < 0.01 * at_origin, (mean_cost, at_origin)


@pytest.mark.parametrize("name", CONVERGENCE)
def test_mpc_cost_gap_shrinks_with_budget(name, mpc_problems):
    qps, x_stars = mpc_problems
    mean_gap = {}
    for iters in (5, 50, 400):
        gaps = []
        for seed in (0, 1):
            backend = get_solver(name, seed=seed, iterations=iters)
            for qp, xs in zip(qps, x_stars, strict=True):
                gaps.append(score(qp, backend.solve(qp).x, xs, 6).cost_gap)
        mean_gap[iters] = float(np.mean(gaps))
    assert mean_gap[5] > mean_gap[50] > mean_gap[400], mean_gap
    assert mean_gap[400] < 0.5 * mean_gap[5], mean_gap


def ssa_reference(qp: QP, lo, hi, n_pop, n_iter, n_prod, n_scout, st, rng):
    """A plain transcription of the SSA rules of solvers/ssa.py (Xue & Shen 2020), one sparrow
    at a time, drawing from ``rng`` in the documented order; for box-only QPs."""
    d = qp.n

    def f(x):
        return 0.5 * x @ qp.H @ x + qp.g @ x

    X = np.array([[lo[j] + (hi[j] - lo[j]) * rng.random() for j in range(d)] for _ in range(n_pop)])
    F = np.array([f(x) for x in X])
    for _ in range(n_iter):
        order = np.argsort(F, kind="mergesort")
        X, F = X[order], F[order]
        r2 = rng.random()
        for i in range(n_prod):                       # producers
            if r2 < st:
                alpha = 1.0 - rng.random()
                x = X[i] * np.exp(-(i + 1) / (alpha * n_iter))
            else:
                x = X[i] + rng.normal() * np.ones(d)
            x = np.clip(x, lo, hi)
            if f(x) < F[i]:
                X[i], F[i] = x, f(x)
        XP = X[np.argmin(F[:n_prod])].copy()
        Xw = X[np.argmax(F)].copy()
        new = []
        for i in range(n_prod, n_pop):                # scroungers
            rank = i + 1
            if rank > n_pop / 2:
                x = rng.normal() * np.exp((Xw - X[i]) / rank ** 2)
            else:
                A = np.array([1.0 if rng.random() < 0.5 else -1.0 for _ in range(d)])[None, :]
                A_plus = A.T @ np.linalg.inv(A @ A.T)
                x = XP + (np.abs(X[i] - XP)[None, :] @ A_plus @ np.ones((1, d)))[0]
            new.append((i, np.clip(x, lo, hi)))
        for i, x in new:
            if f(x) < F[i]:
                X[i], F[i] = x, f(x)
        b, w = np.argmin(F), np.argmax(F)
        fg, fw, Xb, Xw = F[b], F[w], X[b].copy(), X[w].copy()
        perm = list(range(n_pop))                     # scouts, without replacement
        for k in range(n_scout):
            j = k + min(int(rng.random() * (n_pop - k)), n_pop - k - 1)
            perm[k], perm[j] = perm[j], perm[k]
        new = []
        for i in perm[:n_scout]:
            if F[i] > fg:
                x = Xb + np.array([rng.normal() for _ in range(d)]) * np.abs(X[i] - Xb)
            else:
                x = X[i] + rng.uniform(-1.0, 1.0) * np.abs(X[i] - Xw) / ((F[i] - fw) + 1e-50)
            new.append((i, np.clip(x, lo, hi)))
        for i, x in new:
            if f(x) < F[i]:
                X[i], F[i] = x, f(x)
    return X[np.argmin(F)]


@pytest.mark.parametrize("population,safety_threshold", [(10, 0.8), (7, 0.5), (12, 1.0)])
def test_ssa_kernel_follows_the_documented_rules(population, safety_threshold):
    rng = np.random.default_rng(11)
    qp = shifted_qp(4, rng, True)
    lo, hi = -10 * np.ones(4), 10 * np.ones(4)
    backend = SSABackend(seed=3, population=population, iterations=8,
                         safety_threshold=safety_threshold, scouts=0.2)
    n_prod, n_scout = max(1, round(0.2 * population)), max(1, round(0.2 * population))
    got = backend.solve(qp).x
    want = ssa_reference(qp, lo, hi, population, 8, n_prod, n_scout, safety_threshold,
                         np.random.default_rng(3))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


# ----------------------------------------------------------------------------- randomness
@pytest.mark.parametrize("name", METAHEURISTICS)
def test_same_seed_same_result_different_seed_different_result(name, mpc_problems):
    # interior optima: with active bounds everywhere two seeds may land on the same vertex
    qps = [shifted_qp(10, np.random.default_rng(0), True), *mpc_problems[0][3:]]
    a, b, c = (get_solver(name, seed=s, iterations=10) for s in (7, 7, 8))
    xa = [a.solve(qp).x for qp in qps]
    xb = [b.solve(qp).x for qp in qps]
    xc = [c.solve(qp).x for qp in qps]
    for u, v in zip(xa, xb, strict=True):
        np.testing.assert_array_equal(u, v)
    assert all(not np.array_equal(u, w) for u, w in zip(xa, xc, strict=True))
    # the generator advances across calls, and reset() re-creates it
    again = a.solve(qps[0]).x
    assert not np.array_equal(again, xa[0])
    a.reset()
    np.testing.assert_array_equal(a.solve(qps[0]).x, xa[0])


# ----------------------------------------------------------------------------- budget
@pytest.mark.parametrize("population,iterations", [(2, 3), (5, 0), (7, 1), (20, 50), (11, 13)])
def test_evaluations_equal_budget(population, iterations, mpc_problems):
    qp = mpc_problems[0][0]
    n_scouts = max(1, round(0.1 * population))
    expected = {"ssa": population * (iterations + 1) + iterations * n_scouts,
                "ga": population * (iterations + 1),
                "pso": population * (iterations + 1)}
    for name in OURS:
        backend = get_solver(name, population=population, iterations=iterations)
        res = backend.solve(qp)
        assert res.evaluations == expected[name] \
            == type(backend).budget_evaluations(backend.options)
        assert res.iterations == iterations
        assert res.status is Status.ITERATION_LIMIT


@pytest.mark.parametrize("name", METAHEURISTICS)
def test_every_metaheuristic_reports_its_work(name, mpc_problems):
    """Status, generations and objective evaluations of one solve, as docs/backends.md states
    them."""
    qp = mpc_problems[0][0]
    res = get_solver(name, population=10, iterations=3, seed=2).solve(qp)
    assert res.ok and res.status is Status.ITERATION_LIMIT
    assert res.iterations == 3 and res.evaluations >= 10 * 4
    assert res.x.shape == (qp.n,) and res.violation == qp.violation(res.x) \
        and res.cost == qp.cost(res.x)


def test_default_budget_is_the_seed_budget_in_evaluations_for_all():
    """The default budget is the seed's SSA budget (20 x 50, 1120 evaluations), the same number
    of counted evaluations for every built-in metaheuristic (GA and PSO: 55 generations)."""
    o = SSABackend().options
    assert (o.population, o.iterations, o.evaluations) == (20, 50, 1120)
    assert (o.producers, o.scouts, o.safety_threshold) == (0.2, 0.1, 0.8)
    assert SSABackend.budget_evaluations(o) == 20 * 51 + 50 * 2 == DEFAULT_EVALUATIONS
    for cls in (GABackend, PSOBackend):
        o = cls().options
        assert (o.population, o.iterations, o.use_warm_start, o.seed) == (20, 55, False, 0)
    qp = synthetic_mpc_qps(1, seed=4)[0]
    counted = {name: get_solver(name).solve(qp).evaluations for name in OURS}
    assert set(counted.values()) == {DEFAULT_EVALUATIONS}, counted


@pytest.mark.parametrize("name", OURS)
@pytest.mark.parametrize("budget", [20, 21, 41, 500, 1119, 1120])
def test_a_budget_in_evaluations_is_never_exceeded(name, budget):
    """``evaluations`` is a cap on counted evaluations: the most iterations that fit, and one
    more iteration would exceed it."""
    qp = synthetic_mpc_qps(1, seed=5)[0]
    backend = get_solver(name, evaluations=budget)
    o = backend.options
    res = backend.solve(qp)
    assert res.evaluations == o.evaluations_for(o.iterations) <= budget < \
        o.evaluations_for(o.iterations + 1)
    assert res.iterations == o.iterations and o.evaluations == budget


@pytest.mark.bad_input
@pytest.mark.parametrize("options,fragment", [
    ({"evaluations": 19}, "does not cover the initial population"),
    ({"evaluations": 0}, "'evaluations' must be >= 1"),
    ({"iterations": 50, "evaluations": 1000}, "disagree"),
])
def test_budget_options_refused(options, fragment):
    with pytest.raises(OptionError, match=fragment):
        get_solver("ga", **options)


# ----------------------------------------------------------------------------- constraints
def tight_box_qp(rng: np.random.Generator, n: int = 8) -> tuple[QP, np.ndarray, np.ndarray]:
    """A QP whose unconstrained optimum is far outside a tight box given by scaled,
    negative and one-sided single-nonzero rows, plus general rows; returns (qp, lo, hi)."""
    M = rng.normal(size=(n, n))
    H = M @ M.T + np.eye(n)
    g = 50.0 * rng.normal(size=n)
    lo = rng.uniform(-0.5, 0.0, n)
    hi = lo + rng.uniform(0.01, 0.3, n)
    scale = rng.uniform(0.5, 3.0, n) * rng.choice([-1.0, 1.0], n)
    A_box = np.diag(scale)
    lb_box = np.where(scale > 0, lo * scale, hi * scale)
    ub_box = np.where(scale > 0, hi * scale, lo * scale)
    # split half of the variables' bounds into two one-sided rows
    half = n // 2
    A_one = np.eye(n)[:half]
    lb_one, ub_one = lo[:half] - 1.0, np.full(half, np.inf)  # looser, redundant lower rows
    A_gen = rng.normal(size=(3, n))
    mid = A_gen @ (0.5 * (lo + hi))
    A = np.vstack([A_box, A_one, A_gen])
    lb = np.r_[lb_box, lb_one, mid - 0.05]
    ub = np.r_[ub_box, ub_one, mid + 0.05]
    return QP(H, g, A, lb, ub), lo, hi


@pytest.mark.parametrize("name", METAHEURISTICS)
def test_box_bounds_are_never_broken_and_violation_is_reported(name):
    _population_based(name)
    rng = np.random.default_rng(5)
    backend = get_solver(name, iterations=20)
    for _ in range(10):
        qp, lo, hi = tight_box_qp(rng)
        res = backend.solve(qp)
        assert res.ok
        tol = 1e-12 * (1 + np.abs(lo) + np.abs(hi))
        assert np.all(res.x >= lo - tol) and np.all(res.x <= hi + tol)
        assert res.violation == qp.violation(res.x)
        # the box rows themselves hold (up to rounding of the scaled rows)
        n = qp.n
        box = QP(qp.H, qp.g, qp.A_dense[:n], qp.lb[:n], qp.ub[:n])
        assert box.violation(res.x) <= 1e-12


@pytest.mark.parametrize("name", METAHEURISTICS)
def test_remaining_violation_of_general_rows_is_not_hidden(name):
    _population_based(name)
    # minimise |x - 5|^2 subject to x1 + x2 <= 0 with a weak penalty: the answer violates
    n = 2
    qp = QP(np.eye(n), -5 * np.ones(n), np.ones((1, n)), [-np.inf], [0.0])
    res = get_solver(name, penalty_weight=0.1, iterations=100).solve(qp)
    assert res.violation > 1.0
    assert res.violation == qp.violation(res.x)
    strict = get_solver(name, penalty="l1", penalty_weight=100.0, iterations=100).solve(qp)
    assert strict.violation < res.violation


@pytest.mark.parametrize("name", METAHEURISTICS)
def test_unbounded_variables_are_searched_within_search_radius(name):
    _population_based(name)
    qp = QP(np.eye(3), -np.array([30.0, 0.0, -30.0]))  # optimum (30, 0, -30), no rows
    res = get_solver(name, search_radius=2.0).solve(qp)
    assert np.all(np.abs(res.x) <= 2.0)
    # around the warm start when warm-starting
    res = get_solver(name, search_radius=2.0, use_warm_start=True).solve(
        qp, warm_start=np.array([29.0, 0, -29.0]))
    assert np.all(np.abs(res.x - [29.0, 0.0, -29.0]) <= 2.0)
    assert res.cost < qp.cost(np.array([29.0, 0.0, -29.0])) + 1e-12


def test_box_detection_and_penalised_fitness():
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    g = np.array([1.0, -1.0])
    A = np.array([[2.0, 0.0], [0.0, -4.0], [1.0, 1.0], [0.0, 1.0]])
    lb = np.array([-1.0, -2.0, -0.5, -np.inf])
    ub = np.array([1.0, 8.0, 0.5, 0.25])
    qp = QP(H, g, A, lb, ub)
    prob = prepare(qp, PopulationOptions(penalty_weight=3.0), None)
    np.testing.assert_allclose(prob.lo, [-0.5, -2.0])
    np.testing.assert_allclose(prob.hi, [0.5, 0.25])
    assert (prob.n_box_rows, prob.n_general_rows) == (3, 1)
    assert prob.mu == 3.0 * 2.0
    X = np.array([[0.4, 0.2], [-0.5, -2.0]])
    viol = np.maximum(0.0, np.maximum(-0.5 - X.sum(1), X.sum(1) - 0.5))
    expected = 0.5 * np.sum((X @ H) * X, 1) + X @ g + 6.0 * viol ** 2
    np.testing.assert_allclose(penalised_fitness(prob, X), expected, rtol=1e-14)
    l1 = prepare(qp, PopulationOptions(penalty="l1", penalty_weight=3.0), None)
    np.testing.assert_allclose(penalised_fitness(l1, X), expected - 6.0 * viol ** 2 + 6.0 * viol)


# ----------------------------------------------------------------------------- options
@pytest.mark.parametrize("name", METAHEURISTICS)
def test_options_are_validated(name):
    _population_based(name)
    with pytest.raises(OptionError, match="no option 'popsize'"):
        get_solver(name, popsize=10)
    with pytest.raises(OptionError, match="'population' must be >= 2"):
        get_solver(name, population=1)
    with pytest.raises(OptionError, match="'iterations' must be >= 0"):
        get_solver(name, iterations=-1)
    with pytest.raises(OptionError, match="'penalty' must be one of"):
        get_solver(name, penalty="barrier")
    with pytest.raises(OptionError, match="'seed' must be int"):
        get_solver(name, seed=1.5)


@pytest.mark.parametrize("name,option,value", [
    ("ssa", "producers", 1.0), ("ssa", "scouts", -0.1), ("ssa", "safety_threshold", 0.3),
    ("ga", "tournament_size", 0), ("ga", "crossover_rate", 1.5), ("ga", "elites", 20),
    ("ga", "mutation_rate", 2.0), ("pso", "inertia", 1.0), ("pso", "vmax_fraction", 0.0),
])
def test_algorithm_parameters_are_validated(name, option, value):
    with pytest.raises(OptionError, match=f"'{option}'"):
        get_solver(name, **{option: value})


@pytest.mark.parametrize("name", CONVERGENCE)
def test_warm_start_is_injected_only_when_asked(name, mpc_problems):
    _population_based(name)
    qps, x_stars = mpc_problems
    assert type(get_solver(name)).warm_starts
    for qp, xs in zip(qps[:3], x_stars, strict=False):
        on = get_solver(name, use_warm_start=True, iterations=0)
        res = on.solve(qp, warm_start=xs)
        assert res.extras["warm_started"]
        assert res.cost <= qp.cost(xs) + 1e-9 * abs(qp.cost(xs))
        off = get_solver(name, iterations=0)
        res_off = off.solve(qp, warm_start=xs)
        assert not res_off.extras["warm_started"]
        assert res_off.cost > qp.cost(xs) * (1 + 1e-6)
    # a warm start outside the box is clipped into it
    qp = qps[0]
    far = 100 * np.ones(qp.n)
    res = get_solver(name, use_warm_start=True, iterations=0).solve(qp, warm_start=far)
    assert np.all(res.x <= qp.ub[-qp.n:] + 1e-12)


# ----------------------------------------------------------------------------- mealpy
def test_mealpy_backends_run_on_a_small_problem(capfd):
    pytest.importorskip("mealpy")
    from mpcbench.backends.registry import available_solvers

    members = [n for n in available_solvers() if n.startswith("mealpy:")]
    assert {"mealpy:originalssa", "mealpy:originalpso", "mealpy:basega"} <= set(members)
    rng = np.random.default_rng(0)
    qp, lo, hi = tight_box_qp(rng, n=5)
    for name in ("mealpy:originalssa", "mealpy:originalpso", "mealpy:basega"):
        backend = get_solver(name, population=10, iterations=5, seed=3)
        res = backend.solve(qp)
        assert res.ok, res.extras
        assert np.all(res.x >= lo - 1e-12) and np.all(res.x <= hi + 1e-12)
        assert res.violation == qp.violation(res.x)
        assert res.evaluations >= 10 * 6
        backend.reset()
        np.testing.assert_array_equal(backend.solve(qp).x, res.x)
        assert not np.array_equal(get_solver(name, population=10, iterations=5, seed=4).solve(qp).x,
                                  res.x)
    with pytest.raises(OptionError, match="'population' must be >= 5"):
        get_solver("mealpy:originalssa", population=3)
    with pytest.raises(OptionError, match="'population' must be >= 10"):
        get_solver("mealpy:basega", population=8)
    # warm start injected into mealpy's starting population
    x_in = 0.5 * (lo + hi)
    for name in ("mealpy:originalssa", "mealpy:originalpso", "mealpy:basega"):
        res = get_solver(name, population=10, iterations=1, use_warm_start=True).solve(
            qp, warm_start=x_in)
        assert res.extras["warm_started"]
        assert res.extras["fitness"] \
            <= penalised_fitness(prepare(qp, PopulationOptions(), None), x_in)[0] + 1e-9
    out, err = capfd.readouterr()
    assert "mealpy" not in out + err  # logging silenced


# ----------------------------------------------------------------------------- scoring, bench
def test_score():
    qp = QP(2 * np.eye(3), np.zeros(3), offset=4.0)     # J = |x|^2 + 4, J* = 4 at 0
    s = score(qp, np.array([1.0, -2.0, 0.0]), np.zeros(3), 2)
    assert isinstance(s, Score)
    assert s.cost == 9.0 and s.cost_ref == 4.0
    assert s.cost_gap == pytest.approx(5.0 / 4.0)
    assert s.first_move_error == 2.0
    assert s.violation == 0.0
    bad = score(qp, None, np.zeros(3), 2)
    assert bad.cost_gap == bad.violation == bad.first_move_error == float("inf")
    with pytest.raises(ValueError, match="n_first"):
        score(qp, np.zeros(3), np.zeros(3), 4)


def test_synthetic_mpc_qps_and_bench(mpc_problems):
    qps, x_stars = mpc_problems
    for qp, xs in zip(qps, x_stars, strict=True):
        assert (qp.n, qp.m) == (30, 60)
        assert qp.cost(xs) >= 0.0
        assert qp.violation(xs) < 1e-8
    # constraints are often active at the optimum
    active = [np.sum(np.isclose(qp.A @ xs, qp.lb, atol=1e-7)
                     | np.isclose(qp.A @ xs, qp.ub, atol=1e-7))
              for qp, xs in zip(qps, x_stars, strict=True)]
    assert max(active) >= 10
    df = bench_metaheuristics(qps[:3], names=("ssa", "pso", "hold"), evaluations=130)
    assert isinstance(df, pd.DataFrame)
    assert list(df.index) == [("ssa", "as-posed"), ("pso", "as-posed"), ("hold", "as-posed")]
    assert df.loc[("ssa", "as-posed"), "time_vs_ssa"] == 1.0
    assert df.loc[("ssa", "as-posed"), "evaluations"] == 20 * 6 + 5 * 2
    assert df.loc[("pso", "as-posed"), "evaluations"] == 20 * 6
    assert df.loc[("hold", "as-posed"), "evaluations"] == 0
    assert (df.loc[("hold", "as-posed"), ["median_hold_gap", "p95_hold_gap"]] == 1.0).all()
    assert (df["median_gap"] >= -1e-6).all() and (df["max_violation"] < 1e-3).all()


@pytest.fixture(scope="module")
def recorded_mpc_problems():
    """Eight of the seed's QPs recorded along a closed loop on the helix (transient and steady)."""
    from mpcbench.bench.qp import record_qps

    seq = record_qps(600, "seed")
    idx = np.linspace(0, 599, 8).astype(int)
    return [seq.qps[i] for i in idx], [seq.reference[i] for i in idx]


@pytest.mark.parametrize("name", CONVERGENCE)
def test_cost_gap_shrinks_with_budget_on_recorded_mpc_qps(name, recorded_mpc_problems):
    qps, x_stars = recorded_mpc_problems
    mean_gap = {}
    for iters in (5, 50, 400):
        gaps = [score(qp, get_solver(name, seed=seed, iterations=iters).solve(qp).x, xs, 6).cost_gap
                for seed in (0, 1) for qp, xs in zip(qps, x_stars, strict=True)]
        mean_gap[iters] = float(np.mean(gaps))
    assert mean_gap[5] > mean_gap[400], mean_gap
    assert mean_gap[400] < 0.5 * mean_gap[5], mean_gap
