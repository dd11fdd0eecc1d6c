"""The geometric tracking controller on SE(3) of Lee, Leok and McClamroch (2010), a baseline.

With position error ``e_x = X - X_d``, velocity error ``e_v = V - V_d`` (inertial, z up),
the rotation ``R = T(psi, theta, phi)`` of the state and the body rates ``Omega``::

    F_des = m (-k_x e_x - k_v e_v + a_d + g e3)          desired force (inertial)
    f     = F_des . R e3                                 collective thrust
    b3d   = F_des / |F_des|,  b2d = b3d x b1c / |b3d x b1c|,  b1d = b2d x b3d,
    b1c   = (cos psi_d, sin psi_d, 0),  R_d = [b1d b2d b3d]
    e_R   = vee(R_d' R - R' R_d) / 2,  e_W = Omega - R' R_d Omega_d
    M     = J (-k_R e_R - k_W e_W) + Omega x J Omega

``Omega_d`` is the feed-forward of the reference: its roll and pitch rates follow from the
reference jerk (``b3d' = (I - b3d b3d') m j / |F_des|``, ``Omega_d = (-b2d . b3d', b1d . b3d',
psi_d' b3d . e3)``); the angular-acceleration feed-forward is left out. The attitude gains are
per unit inertia (``M`` scales with ``J``), the position gains per unit mass, so the same gains
suit airframes of other sizes. The defaults are RotorPy's for its SE(3) controller
(``k_x = (6.5, 6.5, 15)``, ``k_v = (4, 4, 9)``, ``k_R = 544``, ``k_W = 46.64``). Thrust and
torques go through the controller's believed mixer with the SMC's desaturating allocation
(:func:`mpcbench.model.smc.nb_allocate`: yaw torque reduced first). It commands the four rotor
thrusts directly (no inner loop), once per ``period``.
"""

from __future__ import annotations

import math

import numpy as np

from mpcbench.control.base import Command, Controller
from mpcbench.errors import ParameterError
from mpcbench.model.kinematics import nb_rotation
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.references import Reference
from mpcbench.model.smc import nb_allocate
from mpcbench.model.validation import check_positive, check_vec3

__all__ = ["GeometricController"]


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not n > 1e-9:
        raise ParameterError(f"the SE(3) controller's {name} has no direction (norm {n:g})")
    return v / n


class GeometricController(Controller):
    """Lee-Leok-McClamroch SE(3) tracking control (see the module doc).

    Parameters
    ----------
    believed : QuadrotorParams, optional
        Mass, inertia, gravity, mixer and thrust limits the controller uses (default: the seed's).
    k_x, k_v : float or 3-vector
        Position (1/s^2) and velocity (1/s) gains per unit mass.
    k_r, k_w : float
        Attitude (1/s^2) and body-rate (1/s) gains per unit inertia.
    period : float
        Control period (s); the thrusts are held in between.
    """

    name = "se3"
    inner = None

    def __init__(self, believed: QuadrotorParams | None = None, k_x=(6.5, 6.5, 15.0),
                 k_v=(4.0, 4.0, 9.0), k_r: float = 544.0, k_w: float = 46.64,
                 period: float = 0.01) -> None:
        self.believed = believed or QuadrotorParams()
        self.k_x = np.array(check_vec3("k_x", k_x, positive=True, allow_zero=False))
        self.k_v = np.array(check_vec3("k_v", k_v, positive=True, allow_zero=False))
        self.k_r = check_positive("k_r", k_r)
        self.k_w = check_positive("k_w", k_w)
        self.period = check_positive("period", period)
        self._p = self.believed.as_array()
        self._J = self.believed.inertia_matrix
        self._R = np.empty((3, 3))
        self._F = np.empty(4)

    def step(self, t: float, state: np.ndarray, reference: Reference) -> Command:
        r = reference.evaluate(t)
        p = self.believed
        m, g = p.mass, p.gravity
        R = self._R
        nb_rotation(state[3], state[4], state[5], R)
        V = R @ state[6:9]
        W = state[9:12]
        e_x = state[:3] - r.pos[0]
        e_v = V - r.vel[0]
        e3 = np.array([0.0, 0.0, 1.0])
        F_des = m * (-self.k_x * e_x - self.k_v * e_v + r.acc[0] + g * e3)
        f = float(F_des @ R[:, 2])
        b3 = _unit(F_des, "desired force")
        psi = float(r.yaw[0])
        b2 = _unit(np.cross(b3, np.array([math.cos(psi), math.sin(psi), 0.0])),
                   "desired heading (thrust along it)")
        b1 = np.cross(b2, b3)
        Rd = np.column_stack([b1, b2, b3])
        # feed-forward body rates of the reference from its jerk and yaw rate
        db3 = (m * r.jerk[0] - b3 * (b3 @ (m * r.jerk[0]))) / float(np.linalg.norm(F_des))
        Wd = np.array([-(b2 @ db3), b1 @ db3, float(r.yaw_rate[0]) * b3[2]])
        S = 0.5 * (Rd.T @ R - R.T @ Rd)
        e_r = np.array([S[2, 1], S[0, 2], S[1, 0]])
        e_w = W - R.T @ Rd @ Wd
        J = self._J
        M = J @ (-self.k_r * e_r - self.k_w * e_w) + np.cross(W, J @ W)
        nb_allocate(f, float(M[0]), float(M[1]), float(M[2]), self._p, self._F)
        return Command(thrusts=self._F.copy(), yaw=psi)

    def describe(self) -> dict:
        return {"name": self.name, "period": self.period, "k_x": self.k_x.tolist(),
                "k_v": self.k_v.tolist(), "k_r": self.k_r, "k_w": self.k_w,
                "believed_mass": self.believed.mass,
                "believed_inertia_xx": float(self._J[0, 0])}
