"""Wang and Boyd's oscillating masses: the standard test of fast MPC solvers.

Y. Wang and S. Boyd, "Fast model predictive control using online optimization", IEEE Trans.
Control Systems Technology 18(2), 267-278, 2010, section VI-A (and their code ``masses_example.m``
of the ``fast_mpc`` package). Six unit masses on a line, joined to each other and to a wall at
each end by springs of constant ``k = 1`` (no damping); three actuators exert tensions between
masses 1-2, 3-5 and 4-6. The state is the six displacements and then the six velocities
(``nx = 12``, ``nu = 3``), sampled every 0.5 s with the input held (ZOH). ``|u| <= 0.5``,
``|x| <= 4``, ``Q = I``, ``R = I``, horizon 30. A random force acts on every mass: the disturbance
added to each velocity after a step is uniform on ``[-0.5, 0.5]``, independently per mass and
step. The state starts at rest at 0; the MPC rejects the disturbance.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import ClassVar

import numpy as np

from mpcbench.systems.linear import LTISystem, zoh

__all__ = ["OscillatingMasses", "masses_continuous"]

#: the actuators: (mass pulled forwards, mass pulled backwards), 0-based
ACTUATORS = ((0, 1), (2, 4), (3, 5))


def masses_continuous(n_masses: int = 6, spring: float = 1.0, damping: float = 0.0,
                      actuators=ACTUATORS) -> tuple[np.ndarray, np.ndarray]:
    """``(Ac, Bc)`` of the chain: ``x = [p; v]``, ``v' = -(K p + D v)/m + T u`` with ``K`` and ``D``
    the tridiagonal stiffness and damping of a chain fixed at both walls (unit masses)."""
    p = n_masses
    K = spring * (2.0 * np.eye(p) - np.eye(p, k=1) - np.eye(p, k=-1))
    D = damping * (2.0 * np.eye(p) - np.eye(p, k=1) - np.eye(p, k=-1))
    Ac = np.block([[np.zeros((p, p)), np.eye(p)], [-K, -D]])
    T = np.zeros((p, len(actuators)))
    for j, (fwd, back) in enumerate(actuators):
        T[fwd, j] = 1.0
        T[back, j] = -1.0
    Bc = np.vstack([np.zeros((p, len(actuators))), T])
    return Ac, Bc


class OscillatingMasses(LTISystem):
    name = "masses"
    description = "six oscillating masses, 12 states, 3 inputs (Wang and Boyd 2010)"
    source = ("Y. Wang and S. Boyd, Fast model predictive control using online optimization, "
              "IEEE Trans. Control Syst. Technol. 18(2), 267-278, 2010, sec. VI-A")
    state_names = tuple(f"p{i}" for i in range(1, 7)) + tuple(f"v{i}" for i in range(1, 7))
    input_names = ("u1", "u2", "u3")
    dt = 0.5
    duration = 50.0
    horizon = 30
    metrics: ClassVar[Mapping[str, str]] = MappingProxyType({
        "displacement_max": "largest |displacement| of any mass (m; bound 4)"})

    @classmethod
    def parameters(cls):
        return {"disturbance": 0.5, "u_max": 0.5, "x_max": 4.0}

    def __init__(self, **params) -> None:
        super().__init__(**params)
        self.A, self.B = zoh(*masses_continuous(), self.dt)
        self.Q = np.eye(12)
        self.R = np.eye(3)

    def initial_state(self):
        return np.zeros(12)

    def input_bounds(self):
        u = float(self.params["u_max"])
        return np.full(3, -u), np.full(3, u)

    def state_bounds(self):
        x = float(self.params["x_max"])
        return np.full(12, -x), np.full(12, x)

    def disturbance(self, rng, k):
        w = np.zeros(12)
        a = float(self.params["disturbance"])
        w[6:] = rng.uniform(-a, a, 6)
        return w

    def own_metrics(self, t, x, u):
        return {"displacement_max": float(np.max(np.abs(x[:, :6])))}
