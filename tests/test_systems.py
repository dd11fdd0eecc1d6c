"""The shipped systems' models against independent derivations, the LinearOCP's two formulations
against each other and against simulation, the System contract's one-line refusals, and the
generic linear MPC's closed loop."""

import numpy as np
import pytest
import scipy.integrate
import scipy.signal
from scipy.linalg import expm

from mpcbench import get_solver
from mpcbench.control.linear_mpc import LinearMPC
from mpcbench.core.ocp import LinearOCP, Poser, pose
from mpcbench.errors import ParameterError
from mpcbench.simulation.system_loop import fly, system_metrics
from mpcbench.systems import (
    System,
    SystemContractError,
    available_systems,
    get_system,
    register,
    system_class,
    unregister,
)
from mpcbench.systems.afti16 import AC, BC
from mpcbench.systems.cartpole import GRAVITY, LENGTH, M_BOB, M_CART, cartpole_rhs
from mpcbench.systems.linear import zoh
from mpcbench.systems.masses import masses_continuous

SHIPPED = ("afti16", "cartpole", "masses")


def test_shipped_systems_are_registered_by_entry_point():
    assert set(SHIPPED) <= set(available_systems())
    for name in SHIPPED:
        s = get_system(name)
        assert s.name == name and s.source and s.description
        assert (s.nx, s.nu) == {"masses": (12, 3), "afti16": (4, 2), "cartpole": (4, 1)}[name]


# ------------------------------------------------------------------ models
def test_masses_model_from_newtons_law():
    """Each mass: m a_i = sum of the spring forces of its two neighbours (walls at both ends) plus
    the actuators' tensions, written out spring by spring; the fast_mpc example's matrices."""
    k = 1.0
    springs = [(-1, 0)] + [(i, i + 1) for i in range(5)] + [(5, -1)]  # -1: a wall
    Ac = np.zeros((12, 12))
    Ac[:6, 6:] = np.eye(6)
    for a, b in springs:  # force k (p_b - p_a) on a, the opposite on b (walls do not move)
        for i, j in ((a, b), (b, a)):
            if i >= 0:
                Ac[6 + i, i] -= k
                if j >= 0:
                    Ac[6 + i, j] += k
    Bc = np.zeros((12, 3))
    for col, (fwd, back) in enumerate(((0, 1), (2, 4), (3, 5))):
        Bc[6 + fwd, col], Bc[6 + back, col] = 1.0, -1.0
    A_ref, B_ref = masses_continuous()
    np.testing.assert_array_equal(A_ref, Ac)
    np.testing.assert_array_equal(B_ref, Bc)
    # fast_mpc's discretisation: A = expm(ts Ac), B = Ac^-1 (A - I) Bc (Ac is invertible here)
    s = get_system("masses")
    A = expm(0.5 * Ac)
    B = np.linalg.solve(Ac, (A - np.eye(12)) @ Bc)
    np.testing.assert_allclose(s.A, A, atol=1e-12)
    np.testing.assert_allclose(s.B, B, atol=1e-12)
    assert s.dt == 0.5 and s.horizon == 30


def test_masses_disturbance_is_uniform_on_the_velocities_and_seeded():
    s = get_system("masses")
    rng = np.random.default_rng(3)
    W = np.array([s.disturbance(rng, k) for k in range(4000)])
    assert np.all(W[:, :6] == 0.0)
    assert W[:, 6:].min() >= -0.5 and W[:, 6:].max() <= 0.5
    assert abs(W[:, 6:].var() - 1.0 / 12.0) < 0.005  # the variance of U[-0.5, 0.5]
    again = np.array([s.disturbance(np.random.default_rng(3), 0)])
    np.testing.assert_array_equal(again[0], W[0])


def test_afti16_discretisation_and_published_properties():
    s = get_system("afti16")
    Ad, Bd, *_ = scipy.signal.cont2discrete((AC, BC, np.eye(4), np.zeros((4, 2))), 0.05,
                                            method="zoh")
    np.testing.assert_allclose(s.A, Ad, atol=1e-12)
    np.testing.assert_allclose(s.B, Bd, atol=1e-12)
    # open-loop unstable (one real pole near +5.45 rad/s), the property the literature cites
    poles = np.linalg.eigvals(AC)
    assert poles.real.max() > 5.0
    assert np.abs(np.linalg.eigvals(s.A)).max() > 1.0
    lo, hi = s.state_bounds()
    assert (lo[1], hi[1]) == (-0.5, 0.5) and np.all(np.isinf(lo[[0, 2, 3]]))
    assert np.all(s.input_bounds()[1] == 25.0)


def test_zoh_matches_scipy_for_a_singular_matrix():
    Ac = np.array([[0.0, 1.0], [0.0, 0.0]])  # a double integrator: Ac is singular
    Bc = np.array([[0.0], [1.0]])
    A, B = zoh(Ac, Bc, 0.1)
    np.testing.assert_allclose(A, [[1.0, 0.1], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(B, [[0.005], [0.1]], atol=1e-15)


def _cartpole_lagrange(x, F):
    """The cart-pole by Lagrange's equations solved numerically: with the bob at
    (p - l sin th, l cos th), M(q) q'' = f(q, q', F)."""
    M, m, l, g = M_CART, M_BOB, LENGTH, GRAVITY
    _, th, v, om = x
    Mq = np.array([[M + m, -m * l * np.cos(th)], [-m * l * np.cos(th), m * l * l]])
    f = np.array([F - m * l * np.sin(th) * om * om, m * g * l * np.sin(th)])
    acc = np.linalg.solve(Mq, f)
    return np.array([v, om, acc[0], acc[1]])


def test_cartpole_equations_of_motion_from_lagrange():
    rng = np.random.default_rng(0)
    for _ in range(200):
        x = rng.uniform([-2, -np.pi, -3, -5], [2, np.pi, 3, 5])
        F = rng.uniform(-80, 80)
        np.testing.assert_allclose(cartpole_rhs(x, np.array([F])), _cartpole_lagrange(x, F),
                                   rtol=1e-12, atol=1e-12)


def test_cartpole_plant_and_linearisation():
    s = get_system("cartpole")
    x0 = np.array([0.1, 0.3, -0.2, 0.5])
    u = np.array([5.0])
    sol = scipy.integrate.solve_ivp(lambda t, x: _cartpole_lagrange(x, 5.0), (0, s.dt), x0,
                                    rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(s.plant_step(x0, u, np.zeros(0)), sol.y[:, -1], atol=1e-8)
    # the LTV model along a plan: x_{k+1} = A_k x_k + B_k u_k + c_k reproduces the rollout, and
    # A_k, B_k are the model's Jacobians (central differences)
    guess = np.linspace(-3.0, 3.0, 5).reshape(5, 1)
    ocp = s.linear_ocp(0.0, x0, guess, 5)
    xs = ocp.rollout(guess)
    f = s.casadi_dynamics()

    def step(x, u):
        return np.asarray(f(x, u)).ravel()

    h = 1e-6
    for k in range(5):
        np.testing.assert_allclose(xs[k + 1], step(xs[k], guess[k]), atol=1e-12)
        J = np.column_stack([(step(xs[k] + h * e, guess[k]) - step(xs[k] - h * e, guess[k]))
                             / (2 * h) for e in np.eye(4)])
        np.testing.assert_allclose(ocp.A[k], J, atol=1e-6)
        Ju = (step(xs[k], guess[k] + h) - step(xs[k], guess[k] - h)) / (2 * h)
        np.testing.assert_allclose(ocp.B[k][:, 0], Ju, atol=1e-6)


# ------------------------------------------------------------ formulations
@pytest.mark.parametrize("name", SHIPPED)
def test_condensed_and_sparse_are_the_same_problem(name):
    s = get_system(name)
    rng = np.random.default_rng(1)
    x = s.initial_state() + 0.05 * rng.normal(size=s.nx)
    guess = rng.normal(size=(s.horizon, s.nu))
    ocp = s.linear_ocp(0.7, x, guess, s.horizon)
    qc, qs = pose(ocp, "condensed"), pose(ocp, "sparse")
    assert qs.stages == ((0, *[s.nx] * s.horizon), tuple([s.nu] * s.horizon))
    sol = get_solver("clarabel", accuracy="high")
    rc, rs = sol.solve(qc), sol.solve(qs)
    assert rc.certified and rs.certified
    u_sparse = Poser("sparse")
    u_sparse.build(ocp)
    us = u_sparse.inputs(rs.x)
    np.testing.assert_allclose(rc.x.reshape(-1, s.nu), us, atol=1e-6 * max(1, abs(rc.x).max()))
    # cost() is J itself in both: the model simulated under the answer
    for qp, z, u in ((qc, rc.x, rc.x), (qs, rs.x, us)):
        assert qp.cost(z) == pytest.approx(ocp.cost(u), rel=1e-9, abs=1e-9)
    # and a random input sequence scores the same in the condensed QP as by simulation
    u_rand = rng.normal(size=s.horizon * s.nu)
    assert qc.cost(u_rand) == pytest.approx(ocp.cost(u_rand), rel=1e-9)


def test_condensed_rows_bound_the_predicted_states():
    s = get_system("masses")
    ocp = s.linear_ocp(0.0, np.full(12, 3.9), None, 4)
    qp = pose(ocp)
    u = np.full(12, 0.5)
    xs = ocp.rollout(u)
    over = max(0.0, float(np.max(np.abs(xs[1:]) - 4.0)))
    assert qp.violation(u) == pytest.approx(over, abs=1e-12)


def test_linear_ocp_refuses_wrong_shapes_in_one_line():
    A, B = np.eye(2), np.ones((2, 1))
    for kwargs, fragment in (({"x0": np.zeros(3)}, "x0 must have shape (2,)"),
                             ({"Q": np.eye(3)}, "Q must have shape (2, 2)"),
                             ({"x_ref": np.zeros((7, 2))}, "x_ref must have shape"),
                             ({"u_lo": [1.0], "u_hi": [0.0]}, "lo <= hi")):
        args = {"x0": np.zeros(2), "Q": np.eye(2), "R": np.eye(1), **kwargs}
        with pytest.raises(ParameterError, match="LinearOCP") as exc:
            LinearOCP(A, B, args.pop("x0"), args.pop("Q"), args.pop("R"), 3, **args)
        assert fragment in str(exc.value) and "\n" not in str(exc.value)


# ----------------------------------------------------------------- contract
class _Broken(System):
    name = "broken"
    state_names = ("a", "b")
    input_names = ("u",)

    def initial_state(self):
        return np.zeros(2)

    def input_bounds(self):
        return np.array([-1.0]), np.array([1.0])

    def plant_step(self, x, u, w):
        return x

    def linear_ocp(self, t, x, guess, horizon):
        return LinearOCP(np.eye(3), np.ones((3, 1)), np.zeros(3), np.eye(3), np.eye(1), horizon)


@pytest.mark.bad_input
def test_a_system_with_the_wrong_shapes_is_named_in_one_line():
    register("broken", _Broken)
    try:
        with pytest.raises(SystemContractError) as exc:
            get_system("broken")
        msg = str(exc.value)
        assert "_Broken" in msg and "nx = 2" in msg and "nx = 3" in msg and "\n" not in msg
    finally:
        unregister("broken")


@pytest.mark.bad_input
def test_unknown_system_and_parameter_in_one_line():
    with pytest.raises(ParameterError, match=r"unknown system 'mases' \(did you mean 'masses'"):
        system_class("mases")
    with pytest.raises(ParameterError, match="system 'masses': unknown parameter 'spring_k'"):
        get_system("masses", spring_k=2.0)


# --------------------------------------------------------------- closed loop
@pytest.mark.parametrize("name", SHIPPED)
def test_exact_backends_fly_the_same_flight_in_both_formulations(name):
    s = get_system(name)
    logs = [fly(s, LinearMPC(s, b, formulation=f),
                seed=2, duration=min(s.duration, 40 * s.dt))
            for b, f in (("daqp", "condensed"), ("clarabel", "sparse"))]
    for log in logs:
        assert log.status == "completed"
        assert np.nansum(log.info["fallback"]) == 0
        assert np.nanmean(log.info["uncertified"]) == 0.0
    scale = max(1.0, float(np.abs(logs[0].u).max()))
    np.testing.assert_allclose(logs[0].u, logs[1].u, atol=1e-3 * scale)


def test_a_flight_is_reproducible_from_its_seed_and_depends_on_it():
    s = get_system("masses")
    a, b, c = (fly(s, LinearMPC(s, "daqp"), seed=seed, duration=10.0) for seed in (5, 5, 6))
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x, c.x)


def test_metrics_of_a_flight():
    s = get_system("afti16")
    log = fly(s, LinearMPC(s, "daqp"))
    m = system_metrics(s, log)
    assert m["status"] == "completed" and m["t_end"] == pytest.approx(s.duration)
    assert m["attack_max"] <= 0.5 + 1e-6 and m["state_violation_max"] <= 1e-6
    assert m["certified_fraction"] == 1.0 and m["solver_failures"] == 0
    assert 0 < m["pitch_rmse"] < 10.0
    # tracking_rmse measures the tracked states only (attack and pitch; the speed is free)
    e = log.x[1:, [1, 3]] - log.x_ref[1:, [1, 3]]
    assert m["tracking_rmse"] == pytest.approx(float(np.sqrt(np.mean(np.sum(e * e, axis=1)))))


def test_the_metaheuristics_fly_the_condensed_form_only():
    s = get_system("cartpole")
    log = fly(s, LinearMPC(s, "pso", backend_options={"seed": 0}), duration=1.0)
    assert log.status == "completed" and "uncertified" not in log.info
    with pytest.raises(ParameterError, match="formulation 'sparse' needs an exact QP backend"):
        LinearMPC(s, "pso", formulation="sparse")


def test_a_diverging_flight_is_recorded_as_such():
    s = get_system("cartpole", F_max=0.01, theta0=1.0)  # too weak to catch it: it falls and spins
    s.diverged = lambda x: abs(float(x[1])) > 2.0  # type: ignore[method-assign]
    log = fly(s, LinearMPC(s, "daqp"))
    assert log.status == "diverged" and "t =" in log.reason and log.t_end < s.duration
    m = system_metrics(s, log)
    assert m["status"] == "diverged" and np.isfinite(m["tracking_rmse"])


# ---------------------------------------------------------------------- NMPC
def test_the_nmpc_of_a_system_with_ipopt_and_fatrop_flies_one_flight_close_to_the_ltv_mpc():
    from mpcbench.control.system_nmpc import SystemNMPC

    s = get_system("cartpole", theta0=0.3)
    logs = {b: fly(s, SystemNMPC(s, b), duration=2.0) for b in ("nmpc-ipopt", "nmpc-fatrop")}
    ltv = fly(s, LinearMPC(s, "daqp"), duration=2.0)
    for log in logs.values():
        assert log.status == "completed" and np.nansum(log.info["fallback"]) == 0
        assert np.nanmax(log.info["iterations"]) >= 1
    np.testing.assert_allclose(logs["nmpc-ipopt"].x, logs["nmpc-fatrop"].x, atol=1e-5)
    # the LTV MPC solves the same problem linearised along its plan: the same flight, nearly
    m_nl, m_ltv = system_metrics(s, logs["nmpc-ipopt"]), system_metrics(s, ltv)
    assert m_ltv["stage_cost"] == pytest.approx(m_nl["stage_cost"], rel=0.05)
    assert m_ltv["stage_cost"] >= m_nl["stage_cost"] * (1 - 1e-3)  # not better than the NLP


@pytest.mark.bad_input
def test_a_system_without_casadi_dynamics_has_no_nmpc():
    from mpcbench.control.system_nmpc import SystemNMPC, check_system_nmpc

    with pytest.raises(ParameterError, match="system 'masses' has no CasADi dynamics"):
        SystemNMPC(get_system("masses"))
    with pytest.raises(ParameterError, match="'nmpc-rti' does not fly a system"):
        check_system_nmpc("nmpc-rti", {})
    with pytest.raises(ParameterError, match="no options for 'nmpc-ipopt' on a system"):
        check_system_nmpc("nmpc-ipopt", {"horizon": 10})


# ------------------------------------------------------------------- the quadrotor
def test_the_quadrotor_is_the_first_registered_system_with_rotorpy_as_its_plant():
    from mpcbench.model.plant import rk4_step
    from mpcbench.systems.quadrotor import ROTORPY, Quadrotor

    q = get_system("quadrotor")
    assert isinstance(q, Quadrotor) and q.own_simulator and (q.nx, q.nu) == (12, 4)
    assert dict(q.plants) == {"rotorpy": ROTORPY}
    assert ROTORPY.keys == {"aero", "motor_dynamics", "wind", "dt"}
    # its plant over one outer period is ten of the rigid body's 1 ms RK4 steps, thrusts held
    x0 = np.array([0.1, -0.2, 1.0, 0.05, -0.03, 0.2, 0.5, 0.1, -0.2, 0.1, 0.0, -0.1])
    u = np.array([3.0, 3.6, 3.2, 3.4])
    x = x0
    for _ in range(10):
        x = rk4_step(x, u, 1e-3, q.airframe)
    np.testing.assert_array_equal(q.plant_step(x0, u, None), x)
    hover = np.full(4, q.airframe.hover_thrust)
    np.testing.assert_allclose(q.plant_step(np.zeros(12), hover, None), np.zeros(12), atol=1e-12)
    lo, hi = q.input_bounds()
    assert np.all(lo == q.airframe.thrust_min) and np.all(hi == q.airframe.thrust_max)
    with pytest.raises(ParameterError, match="the quadrotor's MPC is the mpc-smc cascade"):
        q.linear_ocp(0.0, np.zeros(12), None, 5)


@pytest.mark.bad_input
def test_a_bad_rotorpy_table_is_named_through_the_registered_plant():
    from mpcbench.systems.quadrotor import ROTORPY

    for plant, fragment in (({"aero": 1}, "aero: expected true or false"),
                            ({"dt": -1.0}, "dt: expected a positive number"),
                            ({"gravity": 9.0}, "gravity: expected 9.81"),
                            ({"wind": 3}, "wind: expected a table")):
        with pytest.raises(ParameterError, match=fragment):
            ROTORPY.validate(plant, {"name": "none"})
    with pytest.raises(ParameterError, match="disturbance: expected \"none\""):
        ROTORPY.validate({}, {"name": "seed"})
