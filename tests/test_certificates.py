"""Every verdict a certificate: the optimality conditions computed from the QP, the backends'
multipliers in one sign convention, the accuracy profiles mapped for every exact backend, and
claims of optimality that the certificate refutes reported as such.

The certificate (``mpcbench.core.certificate``) is checked against an independent NumPy
computation and against points whose optimality is known by construction; every exact backend's
multipliers are checked by the certificate they give on random QPs of every row kind.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import mpcbench
from mpcbench import Kind, RawSolution, Status
from mpcbench.backends.accuracy import PROFILES, accuracy_table, field_tolerance
from mpcbench.backends.registry import register, solver_class, unregister
from mpcbench.core.certificate import Tolerance, certify, estimate_duals
from mpcbench.core.problems import random_box_qp, random_qp, reference_solution
from mpcbench.errors import ProblemError

EXACT = [n for n in mpcbench.available_solvers() if solver_class(n).kind is Kind.EXACT_QP]


def _numpy_certificate(qp, x, y):
    """The module doc's definitions, written out with NumPy (no shared code)."""
    H, A = qp.H_dense, qp.A_dense
    y = y.copy()
    y[(y > 0) & np.isinf(qp.ub)] = 0.0
    y[(y < 0) & np.isinf(qp.lb)] = 0.0
    Ax = A @ x
    primal = max(0.0, float(np.max(qp.lb - Ax, initial=0.0)), float(np.max(Ax - qp.ub,
                                                                          initial=0.0)))
    grad = H @ x + qp.g + A.T @ y
    support = np.where(y > 0, np.where(np.isinf(qp.ub), 0.0, qp.ub) * y,
                       np.where(np.isinf(qp.lb), 0.0, qp.lb) * y)
    gap = abs(x @ H @ x + qp.g @ x + support.sum())
    return primal, float(np.abs(grad).max()), gap


@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
def test_the_certificate_is_the_kkt_residuals(sparse):
    rng = np.random.default_rng(1)
    for _ in range(10):
        qp = random_qp(12, 20, rng, sparse=sparse)
        x, y = rng.standard_normal(qp.n), rng.standard_normal(qp.m)
        c = certify(qp, x, y)
        want = _numpy_certificate(qp, x, y)
        np.testing.assert_allclose((c.primal, c.dual, c.gap), want, rtol=1e-12, atol=1e-12)
        assert c.duals == "solver"
        assert c.dual_rel == pytest.approx(c.dual / c.dual_scale)


def test_an_optimum_and_its_multipliers_certify_and_a_moved_point_does_not():
    rng = np.random.default_rng(2)
    for _ in range(5):
        qp = random_qp(20, 40, rng)
        r = mpcbench.get_solver("daqp").solve(qp)
        c = r.certificate
        assert max(c.primal_rel, c.dual_rel, c.gap_rel) < 1e-10
        assert c.holds(PROFILES["high"])
        moved = certify(qp, r.x + 1e-3 * rng.standard_normal(qp.n), r.y)
        assert not moved.holds(PROFILES["mid"])
        assert not certify(qp, r.x, -r.y).holds(PROFILES["low"])  # wrong signs


def test_a_multiplier_against_an_infinite_side_is_projected_away():
    """min (x - 2)^2 / 2 s.t. x <= 1 (no lower side): y = 1 at the optimum. A negative
    multiplier would push against the missing lower side: dropped, so stationarity fails."""
    qp = mpcbench.QP(np.eye(1), [-2.0], np.eye(1), [-np.inf], [1.0])
    assert certify(qp, [1.0], [1.0]).holds(Tolerance(1e-14))
    c = certify(qp, [1.0], [-1.0])
    assert c.dual == pytest.approx(1.0) and not c.holds(PROFILES["low"])


def test_duals_are_estimated_when_none_are_given():
    rng = np.random.default_rng(3)
    qp = random_box_qp(8, rng)
    x = reference_solution(qp)
    y = estimate_duals(qp, x)
    c = certify(qp, x, None)
    assert c.duals == "estimated" and c.holds(PROFILES["default"])
    np.testing.assert_allclose(certify(qp, x, y).dual, c.dual)
    # a point off the optimum gets no certificate from any multipliers
    assert not certify(qp, 0.9 * x, None).holds(PROFILES["low"])


def test_a_missing_or_non_finite_point_has_infinite_residuals():
    qp = random_qp(5, 8, np.random.default_rng(4))
    for x in (None, np.full(qp.n, np.nan), np.ones(qp.n + 1)):
        c = certify(qp, x, None)
        assert np.isinf([c.primal, c.dual, c.gap]).all() and not c.holds(Tolerance(1e300))


def test_tolerance_admits_absolute_plus_relative():
    tol = Tolerance(1e-9, 1e-6)
    assert tol.admits(1e-9, 0.0) and tol.admits(1e-6, 1.0) and not tol.admits(2e-6, 1.0)
    assert PROFILES["high"] == Tolerance(1e-9) and PROFILES["low"].eps_rel == 0.0
    with pytest.raises(ValueError, match="eps_abs"):
        Tolerance(-1.0)


# ------------------------------------------------------------------ every exact backend
@pytest.fixture(scope="module")
def kinds_of_rows():
    """QPs with two-sided, one-sided, equality and free rows, dense and sparse, and box QPs."""
    rng = np.random.default_rng(20261221)
    qps = [random_qp(20, 40, rng, sparse=k % 2 == 1) for k in range(6)]
    return [*qps, random_box_qp(10, rng), random_box_qp(10, rng, sparse=True)]


@pytest.mark.parametrize("name", EXACT)
def test_every_exact_backend_gives_its_multipliers_in_mpcbench_convention(name, kinds_of_rows):
    """The backend's own multipliers (never estimated) certify its answer: a wrong sign or a
    row mapped to the wrong place shows as a dual residual of the size of the multipliers."""
    backend = mpcbench.get_solver(name)
    for k, qp in enumerate(kinds_of_rows):
        r = backend.solve(qp)
        assert r.ok, (name, k, r.status, r.extras)
        assert r.y is not None and r.y.shape == (qp.m,), (name, k)
        c = r.certificate
        assert c.duals == "solver"
        assert c.dual_rel < 1e-5 and c.gap_rel < 1e-5, (name, k, c)
        assert r.certified and r.status is Status.OPTIMAL, (name, k, c)


@pytest.mark.parametrize("name", EXACT)
def test_every_exact_backend_maps_every_profile(name):
    """low, mid and high ask each built-in exact backend for the profile through its own knobs
    (a plugin may declare none: then it reports defaults); the options build, the tolerance is
    the profile's, and the default profile runs mpcbench's defaults."""
    cls = solver_class(name)
    assert cls.accuracy_options("default") == {}
    for profile in ("low", "mid", "high"):
        mapped = cls.accuracy_options(profile)
        assert mapped is not None, f"{name} has no mapping for {profile}"
        b = mpcbench.get_solver(name, accuracy=profile)
        assert b.accuracy == profile and b.tolerance == PROFILES[profile] and b.accuracy_mapped
        for k, v in mapped.items():
            assert getattr(b.options, k) == v
    assert mpcbench.get_solver(name).options == cls.parse_options({})


def test_options_given_by_hand_win_over_the_profile():
    b = mpcbench.get_solver("osqp", accuracy="low", eps_abs=1e-5)
    assert b.options.eps_abs == 1e-5 and b.options.eps_rel == 0.0 and b.tolerance.eps_abs == 1e-3


@pytest.mark.bad_input
def test_an_unknown_profile_is_one_line():
    with pytest.raises(mpcbench.OptionError,
                       match=r"^backend 'daqp': option 'accuracy' must be one of default, low, "
                             r"mid, high, got 'best'$"):
        mpcbench.get_solver("daqp", accuracy="best")


def test_the_docs_table_is_the_code_mapping():
    """docs/backends.md shows every built-in exact backend's mapping as the code has it."""
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "docs" / "backends.md").read_text()
    for row in accuracy_table(EXACT):
        line = "| `" + row["backend"] + "` | " + " | ".join(row[p] for p in PROFILES) + " |"
        assert line in text, f"docs/backends.md lacks or differs from: {line}"


def test_field_tolerance_is_the_profile_tolerance():
    assert [field_tolerance(p) for p in PROFILES] == [None, 1e-3, 1e-6, 1e-9]


# ------------------------------------------------------------------ claims refuted
class _Shifted(mpcbench.Backend):
    """Claims OPTIMAL for the optimum of the same constraints with a shifted linear term: a
    feasible point, not the optimum (the lie the yardstick must catch)."""

    name = "shifted-liar"
    kind = Kind.EXACT_QP

    def _solve(self, qp, warm_start):
        import daqp

        A = qp.A_dense
        x, *_ = daqp.solve(qp.H_dense, qp.g + 0.5, A, qp.ub, qp.lb,
                           np.zeros(qp.m, dtype=np.intc))
        return RawSolution(np.asarray(x, dtype=np.float64), Status.OPTIMAL,
                           extras={"raw_status": "claimed"})


@pytest.fixture
def liar():
    register(_Shifted.name, _Shifted)
    yield _Shifted.name
    unregister(_Shifted.name)


def test_a_feasible_but_suboptimal_point_claimed_optimal_is_inaccurate(liar):
    rng = np.random.default_rng(5)
    for _ in range(5):
        qp = random_qp(12, 24, rng)
        r = mpcbench.get_solver(liar).solve(qp)
        assert r.violation <= 1e-9  # feasible
        assert r.claimed_status is Status.OPTIMAL and r.status is Status.INACCURATE
        assert r.certificate.duals == "estimated" and r.certified is False


def test_bench_problem_set_judges_the_liar_alone(liar, tmp_path):
    """Run alone (no other backend to compare costs with), the liar succeeds exactly where its
    point happens to be the optimum (the shifted term can leave it unchanged on a QP whose
    bounds pin every variable): the verdict is the truth, not the claim."""
    from mpcbench.bench.problems import SETTINGS, bench_problem_set
    from mpcbench.core.problems import synthetic_mpc_qps

    qps = synthetic_mpc_qps(8, seed=2)
    problems = [(f"p{k}", qp) for k, qp in enumerate(qps)]
    summary, per = bench_problem_set(problems, [liar])
    assert set(summary["setting"]) == set(SETTINGS)
    assert (per["claimed_status"] == "optimal").all()
    truth = {f"p{k}": abs(qp.cost(mpcbench.get_solver(liar).solve(qp).x)
                          - qp.cost(reference_solution(qp))) <= 1e-9 * abs(qp.cost(
                              reference_solution(qp))) for k, qp in enumerate(qps)}
    assert sum(not t for t in truth.values()) >= 5  # most are lies
    for row in per.itertuples():
        assert row.success == truth[row.problem], (row.problem, row.setting)
        assert row.status == ("optimal" if truth[row.problem] else "inaccurate")


def test_the_closed_loop_counts_uncertified_steps(liar):
    from mpcbench.control.cascade import MPCSMC
    from mpcbench.control.mpc.settings import MPCSettings
    from mpcbench.model.references import Hover
    from mpcbench.simulation.metrics import compute_metrics
    from mpcbench.simulation.simulate import simulate

    for name, expect in ((liar, True), ("daqp", False)):
        ctrl = MPCSMC(name, MPCSettings.tuned())
        log = simulate(ctrl, Hover(position=(0.5, 0.0, 1.0)), duration=0.3)
        m = compute_metrics(log)
        steps = log.outer_t.size
        assert m["uncertified_steps"] == (steps if expect else 0), name
        if expect:
            assert set(log.solve_status) == {"inaccurate"}
        else:
            assert m["dual_residual_rel_max"] < 1e-9 and m["gap_rel_max"] < 1e-9


# ------------------------------------------------------------------ the QP's stages
@pytest.mark.bad_input
@pytest.mark.parametrize("stages,fragment", [
    ("ab", r"stages must be a pair"),
    (((0, 2), (1, 1)), r"nx must have one entry more than nu"),
    (((0, 2.0), (1,)), r"got the entry 2.0"),
    (((0, -1), (4,)), r"got the entry -1"),
    (((0, 2), (2,)), r"must sum to n = 3"),
])
def test_stages_are_validated(stages, fragment):
    with pytest.raises(ProblemError, match=fragment):
        mpcbench.QP(np.eye(3), np.zeros(3), stages=stages)


def test_stages_are_kept_and_default_to_none():
    qp = mpcbench.QP(sp.identity(3, format="csc"), np.zeros(3), stages=[[0, 2], [1]])
    assert qp.stages == ((0, 2), (1,))
    assert mpcbench.QP(np.eye(2), np.zeros(2)).stages is None
