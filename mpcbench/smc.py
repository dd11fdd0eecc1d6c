"""The sliding-mode inner loop: velocity -> force -> attitude -> body rates -> torques.

The seed's law is dimensionally inconsistent (seed-notes item 3) and asks a
quadrotor for a full 3-D force (item 1). mpcbench implements the consistent
version documented in ``docs/deviations.md``:

Translational channel (inertial velocity ``V = T v``, error ``e_v = V_d - V``),
integral sliding surface of relative degree one from force to velocity::

    s_v   = e_v + Lambda_v int e_v
    F_des = m (a_d + Lambda_v e_v + K_v sw(s_v / Phi_v)) - G

so that ``s_v' = -K_v sw(.) - F_d / m`` (equivalent + switching control).
``F_des`` is limited to ``max_tilt``; collective thrust ``f = F_des . b3`` and
the desired roll and pitch follow from the direction of ``F_des`` at the
measured yaw (closed form for ZYX angles). A proportional attitude loop
(``attitude_gain``) turns the Euler-angle error into the body-rate command
``w_d = R^-1 (K_att (delta_d - delta) + [0, 0, psi_d'])``, unless the outer
loop commands body rates itself (the seed's structure).

Rotational channel (body rates, error ``e_w = w_d - w``)::

    s_w = e_w + Lambda_w int e_w
    M   = I (Lambda_w e_w + K_w sw(s_w / Phi_w)) + w x I w

``sw`` is ``sat`` (boundary layer) or ``sign``. Thrust and torques go through
the inverse of the seed's mixer; when a rotor would saturate, the yaw torque is
reduced first (yaw has the least authority), then thrusts are clipped.
All of it uses the parameters the controller *believes* in.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .params import QuadrotorParams, SMCGains
from .plant import P_ARM, P_FMAX, P_FMIN, P_G, P_I, P_KAPPA, P_MASS, _nb_rotation

__all__ = ["SMC", "CMD_LEN", "SMC_STATE_LEN", "MODE_ATTITUDE", "MODE_RATES", "MODE_THRUST"]

# command array layout (what Command is packed into)
C_VEL, C_ACC, C_YAW, C_YAWRATE, C_RATES, C_MODE, C_THRUST = 0, 3, 6, 7, 8, 11, 12
CMD_LEN = 16
MODE_ATTITUDE, MODE_RATES, MODE_THRUST = 0, 1, 2

# gain array layout (SMCGains.as_array)
G_LV, G_KV, G_PHIV, G_LW, G_KW, G_PHIW, G_KATT, G_SIGN, G_TILT, G_ILV, G_ILW = 0, 3, 6, 9, 12, 15, 18, 21, 22, 23, 24

# controller state layout
S_IV, S_IW, S_FDES, S_ATT, S_RATES = 0, 3, 6, 9, 12
SMC_STATE_LEN = 15

_jit = nb.njit(cache=True, nogil=True)


@_jit
def _sw(s, phi, use_sign):
    if use_sign:
        return 1.0 if s > 0 else (-1.0 if s < 0 else 0.0)
    z = s / phi
    return 1.0 if z > 1.0 else (-1.0 if z < -1.0 else z)


@_jit
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@_jit
def _nb_allocate(f, tx, ty, tz, pb, out):
    """Rotor thrusts from collective thrust and torques (inverse seed mixer),
    reducing the yaw torque first when a rotor would leave [Fmin, Fmax]."""
    l, k = pb[P_ARM], pb[P_KAPPA]
    fmin, fmax = pb[P_FMIN], pb[P_FMAX]
    # without yaw: F = base; yaw adds tz/(4k) * [-1, 1, -1, 1]
    base0 = 0.25 * f + 0.5 * ty / l
    base1 = 0.25 * f - 0.5 * tx / l
    base2 = 0.25 * f - 0.5 * ty / l
    base3 = 0.25 * f + 0.5 * tx / l
    y = tz / (4.0 * k)
    alpha = 1.0
    bases = (base0, base1, base2, base3)
    signs = (-1.0, 1.0, -1.0, 1.0)
    for i in range(4):
        b = bases[i]
        dy = signs[i] * y
        if b >= fmin and b <= fmax and dy != 0.0:
            if b + dy > fmax:
                alpha = min(alpha, (fmax - b) / dy)
            elif b + dy < fmin:
                alpha = min(alpha, (fmin - b) / dy)
    alpha = max(alpha, 0.0)
    for i in range(4):
        v = bases[i] + alpha * signs[i] * y
        out[i] = fmin if v < fmin else (fmax if v > fmax else v)


@_jit
def _nb_smc(x, tau, cmd, pb, g, dt, cs, out):
    """One inner-loop step: rotor thrust commands into ``out`` (4); updates ``cs``."""
    T = np.empty((3, 3))
    phi, theta, psi = x[3], x[4], x[5]
    _nb_rotation(phi, theta, psi, T)
    m = pb[P_MASS]
    use_sign = g[G_SIGN] > 0.5
    # ---- translational SMC on the inertial velocity
    F = np.empty(3)
    for i in range(3):
        V = T[i, 0] * x[6] + T[i, 1] * x[7] + T[i, 2] * x[8]
        vd = cmd[C_VEL + i] + cmd[C_ACC + i] * tau
        ev = vd - V
        iv = cs[S_IV + i] + ev * dt
        lim = g[G_ILV]
        iv = lim if iv > lim else (-lim if iv < -lim else iv)
        cs[S_IV + i] = iv
        s = ev + g[G_LV + i] * iv
        F[i] = m * (cmd[C_ACC + i] + g[G_LV + i] * ev + g[G_KV + i] * _sw(s, g[G_PHIV + i], use_sign))
    F[2] += m * pb[P_G]
    # tilt limit: keep the vertical component, scale the horizontal one
    fz_min = 0.05 * m * pb[P_G]
    if F[2] < fz_min:
        F[2] = fz_min
    h = math.hypot(F[0], F[1])
    hmax = F[2] * math.tan(g[G_TILT])
    if h > hmax:
        F[0] *= hmax / h
        F[1] *= hmax / h
    for i in range(3):
        cs[S_FDES + i] = F[i]
    fn = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
    # collective thrust: projection on the body z axis
    f = F[0] * T[0, 2] + F[1] * T[1, 2] + F[2] * T[2, 2]
    fmax_tot = 4.0 * pb[P_FMAX]
    f = 0.0 if f < 0.0 else (fmax_tot if f > fmax_tot else f)
    # desired roll/pitch from the force direction at the measured yaw
    sp, cp = math.sin(psi), math.cos(psi)
    arg = (F[0] * sp - F[1] * cp) / fn
    arg = 1.0 if arg > 1.0 else (-1.0 if arg < -1.0 else arg)
    phi_d = math.asin(arg)
    theta_d = math.atan2(F[0] * cp + F[1] * sp, F[2])
    psi_d = cmd[C_YAW] + cmd[C_YAWRATE] * tau
    cs[S_ATT] = phi_d
    cs[S_ATT + 1] = theta_d
    cs[S_ATT + 2] = psi_d
    # ---- body-rate command
    wd = np.empty(3)
    if cmd[C_MODE] == 1.0:
        for i in range(3):
            wd[i] = cmd[C_RATES + i]
    else:
        e0 = g[G_KATT] * (phi_d - phi)
        e1 = g[G_KATT + 1] * (theta_d - theta)
        e2 = g[G_KATT + 2] * _wrap(psi_d - psi) + cmd[C_YAWRATE]
        # omega = R^-1 delta'
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        wd[0] = e0 - st * e2
        wd[1] = cf * e1 + sf * ct * e2
        wd[2] = -sf * e1 + cf * ct * e2
    for i in range(3):
        cs[S_RATES + i] = wd[i]
    # ---- rotational SMC on the body rates
    I = pb[P_I:P_I + 9]
    w0, w1, w2 = x[9], x[10], x[11]
    acc = np.empty(3)
    for i in range(3):
        ew = wd[i] - x[9 + i]
        iw = cs[S_IW + i] + ew * dt
        lim = g[G_ILW]
        iw = lim if iw > lim else (-lim if iw < -lim else iw)
        cs[S_IW + i] = iw
        s = ew + g[G_LW + i] * iw
        acc[i] = g[G_LW + i] * ew + g[G_KW + i] * _sw(s, g[G_PHIW + i], use_sign)
    Iw0 = I[0] * w0 + I[1] * w1 + I[2] * w2
    Iw1 = I[3] * w0 + I[4] * w1 + I[5] * w2
    Iw2 = I[6] * w0 + I[7] * w1 + I[8] * w2
    tx = I[0] * acc[0] + I[1] * acc[1] + I[2] * acc[2] + (w1 * Iw2 - w2 * Iw1)
    ty = I[3] * acc[0] + I[4] * acc[1] + I[5] * acc[2] + (w2 * Iw0 - w0 * Iw2)
    tz = I[6] * acc[0] + I[7] * acc[1] + I[8] * acc[2] + (w0 * Iw1 - w1 * Iw0)
    _nb_allocate(f, tx, ty, tz, pb, out)


class SMC:
    """The sliding-mode inner loop with the parameters the controller believes in.

    Parameters
    ----------
    believed : QuadrotorParams
        Mass, inertia, arm, kappa and rotor limits the controller uses (not the plant's).
    gains : SMCGains
        Default: the seed's gains (Lambda = 2, K = 5, Phi = 0.1).

    The compiled step runs inside the simulator at the inner rate; ``state``
    holds the integrators and the last force demand, attitude and rate commands
    (readable by an outer loop).
    """

    def __init__(self, believed: QuadrotorParams | None = None, gains: SMCGains | None = None) -> None:
        self.believed = believed or QuadrotorParams()
        self.gains = gains or SMCGains.seed()
        self.p_array = self.believed.as_array()
        self.g_array = self.gains.as_array()
        self.state = np.zeros(SMC_STATE_LEN)

    def reset(self) -> None:
        self.state[:] = 0.0

    @property
    def force_demand(self) -> np.ndarray:
        """Last desired force F_des (N, inertial)."""
        return self.state[S_FDES:S_FDES + 3].copy()

    @property
    def attitude_command(self) -> np.ndarray:
        """Last desired (phi, theta, psi) (rad)."""
        return self.state[S_ATT:S_ATT + 3].copy()

    def step(self, state, command: np.ndarray, dt: float, tau: float = 0.0) -> np.ndarray:
        """One inner step in Python (for tests): rotor thrust commands (N) for a packed command."""
        out = np.empty(4)
        _nb_smc(np.asarray(state, dtype=np.float64), float(tau), np.asarray(command, dtype=np.float64),
                self.p_array, self.g_array, float(dt), self.state, out)
        return out

    def describe(self) -> dict:
        g = self.gains
        return {"switching": g.switching, "lambda_v": g.lambda_v[0], "k_v": g.k_v[0], "phi_v": g.phi_v[0],
                "lambda_w": g.lambda_w[0], "k_w": g.k_w[0], "phi_w": g.phi_w[0],
                "believed_mass": self.believed.mass, "believed_inertia_xx": self.believed.inertia[0][0]}
