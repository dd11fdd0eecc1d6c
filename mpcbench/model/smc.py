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
import numbers
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from mpcbench.errors import ParameterError
from mpcbench.model.kinematics import nb_body_rates, nb_rotation, nb_tilt_from_force, nb_wrap_angle
from mpcbench.model.params import P_ARM, P_FMAX, P_FMIN, P_G, P_I, P_KAPPA, P_MASS, QuadrotorParams
from mpcbench.model.validation import check_positive, check_vec3

__all__ = ["CMD_LEN", "GAINS_LEN", "MODE_ATTITUDE", "MODE_RATES", "MODE_THRUST", "SMC",
           "SMC_STATE_LEN", "SMCGains", "nb_allocate", "nb_smc", "pack_command"]

# ------------------------------------------------------------------------ gains
# Layout of SMCGains.as_array(): lambda_v (3) | k_v (3) | phi_v (3) | lambda_w (3) | k_w (3) |
# phi_w (3) | attitude_gain (3) | sign switching (1.0) or sat (0.0) | max_tilt |
# integral limits v, w
G_LV, G_KV, G_PHIV, G_LW, G_KW, G_PHIW, G_KATT = 0, 3, 6, 9, 12, 15, 18
G_SIGN, G_TILT, G_ILV, G_ILW = 21, 22, 23, 24
GAINS_LEN = 25


def _check_real(name: str, value: Any, expected: str) -> None:
    """ParameterError naming the gain unless ``value`` is a real number or a sequence of them
    (a string, a boolean or a table is no gain; the shape is checked afterwards)."""
    vector = isinstance(value, (list, tuple, np.ndarray))
    items = np.ravel(np.asarray(value, dtype=object)) if vector else [value]
    if not all(isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
               for v in items):
        raise ParameterError(f"{name} must be {expected}, got {value!r}")


@dataclass(frozen=True)
class SMCGains:
    """Gains of the sliding-mode inner loop (see ``docs/deviations.md`` for the law).

    Translational channel (inertial velocity V = T v, error e_v = V_d - V):
    ``s_v = e_v + Lambda_v int e_v``,
    ``F_des = m (a_d + Lambda_v e_v + K_v sw(s_v)) - G``.
    Rotational channel (body rates, error e_w = w_d - w):
    ``s_w = e_w + Lambda_w int e_w``,
    ``M = I (Lambda_w e_w + K_w sw(s_w)) + w x I w``,
    with ``sw(s) = sat(s / Phi)`` or ``sign(s)``.
    """

    #: translational surface slope Lambda_v (1/s)
    lambda_v: tuple = (2.0, 2.0, 2.0)
    #: translational switching gain K_v (m/s^2 of robust authority, multiplied by m)
    k_v: tuple = (5.0, 5.0, 5.0)
    #: translational boundary layer Phi_v (m/s)
    phi_v: tuple = (0.1, 0.1, 0.1)
    #: rotational surface slope Lambda_w (1/s)
    lambda_w: tuple = (2.0, 2.0, 2.0)
    #: rotational switching gain K_w (rad/s^2, multiplied by I)
    k_w: tuple = (5.0, 5.0, 5.0)
    #: rotational boundary layer Phi_w (rad/s)
    phi_w: tuple = (0.1, 0.1, 0.1)
    #: switching function: "sat" (boundary layer) or "sign" (discontinuous)
    switching: str = "sat"
    #: proportional attitude loop (roll, pitch, yaw) producing the body-rate command (1/s)
    attitude_gain: tuple = (15.0, 15.0, 15.0)
    #: largest tilt the translational loop may demand (rad)
    max_tilt: float = 0.6
    #: bound on |int e_v| per axis (m): anti-windup of the translational integral
    integral_limit_v: float = 2.0
    #: bound on |int e_w| per axis (rad): anti-windup of the rotational integral
    integral_limit_w: float = 0.5

    def __post_init__(self) -> None:
        for name in ("lambda_v", "k_v", "phi_v", "lambda_w", "k_w", "phi_w", "attitude_gain"):
            _check_real(name, getattr(self, name), "a number or 3 numbers (one per axis)")
        for name in ("max_tilt", "integral_limit_v", "integral_limit_w"):
            _check_real(name, getattr(self, name), "a number")
        for name in ("lambda_v", "k_v", "lambda_w", "k_w", "attitude_gain"):
            object.__setattr__(self, name, check_vec3(name, getattr(self, name), positive=True))
        for name in ("phi_v", "phi_w"):
            object.__setattr__(self, name, check_vec3(name, getattr(self, name), positive=True,
                                                      allow_zero=False))
        if self.switching not in ("sat", "sign"):
            raise ParameterError(f"switching must be 'sat' or 'sign', got {self.switching!r}")
        mt = check_positive("max_tilt", self.max_tilt)
        if mt >= math.pi / 2:
            raise ParameterError(f"max_tilt must be below pi/2 rad, got {self.max_tilt!r}")
        object.__setattr__(self, "max_tilt", mt)
        object.__setattr__(self, "integral_limit_v", check_positive("integral_limit_v",
                                                                    self.integral_limit_v,
                                                                    allow_zero=True))
        object.__setattr__(self, "integral_limit_w", check_positive("integral_limit_w",
                                                                    self.integral_limit_w,
                                                                    allow_zero=True))

    @classmethod
    def seed(cls, **overrides) -> SMCGains:
        """The seed's gains exactly: Lambda = 2, K = 5, Phi = 0.1 in both loops."""
        return cls(**overrides)

    @classmethod
    def tuned(cls, **overrides) -> SMCGains:
        """Gains separated in bandwidth (see ``docs/tuning.md``)."""
        base: dict[str, Any] = {"lambda_v": 1.0, "k_v": 4.0, "phi_v": 2.0, "lambda_w": 2.0,
                                "k_w": 20.0, "phi_w": 0.5, "attitude_gain": (15.0, 15.0, 8.0)}
        base.update(overrides)
        return cls(**base)

    def as_array(self) -> np.ndarray:
        """Packed float64 array for the compiled kernels (layout: the ``G_*`` offsets below)."""
        out = np.empty(GAINS_LEN)
        for offset, name in ((G_LV, "lambda_v"), (G_KV, "k_v"), (G_PHIV, "phi_v"),
                             (G_LW, "lambda_w"), (G_KW, "k_w"), (G_PHIW, "phi_w"),
                             (G_KATT, "attitude_gain")):
            out[offset:offset + 3] = getattr(self, name)
        out[G_SIGN] = 1.0 if self.switching == "sign" else 0.0
        out[G_TILT], out[G_ILV], out[G_ILW] = (self.max_tilt, self.integral_limit_v,
                                               self.integral_limit_w)
        return out


# ---------------------------------------------------------------------- command
# Layout of the packed command the inner loop runs on (written by pack_command):
# velocity (3, inertial, m/s) | acceleration (3, m/s^2) | yaw (rad) | yaw rate (rad/s) |
# body rates (3, rad/s; MODE_RATES only) | mode | rotor thrusts (4, N; MODE_THRUST only)
C_VEL, C_ACC, C_YAW, C_YAWRATE, C_RATES, C_MODE, C_THRUST = 0, 3, 6, 7, 8, 11, 12
CMD_LEN = 16
#: modes: the SMC's attitude loop makes the body-rate command | the command carries body rates |
#: the command carries rotor thrusts (no inner loop)
MODE_ATTITUDE, MODE_RATES, MODE_THRUST = 0.0, 1.0, 2.0


def pack_command(out: np.ndarray, *, velocity=None, acceleration=None, yaw: float = 0.0,
                 yaw_rate: float = 0.0, body_rates=None, thrusts=None) -> None:
    """Write a command into ``out`` (``CMD_LEN``): rotor thrusts (``MODE_THRUST``), or a velocity
    with its acceleration, yaw and yaw rate, and optionally body rates (``MODE_RATES``)."""
    out[:] = 0.0
    if thrusts is not None:
        out[C_MODE] = MODE_THRUST
        out[C_THRUST:C_THRUST + 4] = thrusts
        return
    if velocity is None:
        raise ValueError("the command has neither a velocity nor rotor thrusts")
    out[C_VEL:C_VEL + 3] = velocity
    out[C_ACC:C_ACC + 3] = acceleration
    out[C_YAW] = yaw
    out[C_YAWRATE] = yaw_rate
    if body_rates is not None:
        out[C_MODE] = MODE_RATES
        out[C_RATES:C_RATES + 3] = body_rates
    else:
        out[C_MODE] = MODE_ATTITUDE


# ------------------------------------------------------------- controller state
# Layout of SMC.state: integral of e_v (3) | integral of e_w (3) | last force demand F_des (3) |
# last attitude command (3) | last body-rate command (3)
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
def nb_allocate(f, tx, ty, tz, pb, out):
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
def nb_smc(x, tau, cmd, pb, g, dt, cs, out):
    """One inner-loop step: rotor thrust commands into ``out`` (4); updates ``cs``."""
    T = np.empty((3, 3))
    phi, theta, psi = x[3], x[4], x[5]
    nb_rotation(phi, theta, psi, T)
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
        F[i] = m * (cmd[C_ACC + i] + g[G_LV + i] * ev
                    + g[G_KV + i] * _sw(s, g[G_PHIV + i], use_sign))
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
    # collective thrust: projection on the body z axis
    f = F[0] * T[0, 2] + F[1] * T[1, 2] + F[2] * T[2, 2]
    fmax_tot = 4.0 * pb[P_FMAX]
    f = 0.0 if f < 0.0 else (fmax_tot if f > fmax_tot else f)
    # desired roll/pitch from the force direction at the measured yaw
    phi_d, theta_d = nb_tilt_from_force(F[0], F[1], F[2], math.sin(psi), math.cos(psi))
    psi_d = cmd[C_YAW] + cmd[C_YAWRATE] * tau
    cs[S_ATT] = phi_d
    cs[S_ATT + 1] = theta_d
    cs[S_ATT + 2] = psi_d
    # ---- body-rate command
    wd = np.empty(3)
    if cmd[C_MODE] == MODE_RATES:
        for i in range(3):
            wd[i] = cmd[C_RATES + i]
    else:
        e0 = g[G_KATT] * (phi_d - phi)
        e1 = g[G_KATT + 1] * (theta_d - theta)
        e2 = g[G_KATT + 2] * nb_wrap_angle(psi_d - psi) + cmd[C_YAWRATE]
        # omega = R^-1 delta'
        wd[0], wd[1], wd[2] = nb_body_rates(math.cos(phi), math.sin(phi), math.cos(theta),
                                            math.sin(theta), e0, e1, e2)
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
    nb_allocate(f, tx, ty, tz, pb, out)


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

    def __init__(self, believed: QuadrotorParams | None = None,
                 gains: SMCGains | None = None) -> None:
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
        nb_smc(np.asarray(state, dtype=np.float64), float(tau),
               np.asarray(command, dtype=np.float64), self.p_array, self.g_array, float(dt),
               self.state, out)
        return out

    def describe(self) -> dict:
        g = self.gains
        return {"switching": g.switching, "lambda_v": g.lambda_v[0], "k_v": g.k_v[0],
                "phi_v": g.phi_v[0], "lambda_w": g.lambda_w[0], "k_w": g.k_w[0],
                "phi_w": g.phi_w[0], "believed_mass": self.believed.mass,
                "believed_inertia_xx": self.believed.inertia[0][0]}
