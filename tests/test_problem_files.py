"""External test sets: qpsolvers Problem files read without running code, and the benchmark."""

from __future__ import annotations

import io
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mpcbench.core.problems import synthetic_mpc_qps
from mpcbench.core.qpfile import load_qp_file
from mpcbench.errors import ProblemError


def _npy(array=None, *, payload: bytes | None = None) -> bytes:
    buf = io.BytesIO()
    if payload is None:
        np.lib.format.write_array(buf, np.asarray(array), allow_pickle=True)
    else:  # a hand-made object member: header, then the given pickle
        np.lib.format.write_array_header_1_0(buf, {"descr": "|O", "fortran_order": False,
                                                   "shape": ()})
        buf.write(payload)
    return buf.getvalue()


def _npz(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for k, v in members.items():
            z.writestr(f"{k}.npy", v)
    return path


class _CreatesAFile:
    def __init__(self, target: str) -> None:
        self.target = target

    def __reduce__(self):
        return (open, (self.target, "w"))


def test_a_qpsolvers_problem_file_round_trips(tmp_path):
    from mpcbench.core.conversions import to_qpsolvers_problem

    rng = np.random.default_rng(0)
    for k, qp in enumerate(synthetic_mpc_qps(3, seed=2)):
        p = tmp_path / f"p{k}.npz"
        to_qpsolvers_problem(qp).save(str(p))  # A, b, lb, ub absent: object arrays of None
        back = load_qp_file(p)
        for _ in range(3):
            x = rng.normal(size=qp.n)
            assert back.cost(x) == pytest.approx(qp.cost(x) - qp.offset, rel=1e-12, abs=1e-9)
            assert back.violation(x) == pytest.approx(qp.violation(x), abs=1e-12)


@pytest.mark.bad_input
def test_a_pickled_payload_is_refused_and_never_runs(tmp_path):
    target = tmp_path / "created-by-unpickling"
    payload = pickle.dumps(_CreatesAFile(str(target)))
    # the payload is dangerous: unpickling it creates the file
    proof = tmp_path / "proof"
    pickle.loads(pickle.dumps(_CreatesAFile(str(proof)))).close()
    assert proof.exists()
    d = tmp_path / "set"
    d.mkdir()
    _npz(d / "evil.npz", {"P": _npy(np.eye(2)), "q": _npy(np.zeros(2)), "G": _npy(payload=payload)})
    with pytest.raises(ProblemError, match=r"evil\.npz: member 'G': a pickled object naming "
                                           r"(builtins|io)\.open, not None"):
        load_qp_file(d / "evil.npz")
    assert not target.exists()
    r = subprocess.run([sys.executable, "-m", "mpcbench.cli", "bench-qp", "--problems", str(d)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "evil.npz" in r.stderr
    assert not target.exists() and r.stdout == ""


@pytest.mark.bad_input
@pytest.mark.parametrize("members,fragment", [
    ({"P": np.eye(2), "q": np.zeros(2), "G": np.array("text", dtype=object)},
     "holding something other than None"),
    ({"P": np.eye(2), "q": np.zeros(2), "extra": np.zeros(1)}, "expected only P, q"),
    ({"q": np.zeros(2)}, "expected the members P and q"),
    ({"P": np.eye(3), "q": np.zeros(2)}, "H must"),
    ({"P": np.eye(2) * (1 + 1j), "q": np.zeros(2)}, "member 'P': complex entries"),
    ({"P": np.eye(2), "q": np.array(["a", "b"])}, "member 'q': dtype <U1; expected real"),
])
def test_malformed_problem_files_are_one_line_errors(tmp_path, members, fragment):
    p = _npz(tmp_path / "bad.npz", {k: _npy(v) for k, v in members.items()})
    with pytest.raises(ProblemError, match=fragment) as exc:
        load_qp_file(p)
    assert str(exc.value).startswith(str(p)) and "\n" not in str(exc.value)


def test_bench_on_a_problem_directory(tmp_path):
    from mpcbench.bench.problems import SETTINGS, bench_problem_set, load_problem_set
    from mpcbench.core.conversions import to_qpsolvers_problem

    for k, qp in enumerate(synthetic_mpc_qps(4, seed=3)):
        to_qpsolvers_problem(qp).save(str(tmp_path / f"mpc_{k}.npz"))
    problems = load_problem_set(tmp_path)
    summary, per = bench_problem_set(problems, ["daqp", "osqp"])
    assert len(per) == 4 * 2 * len(SETTINGS)
    assert set(summary["setting"]) == set(SETTINGS)
    daqp = summary[summary["backend"] == "daqp"].set_index("setting")
    assert (daqp["success_rate"] == 1.0).all()
    # a success is a certificate within the setting's tolerance, every residual
    from mpcbench.backends.accuracy import PROFILES

    for row in per[per["success"]].itertuples():
        tol = PROFILES[row.setting]
        for res in ("primal", "dual", "gap"):
            r = getattr(row, res)
            assert r <= tol.eps_abs + tol.eps_rel * r / max(getattr(row, f"{res}_rel"), 1e-300)
    assert (summary["time_ratio"] >= 1.0).all() and (summary["dual_ratio"] >= 1.0).all()


def test_bound_rows_intersect_every_row_of_a_variable():
    """Rows with one entry become bounds on their variable: divided by the coefficient (sides
    swapped when it is negative), several rows on one variable intersected, checked against a
    plain loop over the rows."""
    import scipy.sparse as sp

    from mpcbench.core.conversions import BoundRows

    rng = np.random.default_rng(3)
    for trial in range(20):
        n, rows = 7, []
        for _ in range(12):
            if rng.random() < 0.3:  # a general row
                rows.append(rng.standard_normal(n) * (rng.random(n) < 0.5) + np.eye(n)[0])
                rows[-1][1] = 1.0
            else:
                r = np.zeros(n)
                r[rng.integers(n)] = rng.choice([-2.0, -1.0, 0.5, 3.0])
                rows.append(r)
        A = np.array(rows)
        lb, ub = -rng.random(len(rows)) * 5, rng.random(len(rows)) * 5
        lb[rng.random(len(rows)) < 0.2] = -np.inf
        br = BoundRows(sp.csc_matrix(A))
        lbx, ubx = br.bounds(lb, ub, n)
        want_lo, want_hi = np.full(n, -np.inf), np.full(n, np.inf)
        for i, r in enumerate(A):
            nz = np.flatnonzero(r)
            if len(nz) != 1:
                continue
            j, a = nz[0], r[nz[0]]
            lo, hi = sorted((lb[i] / a, ub[i] / a))
            want_lo[j], want_hi[j] = max(want_lo[j], lo), min(want_hi[j], hi)
        assert np.array_equal(lbx, want_lo) and np.array_equal(ubx, want_hi), trial
        assert set(br.general) == {i for i, r in enumerate(A) if np.count_nonzero(r) > 1}


def _header_claiming(shape: tuple[int, ...], data: bytes) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False,
                                               "shape": shape})
    return buf.getvalue() + data


@pytest.mark.bad_input
def test_damaged_or_oversized_problem_files_are_refused_before_allocating(tmp_path):
    def refused(name: str, members: dict[str, bytes], fragment: str, **kw) -> None:
        p = _npz(tmp_path / name, members)
        with pytest.raises(ProblemError, match=fragment) as exc:
            load_qp_file(p, **kw)
        assert str(exc.value).startswith(str(p)) and "\n" not in str(exc.value)

    P, q = _npy(np.eye(2)), _npy(np.zeros(2))
    # a header claiming 10^12 elements: refused from the header, nothing allocated
    refused("claims.npz", {"P": _header_claiming((10**6, 10**6), b"\0" * 64), "q": q},
            r"member 'P': its header claims shape \(1000000, 1000000\)")
    refused("short.npz", {"P": _header_claiming((2, 2), b"\0" * 8), "q": q}, "holds 8 bytes")
    # a member cut short inside a compressed archive
    good = tmp_path / "good.npz"
    with zipfile.ZipFile(good, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("P.npy", _npy(np.random.default_rng(0).normal(size=(40, 40))))
        z.writestr("q.npy", q)
    data = good.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[:200] + data[600:])
    with pytest.raises(ProblemError, match=r"cut\.npz: not a readable \.npz archive"):
        load_qp_file(cut)
    # more variables than the limit: refused before P is read
    refused("wide.npz", {"P": P, "q": _npy(np.zeros(30))}, "30 variables, more than "
            "--max-variables 20", max_variables=20)


def test_a_large_problem_has_sparse_bound_rows(tmp_path):
    import scipy.sparse as sp

    from mpcbench.core.qpfile import SPARSE_BOUND_ROWS

    n = SPARSE_BOUND_ROWS + 1
    p = _npz(tmp_path / "big.npz", {"P": _npy(np.eye(n)), "q": _npy(np.ones(n)),
                                    "lb": _npy(-np.ones(n)), "ub": _npy(np.ones(n))})
    qp = load_qp_file(p)
    assert sp.issparse(qp.A) and qp.A.shape == (n, n) and qp.A.nnz == n
    x = -np.ones(n)  # the optimum of 1/2 x'x + 1'x on the box
    assert qp.violation(x) == 0.0 and qp.violation(x - 0.5) == pytest.approx(0.5)


@pytest.mark.bad_input
@pytest.mark.parametrize("argv, needle", [
    (["--backends", ","], "--backends: expected comma-separated backend names, got ','"),
    (["--steps", "5", "--out", "{file}/o"], "--out {file}/o: cannot be created"),
    (["--steps", "5", "--export", "{file}/e"], "--export {file}/e: cannot be created"),
    (["--problems", "{tmp}", "--max-variables", "0"], "--max-variables"),
])
def test_bench_qp_arguments_are_checked_before_the_benchmark(tmp_path, argv, needle, capsys):
    from mpcbench.cli import main

    (tmp_path / "file").write_text("")
    fill = {"file": str(tmp_path / "file"), "tmp": str(tmp_path)}
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(["bench-qp", *(a.format(**fill) for a in argv)]))
    assert exc.value.code == 2
    out = capsys.readouterr()
    assert needle.format(**fill) in out.err.strip().splitlines()[-1] and out.out == ""
