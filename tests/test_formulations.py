"""The MPC posed once as an OCP, handed over condensed or sparse (issue 12, item 1)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mpcbench import get_solver
from mpcbench.control.cascade import make_mpc_smc
from mpcbench.control.mpc.analysis import condense
from mpcbench.control.mpc.builder import QPBuilder
from mpcbench.control.mpc.settings import MPCSettings
from mpcbench.errors import ParameterError
from mpcbench.model.references import make_reference
from mpcbench.simulation.simulate import simulate

HORIZONS = [(5, 5), (3, 1), (20, 5), (12, 12), (100, 5)]


def _exact():
    return get_solver("osqp", eps_abs=1e-12, eps_rel=1e-12, max_iter=100_000)


def _step(rng, scale=1.0):
    eta_e = rng.normal(size=6) * 0.3 * scale
    u_prev = rng.normal(size=6) * 0.5 * scale
    eta_d = np.r_[rng.normal(size=3), rng.normal(size=3) * 0.2]
    vd = rng.normal(size=6) * 0.5
    return eta_e, u_prev, eta_d, vd


def _settings(Np, Nc, preset):
    base = MPCSettings.tuned if preset == "tuned" else MPCSettings.seed
    return base(prediction_horizon=Np, control_horizon=Nc)


@pytest.mark.parametrize("preset", ["seed", "tuned"])
@pytest.mark.parametrize("Np,Nc", HORIZONS)
def test_condensed_form_is_the_textbook_condensing_of_the_ocp(Np, Nc, preset):
    rng = np.random.default_rng(Np * 31 + Nc)
    b = QPBuilder(_settings(Np, Nc, preset))
    for _ in range(3):
        args = _step(rng, scale=3.0)  # large enough that some velocity bounds relax
        qp = b.build(*args)
        H, g, A, lb, ub, offset = condense(b.pose(*args))
        scale = max(1.0, np.abs(H).max())
        assert np.abs(qp.H - H).max() <= 1e-12 * scale
        assert np.abs(qp.g - g).max() <= 1e-12 * max(1.0, np.abs(g).max())
        assert np.array_equal(qp.A, A)
        assert np.allclose(qp.lb, lb, rtol=0, atol=1e-12)
        assert np.allclose(qp.ub, ub, rtol=0, atol=1e-12)
        assert qp.offset == pytest.approx(offset, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("Np,Nc", HORIZONS)
def test_sparse_and_condensed_give_the_same_first_move_and_cost(Np, Nc):
    rng = np.random.default_rng(7 * Np + Nc)
    s = _settings(Np, Nc, "tuned")
    bc, bs = QPBuilder(s), QPBuilder(s, formulation="sparse")
    for _ in range(4):
        args = _step(rng, scale=2.0)
        qc, qs = bc.build(*args), bs.build(*args)
        assert qs.is_sparse and qs.n == 6 * Nc + 12 * Np and qs.m == 12 * Np + 12 * Nc
        # OSQP at tight tolerances with polishing: exact to rounding on both forms (DAQP, an
        # active-set method for strictly convex QPs, loses digits on the sparse form's
        # semidefinite H: up to 3.5e-7 in the first move here)
        rc, rs = _exact().solve(qc), _exact().solve(qs)
        assert rc.ok and rs.ok
        assert np.abs(rc.x[:6] - rs.x[:6]).max() <= 1e-8
        assert qs.cost(rs.x) == pytest.approx(qc.cost(rc.x), rel=1e-9, abs=1e-12)
        # the cost is J itself in both (no constant in the sparse form)
        ocp = bs.last_ocp
        assert qs.offset == 0.0
        assert ocp.cost(rc.x) == pytest.approx(qc.cost(rc.x), rel=1e-10, abs=1e-12)


def test_the_sparse_qp_states_follow_the_dynamics_and_its_cost_is_j():
    rng = np.random.default_rng(3)
    s = _settings(8, 3, "tuned")
    b = QPBuilder(s, formulation="sparse")
    args = _step(rng)
    qs = b.build(*args)
    ocp = b.last_ocp
    moves = rng.normal(size=18) * 0.1
    # the feasible point of these moves: states by the OCP's own rollout
    z = np.empty(qs.n)
    xs = ocp.rollout(moves)
    f = b._sparse
    for k in range(3):
        z[f._off_u[k]:f._off_u[k] + 6] = moves[6 * k:6 * k + 6]
    for k in range(1, 9):
        z[f._off_x[k]:f._off_x[k] + 12] = xs[k - 1]
    eq = qs.lb == qs.ub
    assert np.abs(qs.A @ z - qs.lb)[eq].max() <= 1e-12
    assert qs.cost(z) == pytest.approx(ocp.cost(moves), rel=1e-12)
    qc = QPBuilder(s).build(*args)
    assert qc.cost(moves) == pytest.approx(ocp.cost(moves), rel=1e-12)
    assert qs.violation(z) == pytest.approx(qc.violation(moves), abs=1e-12)


@pytest.mark.parametrize("Np,Nc", [(6, 2), (6, 6)])
def test_the_stage_structure_describes_the_sparse_qp(Np, Nc):
    qs = QPBuilder(_settings(Np, Nc, "tuned"), formulation="sparse").build(
        *_step(np.random.default_rng(0)))
    nx, nu = qs.stages
    assert len(nx) == Np + 1 and len(nu) == Np and nx[0] == 0
    assert sum(nx) + sum(nu) == qs.n
    A = sp.csr_matrix(qs.A)
    multi = np.flatnonzero(np.diff(A.indptr) > 1)
    assert multi.size == sum(nx[1:])  # the dynamics rows; every other row is a bound
    # stage k's dynamics rows touch only x_k, u_k and x_{k+1}, in stage order
    start = np.cumsum([0] + [a + b for a, b in zip(nx[:-1], nu, strict=True)])
    for k in range(Np):
        rows = multi[12 * k:12 * k + 12]
        cols = np.unique(A[rows].indices)
        assert cols.min() >= start[k] and cols.max() < start[k + 1] + nx[k + 1]
    assert QPBuilder(_settings(Np, Nc, "tuned")).build(*_step(np.random.default_rng(0))).stages \
        is None


def test_sparse_build_is_linear_in_the_horizon():
    nnz = {}
    for Np in (50, 100, 150):
        qs = QPBuilder(_settings(Np, 5, "tuned"), formulation="sparse").build(
            *_step(np.random.default_rng(1)))
        nnz[Np] = qs.A.nnz + qs.H.nnz
    assert nnz[150] - nnz[100] == nnz[100] - nnz[50]  # a constant number per stage


def test_the_trusted_sparse_path_gives_the_validated_qp():
    s = _settings(10, 4, "tuned")
    rng = np.random.default_rng(5)
    fast = QPBuilder(s, formulation="sparse", validate=False)
    slow = QPBuilder(s, formulation="sparse", validate=True)
    for _ in range(3):
        args = _step(rng)
        a, b = fast.build(*args), slow.build(*args)
        assert (a.A != b.A).nnz == 0 and np.array_equal(a.lb, b.lb) and np.array_equal(a.ub, b.ub)
        assert a.structure_key == b.structure_key
        assert a.stages == b.stages


def test_shift_moves_the_sparse_solution_one_stage():
    s = _settings(6, 3, "tuned")
    b = QPBuilder(s, formulation="sparse")
    qs = b.build(*_step(np.random.default_rng(2)))
    z = _exact().solve(qs).x
    w = b.shift(z)
    f = b._sparse
    assert np.array_equal(w[f._off_u[0]:f._off_u[0] + 6], z[f._off_u[1]:f._off_u[1] + 6])
    assert np.array_equal(w[f._off_u[2]:f._off_u[2] + 6], np.zeros(6))
    assert np.array_equal(w[f._off_x[1]:f._off_x[1] + 12], z[f._off_x[2]:f._off_x[2] + 12])
    assert np.array_equal(w[f._off_x[6]:], z[f._off_x[6]:])
    bc = QPBuilder(s)
    x = np.arange(18.0)
    assert np.array_equal(bc.shift(x), np.r_[x[6:], np.zeros(6)])


def test_sparse_closed_loop_flies_the_condensed_trajectory():
    ref = make_reference("helix")
    logs = {f: simulate(make_mpc_smc("tuned", "osqp", formulation=f,
                                     settings=_settings(20, 5, "tuned"), eps_abs=1e-12,
                                     eps_rel=1e-12, max_iter=100_000), ref, dt=0.001,
                        duration=0.6)
            for f in ("condensed", "sparse")}
    a, b = logs["condensed"], logs["sparse"]
    assert np.abs(a.state - b.state).max() <= 1e-6


@pytest.mark.bad_input
def test_formulation_is_checked():
    with pytest.raises(ParameterError, match="formulation must be one of"):
        QPBuilder(formulation="dense")
    with pytest.raises(ParameterError, match="needs an exact QP backend"):
        make_mpc_smc("tuned", "ssa", formulation="sparse")
    with pytest.raises(ParameterError, match="need the condensed formulation"):
        make_mpc_smc("tuned", "daqp", formulation="sparse", coordinates="shifted")


def test_riccati_is_exact_on_every_path():
    """The recursion's point where no bound is active, the interior point's where one is, the
    fallback's for a QP without stages or when the interior point stops short."""
    s = _settings(30, 30, "tuned")
    b = QPBuilder(s, formulation="sparse")
    rng = np.random.default_rng(11)
    paths = set()
    for scale in (0.01, 0.02, 3.0, 5.0):  # small errors: bounds inactive; large: active
        qs = b.build(*_step(rng, scale=scale))
        r = get_solver("riccati").solve(qs)
        ref = _exact().solve(qs)
        assert r.ok and r.violation <= 1e-9
        assert r.cost == pytest.approx(ref.cost, rel=1e-8, abs=1e-12)
        paths.add(r.extras["path"])
        if r.extras["path"] == "ipm":
            assert r.iterations >= 2
            short = get_solver("riccati", max_iter=1).solve(qs)  # stops short: the fallback
            assert short.extras["path"] == "hpipm" and short.ok
            assert short.cost == pytest.approx(ref.cost, rel=1e-6)
    assert paths == {"riccati", "ipm"}
    dense = QPBuilder(s).build(*_step(rng, scale=0.01))  # no stages: the fallback
    r = get_solver("riccati").solve(dense)
    assert r.ok and r.extras["path"] == "hpipm"


@pytest.mark.parametrize("Np, Nc", [(5, 5), (20, 5), (20, 20), (60, 60)])
def test_riccati_interior_point_matches_an_exact_solver_with_bounds_active(Np, Nc):
    """States and inputs at their bounds, several horizons: the interior point's optimum is the
    reference solver's (cost to 1e-8), within every bound, and certified. The first move is
    compared to 2e-3 only: the QP is flat along some directions (Clarabel's first move differs
    from OSQP's at 1e-12 by 1.4e-4 at N_c = 60, at a cost equal to 2e-12), and the interior
    point stops at a duality gap of 1e-8 relative to the objective's terms (scale-invariant), which
    leaves the first move 1.65e-3 off on one QP at N_p = 20, N_c = 5 (a relative gap of 1.3e-9)."""
    s = _settings(Np, Nc, "tuned")
    b = QPBuilder(s, formulation="sparse")
    rng = np.random.default_rng(Np + Nc)
    ipm = 0
    for _ in range(6):
        qs = b.build(*_step(rng, scale=4.0))
        r = get_solver("riccati").solve(qs)
        ref = _exact().solve(qs)
        ipm += r.extras["path"] == "ipm"
        # the interior point's primal test is relative to the terms its residuals sum
        assert r.ok and r.certificate.primal_rel <= 1e-8
        assert r.cost == pytest.approx(ref.cost, rel=1e-8, abs=1e-10)
        assert r.certified
        assert np.abs(r.x[:6] - ref.x[:6]).max() <= 2e-3 * max(1.0, np.abs(ref.x[:6]).max())
    assert ipm >= 3  # the bounds were active


@pytest.mark.bad_input
@pytest.mark.parametrize("option, value, needle", [("tol", 0.0, "'tol'"),
                                                   ("max_iter", 0, "'max_iter'")])
def test_riccati_interior_point_options_are_checked(option, value, needle):
    with pytest.raises(Exception, match=needle):
        get_solver("riccati", **{option: value})


@pytest.mark.bad_input
@pytest.mark.parametrize("fallback, needle", [("ssa", "exact QP backend"),
                                              ("riccati", "another exact QP backend")])
def test_riccati_fallback_is_checked(fallback, needle):
    with pytest.raises(Exception, match=needle):
        get_solver("riccati", fallback=fallback)


def test_riccati_warm_start_changes_the_path_not_the_answer():
    """From the shifted previous optimum (on its bounds) the interior point starts there and the
    recursion is skipped; a warm start on a bound for a QP whose optimum has none active still
    ends at that optimum; a warm start of the wrong size or not finite is ignored."""
    s = _settings(40, 40, "tuned")
    b = QPBuilder(s, formulation="sparse")
    rng = np.random.default_rng(5)
    args = _step(rng, scale=4.0)
    first = b.build(*args)
    x1 = get_solver("riccati").solve(first).x
    nxt = b.build(*_step(rng, scale=3.0))
    cold, warm = get_solver("riccati").solve(nxt), get_solver("riccati").solve(
        nxt, warm_start=b.shift(x1))
    assert warm.extras["path"] == "ipm"
    assert warm.cost == pytest.approx(cold.cost, rel=1e-8)
    calm = b.build(*_step(rng, scale=0.01))  # no bound active at its optimum
    ref = get_solver("riccati").solve(calm)
    assert ref.extras["path"] == "riccati"
    r = get_solver("riccati").solve(calm, warm_start=b.shift(x1))
    assert r.extras["path"] == "ipm" and r.cost == pytest.approx(ref.cost, rel=1e-8, abs=1e-10)
    for bad in (np.zeros(3), np.full(calm.n, np.nan)):
        r = get_solver("riccati").solve(calm, warm_start=bad)
        assert r.extras["path"] == "riccati" and r.cost == pytest.approx(ref.cost, rel=1e-12)


def test_riccati_keeps_its_multipliers_for_the_next_warm_started_step():
    """Along a drifting sequence of bounded QPs (each warm-started from the previous optimum,
    shifted), one backend starts its interior point from its last multipliers too: the same
    optima, fewer iterations than fresh backends given the same primal warm starts; reset()
    forgets them."""
    s = _settings(30, 30, "tuned")
    b = QPBuilder(s, formulation="sparse")
    rng = np.random.default_rng(8)
    eta_e, u_prev, eta_d, vd = _step(rng, scale=4.0)
    drift = rng.normal(size=6) * 0.02
    kept = get_solver("riccati")
    x = None
    iters = {"kept": 0, "fresh": 0}
    for t in range(8):
        qp = b.build(eta_e + t * drift, u_prev, eta_d, vd)
        warm = None if x is None else b.shift(x)
        r, f = kept.solve(qp, warm_start=warm), get_solver("riccati").solve(qp, warm_start=warm)
        ref = _exact().solve(qp)
        for res in (r, f):
            assert res.ok and res.extras["path"] == "ipm"
            assert res.cost == pytest.approx(ref.cost, rel=1e-8, abs=1e-10)
        if t:
            iters["kept"] += r.iterations
            iters["fresh"] += f.iterations
        x = r.x
    assert iters["kept"] < iters["fresh"], iters
    kept.reset()
    assert kept.solve(qp, warm_start=b.shift(x)).iterations == \
        get_solver("riccati").solve(qp, warm_start=b.shift(x)).iterations


def test_riccati_flies_a_long_horizon_without_a_failed_solve():
    """The tuned cascade at N_c = N_p = 200 on the sparse form, 2 s of the helix: no step's solve
    fails. Here the interior point once stepped exactly onto the boundary (its fraction to the
    boundary 1 - mu rounded to 1.0 at mu below 1e-16), a slack became 0 and it divided by
    zero."""
    ctrl = make_mpc_smc("tuned", "riccati", formulation="sparse",
                        settings=_settings(200, 200, "tuned"))
    log = simulate(ctrl, make_reference("helix"), duration=2.0, dt=0.001)
    assert log.failure_messages == []


def test_riccati_compiles_its_kernels_when_made_not_in_a_step():
    """Making the backend compiles (or loads) every kernel for the argument types its solves
    use, so that a closed loop adds no compilation inside a timed step (a study's warm-up at
    the smallest horizon may never reach the interior point). In a fresh process: in this one
    earlier tests have compiled them already."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent("""
        import sys
        from mpcbench import get_solver
        from mpcbench.backends.riccati import lq_factor, lq_solve
        from mpcbench.backends.stage_ipm import solve_box_qp
        from mpcbench.backends.stage_layout import gather_tagged, place_bounds
        from mpcbench.control.cascade import make_mpc_smc
        from mpcbench.control.mpc.settings import MPCSettings
        from mpcbench.model.references import make_reference
        from mpcbench.simulation.simulate import simulate

        backend = get_solver("riccati")
        kernels = (solve_box_qp, lq_factor, lq_solve, place_bounds, gather_tagged)
        before = [len(k.signatures) for k in kernels]
        s = MPCSettings.tuned(prediction_horizon=30, control_horizon=30)
        ctrl = make_mpc_smc("tuned", backend, formulation="sparse", settings=s)
        simulate(ctrl, make_reference("helix"), duration=0.3, dt=0.001)
        print(before, [len(k.signatures) for k in kernels])
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split("\n")[-2] == "[1, 1, 1, 1, 1] [1, 1, 1, 1, 1]", r.stdout


@pytest.mark.parametrize("change, reason", [
    ("H", "H couples different stages"),
    ("A", "dynamics rows touch another stage"),
    ("I", "does not enter its dynamics rows as -I"),
])
def test_riccati_hands_a_qp_without_lq_stages_to_its_fallback(change, reason):
    """Stages that are not an LQ problem: a cost coupling two stages, a dynamics row reaching
    another stage, a next state that does not enter as -I. The fallback solves the QP and the
    answer says why (here Clarabel: the default, HPIPM, needs the stage structure too)."""
    from mpcbench.core.qp import QP

    qs = QPBuilder(_settings(4, 4, "tuned"), formulation="sparse").build(
        *_step(np.random.default_rng(3), scale=0.01))
    H, A = sp.lil_matrix(qs.H_csc), sp.lil_matrix(qs.A_csc)
    x1, x2 = 6, 6 + 18  # a state of stage 1 and one of stage 2
    row0 = int(np.flatnonzero(np.abs(qs.A_csc[:, x1].toarray().ravel()) == 1.0)[0])
    if change == "H":
        H[x1, x2] = H[x2, x1] = 1e-3
    elif change == "A":
        A[row0, x2] = 0.5
    else:
        A[row0, x1] = -2.0
    qp = QP(sp.csc_matrix(H), qs.g, sp.csc_matrix(A), qs.lb, qs.ub, stages=qs.stages)
    r = get_solver("riccati", fallback="clarabel").solve(qp)
    assert r.extras["path"] == "clarabel" and reason in r.extras["fallback_reason"]
    assert r.ok and r.cost == pytest.approx(_exact().solve(qp).cost, rel=1e-6, abs=1e-9)


def test_riccati_never_reports_an_infeasible_stage_qp_solved():
    """The first increment held at zero and the next state's velocities bounded away from the
    previous command: no point satisfies the QP. The interior point does not converge, the
    fallback gets it, and no usable point is claimed."""
    from mpcbench.core.conversions import BoundRows
    from mpcbench.core.qp import QP

    b = QPBuilder(_settings(20, 20, "tuned"), formulation="sparse")
    qp = b.build(*_step(np.random.default_rng(1)))
    lb, ub = qp.lb.copy(), qp.ub.copy()
    br = BoundRows(qp.A_csc)
    for r, c, a in zip(br.rows, br.cols, br.coef, strict=True):
        if c < 6:  # u_0 = 0
            lb[r] = ub[r] = 0.0
        elif 12 <= c < 18:  # x_1's velocities in [10, 11], the previous command near zero
            lb[r], ub[r] = sorted((10.0 * a, 11.0 * a))
    bad = QP(qp.H, qp.g, qp.A, lb, ub, stages=qp.stages)
    r = get_solver("riccati").solve(bad)
    assert not r.ok and r.extras["path"] == "hpipm"
