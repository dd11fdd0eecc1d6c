"""The standalone NMPC baseline (solvers/nmpc.py): model, formulation, both methods, closed loop.

Closed-loop bounds used here (documented in the NMPC's module docstring and the report):

- hover: position within 5 mm of the reference over 5 s;
- step (0,0,0) -> (1,1,1) at 0.5 s: overshoot at most 10 % per axis, error norm below
  2 cm from 3 s on;
- helix, 20 s: both methods complete, positions of IPOPT and RTI within 2 cm of each
  other all the way, RMSE over 5-20 s below 1 cm per axis and RTI within 10 % of IPOPT;
- rotor thrusts (logged commands and every planned input) within the limits up to 1e-6;
- offset-free NMPC (disturbance estimation, on by default): a constant force
  (0.5, -0.3, 0.4) N during a hover leaves under 1 cm of error from 4 s on with the
  estimate within 2 % of the force, and over 5 cm without estimation (measured
  0.12 m); a believed mass 20 % too high leaves under 1 mm (0.34 m without); the helix
  under the seed's disturbance on a kappa = 0.05 plant completes with an RMSE per
  axis under half of the plain NMPC's (measured 0.12 / 0.11 / 0.015 m against
  0.44 / 0.48 / 0.19 m), RTI within 10 % of IPOPT.

No wall-clock thresholds: timing is the benchmark's business (mpcbench/bench_nmpc.py).
"""

import math

import numpy as np
import pytest

from mpcbench import OptionError, ParameterError, Status, get_solver
from mpcbench.control.nmpc import (
    DisturbanceEstimator,
    NMPCController,
    NMPCFormulation,
    NMPCOptions,
    casadi_dynamics,
    casadi_rk4,
    make_nmpc,
    reference_preview,
)
from mpcbench.model.disturbances import ConstantDisturbance, SeedDisturbance
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.plant import rk4_step, state_derivative
from mpcbench.model.references import Helix, Hover, Step
from mpcbench.simulation.metrics import compute_metrics
from mpcbench.simulation.simulate import ExitStatus, simulate
from mpcbench_solvers.nmpc_ipopt import NMPCIpopt
from mpcbench_solvers.nmpc_rti import NMPCRTI

P = QuadrotorParams()
METHODS = ("ipopt", "rti")


def _random_params(rng):
    M = rng.normal(size=(3, 3)) * 0.01
    inertia = np.diag(rng.uniform(0.01, 0.08, 3)) + 0.5 * (M + M.T) * 0.2
    return QuadrotorParams(mass=rng.uniform(0.5, 3.0), inertia=inertia,
                           arm_length=rng.uniform(0.1, 0.4), gravity=rng.uniform(9.0, 10.0),
                           kappa=rng.uniform(0.01, 0.06))


def _thrusts_ok(log, params=P, tol=1e-6):
    F = log.thrust_cmd
    assert np.all(F >= params.thrust_min - tol) and np.all(F <= params.thrust_max + tol)
    assert np.all(log.info["plan_thrust_min"] >= params.thrust_min - tol)
    assert np.all(log.info["plan_thrust_max"] <= params.thrust_max + tol)


# ------------------------------------------------------------------ model
def test_casadi_model_equals_the_plant():
    rng = np.random.default_rng(0)
    for _ in range(5):
        params = _random_params(rng)
        f = casadi_dynamics(params)
        for _ in range(20):
            x = rng.normal(size=12) * np.r_[5, 5, 5, 0.6, 0.6, 3, 3, 3, 3, 2, 2, 2]
            u = rng.uniform(0, 10, 4)
            d = rng.normal(size=6)
            ours = np.asarray(f(x, u, d)).ravel()
            theirs = state_derivative(x, u, params, d[:3], d[3:])
            assert np.max(np.abs(ours - theirs)) <= 1e-10 * max(1.0, np.max(np.abs(theirs)))
            # and without disturbance through the public wrapper's defaults
            assert np.allclose(np.asarray(f(x, u, np.zeros(6))).ravel(),
                               state_derivative(x, u, params), rtol=0, atol=1e-10)


def test_casadi_rk4_equals_the_plants_rk4():
    rng = np.random.default_rng(1)
    params = _random_params(rng)
    F = casadi_rk4(params, 0.02, 2)
    for _ in range(10):
        x = rng.normal(size=12) * 0.5
        u = rng.uniform(1, 6, 4)
        ours = np.asarray(F(x, u)).ravel()
        theirs = rk4_step(rk4_step(x, u, 0.01, params), u, 0.01, params)
        assert np.max(np.abs(ours - theirs)) <= 1e-10


# ------------------------------------------------------------ formulation
@pytest.fixture(scope="module")
def form():
    return NMPCFormulation(NMPCOptions())


def test_formulation_sizes_and_scoring(form):
    N = 20
    assert form.N == N and form.h == 0.05
    assert form.n == 12 * (N + 1) + 4 * N
    x0 = np.r_[1.0, 2.0, 3.0, 0.1, -0.1, 0.3, 0.5, 0.0, -0.2, 0.1, 0.0, 0.05]
    preview = reference_preview(Hover(position=(1, 2, 3)), 0.0, form, x0[5])
    prob = form.problem(x0, preview, np.full(4, P.hover_thrust))
    assert prob.n == form.n
    # a rollout of the model is feasible: zero defects
    w = form.initial_guess(x0)
    X = [x0]
    for k in range(N):
        X.append(np.asarray(form.F(X[-1], w[form.u_index[k]])).ravel())
    w[form.x_index] = np.array(X)
    assert prob.violation(w) < 1e-12
    assert prob.cost(w) > 0
    # defects and bound excesses are measured
    bad = w.copy()
    bad[form.x_index[3, 2]] += 0.5
    assert prob.violation(bad) == pytest.approx(0.5, rel=1e-9)
    bad = w.copy()
    bad[form.u_index[4, 1]] = P.thrust_max + 0.25
    assert prob.violation(bad) >= 0.25
    # the shifted rollout stays a rollout for the next measured state
    prob1 = form.problem(X[1], preview, w[form.u_index[0]])
    assert prob1.violation(form.shift(w)) < 1e-12
    with pytest.raises(ParameterError, match="preview must have shape"):
        form.problem(x0, preview[:-1], np.zeros(4))


def test_preview_wraps_yaw_and_uses_the_flat_attitude(form):
    helix = Helix()
    t = 100.0  # reference yaw 20 rad
    pv = reference_preview(helix, t, form, yaw_now=20.0 - 6 * math.pi + 0.1)
    assert abs(pv[0, 8] - (20.0 - 6 * math.pi)) < 1e-12
    assert np.allclose(np.diff(pv[:, 8]), 0.2 * form.h)  # continuous along the horizon
    s = helix.evaluate(t + form.h * np.arange(form.N + 1))
    assert np.allclose(pv[:, 0:3], s.pos) and np.allclose(pv[:, 3:6], s.vel)
    # centripetal acceleration 0.8 m/s^2 needs about 0.08 rad of tilt
    assert np.all(np.abs(np.hypot(pv[:, 6], pv[:, 7]) - math.atan(0.8 / 9.81)) < 1e-3)
    assert np.allclose(pv[:, 12], P.hover_thrust)


def test_shifted_duals_predict_the_next_steps_duals(form):
    ipopt = NMPCIpopt(tol=1e-10)
    ref = Step(start=(0, 0, 0), end=(1, 1, 1), t_step=0.5)
    u = np.full(4, P.hover_thrust)
    r0 = ipopt.solve(form.problem(np.zeros(12), reference_preview(ref, 0.0, form, 0.0), u))
    assert r0.status is Status.OPTIMAL and r0.violation < 1e-8
    X, U = form.unpack(r0.x)
    r1 = ipopt.solve(form.problem(X[1], reference_preview(ref, form.h, form, X[1, 5]), U[0]))
    assert r1.status is Status.OPTIMAL
    _, lg = form.shift_duals(r0.extras["lam_x"], r0.extras["lam_g"])
    new = r1.extras["lam_g"]
    n = form.ng - 36  # the tail differs (the horizon moved)
    err_shift = np.linalg.norm(lg[:n] - new[:n]) / np.linalg.norm(new[:n])
    err_plain = np.linalg.norm(r0.extras["lam_g"][:n] - new[:n]) / np.linalg.norm(new[:n])
    assert err_shift < 0.1 and err_shift < 0.5 * err_plain
    # the initial-state multiplier has the right sign
    cos = lg[:12] @ new[:12] / (np.linalg.norm(lg[:12]) * np.linalg.norm(new[:12]))
    assert cos > 0.99


# ---------------------------------------------------------------- backends
def test_backends_are_registered_and_reject_unknown_options():
    assert isinstance(get_solver("nmpc-ipopt"), NMPCIpopt)
    assert isinstance(get_solver("nmpc-rti", horizon=10), NMPCRTI)
    with pytest.raises(OptionError, match="has no option 'bogus'"):
        get_solver("nmpc-rti", bogus=1)
    with pytest.raises(OptionError, match="horizon must be at least 1"):
        make_nmpc("ipopt", horizon=0)
    with pytest.raises(OptionError, match="qpsol"):
        make_nmpc("rti", qpsol="nonsense")
    with pytest.raises(ParameterError, match="method must be one of"):
        make_nmpc("sqp")
    ctrl = make_nmpc("rti", step=0.02, horizon=15)
    assert isinstance(ctrl, NMPCController) and ctrl.inner is None
    assert ctrl.period == 0.02 and ctrl.formulation.N == 15


def test_ipopt_status_mapping():
    m = NMPCIpopt.map_status
    assert m("Solve_Succeeded") is Status.OPTIMAL
    assert m("Solved_To_Acceptable_Level") is Status.INACCURATE
    assert m("Maximum_Iterations_Exceeded") is Status.ITERATION_LIMIT
    assert m("Infeasible_Problem_Detected") is Status.INFEASIBLE
    assert m("Invalid_Number_Detected") is Status.ERROR


def test_ipopt_and_one_converged_rti_agree_on_one_problem(form):
    """From a cold start the RTI iterates its SQP to convergence: same optimum as IPOPT."""
    ref = Helix()
    prob = form.problem(np.zeros(12), reference_preview(ref, 0.0, form, 0.0),
                        np.full(4, P.hover_thrust))
    a = NMPCIpopt(tol=1e-10).solve(prob)
    b = NMPCRTI(init_tol=1e-9).solve(prob)
    assert a.status is Status.OPTIMAL and b.status is Status.OPTIMAL
    assert b.iterations > 1 and a.setup_time > 0 and b.setup_time > 0
    assert a.violation < 1e-7 and b.violation < 1e-7
    # Gauss-Newton and the exact Hessian have the same stationary points here (small residuals
    # aside)
    assert abs(a.cost - b.cost) <= 1e-6 * max(1.0, a.cost)
    assert np.max(np.abs(a.x - b.x)) < 1e-4
    # a warm-started RTI call is one SQP iteration
    c = NMPCRTI().solve(prob, warm_start=b.x)
    assert c.status is Status.OPTIMAL and c.iterations == 1 and c.extras["step_norm"] < 1e-6


# -------------------------------------------------------------- closed loop
@pytest.mark.parametrize("method", METHODS)
def test_hover_holds(method):
    # the reference yaw is a full turn away from the vehicle's yaw: the preview wraps it
    ref = Hover(position=(1.0, -2.0, 3.0), yaw=0.3 + 2 * math.pi)
    x0 = np.zeros(12)
    x0[:3] = (1.0, -2.0, 3.0)
    x0[5] = 0.3
    log = simulate(make_nmpc(method), ref, duration=5.0, state0=x0)
    assert log.status is ExitStatus.COMPLETED
    assert np.max(np.linalg.norm(log.position_error, axis=1)) < 5e-3
    assert np.max(np.abs(log.state[:, 5] - 0.3)) < 1e-2
    _thrusts_ok(log)
    assert set(log.solve_status) == {"optimal"}


@pytest.mark.parametrize("method", METHODS)
def test_position_step_converges_without_overshoot(method):
    ref = Step(start=(0, 0, 0), end=(1, 1, 1), t_step=0.5)
    log = simulate(make_nmpc(method), ref, duration=6.0)
    assert log.status is ExitStatus.COMPLETED
    pos = log.state[:, :3]
    assert np.all(pos.max(axis=0) <= 1.10)      # at most 10 % overshoot
    assert np.all(pos.min(axis=0) >= -0.10)     # and no 10 % undershoot
    err = np.linalg.norm(log.position_error, axis=1)
    assert np.all(err[log.t >= 3.0] < 0.02)     # settled
    assert np.linalg.norm(pos[-1] - 1.0) < 1e-3
    _thrusts_ok(log)
    assert np.all(log.info["fallback"] == 0)


@pytest.fixture(scope="module")
def helix_logs():
    return {m: simulate(make_nmpc(m), Helix(), duration=20.0) for m in METHODS}


def test_both_methods_track_the_helix_and_agree(helix_logs):
    a, b = helix_logs["ipopt"], helix_logs["rti"]
    for log in (a, b):
        assert log.status is ExitStatus.COMPLETED and log.t_end == pytest.approx(20.0)
        _thrusts_ok(log)
        assert np.all(log.info["fallback"] == 0)
        assert all(Status(s).has_solution for s in log.solve_status)
    assert np.max(np.linalg.norm(a.state[:, :3] - b.state[:, :3], axis=1)) < 0.02
    ma, mb = compute_metrics(a, window=(5.0, 20.0)), compute_metrics(b, window=(5.0, 20.0))
    for ax in "xyz":
        assert ma[f"rmse_{ax}"] < 0.01 and mb[f"rmse_{ax}"] < 0.01
        assert mb[f"rmse_{ax}"] <= 1.10 * ma[f"rmse_{ax}"] + 1e-6
    # the warm start works: IPOPT needs few iterations after the transient, the RTI one
    assert np.median(a.iterations[a.outer_t > 5.0]) <= 5
    assert np.all(b.iterations[1:] == 1)


def test_believed_parameters_are_the_controllers_model():
    """Believing the vehicle 20 % heavier (no integral action): it hovers above the reference."""
    ctrl = make_nmpc("rti", believed=P.scaled(mass=1.2), disturbance_estimation=False)
    log = simulate(ctrl, Hover(), plant=P, duration=5.0)
    assert log.status is ExitStatus.COMPLETED
    assert log.state[-1, 2] > 0.01
    assert ctrl.params.mass == pytest.approx(1.2 * P.mass)


def test_a_failing_solve_applies_the_shifted_plan():
    ctrl = make_nmpc("rti")
    ref = Step(start=(0, 0, 0), end=(1, 1, 1), t_step=0.5)
    x = np.zeros(12)
    ctrl.reset(ref, x)
    cmd0 = ctrl.step(0.0, x, ref)
    assert cmd0.solve.ok and cmd0.info["fallback"] == 0
    plan = ctrl.formulation.unpack(cmd0.solve.x)[1]

    def boom(problem, warm_start):
        raise RuntimeError("solver crashed")

    ctrl.backend._solve = boom
    x1 = rk4_step(x, cmd0.thrusts, 0.05, P)
    for k in (1, 2):
        cmd = ctrl.step(0.05 * k, x1, ref)  # never raises
        assert cmd.solve.status is Status.ERROR and "solver crashed" in cmd.solve.extras["error"]
        assert cmd.info["fallback"] == 1
        assert np.allclose(cmd.thrusts, plan[k])
    # after N failures it holds hover thrust
    for k in range(3, 25):
        cmd = ctrl.step(0.05 * k, x1, ref)
    assert np.allclose(cmd.thrusts, P.hover_thrust)


# ------------------------------------------------------ offset-free NMPC
def test_disturbance_options_are_validated():
    o = NMPCOptions()
    assert o.disturbance_estimation is True
    assert make_nmpc("rti").estimator is not None
    assert make_nmpc("ipopt", disturbance_estimation=False).estimator is None
    for name in ("disturbance_tau_force", "disturbance_tau_torque", "disturbance_force_limit",
                 "disturbance_torque_limit"):
        for bad in (0.0, -1.0, math.inf):
            with pytest.raises(OptionError, match=name):
                make_nmpc("rti", **{name: bad})
    with pytest.raises(OptionError, match="disturbance_estimation"):
        make_nmpc("ipopt", disturbance_estimation="yes")
    assert make_nmpc("rti").describe()["disturbance_estimation"] is True


def test_predictions_hold_the_disturbance_parameters(form):
    x0 = np.zeros(12)
    x0[:3] = (1.0, 2.0, 3.0)
    d = np.array([0.5, -0.3, 0.4, 0.05, -0.04, 0.03])
    u = np.full(4, P.hover_thrust)
    preview = reference_preview(Hover(position=(1, 2, 3)), 0.0, form, 0.0, force=d[:3])
    prob = form.problem(x0, preview, u, disturbance=d)
    assert np.array_equal(prob.disturbance, d)
    X = [x0]
    for _ in range(form.N):
        X.append(np.asarray(form.Fd(X[-1], u, d)).ravel())
    w = form.initial_guess(x0)
    w[form.x_index] = np.array(X)
    assert prob.violation(w) < 1e-12                        # the rollout with d is feasible
    assert form.problem(x0, preview, u).violation(w) > 1e-3  # and not without it
    assert prob.violation(form.shift(w, d)) > 0 \
        and form.problem(X[1], preview, u, disturbance=d).violation(form.shift(w, d)) < 1e-12
    # the steady-state target: the thrust vector balances gravity and the force
    f = np.array([0.0, 0.0, P.mass * P.gravity]) - d[:3]
    assert np.allclose(preview[:, 12], np.linalg.norm(f) / 4)
    assert np.allclose(preview[:, 7], math.atan2(f[0], f[2]))       # pitch back against +x
    assert np.allclose(preview[:, 6], math.asin(-f[1] / np.linalg.norm(f)))  # roll against -y
    assert preview[0, 6] < 0 and preview[0, 7] < 0
    with pytest.raises(ParameterError, match="disturbance must be"):
        form.problem(x0, preview, u, disturbance=np.zeros(5))


def test_estimator_recovers_a_constant_disturbance_of_the_model(form):
    """On the model itself a constant force shrinks the estimate's error by 1 - g_F per step."""
    est = DisturbanceEstimator(form)
    g_f, g_m = est.gain_force, est.gain_torque
    assert g_f == pytest.approx(1 - math.exp(-0.05 / 0.15)) \
        and g_m == pytest.approx(1 - math.exp(-1.0))
    u = np.full(4, P.hover_thrust)
    for d in (np.array([0.5, -0.3, 0.4, 0, 0, 0]), np.array([0.5, -0.3, 0.4, 0.05, -0.04, 0.03])):
        est.reset()
        x, t = np.zeros(12), 0.0
        assert np.array_equal(est.update(t, x), np.zeros(6))  # nothing recorded: held
        for k in range(40):
            est.record(t, x, u)
            x = np.asarray(form.Fd(x, u, d)).ravel()
            t += form.h
            e = est.update(t, x)
            if k == 0 and not d[3:].any():
                assert np.allclose(e[:3], g_f * d[:3], rtol=1e-9)
        assert np.allclose(e, d, rtol=1e-4, atol=1e-6)
    # a gap in time holds the estimate
    est.record(t, x, u)
    held = est.estimate.copy()
    assert np.array_equal(est.update(t + 2 * form.h, np.asarray(form.Fd(x, u, 2 * d)).ravel()),
                          held)


def test_estimator_is_clamped(form):
    est = DisturbanceEstimator(form)
    u = np.full(4, P.hover_thrust)
    x = np.zeros(12)
    roll = 2 * P.arm_length * min(P.hover_thrust - P.thrust_min, P.thrust_max - P.hover_thrust)
    for huge in (np.array([100.0, 0.0, -100.0, 0.0, 0.0, 0.0]),
                 np.array([0.0, 0.0, 0.0, 50.0, -50.0, 50.0])):
        est.reset()
        t = 0.0
        for _ in range(20):  # always from the same state: the prediction error stays large
            est.record(t, x, u)
            t += form.h
            e = est.update(t, np.asarray(form.Fd(x, u, huge)).ravel())
        if huge[:3].any():
            assert np.linalg.norm(e[:3]) == pytest.approx(0.5 * P.mass * P.gravity)
            assert np.allclose(e[:3] / np.linalg.norm(e[:3]), huge[:3] / np.linalg.norm(huge[:3]),
                               atol=1e-9)
        else:
            assert np.allclose(e[3:], [roll, -roll, P.yaw_authority()])


@pytest.mark.parametrize("method", METHODS)
def test_a_constant_force_leaves_no_offset_with_estimation(method):
    dist = ConstantDisturbance(force=(0.5, -0.3, 0.4))
    on = simulate(make_nmpc(method), Hover(), disturbance=dist, duration=8.0)
    off = simulate(make_nmpc(method, disturbance_estimation=False), Hover(), disturbance=dist,
                   duration=8.0)
    for log in (on, off):
        assert log.status is ExitStatus.COMPLETED
        _thrusts_ok(log)
    late = on.t >= 4.0
    assert np.max(np.linalg.norm(on.position_error[late], axis=1)) < 0.01
    assert np.linalg.norm(on.position_error[-1]) < 1e-3
    assert np.linalg.norm(off.position_error[-1]) > 0.05  # the plain NMPC: about 0.12 m
    F = np.c_[on.info["dist_fx"], on.info["dist_fy"], on.info["dist_fz"]]
    M = np.c_[on.info["dist_mx"], on.info["dist_my"], on.info["dist_mz"]]
    k = on.outer_t >= 4.0
    assert np.all(np.linalg.norm(F[k] - dist.force, axis=1) < 0.02 * np.linalg.norm(dist.force))
    assert np.all(np.abs(M[k]) < 1e-3)
    assert np.allclose(on.info["dist_force_norm"], np.linalg.norm(F, axis=1))
    assert "dist_fx" not in off.info


def test_a_wrong_believed_mass_leaves_no_offset_with_estimation():
    ctrl = make_nmpc("rti", believed=P.scaled(mass=1.2))
    log = simulate(ctrl, Hover(), plant=P, duration=8.0)
    assert log.status is ExitStatus.COMPLETED
    assert np.max(np.linalg.norm(log.position_error[log.t >= 4.0], axis=1)) < 1e-3
    # the model believes a heavier vehicle: the lumped estimate is the missing lift, 0.2 m g
    assert log.info["dist_fz"][-1] == pytest.approx(0.2 * P.mass * P.gravity, rel=0.02)


def test_seed_disturbance_on_the_helix_estimation_beats_the_plain_nmpc():
    plant = QuadrotorParams(kappa=0.05)
    dist = SeedDisturbance()
    logs = {name: simulate(make_nmpc(m, believed=plant, disturbance_estimation=on), Helix(),
                           plant=plant, disturbance=dist, duration=20.0)
            for name, m, on in (("ipopt", "ipopt", True), ("rti", "rti", True),
                                ("plain", "rti", False))}
    for log in logs.values():
        assert log.status is ExitStatus.COMPLETED and log.t_end == pytest.approx(20.0)
        _thrusts_ok(log, plant)
    m = {k: compute_metrics(v, window=(5.0, 20.0)) for k, v in logs.items()}
    for ax in "xyz":
        assert m["rti"][f"rmse_{ax}"] < 0.5 * m["plain"][f"rmse_{ax}"]
        assert m["rti"][f"rmse_{ax}"] <= 1.10 * m["ipopt"][f"rmse_{ax}"] + 1e-6
    # the step force along x is seen: the estimate's mean over 12-20 s is about 0.5 N
    k = logs["rti"].outer_t >= 12.0
    assert np.mean(logs["rti"].info["dist_fx"][k]) == pytest.approx(0.5, abs=0.05)
