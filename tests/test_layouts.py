"""The packed arrays the compiled kernels read: each layout against its packer, one test per
layout."""

import numpy as np
import pytest

from mpcbench.model import params as pl
from mpcbench.model import smc as sl
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.plant import N_STATE, X_ATT, X_POS, X_RATES, X_VEL, Quadrotor
from mpcbench.model.smc import SMC, SMCGains, pack_command


def _covers(spans: list[tuple[int, int]], length: int) -> None:
    """The (offset, size) spans tile [0, length) exactly once."""
    cells = np.zeros(length, dtype=int)
    for offset, size in spans:
        cells[offset:offset + size] += 1
    assert np.all(cells == 1), cells


def test_params_layout():
    I = np.array([[0.031, 0.001, -0.002], [0.001, 0.032, 0.003], [-0.002, 0.003, 0.041]])
    p = QuadrotorParams(mass=1.7, inertia=I, arm_length=0.23, gravity=9.7, kappa=0.021,
                        thrust_min=0.1, thrust_max=9.5, motor_time_constant=0.02)
    a = p.as_array()
    assert a.shape == (pl.PARAMS_LEN,)
    assert a[pl.P_MASS] == 1.7
    np.testing.assert_array_equal(a[pl.P_I:pl.P_I + 9], I.ravel())
    np.testing.assert_allclose(a[pl.P_IINV:pl.P_IINV + 9].reshape(3, 3) @ I, np.eye(3), atol=1e-12)
    assert (a[pl.P_ARM], a[pl.P_KAPPA], a[pl.P_G]) == (0.23, 0.021, 9.7)
    assert (a[pl.P_FMIN], a[pl.P_FMAX], a[pl.P_TAU]) == (0.1, 9.5, 0.02)
    _covers([(pl.P_MASS, 1), (pl.P_I, 9), (pl.P_IINV, 9), (pl.P_ARM, 1), (pl.P_KAPPA, 1),
             (pl.P_G, 1), (pl.P_FMIN, 1), (pl.P_FMAX, 1), (pl.P_TAU, 1)], pl.PARAMS_LEN)


def test_gains_layout():
    g = SMCGains(lambda_v=(1.1, 1.2, 1.3), k_v=(2.1, 2.2, 2.3), phi_v=(3.1, 3.2, 3.3),
                 lambda_w=(4.1, 4.2, 4.3), k_w=(5.1, 5.2, 5.3), phi_w=(6.1, 6.2, 6.3),
                 attitude_gain=(7.1, 7.2, 7.3), switching="sign", max_tilt=0.5,
                 integral_limit_v=1.5, integral_limit_w=0.4)
    a = g.as_array()
    assert a.shape == (sl.GAINS_LEN,)
    for offset, field in ((sl.G_LV, "lambda_v"), (sl.G_KV, "k_v"), (sl.G_PHIV, "phi_v"),
                          (sl.G_LW, "lambda_w"), (sl.G_KW, "k_w"), (sl.G_PHIW, "phi_w"),
                          (sl.G_KATT, "attitude_gain")):
        np.testing.assert_array_equal(a[offset:offset + 3], getattr(g, field))
    assert (a[sl.G_SIGN], a[sl.G_TILT], a[sl.G_ILV], a[sl.G_ILW]) == (1.0, 0.5, 1.5, 0.4)
    assert SMCGains(switching="sat").as_array()[sl.G_SIGN] == 0.0
    _covers([(o, 3) for o in (sl.G_LV, sl.G_KV, sl.G_PHIV, sl.G_LW, sl.G_KW, sl.G_PHIW, sl.G_KATT)]
            + [(o, 1) for o in (sl.G_SIGN, sl.G_TILT, sl.G_ILV, sl.G_ILW)], sl.GAINS_LEN)


def test_command_layout():
    out = np.full(sl.CMD_LEN, np.nan)
    pack_command(out, velocity=[1.0, 2.0, 3.0], acceleration=[4.0, 5.0, 6.0], yaw=7.0, yaw_rate=8.0,
                 body_rates=[9.0, 10.0, 11.0])
    np.testing.assert_array_equal(out[sl.C_VEL:sl.C_VEL + 3], [1, 2, 3])
    np.testing.assert_array_equal(out[sl.C_ACC:sl.C_ACC + 3], [4, 5, 6])
    assert (out[sl.C_YAW], out[sl.C_YAWRATE], out[sl.C_MODE]) == (7.0, 8.0, sl.MODE_RATES)
    np.testing.assert_array_equal(out[sl.C_RATES:sl.C_RATES + 3], [9, 10, 11])
    np.testing.assert_array_equal(out[sl.C_THRUST:sl.C_THRUST + 4], 0.0)
    pack_command(out, velocity=[1.0, 2.0, 3.0], acceleration=[0.0, 0.0, 0.0])
    assert out[sl.C_MODE] == sl.MODE_ATTITUDE and np.all(out[sl.C_RATES:sl.C_RATES + 3] == 0)
    pack_command(out, thrusts=[1.0, 2.0, 3.0, 4.0])
    assert out[sl.C_MODE] == sl.MODE_THRUST
    np.testing.assert_array_equal(out[sl.C_THRUST:sl.C_THRUST + 4], [1, 2, 3, 4])
    np.testing.assert_array_equal(out[:sl.C_MODE], 0.0)
    with pytest.raises(ValueError, match="neither a velocity nor rotor thrusts"):
        pack_command(out)
    _covers([(sl.C_VEL, 3), (sl.C_ACC, 3), (sl.C_YAW, 1), (sl.C_YAWRATE, 1), (sl.C_RATES, 3),
             (sl.C_MODE, 1), (sl.C_THRUST, 4)], sl.CMD_LEN)
    assert len({sl.MODE_ATTITUDE, sl.MODE_RATES, sl.MODE_THRUST}) == 3


def test_smc_state_layout():
    """The inner loop writes its integrators and last commands where the SMC's views read them."""
    smc = SMC(QuadrotorParams(), SMCGains.tuned())
    cmd = np.zeros(sl.CMD_LEN)
    pack_command(cmd, velocity=[2.0, -1.0, 0.5], acceleration=[0.3, 0.0, 0.0], yaw=0.2)
    x = np.zeros(N_STATE)
    smc.step(x, cmd, 1e-3)
    s = smc.state
    assert s.shape == (sl.SMC_STATE_LEN,)
    # e_v dt, V = 0
    np.testing.assert_allclose(s[sl.S_IV:sl.S_IV + 3], np.array([2.0, -1.0, 0.5]) * 1e-3)
    np.testing.assert_array_equal(smc.force_demand, s[sl.S_FDES:sl.S_FDES + 3])
    np.testing.assert_array_equal(smc.attitude_command, s[sl.S_ATT:sl.S_ATT + 3])
    assert smc.attitude_command[2] == pytest.approx(0.2)       # the yaw command
    assert smc.force_demand[0] > 0 and smc.attitude_command[1] > 0  # +x force: pitch forward
    assert s[sl.S_RATES + 1] > 0  # the attitude loop's pitch-rate command towards the pitch command
    _covers([(sl.S_IV, 3), (sl.S_IW, 3), (sl.S_FDES, 3), (sl.S_ATT, 3), (sl.S_RATES, 3)],
            sl.SMC_STATE_LEN)


def test_state_layout():
    x = Quadrotor.hover_state(position=(1.0, 2.0, 3.0), yaw=0.4)
    np.testing.assert_array_equal(x[X_POS:X_POS + 3], [1.0, 2.0, 3.0])
    assert x[X_ATT + 2] == 0.4 and not x[X_VEL:X_VEL + 3].any() and not x[X_RATES:X_RATES + 3].any()
    _covers([(X_POS, 3), (X_ATT, 3), (X_VEL, 3), (X_RATES, 3)], N_STATE)
