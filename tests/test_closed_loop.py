"""The inner loop, the simulator and the metrics."""

import math

import numpy as np
import pytest

from mpcbench import ParameterError
from mpcbench.control.base import Command, Controller
from mpcbench.control.standalone import StandaloneSMC
from mpcbench.model.disturbances import (
    ConstantDisturbance,
    FunctionDisturbance,
    SeedDisturbance,
    SumOfTerms,
    make_disturbance,
)
from mpcbench.model.kinematics import reference_attitude
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.references import Helix, Hover, Lemniscate, Step, make_reference
from mpcbench.model.smc import CMD_LEN, SMC, SMCGains
from mpcbench.simulation.metrics import compute_metrics
from mpcbench.simulation.simulate import ExitStatus, simulate

P = QuadrotorParams()


class Thrusts(Controller):
    """Holds fixed rotor thrusts (no inner loop)."""

    name = "thrusts"

    def __init__(self, F, period=0.01):
        self.F = np.asarray(F, dtype=float)
        self.period = period
        self.inner = None

    def step(self, t, state, reference):
        return Command(thrusts=self.F)


class Raises(Controller):
    name = "raises"
    period = 0.01

    def step(self, t, state, reference):
        if t >= 0.5:
            raise RuntimeError("boom")
        return Command(thrusts=np.full(4, P.hover_thrust))


def test_standalone_smc_tracks_the_helix():
    log = simulate(StandaloneSMC(), Helix(), duration=30.0)
    assert log.status is ExitStatus.COMPLETED
    err = np.linalg.norm(log.position_error, axis=1)
    assert err[log.t > 15].max() < 0.05
    assert err.max() < 3.0  # the start transient is bounded too
    m = compute_metrics(log)
    assert 0 < m["settling_time"] < 15


def test_standalone_smc_tracks_a_lemniscate_and_a_step():
    log = simulate(StandaloneSMC(), Lemniscate(), duration=30.0)
    assert log.status is ExitStatus.COMPLETED
    assert np.linalg.norm(log.position_error, axis=1)[log.t > 15].max() < 0.1
    log = simulate(StandaloneSMC(), Step(end=(2.0, -1.0, 1.0), t_step=0.5), duration=15.0)
    assert log.status is ExitStatus.COMPLETED
    assert np.linalg.norm(log.position_error[-1]) < 0.02


@pytest.mark.parametrize("factor", [0.8, 1.2])
def test_smc_with_wrong_believed_mass_and_inertia_still_tracks(factor):
    c = StandaloneSMC(believed=P.scaled(mass=factor, inertia=factor))
    log = simulate(c, Helix(), plant=P, duration=30.0)
    assert log.status is ExitStatus.COMPLETED
    assert np.linalg.norm(log.position_error, axis=1)[log.t > 20].max() < 0.1


def test_seed_disturbance_is_rejected_on_a_yaw_capable_airframe():
    plant = QuadrotorParams(kappa=0.05)
    log = simulate(StandaloneSMC(believed=plant), Helix(), plant=plant,
                   disturbance=SeedDisturbance(), duration=25.0)
    assert log.status is ExitStatus.COMPLETED
    m = compute_metrics(log, window=(10.0, 25.0))
    assert max(m["rmse_x"], m["rmse_y"], m["rmse_z"]) < 0.1


def test_sign_switching_chatters_more_than_sat():
    res = {}
    for sw in ("sat", "sign"):
        log = simulate(StandaloneSMC(gains=SMCGains.tuned(switching=sw)), Hover(position=(0, 0, 1)),
                       duration=5.0, state0=np.r_[0.0, 0.0, 0.9, np.zeros(9)])
        res[sw] = compute_metrics(log, window=(2.0, 5.0))["chattering"]
    assert res["sign"] > 10 * res["sat"]


def test_seed_gains_diverge_and_the_run_ends_cleanly():
    log = simulate(StandaloneSMC(gains=SMCGains.seed()), Helix(), duration=30.0)
    assert log.status is ExitStatus.DIVERGED
    assert "tilt" in log.reason or "position" in log.reason or "non-finite" in log.reason
    n = log.t.size
    assert log.state.shape == (n, 12) and log.thrust_cmd.shape == (n - 1, 4)
    assert log.t_end == pytest.approx(log.t[-1]) and log.t_end < 30.0
    m = compute_metrics(log)
    assert m["status"] == "diverged" and math.isnan(m["settling_time"])


def test_non_finite_command_diverges_without_raising():
    log = simulate(Thrusts([np.nan] * 4), Hover(), duration=1.0)
    # NaN thrusts are clipped by the plant's limits? No: NaN survives clipping and poisons the
    # state.
    assert log.status is ExitStatus.DIVERGED and "non-finite" in log.reason


def test_controller_exception_is_recorded():
    log = simulate(Raises(), Hover(), duration=2.0)
    assert log.status is ExitStatus.CONTROLLER_ERROR
    assert "boom" in log.reason and log.t_end == pytest.approx(0.5)


def test_disturbance_reaches_the_plant():
    # no thrust, an upward force equal to the weight: the vehicle floats
    d = ConstantDisturbance(force=(0.0, 0.0, P.mass * P.gravity))
    log = simulate(Thrusts(np.zeros(4)), Hover(), disturbance=d, duration=1.0)
    assert np.max(np.abs(log.state[:, :3])) < 1e-9
    # a user function works the same way
    f = FunctionDisturbance(lambda t: np.column_stack([np.zeros((t.size, 2)),
                                                       np.full(t.size, P.mass * P.gravity),
                                                       np.zeros((t.size, 3))]))
    log2 = simulate(Thrusts(np.zeros(4)), Hover(), disturbance=f, duration=1.0)
    np.testing.assert_allclose(log2.state, log.state)


def test_motor_lag_is_first_order():
    tau = 0.05
    plant = QuadrotorParams(motor_time_constant=tau)
    F1 = 1.2 * plant.hover_thrust
    log = simulate(Thrusts([F1] * 4), Hover(), plant=plant, duration=0.3)
    k = round(tau / 1e-3)
    # mean thrust over step k-1..k is close to the exponential at t = tau - dt/2
    F0 = plant.hover_thrust
    expected = F1 + (F0 - F1) * math.exp(-(tau - 0.5e-3) / tau)
    assert log.thrust[k - 1, 0] == pytest.approx(expected, rel=1e-4)
    assert log.thrust_cmd[0, 0] == pytest.approx(F1)


def test_period_must_be_a_multiple_of_dt():
    with pytest.raises(ParameterError, match="multiple of dt"):
        simulate(StandaloneSMC(period=0.0105), Hover(), duration=1.0)
    with pytest.raises(ParameterError, match="duration"):
        simulate(StandaloneSMC(), Hover(), duration=-1.0)


def test_allocation_respects_limits_and_sacrifices_yaw_first():
    smc = SMC(P, SMCGains.tuned())
    from mpcbench.model.smc import nb_allocate
    out = np.empty(4)
    f, tx, ty, tz = P.mass * P.gravity, 0.2, -0.1, 5.0  # absurd yaw demand
    nb_allocate(f, tx, ty, tz, smc.p_array, out)
    assert np.all(out >= P.thrust_min - 1e-12) and np.all(out <= P.thrust_max + 1e-12)
    l = P.arm_length
    assert out.sum() == pytest.approx(f)
    assert l * (out[3] - out[1]) == pytest.approx(tx)
    assert l * (out[0] - out[2]) == pytest.approx(ty)
    mz = P.kappa * (out[3] + out[1] - out[2] - out[0])
    assert 0 < mz < tz


def test_smc_step_python_entry_point():
    smc = SMC(P, SMCGains.tuned())
    cmd = np.zeros(CMD_LEN)
    F = smc.step(np.zeros(12), cmd, 1e-3)
    np.testing.assert_allclose(F, P.hover_thrust, rtol=1e-12)  # at rest, zero command: hover


def test_seed_disturbance_exactly_as_written():
    d = SeedDisturbance().evaluate(np.array([5.0, 10.0, 33.3, 60.0, 60.5]))
    assert np.all(d[[0, 4]] == 0)
    t = 33.3
    np.testing.assert_allclose(d[2], [0.5, 0.2 * np.cos(5 * t) - 0.2 * np.sin(5 * t),
                                      0.2 * np.sin(5 * t), 0.5 * np.cos(2 * t),
                                      0.5 * np.sin(3 * t) - 0.1 * np.cos(2 * t),
                                      0.5 * np.sin(2 * t)])


def test_sum_of_terms_and_bad_terms():
    d = make_disturbance("terms", terms=[{"channel": "fx", "amplitude": 1.0},
                                         {"channel": "mz", "amplitude": 0.5, "omega": 2.0,
                                          "phase": 0.0, "t_start": 1.0, "t_end": 2.0}])
    v = d.evaluate(np.array([0.0, 1.5]))
    np.testing.assert_allclose(v[:, 0], 1.0)
    np.testing.assert_allclose(v[:, 5], [0.0, 0.5 * np.sin(3.0)])
    with pytest.raises(ParameterError, match="channel"):
        SumOfTerms(terms=[{"channel": "fq", "amplitude": 1.0}])
    with pytest.raises(ParameterError, match="unknown key 'freq'"):
        SumOfTerms(terms=[{"channel": "fx", "amplitude": 1.0, "freq": 2}])
    with pytest.raises(ParameterError, match="unknown disturbance"):
        make_disturbance("wind")


def test_helix_derivatives_are_consistent():
    h = Helix()
    t = np.linspace(0, 30, 301)
    r = h.evaluate(t)
    eps = 1e-5
    rp, rm = h.evaluate(t + eps), h.evaluate(t - eps)
    np.testing.assert_allclose((rp.pos - rm.pos) / (2 * eps), r.vel, atol=1e-6)
    np.testing.assert_allclose((rp.vel - rm.vel) / (2 * eps), r.acc, atol=1e-6)
    np.testing.assert_allclose((rp.acc - rm.acc) / (2 * eps), r.jerk, atol=1e-6)
    np.testing.assert_allclose((rp.yaw - rm.yaw) / (2 * eps), r.yaw_rate, atol=1e-6)
    assert np.linalg.norm(r.vel[0]) == pytest.approx(np.sqrt(17.0))  # 4.12 m/s at the start
    np.testing.assert_allclose(r.pos[0], 0.0)
    lem = Lemniscate()
    q, qp, qm = lem.evaluate(t), lem.evaluate(t + eps), lem.evaluate(t - eps)
    np.testing.assert_allclose((qp.pos - qm.pos) / (2 * eps), q.vel, atol=1e-6)
    np.testing.assert_allclose((qp.vel - qm.vel) / (2 * eps), q.acc, atol=1e-6)


def test_reference_factory_rejects_unknown_names():
    with pytest.raises(ParameterError, match="unknown reference 'spiral'"):
        make_reference("spiral")
    with pytest.raises(ParameterError, match="has no parameter 'radiuss'"):
        make_reference("helix", radiuss=3)


def test_reference_attitude_of_hover_is_level():
    att = reference_attitude(np.zeros((3, 3)), np.array([0.0, 1.0, -2.0]))
    np.testing.assert_allclose(att[:, :2], 0.0, atol=1e-15)


def test_gains_validation_names_the_field():
    with pytest.raises(ParameterError, match="switching"):
        SMCGains(switching="tanh")
    with pytest.raises(ParameterError, match="phi_v"):
        SMCGains(phi_v=0.0)
    with pytest.raises(ParameterError, match="k_w"):
        SMCGains(k_w=(1.0, 2.0))
    with pytest.raises(ParameterError, match="max_tilt"):
        SMCGains(max_tilt=2.0)


def test_metrics_on_a_known_run():
    # start 1 m off a hover point: the settling time is when the error last exceeds 0.1 m
    log = simulate(StandaloneSMC(), Hover(position=(0, 0, 0)), duration=12.0,
                   state0=np.r_[1.0, np.zeros(11)])
    m = compute_metrics(log)
    err = np.linalg.norm(log.position_error, axis=1)
    last = np.flatnonzero(err > 0.1)[-1]
    assert m["settling_time"] == pytest.approx(log.t[last + 1])
    assert m["max_position_error"] == pytest.approx(1.0)
    assert m["rmse_y"] < m["rmse_x"]
    tv = np.abs(np.diff(log.thrust_cmd, axis=0)).sum() / (log.thrust_cmd.shape[0] * log.dt)
    assert m["chattering"] == pytest.approx(tv)
    assert math.isnan(m["solve_time_mean"])  # no optimiser in this controller
    late = compute_metrics(log, window=(100.0, 200.0))
    assert math.isnan(late["rmse_x"])


# every shipped reference at its defaults with every tuned preset (the SMC, and the cascade
# with DAQP); the `seed` presets are the paper's own numbers, which diverge within seconds on a
# moving reference (docs/deviations.md, 7): a result the presets study reports, not refused
FLYABLE = [("smc", "tuned", None), ("mpc-smc", "tuned", "daqp"),
           ("mpc-smc", "tuned-attitude", "daqp")]


@pytest.mark.parametrize("reference", ["helix", "hover", "step", "lemniscate"])
@pytest.mark.parametrize("controller, preset, backend", FLYABLE,
                         ids=[f"{c}-{p}" for c, p, _ in FLYABLE])
def test_every_shipped_reference_flies_with_every_preset(reference, controller, preset,
                                                         backend):
    from mpcbench.study.parse import parse_study
    from mpcbench.study.runner import _simulate

    backends = f'backends = ["{backend}"]' if backend else ""
    study = parse_study(f"""
        [study]
        name = "fly"
        duration = 20.0
        [[controllers]]
        type = "{controller}"
        presets = ["{preset}"]
        {backends}
        [[scenarios]]
        name = "s"
        reference = "{reference}"
        [[tables]]
        name = "t"
        metrics = ["rmse_x"]
    """.replace("\n        ", "\n"), "fly")
    (spec,) = study.runs()
    log, _ = _simulate(spec)
    assert log.status is ExitStatus.COMPLETED, (log.status, log.reason, log.t[-1])
