"""Physics of the plant: each test checks a closed-form or conserved quantity."""

import numpy as np
import pytest

from mpcbench import ParameterError
from mpcbench.model.kinematics import euler_rate_matrix, rotation_matrix
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.plant import Quadrotor, mix, rk4_step, state_derivative, unmix

P = QuadrotorParams()


def test_hover_stays_put():
    quad = Quadrotor(P)
    x = quad.hover_state((1.0, -2.0, 3.0), yaw=0.7)
    x0 = x.copy()
    for _ in range(2000):
        x = quad.step(x, [P.hover_thrust] * 4, 1e-3)
    np.testing.assert_allclose(x, x0, atol=1e-10)


def test_free_fall_follows_g_t2_over_2():
    x = np.zeros(12)
    dt, n = 1e-3, 1500
    for _ in range(n):
        x = rk4_step(x, np.zeros(4), dt, P)
    t = n * dt
    assert x[2] == pytest.approx(-0.5 * P.gravity * t**2, rel=1e-10)
    assert x[8] == pytest.approx(-P.gravity * t, rel=1e-10)
    np.testing.assert_allclose(x[[0, 1, 3, 4, 5, 9, 10, 11]], 0.0, atol=1e-12)


def test_derivative_matches_hand_computation():
    rng = np.random.default_rng(3)
    x = rng.normal(size=12) * 0.3
    F = rng.uniform(1, 6, size=4)
    fd, md = rng.normal(size=3), rng.normal(size=3) * 0.1
    d = state_derivative(x, F, P, fd, md)
    T = rotation_matrix(*x[3:6])
    R = euler_rate_matrix(x[3], x[4])
    v, w = x[6:9], x[9:12]
    I = P.inertia_matrix
    f = F.sum()
    l, k = P.arm_length, P.kappa
    Mf = np.array([l * (F[3] - F[1]), l * (F[0] - F[2]), k * (F[3] + F[1] - F[2] - F[0])])
    np.testing.assert_allclose(d[:3], T @ v, atol=1e-12)
    np.testing.assert_allclose(d[3:6], R @ w, atol=1e-12)
    # inertial acceleration: T v' + T (w x v) = (T rho + G + F_d) / m
    acc = T @ (d[6:9] + np.cross(w, v))
    np.testing.assert_allclose(acc, (T @ [0, 0, f] + [0, 0, -P.mass * P.gravity] + fd) / P.mass,
                               atol=1e-12)
    np.testing.assert_allclose(I @ d[9:12] + np.cross(w, I @ w), Mf + md, atol=1e-12)


def _tumble(dt, t_end, params, w0):
    x = np.zeros(12)
    x[9:12] = w0
    xs = [x]
    for _ in range(round(t_end / dt)):
        x = rk4_step(x, np.zeros(4), dt, params)
        xs.append(x)
    return np.array(xs)


def test_torque_free_tumbling_conserves_momentum_and_energy():
    I = np.array([[0.03, 0.002, -0.001], [0.002, 0.045, 0.003], [-0.001, 0.003, 0.06]])
    params = QuadrotorParams(inertia=I, gravity=0.0, thrust_max=10.0)
    w0 = np.array([0.4, -0.3, 2.5])
    xs = _tumble(1e-3, 3.0, params, w0)
    assert np.max(np.abs(xs[:, 4])) < 1.2  # stays away from the Euler singularity
    L = np.array([rotation_matrix(*x[3:6]) @ I @ x[9:12] for x in xs])
    E = np.array([0.5 * x[9:12] @ I @ x[9:12] for x in xs])
    assert np.max(np.linalg.norm(L - L[0], axis=1)) / np.linalg.norm(L[0]) < 1e-8
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-8
    # and the body rates really change (the test is not trivially satisfied)
    assert np.linalg.norm(xs[-1, 9:12] - w0) > 0.05


def test_rk4_error_shrinks_16x_when_dt_halves():
    rng = np.random.default_rng(0)
    x0 = np.zeros(12)
    x0[6:12] = rng.normal(size=6) * np.array([1, 1, 1, 0.5, 0.5, 0.5])
    F = np.array([3.0, 3.8, 3.2, 4.1])
    fd, md = np.array([0.3, -0.2, 0.1]), np.array([0.01, -0.02, 0.005])

    def run(dt, t_end=0.64):
        x = x0.copy()
        for _ in range(round(t_end / dt)):
            x = rk4_step(x, F, dt, P, fd, md)
        return x

    ref = run(0.01 / 64)
    e1 = np.linalg.norm(run(0.04) - ref)
    e2 = np.linalg.norm(run(0.02) - ref)
    e3 = np.linalg.norm(run(0.01) - ref)
    assert 12 < e1 / e2 < 20
    assert 12 < e2 / e3 < 20


@pytest.mark.parametrize("seed", range(5))
def test_T_is_a_rotation(seed):
    ang = np.random.default_rng(seed).uniform(-3, 3, size=3)
    T = rotation_matrix(*ang)
    np.testing.assert_allclose(T @ T.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(T) == pytest.approx(1.0, abs=1e-14)
    # ZYX composition
    phi, theta, psi = ang
    Rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    Ry = np.array([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0],
                   [-np.sin(theta), 0, np.cos(theta)]])
    Rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    np.testing.assert_allclose(T, Rz @ Ry @ Rx, atol=1e-14)


@pytest.mark.parametrize("seed", range(5))
def test_R_maps_body_rates_to_euler_rates(seed):
    rng = np.random.default_rng(seed)
    ang = rng.uniform(-1.2, 1.2, size=3)
    w = rng.normal(size=3)
    dang = euler_rate_matrix(ang[0], ang[1]) @ w
    h = 1e-6
    Tdot = (rotation_matrix(*(ang + h * dang)) - rotation_matrix(*(ang - h * dang))) / (2 * h)
    skew = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    np.testing.assert_allclose(Tdot, rotation_matrix(*ang) @ skew, atol=1e-8)


def test_mixer_matches_seed_and_round_trips():
    rng = np.random.default_rng(1)
    for _ in range(10):
        F = rng.uniform(0, 8, size=4)
        f, mx, my, mz = mix(P, F)
        l, k = P.arm_length, P.kappa
        assert f == pytest.approx(F.sum())
        assert mx == pytest.approx(l * (F[3] - F[1]))
        assert my == pytest.approx(l * (F[0] - F[2]))
        assert mz == pytest.approx(k * (F[3] + F[1] - F[2] - F[0]))
        np.testing.assert_allclose(unmix(P, mix(P, F)), F, atol=1e-12)


def test_motor_lag_and_limits_in_step():
    quad = Quadrotor(P)
    x = quad.step(np.zeros(12), [100.0] * 4, 1e-3)  # clipped to thrust_max
    x_ref = rk4_step(np.zeros(12), [P.thrust_max] * 4, 1e-3, P)
    np.testing.assert_allclose(x, x_ref)


@pytest.mark.parametrize("kwargs, field", [
    ({"mass": -1.0}, "mass"),
    ({"mass": float("nan")}, "mass"),
    ({"inertia": [[0.03, 0, 0], [0, -0.03, 0], [0, 0, 0.04]]}, "positive definite"),
    ({"inertia": [0.03, 0.03]}, "inertia must be a 3-vector or a 3x3"),
    ({"inertia": [[0.03, 0.01, 0], [0, 0.03, 0], [0, 0, 0.04]]}, "symmetric"),
    ({"arm_length": 0.0}, "arm_length"),
    ({"kappa": -0.01}, "kappa"),
    ({"thrust_max": 0.0}, "thrust_max"),
    ({"motor_time_constant": -0.1}, "motor_time_constant"),
])
def test_invalid_parameters_name_the_field(kwargs, field):
    with pytest.raises(ParameterError, match=field):
        QuadrotorParams(**kwargs)


def test_wrong_state_shape_is_rejected():
    with pytest.raises(ParameterError, match=r"state must have shape \(12,\)"):
        state_derivative(np.zeros(11), np.zeros(4))
    with pytest.raises(ParameterError, match="thrusts"):
        state_derivative(np.zeros(12), np.zeros(3))


def test_scaled_params_change_only_mass_and_inertia():
    b = P.scaled(mass=1.2, inertia=0.8)
    assert b.mass == pytest.approx(1.2 * P.mass)
    np.testing.assert_allclose(b.inertia_matrix, 0.8 * P.inertia_matrix)
    assert b.thrust_max == P.thrust_max and b.kappa == P.kappa


def test_yaw_authority_at_hover():
    # kappa * m g when one rotor pair carries all the thrust
    assert P.yaw_authority() == pytest.approx(P.kappa * P.mass * P.gravity)
    assert QuadrotorParams(kappa=0.05).yaw_authority() == pytest.approx(0.05 * P.mass * P.gravity)
