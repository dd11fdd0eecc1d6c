"""The velocity-loop MPC (QP builder) and the MPC-SMC cascade."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.signal import cont2discrete

import mpcbench
from mpcbench import QP, ParameterError
from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.registry import solver_class
from mpcbench.control.cascade import MPCSMC, PRESETS, make_mpc_smc
from mpcbench.control.mpc.analysis import augmented_model, closed_loop_poles, prediction_matrices
from mpcbench.control.mpc.builder import QPBuilder, discretise, kinematics_jacobians
from mpcbench.control.mpc.settings import MPCSettings
from mpcbench.model.kinematics import euler_rate_matrix, flat_attitude, rotation_matrix
from mpcbench.model.references import Helix
from mpcbench.model.smc import SMCGains
from mpcbench.simulation.simulate import ExitStatus, simulate

EXACT = [n for n in mpcbench.available_solvers() if solver_class(n).kind is Kind.EXACT_QP]
FAST_EXACT = "daqp" if "daqp" in EXACT else (EXACT[0] if EXACT else None)
SETTINGS = [MPCSettings.seed(), MPCSettings.tuned(),
            MPCSettings(prediction_horizon=9, control_horizon=3)]
IDS = ["seed", "tuned", "np9-nc3"]


def random_point(rng):
    """A random linearisation point (eta_d, vartheta_d), tilts well below 90 degrees."""
    eta_d = np.r_[rng.normal(size=3) * 5, rng.uniform(-0.6, 0.6, 2), rng.uniform(-math.pi, math.pi)]
    vartheta_d = np.r_[rng.normal(size=3) * 3, rng.normal(size=3)]
    return eta_d, vartheta_d


def build_random(settings, rng, **kw):
    b = QPBuilder(settings, **kw)
    eta_d, vd = random_point(rng)
    eta_e, u_prev = rng.normal(size=6), rng.normal(size=6) * 0.5
    return b, b.build(eta_e, u_prev, eta_d, vd), np.r_[eta_e, u_prev]


# ------------------------------------------------------------------ model
def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    for _ in range(5):
        eta_d, vd = random_point(rng)
        Ac, Bc = kinematics_jacobians(eta_d, vd)

        def f(eta, vd=vd):
            return np.r_[rotation_matrix(*eta[3:]) @ vd[:3],
                         euler_rate_matrix(eta[3], eta[4]) @ vd[3:]]

        J = np.zeros((6, 6))
        for i in range(6):
            h = np.zeros(6)
            h[i] = 1e-6
            J[:, i] = (f(eta_d + h) - f(eta_d - h)) / 2e-6
        np.testing.assert_allclose(Ac, J, atol=1e-7)
        np.testing.assert_allclose(Bc[:3, :3], rotation_matrix(*eta_d[3:]), atol=1e-15)
        np.testing.assert_allclose(Bc[3:, 3:], euler_rate_matrix(eta_d[3], eta_d[4]), atol=1e-15)
        assert np.all(Bc[:3, 3:] == 0) and np.all(Bc[3:, :3] == 0)


@pytest.mark.parametrize("ts", [0.01, 0.2, 3.0])  # 3 s exercises scaling and squaring
def test_zoh_matches_scipy(ts):
    rng = np.random.default_rng(1)
    for _ in range(5):
        Ac, Bc = kinematics_jacobians(*random_point(rng))
        A, B = discretise(Ac, Bc, ts)
        A2, B2, *_ = cont2discrete((Ac, Bc, np.eye(6), np.zeros((6, 6))), ts, method="zoh")
        M = np.zeros((12, 12))
        M[:6, :6], M[:6, 6:] = Ac, Bc
        E = expm(M * ts)
        scale = max(1.0, np.abs(A2).max(), np.abs(B2).max())
        np.testing.assert_allclose(A, A2, atol=1e-13 * scale)
        np.testing.assert_allclose(B, B2, atol=1e-13 * scale)
        np.testing.assert_allclose(A, E[:6, :6], atol=1e-13 * scale)
        np.testing.assert_allclose(B, E[:6, 6:], atol=1e-13 * scale)
        A3, _B3 = discretise(Ac, Bc, ts, "expm")
        np.testing.assert_allclose(A, A3, atol=1e-13 * scale)


def test_builder_uses_the_linearised_discretised_model():
    rng = np.random.default_rng(2)
    b = QPBuilder(MPCSettings.seed())
    eta_d, vd = random_point(rng)
    b.build(np.zeros(6), np.zeros(6), eta_d, vd)
    A, B = discretise(*kinematics_jacobians(eta_d, vd), 0.01, "expm")
    np.testing.assert_allclose(b.A, A, atol=1e-15)
    np.testing.assert_allclose(b.B, B, atol=1e-15)


@pytest.mark.parametrize("settings", SETTINGS, ids=IDS)
def test_prediction_matrices_reproduce_a_forward_simulation(settings):
    rng = np.random.default_rng(3)
    Np, Nc = settings.prediction_horizon, settings.control_horizon
    for _ in range(3):
        Ac, Bc = kinematics_jacobians(*random_point(rng))
        A, B = discretise(Ac, Bc, settings.sample_time)
        Psi, Theta = prediction_matrices(A, B, Np, Nc)
        assert Psi.shape == (6 * Np, 12) and Theta.shape == (6 * Np, 6 * Nc)
        At, Bt, Ct = augmented_model(A, B)
        xi = rng.normal(size=12)
        dU = rng.normal(size=6 * Nc)
        x, Y = xi.copy(), []
        for k in range(Np):
            du = dU[6 * k:6 * k + 6] if k < Nc else np.zeros(6)  # held at zero increment after Nc
            x = At @ x + Bt @ du
            Y.append(Ct @ x)
        np.testing.assert_allclose(Psi @ xi + Theta @ dU, np.concatenate(Y), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("settings", SETTINGS, ids=IDS)
def test_qp_matrices_equal_the_explicit_construction(settings):
    rng = np.random.default_rng(4)
    b, qp, xi = build_random(settings, rng)
    Psi, Theta = prediction_matrices(b.A, b.B, b.Np, b.Nc)
    Qbar = np.kron(np.eye(b.Np), np.diag(settings.q))
    Rbar = np.kron(np.eye(b.Nc), np.diag(settings.r))
    H = 2 * (Theta.T @ Qbar @ Theta + Rbar)
    g = 2 * Theta.T @ Qbar @ Psi @ xi
    offset = xi @ Psi.T @ Qbar @ Psi @ xi
    np.testing.assert_allclose(qp.H, H, rtol=1e-12, atol=1e-12 * np.abs(H).max())
    np.testing.assert_allclose(qp.g, g, rtol=1e-12, atol=1e-12 * np.abs(g).max())
    assert qp.offset == pytest.approx(offset, rel=1e-12)
    assert np.array_equal(qp.H, qp.H.T)
    assert qp.n == 6 * b.Nc and qp.m == 12 * b.Nc


@pytest.mark.parametrize("settings", SETTINGS, ids=IDS)
def test_cost_equals_the_seeds_J_by_explicit_summation(settings):
    rng = np.random.default_rng(5)
    b, qp, xi = build_random(settings, rng)
    At, Bt, _ = augmented_model(b.A, b.B)
    Q, R = np.diag(settings.q), np.diag(settings.r)
    for scale in (0.0, 0.1, 1.0, 10.0):
        x = rng.normal(size=qp.n) * scale
        J, s = 0.0, xi.copy()
        for i in range(b.Np):
            du = x[6 * i:6 * i + 6] if i < b.Nc else np.zeros(6)
            if i < b.Nc:
                J += du @ R @ du
            s = At @ s + Bt @ du
            J += s[:6] @ Q @ s[:6]
        assert qp.cost(x) == pytest.approx(J, rel=1e-10, abs=1e-10)
        assert qp.cost(x) >= 0


def test_seed_qp_has_30_variables_and_60_rows():
    qp = QPBuilder(MPCSettings.seed()).build(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6))
    assert (qp.n, qp.m) == (30, 60)
    assert isinstance(qp, QP) and not qp.is_sparse


# ------------------------------------------------------------ optimum
@pytest.mark.parametrize("settings", SETTINGS, ids=IDS)
def test_unconstrained_optimum_is_the_closed_form(settings):
    rng = np.random.default_rng(6)
    b, qp, xi = build_random(settings, rng)
    x_star = -np.linalg.solve(qp.H, qp.g)
    np.testing.assert_allclose(qp.unconstrained_minimiser(), x_star, rtol=1e-10, atol=1e-12)
    # the closed form of the textbook: dU* = -(Theta' Qbar Theta + Rbar)^-1 Theta' Qbar Psi xi
    Psi, Theta = prediction_matrices(b.A, b.B, b.Np, b.Nc)
    Qbar, Rbar = b.Qbar, b.Rbar
    x_tb = -np.linalg.solve(Theta.T @ Qbar @ Theta + Rbar, Theta.T @ Qbar @ Psi @ xi)
    np.testing.assert_allclose(x_star, x_tb, rtol=1e-8, atol=1e-10)
    # gradient vanishes there and the cost is lowest there
    np.testing.assert_allclose(qp.H @ x_star + qp.g, 0, atol=1e-8 * max(1, np.abs(qp.g).max()))
    for _ in range(5):
        assert qp.cost(x_star + rng.normal(size=qp.n) * 1e-3) > qp.cost(x_star)


@pytest.mark.skipif(FAST_EXACT is None, reason="no exact QP backend installed")
def test_loose_bounds_qp_solved_exactly_gives_the_closed_form():
    rng = np.random.default_rng(7)
    s = MPCSettings.seed(velocity_bound=1e6, increment_bound=1e6)
    _b, qp, _xi = build_random(s, rng)
    x_star = -np.linalg.solve(qp.H, qp.g)
    assert qp.violation(x_star) == 0
    res = mpcbench.get_solver(FAST_EXACT).solve(qp)
    assert res.ok
    np.testing.assert_allclose(res.x, x_star, atol=1e-6 * max(1.0, np.abs(x_star).max()))


# ------------------------------------------------------------ constraints
def test_constraint_rows_are_cumulative_sums_then_identity():
    s = MPCSettings.seed()
    b = QPBuilder(s)
    Nc = s.control_horizon
    A = b.A_inq
    assert A.shape == (12 * Nc, 6 * Nc)
    for i in range(Nc):
        for j in range(Nc):
            blk = A[6 * i:6 * i + 6, 6 * j:6 * j + 6]
            np.testing.assert_array_equal(blk, np.eye(6) if j <= i else np.zeros((6, 6)))
    np.testing.assert_array_equal(A[6 * Nc:], np.eye(6 * Nc))
    rng = np.random.default_rng(8)
    x = rng.normal(size=6 * Nc)
    u_prev = rng.normal(size=6)
    cum = u_prev + np.cumsum(x.reshape(Nc, 6), axis=0)
    np.testing.assert_allclose((A @ x)[:6 * Nc] + np.tile(u_prev, Nc), cum.ravel())


def test_bounds_follow_the_previous_input():
    s = MPCSettings.seed(velocity_bound=(6, 6, 6, 3, 3, 3),
                         increment_bound=(1, 1, 1, 0.5, 0.5, 0.5))
    Nc = s.control_horizon
    vb, db = np.array(s.velocity_bound), np.array(s.increment_bound)
    b = QPBuilder(s)
    rng = np.random.default_rng(9)
    for _ in range(3):
        u_prev = rng.uniform(-1, 1, 6)
        vd = rng.normal(size=6)
        qp = b.build(np.zeros(6), u_prev, np.zeros(6), vd)
        np.testing.assert_allclose(qp.lb[:6 * Nc], np.tile(-vb - u_prev, Nc))
        np.testing.assert_allclose(qp.ub[:6 * Nc], np.tile(vb - u_prev, Nc))
        np.testing.assert_allclose(qp.lb[6 * Nc:], np.tile(-db, Nc))
        np.testing.assert_allclose(qp.ub[6 * Nc:], np.tile(db, Nc))
        # bounds on the absolute command vartheta_d + vartheta_e
        bc = QPBuilder(s.replace(bound_on="command"))
        qpc = bc.build(np.zeros(6), u_prev, np.zeros(6), vd)
        np.testing.assert_allclose(qpc.lb[:6 * Nc], np.tile(-vb - vd - u_prev, Nc))
        np.testing.assert_allclose(qpc.ub[:6 * Nc], np.tile(vb - vd - u_prev, Nc))
        # x feasible <=> every planned command within the bounds
        x = rng.uniform(-0.2, 0.2, 6 * Nc)
        cmd = vd + u_prev + np.cumsum(x.reshape(Nc, 6), axis=0)
        assert (qpc.violation(x) == 0) == bool(np.all(np.abs(cmd) <= vb))


def test_bounds_stay_feasible_when_the_previous_command_is_outside():
    s = MPCSettings.seed(bound_on="command")
    b = QPBuilder(s)
    vb, db = np.array(s.velocity_bound), np.array(s.increment_bound)
    vd = np.zeros(6)
    vd[0] = 8.5  # previous command 8.5 m/s > 6 m/s along x
    vd[4] = -4.2  # and -4.2 rad/s < -3 rad/s about y
    qp = b.build(np.zeros(6), np.zeros(6), np.zeros(6), vd)
    assert np.all(qp.lb <= qp.ub)
    # row i admits the fastest return u_prev -+ (i + 1) increment_bound, no more
    np.testing.assert_allclose(qp.ub[0:30:6], [-1.0, -2.0, -2.5, -2.5, -2.5])
    np.testing.assert_allclose(qp.lb[0:30:6], -vb[0] - vd[0])
    np.testing.assert_allclose(qp.lb[4:30:6], [0.5, 1.0, 1.2, 1.2, 1.2])
    np.testing.assert_allclose(qp.ub[4:30:6], vb[4] - vd[4])
    # the fastest return (full increments towards the bounds) is feasible
    x = np.zeros(qp.n)
    x[0::6] = -db[0]
    x[4::6] = db[4]
    assert qp.violation(x) == 0
    # other channels keep their bounds
    for ch in (1, 2, 3, 5):
        np.testing.assert_allclose(qp.ub[ch:30:6], vb[ch])
        np.testing.assert_allclose(qp.lb[ch:30:6], -vb[ch])
    if FAST_EXACT is not None:
        res = mpcbench.get_solver(FAST_EXACT).solve(qp)
        assert res.ok


def test_trusted_fast_path_gives_the_same_qp():
    rng = np.random.default_rng(10)
    eta_d, vd = random_point(rng)
    args = (rng.normal(size=6), rng.normal(size=6), eta_d, vd)
    checked = QPBuilder(MPCSettings.tuned(), validate=True).build(*args)
    fast_builder = QPBuilder(MPCSettings.tuned(), validate=False)
    fast_builder.build(*args)  # the first one is validated
    fast = fast_builder.build(*args)
    assert type(fast) is QP
    slots = [s for s in QP.__slots__ if s != "__dict__"]
    for name in slots:
        a, b = getattr(checked, name), getattr(fast, name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name
        else:
            assert a == b and type(a) is type(b), name
    assert vars(fast) == {}  # nothing else set: cached properties still work
    assert fast.structure_key == checked.structure_key
    # a non-finite build goes through the validating constructor, which raises
    with pytest.raises(mpcbench.ProblemError):
        fast_builder.build(np.full(6, np.nan), np.zeros(6), eta_d, vd)


# ------------------------------------------------------------- settings
def test_presets_carry_the_seeds_numbers():
    s = MPCSettings.seed()
    assert (s.prediction_horizon, s.control_horizon, s.sample_time) == (5, 5, 0.01)
    assert s.q == (10.0, 10.0, 10.0, 1.0, 1.0, 1.0) and s.r == (0.1,) * 6
    assert s.rate_command and s.bound_on == "error"
    t = MPCSettings.tuned()
    assert t.n_variables == 30 and t.n_rows == 60
    assert MPCSettings.tuned(prediction_horizon=50).prediction_horizon == 50
    assert PRESETS["seed"].mpc == s and PRESETS["seed"].gains == SMCGains.seed()
    assert PRESETS["tuned"].mpc == t and PRESETS["tuned"].gains == SMCGains.tuned()


@pytest.mark.parametrize("field, value", [
    ("prediction_horizon", 0), ("prediction_horizon", 2.5), ("control_horizon", 0),
    ("control_horizon", 6),  # > prediction_horizon
    ("sample_time", 0.0), ("sample_time", float("nan")), ("sample_time", "fast"),
    ("q", (1, 2, 3)), ("q", -1.0), ("r", 0.0), ("r", (1, 1, 1, 1, 1, float("inf"))),
    ("velocity_bound", 0.0), ("velocity_bound", float("nan")), ("increment_bound", -1.0),
    ("bound_on", "absolute"), ("discretisation", "euler"), ("rate_command", "yes"),
    ("attitude_reference", "measured"), ("velocity_frame", "body"),
])
def test_settings_validation_names_the_field(field, value):
    with pytest.raises(ParameterError, match=field):
        MPCSettings(**{field: value})


def test_settings_accept_scalars_and_infinite_bounds():
    s = MPCSettings(r=2, velocity_bound=math.inf)
    assert s.r == (2.0,) * 6 and s.velocity_bound == (math.inf,) * 6
    qp = QPBuilder(s).build(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6))
    assert np.all(np.isinf(qp.ub[:30]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.r = (1.0,) * 6


def test_closed_loop_poles_of_the_presets():
    """The numbers quoted in docs/tuning.md and seed-notes item 5."""
    p_seed = closed_loop_poles(MPCSettings.seed())
    assert np.any(np.isclose(p_seed, -16.17 + 25.92j, atol=0.05))
    p_tuned = closed_loop_poles(MPCSettings.tuned())
    assert np.any(np.isclose(p_tuned, -1.87, atol=0.05)) \
        and np.any(np.isclose(p_tuned, -20.53, atol=0.05))
    assert np.all(p_tuned.real < 0) and np.all(p_seed.real < 0)


def test_flat_attitude_rates_are_the_derivatives():
    h = Helix()
    for t in (0.3, 4.0, 17.0):
        r = h.evaluate(np.array([t - 1e-5, t, t + 1e-5]))
        out = [flat_attitude(r.acc[i], r.jerk[i], r.yaw[i], r.yaw_rate[i]) for i in range(3)]
        phi, theta, dphi, dtheta = out[1]
        assert dphi == pytest.approx((out[2][0] - out[0][0]) / 2e-5, abs=1e-7)
        assert dtheta == pytest.approx((out[2][1] - out[0][1]) / 2e-5, abs=1e-7)
        # the thrust direction of (phi, theta, yaw) is parallel to acc + g e3
        b3 = rotation_matrix(phi, theta, r.yaw[1])[:, 2]
        f = r.acc[1] + np.array([0, 0, 9.81])
        np.testing.assert_allclose(b3, f / np.linalg.norm(f), atol=1e-12)


# --------------------------------------------------------------- cascade
class Failing(Backend):
    """Fails every solve."""

    name = "failing"
    kind = Kind.EXACT_QP

    def _solve(self, qp, warm_start):
        return RawSolution(None, Status.ERROR)


class Recording(Backend):
    """The closed-form unconstrained minimiser plus a fixed offset; records warm starts."""

    name = "recording"
    kind = Kind.METAHEURISTIC

    def __init__(self, shift=0.0):
        super().__init__()
        self.shift = shift
        self.warm = []

    def _solve(self, qp, warm_start):
        self.warm.append(None if warm_start is None else warm_start.copy())
        return RawSolution(qp.unconstrained_minimiser() + self.shift, Status.ITERATION_LIMIT,
                           evaluations=123)


def test_fallback_holds_the_previous_command():
    c = MPCSMC(Failing(), MPCSettings.tuned())
    ref = Helix()
    c.reset(ref, np.zeros(12))
    for k in range(3):
        cmd = c.step(0.01 * k, np.zeros(12), ref)
        assert cmd.info["fallback"] == 1.0
        assert cmd.solve is not None and not cmd.solve.ok
        np.testing.assert_array_equal(c.u_prev, np.zeros(6))  # zero increment
    # the command is the operating point itself: reference velocity and rates
    _, _, _, _, vd, _ = c.operating_point(0.02, ref)
    np.testing.assert_allclose(cmd.velocity, rotation_matrix(0, 0, 0) @ vd[:3])
    np.testing.assert_allclose(cmd.body_rates, vd[3:])
    log = simulate(MPCSMC(Failing(), MPCSettings.tuned()), ref, duration=0.5)
    assert log.status is ExitStatus.COMPLETED and np.all(log.info["fallback"] == 1.0)


def test_receding_horizon_applies_the_first_move_and_shifts_the_warm_start():
    be = Recording()
    c = MPCSMC(be, MPCSettings.tuned())
    ref = Helix()
    c.reset(ref, np.zeros(12))
    state = np.zeros(12)
    cmd0 = c.step(0.0, state, ref)
    x0 = cmd0.solve.x
    np.testing.assert_allclose(c.u_prev, x0[:6])
    _, _, acc, _, vd, _ = c.operating_point(0.0, ref)
    cmd1 = c.step(0.01, state, ref)
    assert be.warm[0] is None
    np.testing.assert_array_equal(be.warm[1], np.r_[x0[6:], np.zeros(6)])
    np.testing.assert_allclose(c.u_prev, x0[:6] + cmd1.solve.x[:6])
    # inertial velocity command: T(measured attitude) (v_d + v_e); rates: omega_d + omega_e
    _, _, acc, _, vd, _ = c.operating_point(0.01, ref)
    np.testing.assert_allclose(cmd1.velocity,
                               rotation_matrix(*state[3:6]) @ (vd[:3] + c.u_prev[:3]))
    np.testing.assert_allclose(cmd1.body_rates, vd[3:] + c.u_prev[3:])
    np.testing.assert_allclose(cmd1.acceleration, acc)
    assert cmd1.yaw == pytest.approx(0.2 * 0.01) and cmd1.yaw_rate == pytest.approx(0.2)
    # without the rate command the SMC's attitude loop makes the body rates
    c2 = MPCSMC(Recording(), MPCSettings.tuned(rate_command=False))
    c2.reset(ref, state)
    assert c2.step(0.0, state, ref).body_rates is None


@pytest.mark.skipif(FAST_EXACT is None, reason="no exact QP backend installed")
def test_score_against_an_exact_backend():
    ref = Helix()
    state = np.zeros(12)
    state[0] = 0.3
    c = MPCSMC(FAST_EXACT, MPCSettings.seed(), score_against=FAST_EXACT)
    c.reset(ref, state)
    cmd = c.step(0.0, state, ref)
    assert cmd.info["cost_gap"] == pytest.approx(0.0, abs=1e-6)
    assert cmd.info["first_move_error"] < 1e-6 and cmd.info["violation"] < 1e-8
    assert cmd.info["evaluations"] == 0
    # a poor (unconstrained, shifted) point has a positive gap; the control uses it regardless
    be = Recording(shift=0.05)
    c = MPCSMC(be, MPCSettings.seed(velocity_bound=1e6, increment_bound=1e6),
               score_against=FAST_EXACT)
    plain = MPCSMC(Recording(shift=0.05), MPCSettings.seed(velocity_bound=1e6, increment_bound=1e6))
    for ctl in (c, plain):
        ctl.reset(ref, state)
    for k in range(3):
        a, b = c.step(0.01 * k, state, ref), plain.step(0.01 * k, state, ref)
        assert a.info["cost_gap"] > 0 \
            and a.info["first_move_error"] == pytest.approx(0.05, rel=1e-5)
        assert a.info["evaluations"] == 123
        assert a.solve.evaluations == 123 and a.solve.status is Status.ITERATION_LIMIT
        np.testing.assert_array_equal(a.velocity, b.velocity)  # scoring does not change the control
        np.testing.assert_array_equal(a.body_rates, b.body_rates)
    with pytest.raises(ParameterError, match="exact"):
        MPCSMC(FAST_EXACT, score_against="ssa")


def test_factory_and_errors():
    with pytest.raises(ParameterError, match="preset"):
        make_mpc_smc("fast")
    with pytest.raises(ParameterError, match="backend"):
        MPCSMC(object())
    c = make_mpc_smc("seed", Recording())
    assert c.settings == MPCSettings.seed() and c.inner.gains == SMCGains.seed()
    assert c.period == 0.01
    d = c.describe()
    assert d["mpc_prediction_horizon"] == 5 and d["backend"] == "recording"
    c = make_mpc_smc("tuned", Recording(), switching="sign", warm_start=False)
    assert c.inner.gains == SMCGains.tuned(switching="sign") and not c.warm_start
    with pytest.raises(ParameterError, match="switching"):
        make_mpc_smc("tuned", Recording(), switching="tanh")
    with pytest.raises(ParameterError, match="backend options"):
        make_mpc_smc("tuned", Recording(), eps_abs=1e-3)


# ------------------------------------------------------------ closed loop
DURATION = 20.0


@pytest.fixture(scope="module")
def reference_run():
    if FAST_EXACT is None:
        pytest.skip("no exact QP backend installed")
    return simulate(make_mpc_smc("tuned", FAST_EXACT), Helix(), duration=DURATION)


@pytest.mark.parametrize("backend", EXACT)
def test_tuned_cascade_tracks_the_helix_with_every_exact_backend(backend, reference_run, capfd):
    log = simulate(make_mpc_smc("tuned", backend), Helix(), duration=DURATION)
    assert log.status is ExitStatus.COMPLETED, log.reason
    assert np.all(log.info["fallback"] == 0.0), "the exact backend failed on some step"
    err = np.linalg.norm(log.position_error, axis=1)
    assert err[log.t >= 10.0].max() < 0.02
    assert err.max() < 3.0  # the start from rest behind a 4.1 m/s reference
    # the same trajectory whichever exact backend solves the QPs
    np.testing.assert_allclose(log.state[:, :3], reference_run.state[:, :3], atol=1e-4, rtol=0)


def test_seed_preset_runs_and_reports(capfd):
    """The seed's numbers: whatever happens (it diverges here) is a result, never a crash."""
    if FAST_EXACT is None:
        pytest.skip("no exact QP backend installed")
    log = simulate(make_mpc_smc("seed", FAST_EXACT), Helix(), duration=3.0)
    assert log.status in (ExitStatus.COMPLETED, ExitStatus.DIVERGED)
    assert np.all(np.isfinite(log.solve_time))
