"""Conformance tests for every registered exact QP backend, and tests of the registry.

Every installed backend of kind ``EXACT_QP`` (the native ones in ``solvers/``,
each ``qpsolvers:<solver>`` and any plugin) must agree with an independent
high-accuracy reference (:func:`mpcbench.testing.reference_solution`) to
``|J - J*| <= 1e-6 max(1, |J*|)`` with a violation of at most 1e-6, on single
QPs and on sequences sharing one structure (the update path of stateful
backends); must not modify the QP; must give the same optimum whatever the
warm start; must give the same answer after ``reset()``; and must report an
infeasible QP as such (see ``NO_INFEASIBILITY_STATUS``). No test depends on
wall-clock thresholds.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp

import mpcbench
from mpcbench import Backend, Kind, OptionError, SolverNotFound, SolverNotInstalled, Status
from mpcbench.backends.base import RawSolution
from mpcbench.backends.registry import solver_class
from mpcbench.core.problems import (
    infeasible_qp,
    random_box_qp,
    random_qp,
    random_qp_sequence,
    reference_solution,
)

EXACT = [n for n in mpcbench.available_solvers() if solver_class(n).kind is Kind.EXACT_QP]
NATIVE = ["osqp", "clarabel", "proxqp", "daqp", "piqp", "qpalm", "highs", "qpoases", "hpipm",
          "riccati"]
# (backend, "dense"/"sparse") that do not report infeasibility as such; for these the test
# only asks that no usable feasible point comes back. qpsolvers' DAQP interface drops DAQP's
# exit flag, so an infeasible QP comes back as "not found" (ERROR); so does its HiGHS interface
# (qpsolvers 4.13.0, highspy 1.16.1; the native `highs` says infeasible), and its CVXOPT
# interface (cvxopt 1.3.3, installed with rotorpy: "unknown"); HPIPM (so `riccati`'s fallback)
# has no infeasibility detection: it stops at a minimal step ("2", an error). ProxQP's sparse
# backend runs into its iteration limit on 2 of 3 small infeasible QPs tried (its dense backend
# detects all three), for any eps_primal_inf from 1e-2 to 1e-8.
NO_INFEASIBILITY_STATUS = {("qpsolvers:daqp", "dense"), ("qpsolvers:daqp", "sparse"),
                           ("qpsolvers:highs", "dense"), ("qpsolvers:highs", "sparse"),
                           ("qpsolvers:cvxopt", "dense"), ("qpsolvers:cvxopt", "sparse"),
                           ("hpipm", "dense"), ("hpipm", "sparse"), ("riccati", "dense"),
                           ("riccati", "sparse"),
                           ("proxqp", "sparse")}
# (backend, case) of tests/test_answers.py::test_a_usable_status_comes_with_a_feasible_point
# that return a usable status with a point violating the QP by more than VIOLATION_TOL (1e-3);
# the check is xfailed for them while they do. Measured with daqp 0.11.0, osqp 1.1.3, proxsuite
# 0.8.0, quadprog 0.1.14, qpsolvers 4.13.0. "ill-conditioned": normalised rows, eigenvalues of
# H from 1e-9 to 1e3, |g| ~ 1e6 (seeds 12, 13, 26, 27); "infeasible": four infeasible_qp.
USABLE_BUT_VIOLATING = {
    ("daqp", "ill-conditioned"): "optimal with violation 0.015 (seed 12) and 0.18 (seed 27)",
    ("osqp", "ill-conditioned"): "iteration_limit (1e5 iterations), violation 0.0018, seed 26",
    ("qpsolvers:daqp", "ill-conditioned"): "optimal ('found') with violation 0.17 to 2 (all 4)",
    ("qpsolvers:quadprog", "ill-conditioned"): "optimal ('found') with violation 0.39, seed 13",
    ("proxqp", "infeasible"): "sparse backend: iteration_limit (PROXQP_MAX_ITER_REACHED) with "
                              "violation 1 on 3 of 4",
}

RTOL, VTOL = 1e-6, 1e-6


def assert_agrees(result, qp, x_ref, what=""):
    J_ref = qp.cost(x_ref)
    assert result.ok, f"{what}: status {result.status.value}, extras {result.extras}"
    assert abs(result.cost - J_ref) <= RTOL * max(1.0, abs(J_ref)), \
        f"{what}: cost {result.cost!r} vs reference {J_ref!r}"
    assert result.violation <= VTOL, f"{what}: violation {result.violation:.3g}"


@pytest.fixture(scope="module")
def cases():
    """20 random QPs (n = 30, m = 60; 10 dense, 10 sparse), two box QPs, and their references."""
    rng = np.random.default_rng(20240611)
    qps = [random_qp(30, 60, rng, sparse=k >= 10) for k in range(20)]
    qps += [random_box_qp(12, rng), random_box_qp(12, rng, sparse=True)]
    return [(qp, reference_solution(qp)) for qp in qps]


@pytest.fixture(scope="module")
def sequences():
    rng = np.random.default_rng(7)
    out = {}
    for sparse in (False, True):
        for vary in (False, True):
            seq = random_qp_sequence(30, 60, 6, rng, sparse=sparse, vary_matrices=vary)
            out[(sparse, vary)] = [(qp, reference_solution(qp)) for qp in seq]
    return out


def test_native_backends_are_registered():
    for name in NATIVE:
        cls = solver_class(name)
        assert cls.name == name and cls.kind is Kind.EXACT_QP
        if cls.is_installed():
            assert name in EXACT


# ------------------------------------------------------------------ agreement
@pytest.mark.parametrize("name", EXACT)
def test_agrees_with_reference_cold(name, cases):
    for k, (qp, x_ref) in enumerate(cases):
        backend = mpcbench.get_solver(name)  # a new instance: the setup path
        assert_agrees(backend.solve(qp), qp, x_ref, f"{name} case {k} {qp!r}")


@pytest.mark.parametrize("name", EXACT)
def test_agrees_on_one_instance_across_structures(name, cases):
    """One instance solving QPs of changing structure (dense, sparse, other sizes)."""
    backend = mpcbench.get_solver(name)
    for k in (0, 10, 1, 20, 11, 21, 2):
        qp, x_ref = cases[k]
        assert_agrees(backend.solve(qp), qp, x_ref, f"{name} case {k} {qp!r}")


@pytest.mark.parametrize("sparse,vary",
                         [(False, False), (False, True), (True, False), (True, True)],
                         ids=["dense-fixedHA", "dense-newHA", "sparse-fixedHA", "sparse-newHA"])
@pytest.mark.parametrize("name", EXACT)
def test_agrees_along_a_sequence(name, sparse, vary, sequences):
    """QPs sharing one structure_key: stateful backends go through their update path."""
    backend = mpcbench.get_solver(name)
    for k, (qp, x_ref) in enumerate(sequences[(sparse, vary)]):
        assert_agrees(backend.solve(qp), qp, x_ref, f"{name} step {k}")


@pytest.mark.parametrize("name", EXACT)
def test_edge_shapes(name):
    """No rows, equality rows only, free rows only, dense H with sparse A."""
    rng = np.random.default_rng(3)
    n = 6
    H = np.diag(rng.uniform(1.0, 2.0, n))
    g = rng.standard_normal(n)
    A = rng.standard_normal((3, n))
    qps = [mpcbench.QP(H, g), mpcbench.QP(H, g, A, np.ones(3), np.ones(3)),
           mpcbench.QP(H, g, A, -np.full(3, np.inf), np.full(3, np.inf)),
           mpcbench.QP(H, g, sp.csc_matrix(A), -np.full(3, 0.1), np.full(3, 0.1))]
    backend = mpcbench.get_solver(name)
    for k, qp in enumerate(qps):
        x_ref = reference_solution(qp) if qp.m else qp.unconstrained_minimiser()
        for _ in range(2):  # setup, then update path
            assert_agrees(backend.solve(qp), qp, x_ref, f"{name} edge case {k}")


# ------------------------------------------------------------------ contract
def _snapshot(qp):
    arrays = [qp.g, qp.lb, qp.ub]
    for M in (qp.H, qp.A):
        arrays += [M.data, M.indices, M.indptr] if sp.issparse(M) else [M]
    return [a.copy() for a in arrays], arrays


@pytest.mark.parametrize("name", EXACT)
def test_inputs_not_mutated(name, cases, sequences):
    backend = mpcbench.get_solver(name)
    qps = [cases[0][0], cases[10][0]] + [qp for qp, _ in sequences[(True, True)][:3]] \
        + [qp for qp, _ in sequences[(False, True)][:3]]
    snaps = [_snapshot(qp) for qp in qps]
    for qp in qps:
        backend.solve(qp)
        backend.solve(qp, warm_start=np.zeros(qp.n))
    for qp, (before, after) in zip(qps, snaps, strict=True):
        for b, a in zip(before, after, strict=True):
            assert b.dtype == a.dtype and np.array_equal(b, a), \
                f"{name} modified an input of {qp!r}"


@pytest.mark.parametrize("name", EXACT)
def test_warm_start_does_not_change_optimum(name, cases, sequences):
    rng = np.random.default_rng(11)
    backend = mpcbench.get_solver(name)
    for qp, x_ref in [cases[0], cases[10], *sequences[(False, False)][:3]]:
        for label, x0 in [("good", x_ref), ("zero", np.zeros(qp.n)),
                          ("bad", 10.0 * rng.standard_normal(qp.n))]:
            assert_agrees(backend.solve(qp, warm_start=x0), qp, x_ref, f"{name} warm start {label}")


@pytest.mark.parametrize("name", EXACT)
def test_reset_gives_the_same_result(name, cases):
    (qp1, _), (qp2, x_ref) = cases[3], cases[4]
    fresh = mpcbench.get_solver(name).solve(qp2)
    backend = mpcbench.get_solver(name)
    backend.solve(qp1)
    backend.reset()
    again = backend.solve(qp2)
    assert_agrees(again, qp2, x_ref, name)
    assert again.status is fresh.status
    np.testing.assert_allclose(again.x, fresh.x, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
@pytest.mark.parametrize("name", EXACT)
def test_infeasible_is_reported(name, sparse):
    backend = mpcbench.get_solver(name)
    qp = infeasible_qp(np.random.default_rng(5), sparse=sparse)
    result = backend.solve(qp)  # must not raise
    known = name in NATIVE or name.startswith("qpsolvers:")
    if (name, "sparse" if sparse else "dense") in NO_INFEASIBILITY_STATUS or not known:
        assert not result.ok or result.violation > VTOL
    else:
        assert result.status is Status.INFEASIBLE, (result.status, result.extras)
        assert not result.status.has_solution and result.x is None
    # and the backend still works afterwards
    qp2 = random_qp(10, 20, np.random.default_rng(6), sparse=sparse)
    assert_agrees(backend.solve(qp2), qp2, reference_solution(qp2), f"{name} after infeasible")


@pytest.mark.parametrize("name", EXACT)
def test_recovers_after_a_failure(name, cases):
    """An infeasible QP of the same structure (the update path) does not spoil later solves."""
    qp, x_ref = cases[0]
    A, lb, ub = qp.A.copy(), qp.lb.copy(), qp.ub.copy()
    A[1] = A[0]
    lb[:2], ub[:2] = [1.0, -np.inf], [np.inf, -1.0]  # a'x >= 1 and a'x <= -1
    bad = mpcbench.QP(qp.H, qp.g, A, lb, ub)
    backend = mpcbench.get_solver(name)
    backend.solve(qp)
    result = backend.solve(bad)  # must not raise
    assert not result.ok or result.violation > VTOL
    assert_agrees(backend.solve(qp), qp, x_ref, f"{name} after an infeasible QP")


@pytest.mark.parametrize("name", EXACT)
def test_result_fields(name, cases):
    backend = mpcbench.get_solver(name)
    qp = cases[0][0]
    for result in (backend.solve(qp), backend.solve(qp)):
        assert isinstance(result.status, Status)
        assert result.x.shape == (qp.n,) and result.x.dtype == np.float64
        assert result.setup_time >= 0.0 and result.solve_time >= 0.0
        assert result.wall_time >= result.solve_time
        assert result.wall_time >= result.setup_time
        assert result.iterations >= 0 and result.evaluations == 0
        assert isinstance(result.extras["raw_status"], str) and result.extras["raw_status"]
        assert result.cost == qp.cost(result.x) and result.violation == qp.violation(result.x)
    assert backend.version() not in ("", None)


@pytest.mark.parametrize("name", EXACT)
def test_options_are_frozen_dataclasses(name):
    backend = mpcbench.get_solver(name)
    assert dataclasses.is_dataclass(backend.options) and backend.option_names()
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(backend.options, backend.option_names()[0], None)


# ------------------------------------------------------------------ registry
def test_unknown_name_lists_available():
    with pytest.raises(SolverNotFound,
                       match=r"unknown backend 'no_such_solver'; available: .*osqp"):
        mpcbench.get_solver("no_such_solver")


def test_unknown_option_is_named():
    with pytest.raises(OptionError, match=r"backend 'osqp' has no option 'eps_absolute'.*eps_abs"):
        mpcbench.get_solver("osqp", eps_absolute=1e-3)


@pytest.mark.parametrize("name,option,value",
                         [("osqp", "max_iter", "many"), ("daqp", "primal_tol", "tight"),
                          ("clarabel", "verbose", 1), ("piqp", "max_iter", 2.5)])
def test_wrong_option_type(name, option, value):
    if not solver_class(name).is_installed():
        pytest.skip(f"{name} not installed")
    with pytest.raises(OptionError, match=rf"backend '{name}': option '{option}' must be"):
        mpcbench.get_solver(name, **{option: value})


def test_options_are_passed():
    backend = mpcbench.get_solver("osqp", eps_abs=1e-4, max_iter=50)
    assert backend.options.eps_abs == 1e-4 and backend.options.max_iter == 50


def test_proxqp_initial_guess_option_is_checked():
    with pytest.raises(OptionError, match=r"option 'previous_result' must be one of"):
        mpcbench.get_solver("proxqp", previous_result="sometimes")


def test_qpsolvers_quadprog_exists_when_installed():
    pytest.importorskip("quadprog")
    assert "qpsolvers:quadprog" in mpcbench.available_solvers()
    cls = solver_class("qpsolvers:quadprog")
    assert cls.name == "qpsolvers:quadprog" and cls.kind is Kind.EXACT_QP and cls.extra == "qp"
    assert solver_class("qpsolvers:quadprog") is cls  # cached
    assert "qpsolvers" in cls.version()


def test_qpsolvers_members_are_its_available_solvers():
    qpsolvers = pytest.importorskip("qpsolvers")
    names = {n for n in mpcbench.available_solvers() if n.startswith("qpsolvers:")}
    assert names == {f"qpsolvers:{s}" for s in qpsolvers.available_solvers}


def test_family_name_without_member():
    with pytest.raises(SolverNotFound,
                       match=r"'qpsolvers' is a backend family: use 'qpsolvers:<member>'"):
        mpcbench.get_solver("qpsolvers")


def test_family_unknown_member():
    with pytest.raises(SolverNotFound,
                       match=r"unknown backend 'qpsolvers:nosuch': 'qpsolvers' has members .*osqp"):
        mpcbench.get_solver("qpsolvers:nosuch")


def test_missing_library_names_the_providing_package():
    class Missing(Backend):
        name = "missing"
        kind = Kind.EXACT_QP
        requires = ("not_a_real_module_xyz",)
        extra = "qp"

        def _solve(self, qp, warm_start):  # pragma: no cover - never reached
            return RawSolution(None, Status.ERROR)

    assert not Missing.is_installed()
    assert Missing.version() == "-"
    # a class no installed package provides: the hint names the library itself
    with pytest.raises(SolverNotInstalled,
                       match=r"'not_a_real_module_xyz'.*pip install not_a_real_module_xyz"):
        Missing()
    # provided by a plugin package with an extra: that package's extra, never mpcbench's
    Missing._provider = ("mpcbench-plugin", "1.0")
    with pytest.raises(SolverNotInstalled,
                       match=r"'not_a_real_module_xyz'.*pip install 'mpcbench-plugin\[qp\]'"):
        Missing()


def test_native_backend_without_its_library(monkeypatch):
    cls = solver_class("piqp")  # a library of mpcbench's extra [qp]
    monkeypatch.setitem(sys.modules, "piqp", None)  # makes `import piqp` fail
    assert not cls.is_installed()
    with pytest.raises(SolverNotInstalled, match=r"backend 'piqp' needs .*'piqp'.*mpcbench\[qp\]"):
        cls()
    daqp = solver_class("daqp")  # a dependency of mpcbench itself: the library is named
    monkeypatch.setitem(sys.modules, "daqp", None)
    with pytest.raises(SolverNotInstalled, match=r"backend 'daqp' needs .*'daqp'.*: pip install "
                                                 r"daqp$"):
        daqp()


def test_modules_import_without_solver_libraries():
    code = ("import sys\n"
            "for m in ['osqp', 'clarabel', 'proxsuite', 'daqp', 'piqp', 'qpsolvers', 'quadprog',\n"
            "          'qpalm', 'highspy']:\n"
            "    sys.modules[m] = None\n"
            "import mpcbench_solvers.osqp_, mpcbench_solvers.clarabel_, mpcbench_solvers.proxqp_\n"
            "import mpcbench_solvers.daqp_, mpcbench_solvers.piqp_\n"
            "import mpcbench_solvers.qpalm_, mpcbench_solvers.highs_\n"
            "import mpcbench_solvers.qpsolvers_\n"
            "from mpcbench.backends.registry import available_solvers\n"
            "names = available_solvers()\n"
            "native = ['osqp', 'daqp', 'piqp', 'clarabel', 'proxqp', 'qpalm', 'highs']\n"
            "assert not any(n in names for n in native), names\n"
            "assert not any(n.startswith('qpsolvers:') for n in names), names\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("name", ["osqp", "clarabel"])
def test_dense_update_outside_the_nonzero_pattern_sets_up_again(name):
    """Sparse solvers get a dense QP's nonzero pattern; a new matrix with nonzeros elsewhere
    must not be squeezed into the old pattern (it would solve another problem)."""
    rng = np.random.default_rng(7)
    n, m = 8, 6
    H = np.eye(n) * 2.0
    A = np.zeros((m, n))
    A[np.arange(m), np.arange(m)] = 1.0
    lb, ub = -np.ones(m), np.ones(m)
    b = mpcbench.get_solver(name)
    qp1 = mpcbench.QP(H, rng.normal(size=n) * 5, A, lb, ub)
    b.solve(qp1)
    H2 = H + 0.3 * (np.ones((n, n)) - np.eye(n)) / n  # fills the zeros of H
    A2 = A.copy()
    A2[:, -1] = 0.5                                    # and new entries in A
    qp2 = mpcbench.QP(H2, rng.normal(size=n) * 5, A2, lb, ub)
    r = b.solve(qp2)
    x_ref = reference_solution(qp2)
    assert r.ok and r.violation <= 1e-6
    assert abs(r.cost - qp2.cost(x_ref)) <= 1e-6 * max(1.0, abs(qp2.cost(x_ref)))


@pytest.mark.parametrize("name", EXACT)
def test_rows_whose_bounds_meet_or_part_on_an_update(name):
    """A sequence with one structure where a row's bounds become equal, then part again:
    the update path must solve every QP of it exactly."""
    rng = np.random.default_rng(11)
    n, m = 12, 10
    M = rng.normal(size=(n, n))
    H = M @ M.T / n + 0.5 * np.eye(n)
    A = rng.normal(size=(m, n))
    b = mpcbench.get_solver(name)
    for k in range(4):
        lb, ub = -np.ones(m), np.ones(m)
        if k in (1, 2):
            lb[3] = ub[3] = 0.3 * k  # an equality row appears (and moves)
        qp = mpcbench.QP(H, rng.normal(size=n) * 4, A, lb, ub)
        assert_agrees(b.solve(qp), qp, reference_solution(qp), f"{name} step {k}")


@pytest.fixture(scope="module")
def recorded_sequences():
    """Consecutive MPC QPs recorded from a closed-loop run on the helix, for both presets."""
    from mpcbench.bench.qp import record_qps

    return {p: record_qps(150, p) for p in ("seed", "tuned")}


@pytest.mark.parametrize("preset", ["seed", "tuned"])
@pytest.mark.parametrize("name", EXACT)
def test_agrees_on_recorded_mpc_qps(name, preset, recorded_sequences):
    """The conformance bound on real MPC QPs (constraints active in many), through the update
    path with the cascade's shifted warm start."""
    seq = recorded_sequences[preset]
    assert seq.active_fraction > 0.3
    b = mpcbench.get_solver(name)
    x_prev = None
    for k, (qp, x_ref) in enumerate(zip(seq.qps, seq.reference, strict=True)):
        ws = None if x_prev is None else np.concatenate([x_prev[6:], np.zeros(6)])
        r = b.solve(qp, warm_start=ws)
        assert_agrees(r, qp, x_ref, f"{name} {preset} step {k}")
        x_prev = r.x


# ------------------------------------------------------------------ stage-structured QPs
# Backends that fail the certificate (or the time limit) on some of the stage QPs below, and
# what was measured (casadi 3.8.2, clarabel 0.11.1, highspy 1.16.1, osqp 1.1.3, piqp 0.7.0,
# proxsuite 0.8.0, qpalm 1.3.0). The 1e-6-scaled QPs (cases 0, 5, 10) have terms near 1e-6:
# solvers with absolute tolerances of 1e-8 stop there at relative residuals above 1e-3.
STAGE_FAILURES = {
    "clarabel": "inaccurate on case 0 (cost scaled by 1e-6)",
    "qpsolvers:clarabel": "inaccurate on case 0 (cost scaled by 1e-6)",
    "highs": "inaccurate on cases 0, 1, 6, 10, 11 (scaled by 1e-6 and 1e-3); case 5 cycles (2.3 "
             "million iterations in 3 s) until its time limit",
    "qpsolvers:highs": "inaccurate on cases 0, 1, 6, 10, 11; case 5 cycles until its time limit",
    "hpipm": "inaccurate on cases 0, 5, 10; iteration limit on 3, error (minimum step) on 8, 9, "
             "14: CasADi passes the infinite sides of one-sided bounds as +-1e4",
    "osqp": "inaccurate on cases 5, 10 (scaled by 1e-6)",
    "qpsolvers:osqp": "inaccurate on cases 5, 10 (scaled by 1e-6)",
    "piqp": "inaccurate on cases 0, 5 (scaled by 1e-6)",
    "qpsolvers:piqp": "inaccurate on case 0 (scaled by 1e-6)",
    "proxqp": "claims infeasible on the feasible cases 0, 5 (scaled by 1e-6)",
    "qpsolvers:proxqp": "claims infeasible on the feasible cases 0, 5, 10 (scaled by 1e-6)",
    "qpsolvers:qpalm": "inaccurate on case 5 (scaled by 1e-6)",
}
STAGE_SCALES = (1e-6, 1e-3, 1.0, 1e3, 1e6)


@pytest.fixture(scope="module")
def stage_cases():
    """15 optimal-control QPs with the stage structure: random stage sizes (states 1-4, inputs
    0-3, horizons 3-8), state-input cross terms in most, active state and input bounds, costs
    scaled by 1e-6 to 1e6; and three infeasible ones."""
    from mpcbench.core.problems import random_stage_qp

    rng = np.random.default_rng(20261221)
    qps = [random_stage_qp(rng, N=int(rng.integers(3, 9)), cost_scale=STAGE_SCALES[k % 5],
                           cross=k % 3 != 2) for k in range(15)]
    bad = [random_stage_qp(rng, N=5, infeasible=True, cost_scale=s) for s in (1e-3, 1.0, 1e3)]
    return [(qp, reference_solution(qp)) for qp in qps], bad


def _limited(name):
    """The backend with its library's own time limit, where it has one (a cycling solver must
    not hang the suite: HiGHS does on one case)."""
    return mpcbench.get_solver(name, **(solver_class(name).time_limit_options(2.0) or {}))


@pytest.mark.parametrize("name", EXACT)
def test_stage_qps_certified_answers_are_right(name, stage_cases):
    """Whatever a backend makes of a stage QP, an answer it is credited with (certified) has the
    reference's cost to 1e-5 relative, at every cost scale; and none claims a feasible point for
    an infeasible one."""
    cases, infeasible = stage_cases
    b = _limited(name)
    for k, (qp, x_ref) in enumerate(cases):
        r = b.solve(qp)
        if r.ok and r.certified:
            J = qp.cost(x_ref)
            assert abs(r.cost - J) <= 1e-5 * abs(J), (name, k, r.cost, J)
    for k, qp in enumerate(infeasible):
        r = b.solve(qp)
        assert not (r.ok and r.certified) and (not r.ok or r.violation > VTOL), (name, k)


@pytest.mark.parametrize("name", EXACT)
def test_stage_qps_are_solved(name, stage_cases):
    cases, _ = stage_cases
    b = _limited(name)
    failed = [f"#{k}: {r.status.value}" for k, (qp, _) in enumerate(cases)
              for r in (b.solve(qp),) if not (r.ok and r.certified)]
    if failed and name in STAGE_FAILURES:
        pytest.xfail(f"known: {STAGE_FAILURES[name]}; now: {', '.join(failed)}")
    assert not failed, f"{name}: {failed}"


def test_riccati_solves_every_stage_qp_by_its_interior_point(stage_cases):
    """The stage QPs' bounds are active, so the unconstrained recursion is never the answer:
    riccati's interior point must be the path taken, at every cost scale, and its answer is
    certified and the reference's; an infeasible stage QP is never reported solved, the
    interior point having tried (its reason, not a structure's, sends it to the fallback)."""
    from mpcbench_solvers.riccati_ import IPM_STATUS

    cases, infeasible = stage_cases
    b = mpcbench.get_solver("riccati")
    for k, (qp, x_ref) in enumerate(cases):
        r = b.solve(qp)
        assert r.extras["path"] == "ipm" and r.iterations >= 1, (k, r.extras)
        assert r.status is Status.OPTIMAL and r.certified, (k, r.certificate)
        J = qp.cost(x_ref)
        assert abs(r.cost - J) <= 1e-6 * abs(J), (k, STAGE_SCALES[k % 5], r.cost, J)
    for k, qp in enumerate(infeasible):
        r = b.solve(qp)
        assert not r.ok or r.violation > VTOL, k
        assert r.extras["path"] == "hpipm" \
            and r.extras["fallback_reason"] in IPM_STATUS.values(), (k, r.extras)


@pytest.mark.parametrize("name", [n for n in EXACT if solver_class(n).takes_stages])
def test_backends_that_take_stages_use_them(name, stage_cases):
    """The same stage QP without its stage structure is solved another way (riccati: by its
    fallback; hpipm: as a one-stage QP) to the same optimum, where both are certified."""
    cases, _ = stage_cases
    qp, _ = cases[2]
    plain = mpcbench.QP(qp.H, qp.g, qp.A, qp.lb, qp.ub)
    with_stages, without = _limited(name).solve(qp), _limited(name).solve(plain)
    if name == "riccati":
        assert with_stages.extras["path"] == "ipm" and without.extras["path"] == "hpipm"
        assert without.extras["fallback_reason"] == "the QP has no stages"
    if with_stages.certified and without.certified:
        assert with_stages.cost == pytest.approx(without.cost, rel=1e-6)
