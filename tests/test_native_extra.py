"""The native backends qpalm, highs and qpoases beyond the conformance suite
(tests/test_backends.py): nothing printed, the update paths and warm starts they declare,
their own option checks and the solver time qpoases reports beside its wall time. No
wall-clock thresholds."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp

import mpcbench
from mpcbench import OptionError, Status
from mpcbench.backends.registry import solver_class
from mpcbench.core.problems import random_qp, reference_solution, synthetic_mpc_qps

NEW = ["qpalm", "highs", "qpoases"]


def _need(name):
    if not solver_class(name).is_installed():
        pytest.skip(f"{name} not installed")


@pytest.mark.parametrize("name", NEW)
def test_nothing_is_printed(name):
    """Not a banner, not a log line, at the file descriptor, from setup, updates and a failure."""
    _need(name)
    code = ("import numpy as np, mpcbench\n"
            "from mpcbench.core.problems import infeasible_qp, synthetic_mpc_qps\n"
            f"b = mpcbench.get_solver({name!r})\n"
            "for qp in synthetic_mpc_qps(5, seed=1):\n"
            "    assert b.solve(qp).ok\n"
            "b.solve(infeasible_qp(np.random.default_rng(5)))\n"
            f"mpcbench.get_solver({name!r}).solve(synthetic_mpc_qps(1, seed=2)[0])\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""


@pytest.mark.bad_input
@pytest.mark.parametrize("name, option, value, needle", [
    ("qpalm", "factorization", "lu", r"option 'factorization' must be one of kkt, schur, auto"),
    ("qpalm", "eps_abs", -1.0, r"option 'eps_abs' must be finite and >= 0"),
    ("highs", "primal_feasibility_tolerance", 0.0,
     r"'primal_feasibility_tolerance' must be finite and > 0"),
    ("qpoases", "hessian_type", "indef", r"option 'hessian_type' must be one of unknown"),
    ("qpoases", "max_working_set_changes", -1,
     r"'max_working_set_changes' must be finite and >= 0"),
])
def test_option_ranges_are_checked(name, option, value, needle):
    _need(name)
    with pytest.raises(OptionError, match=needle):
        mpcbench.get_solver(name, **{option: value})


def _total_iterations(backend, qps, warm):
    backend.reset()
    total, x_prev = 0, None
    for qp in qps:
        ws = np.concatenate([x_prev[6:], np.zeros(6)]) if (warm and x_prev is not None) else None
        if not warm:
            backend.reset()
        r = backend.solve(qp, warm_start=ws)
        assert r.ok and r.status is Status.OPTIMAL
        total += r.iterations
        x_prev = r.x
    return total


def test_qpalm_warm_start_saves_iterations():
    """What `mpcbench solvers` says of qpalm: on consecutive MPC QPs of a closed loop, the
    shifted warm start cuts the iterations."""
    _need("qpalm")
    from mpcbench.bench.qp import record_qps

    qps = record_qps(60, "seed").qps
    b = mpcbench.get_solver("qpalm")
    assert _total_iterations(b, qps, warm=True) < _total_iterations(b, qps, warm=False)


def test_qpalm_and_highs_update_in_place():
    """The same solver object along a sequence of one structure; a new one for another."""
    rng = np.random.default_rng(4)
    for name, attr in (("qpalm", "_solver"), ("highs", "_h")):
        _need(name)
        b = mpcbench.get_solver(name)
        qp = random_qp(12, 20, rng)
        b.solve(qp)
        first = getattr(b, attr)
        qp2 = mpcbench.QP(qp.H, rng.normal(size=12), qp.A, qp.lb - 0.1, qp.ub + 0.1)
        r = b.solve(qp2)
        assert getattr(b, attr) is first
        x_ref = reference_solution(qp2)
        assert abs(r.cost - qp2.cost(x_ref)) <= 1e-6 * max(1.0, abs(qp2.cost(x_ref)))
        b.solve(random_qp(12, 20, rng, sparse=True))
        assert getattr(b, attr) is not first


def test_qpoases_hot_starts_and_reports_its_own_time():
    """After the first QP qpOASES hot-starts (few working-set changes on a nearby QP), and the
    solver time it reports is part of the wall time of the call."""
    _need("qpoases")
    qps = synthetic_mpc_qps(10, seed=5)
    b = mpcbench.get_solver("qpoases")
    results = [b.solve(qp) for qp in qps]
    for qp, r in zip(qps, results, strict=True):
        x_ref = reference_solution(qp)
        assert r.ok and abs(r.cost - qp.cost(x_ref)) <= 1e-6 * max(1.0, abs(qp.cost(x_ref)))
        assert 0.0 < r.extras["library_time"] <= r.solve_time <= r.wall_time
        assert not r.extras["cold_retry"]
    b.reset()
    cold = b.solve(qps[-1])
    again = b.solve(qps[-1])  # the same QP hot: the active set is already right
    assert again.iterations == 0 and not again.extras["cold_retry"]
    np.testing.assert_allclose(again.x, cold.x, atol=1e-9)


@pytest.mark.parametrize("opts", [{"bound_rows": False}, {"sparse": True},
                                  {"sparse": True, "bound_rows": False}],
                         ids=["rows", "sparse", "sparse-rows"])
def test_qpoases_layouts_agree(opts):
    """Bound rows as variable bounds or as rows, dense or sparse matrices: the same optimum,
    including a sparse QP whose bound rows change between two QPs of one structure_key."""
    _need("qpoases")
    rng = np.random.default_rng(8)
    b = mpcbench.get_solver("qpoases", **opts)
    qps = [random_qp(15, 25, rng), random_qp(15, 25, rng, sparse=True)]
    A = sp.csc_matrix(np.vstack([np.eye(3, 15), rng.normal(size=(4, 15))]))
    A2 = A.copy()
    A2.data[A2.indices == 0] *= 2.0  # same pattern, other values
    H = sp.csc_matrix(np.eye(15) * 2.0)
    for M in (A, A2):
        qps.append(mpcbench.QP(H, rng.normal(size=15), M, -np.ones(7), np.ones(7)))
    for qp in qps:
        x_ref = reference_solution(qp)
        r = b.solve(qp)
        assert r.ok and r.violation <= 1e-6
        assert abs(r.cost - qp.cost(x_ref)) <= 1e-6 * max(1.0, abs(qp.cost(x_ref)))


def test_highs_reports_infeasibility_and_recovers():
    _need("highs")
    from mpcbench.core.problems import infeasible_qp

    b = mpcbench.get_solver("highs")
    r = b.solve(infeasible_qp(np.random.default_rng(1)))
    assert r.status is Status.INFEASIBLE and r.x is None
    qp = random_qp(10, 20, np.random.default_rng(2))
    assert b.solve(qp).ok
