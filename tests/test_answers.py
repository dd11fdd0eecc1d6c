"""Every answer is checked by the problem's own violation, and failures keep their messages.

The QP type refuses problems no backend should receive (rows that can never hold, entries
that are not real numbers, an indefinite H). No test depends on wall-clock thresholds.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import mpcbench
import mpcbench.core.qp as qp_module
from mpcbench import ProblemError
from mpcbench.control.cascade import mpc_qp
from mpcbench.control.mpc import MPCSettings, QPBuilder
from mpcbench.model.references import Helix

I2 = np.eye(2)
BASE = {"H": I2, "g": [0.0, 0.0], "A": I2, "lb": [0.0, 0.0], "ub": [1.0, 1.0]}


# ------------------------------------------------------------------ what a QP refuses
@pytest.mark.parametrize("lb, ub, name", [
    ([np.inf, 0.0], [np.inf, 1.0], r"lb\[0\] = \+inf"),
    ([0.0, -np.inf], [1.0, -np.inf], r"ub\[1\] = -inf"),
])
def test_a_row_that_can_never_hold_is_refused(lb, ub, name):
    with pytest.raises(ProblemError, match=name):
        mpcbench.QP(I2, [0.0, 0.0], I2, lb, ub)
    with pytest.raises(ProblemError, match=name):
        mpcbench.QP(sp.csc_matrix(I2), [0.0, 0.0], sp.csc_matrix(I2), lb, ub)


def test_free_and_one_sided_rows_are_still_accepted():
    qp = mpcbench.QP(I2, [0.0, 0.0], I2, [-np.inf, 0.0], [np.inf, np.inf])
    assert qp.m == 2 and qp.violation(np.array([5.0, 0.0])) == 0.0


@pytest.mark.parametrize("field, make", [
    ("H", lambda a: {"H": a * (1 + 0j)}),
    ("g", lambda a: {"g": [1j, 0.0]}),
    ("A", lambda a: {"A": a * 1j}),
    ("A", lambda a: {"A": sp.csc_matrix(a * 1j)}),
    ("lb", lambda a: {"lb": np.array([0.0, 0.0]) + 0j}),
    ("ub", lambda a: {"ub": [1.0 + 0j, 1.0]}),
])
def test_complex_entries_are_refused_not_cast(field, make):
    args = BASE | make(I2)
    with pytest.raises(ProblemError, match=rf"^{field} must .*(complex|real entries)"):
        mpcbench.QP(**args)


@pytest.mark.parametrize("field, value", [
    ("g", ["1", "2"]), ("g", "12"), ("H", [["1", "0"], ["0", "1"]]), ("lb", ["0", "0"]),
    ("ub", np.array([b"1", b"1"])), ("A", [["1", "0"], ["0", "1"]]),
])
def test_strings_are_refused_not_parsed(field, value):
    args = BASE | {field: value}
    with pytest.raises(ProblemError, match=rf"^{field} must be an array of real numbers"):
        mpcbench.QP(**args)


@pytest.mark.parametrize("field, value", [
    ("H", [[1.0, 0.0], [0.0]]), ("A", [[1.0, 0.0], [1.0]]), ("g", [1.0, [2.0, 3.0]]),
    ("lb", [0.0, [0.0]]), ("g", np.array([1.0, None], dtype=object)),
])
def test_ragged_and_object_arrays_are_refused(field, value):
    args = BASE | {field: value}
    with pytest.raises(ProblemError, match=rf"^{field} must be a"):
        mpcbench.QP(**args)


@pytest.mark.parametrize("offset", ["1.0", 1j])
def test_an_offset_that_is_not_a_real_number_is_refused(offset):
    with pytest.raises(ProblemError, match="offset must be a real number"):
        mpcbench.QP(I2, [0.0, 0.0], offset=offset)


def test_integer_and_list_input_is_still_converted():
    qp = mpcbench.QP([[2, 0], [0, 2]], [1, 1], [[1, 0]], [0], [1], offset=np.float32(0.5))
    assert qp.H.dtype == qp.g.dtype == qp.A.dtype == qp.lb.dtype == np.float64
    assert qp.offset == 0.5


@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
@pytest.mark.parametrize("eigenvalues", [(1.0, -1.0), (4.0, -1e-3), (1.0, 2.0, -5.0)])
def test_an_indefinite_H_is_refused(eigenvalues, sparse):
    n = len(eigenvalues)
    Q = np.linalg.qr(np.random.default_rng(0).standard_normal((n, n)))[0]
    H = Q @ np.diag(eigenvalues) @ Q.T
    H = 0.5 * (H + H.T)
    with pytest.raises(ProblemError, match=r"H must be positive semi-definite.*smallest eigen"):
        mpcbench.QP(sp.csc_matrix(H) if sparse else H, np.zeros(n))


@pytest.mark.parametrize("H", [np.zeros((3, 3)), np.diag([1.0, 0.0, 2.0]),
                               np.diag([1.0, 1.0, -1e-10]), np.ones((3, 3))],
                         ids=["zero", "singular", "within-tolerance", "rank-one"])
def test_a_positive_semi_definite_H_is_accepted(H):
    assert mpcbench.QP(H, np.ones(3)).n == 3
    assert mpcbench.QP(sp.csc_matrix(H), np.ones(3)).n == 3


def test_the_mpc_qps_are_convex_and_the_trusted_path_skips_every_check(monkeypatch):
    calls = []
    check = qp_module._check_convex
    monkeypatch.setattr(qp_module, "_check_convex", lambda H, n: calls.append(n) or check(H, n))
    for preset in ("seed", "tuned"):
        mpc_qp(np.zeros(12), Helix(), 0.0, preset=preset)  # validating constructor: convex
    assert calls == [30, 30]
    builder = QPBuilder(MPCSettings.tuned(), validate=False)
    qps = [builder.build(np.full(6, 0.1 * k), np.zeros(6), np.zeros(6), np.ones(6))
           for k in range(4)]
    assert len(calls) == 3  # the first QP of the builder only
    assert all(q.A is qps[0].A for q in qps)
