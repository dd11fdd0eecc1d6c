"""The AFTI-16 aircraft: a linearised, open-loop unstable longitudinal model with saturating
actuators, a classic of the constrained-MPC literature.

P. Kapasouris, M. Athans and G. Stein, "Design of feedback control systems for unstable plants
with saturating actuators", Proc. IFAC Symp. on Nonlinear Control System Design, 302-307, 1990;
used by A. Bemporad, A. Casavola and E. Mosca, "Nonlinear control of constrained linear systems
via predictive reference management", IEEE Trans. Automatic Control 42(3), 340-349, 1997, and
in the AFTI-16 demonstration of MATLAB's MPC Toolbox (by A. Bemporad). The continuous model
(angles in degrees)::

    x = [forward speed, attack angle, pitch rate, pitch angle],  u = [elevator, flaperon] (deg)

sampled every 0.05 s with ZOH; both inputs saturate at +/-25 deg; the attack angle is
constrained to +/-0.5 deg (the toolbox demo's output constraint, here a state bound: the output
is the state itself). The outputs (attack and pitch angle) are weighted 10 each (100 in the
squared cost), horizon 10. The pitch angle follows 10 deg for 3 s, then 0 deg, with the attack
angle at 0. A pitch angle held at zero attack angle is a manoeuvre, not a steady state (its trim
needs a forward-speed change of order 10^4), so the toolbox demo weights the input *rates*
(0.1); the OCP here has no rate variables and weights the inputs themselves, 0.1 (0.01 squared),
against a zero input reference: the pitch angle then settles about 0.1 deg short of 10 deg (a
deviation from the demo, in ``docs/systems.md``).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import ClassVar

import numpy as np

from mpcbench.systems.linear import LTISystem, zoh

__all__ = ["AC", "AFTI16", "BC"]

#: the continuous-time model of Kapasouris, Athans and Stein (1990)
AC = np.array([[-0.0151, -60.5651, 0.0, -32.174],
               [-0.0001, -1.3411, 0.9929, 0.0],
               [0.00018, 43.2541, -0.86939, 0.0],
               [0.0, 0.0, 1.0, 0.0]])
BC = np.array([[-2.516, -13.136],
               [-0.1689, -0.2514],
               [-17.251, -1.5766],
               [0.0, 0.0]])


class AFTI16(LTISystem):
    name = "afti16"
    description = "AFTI-16 aircraft, 4 states, 2 inputs, open-loop unstable (Kapasouris 1990)"
    source = ("P. Kapasouris, M. Athans, G. Stein, Design of feedback control systems for "
              "unstable plants with saturating actuators, IFAC NOLCOS 1990; Bemporad, Casavola, "
              "Mosca, IEEE TAC 42(3), 1997")
    state_names = ("speed", "attack", "pitch_rate", "pitch")
    input_names = ("elevator", "flaperon")
    dt = 0.05
    duration = 6.0
    horizon = 10
    tracked = ("attack", "pitch")
    metrics: ClassVar[Mapping[str, str]] = MappingProxyType({
        "pitch_rmse": "RMS error of the pitch angle (deg)",
        "attack_max": "largest |attack angle| (deg; bound 0.5)"})

    @classmethod
    def parameters(cls):
        return {"pitch_step": 10.0, "switch_time": 3.0, "attack_max": 0.5, "u_max": 25.0}

    def __init__(self, **params) -> None:
        super().__init__(**params)
        self.A, self.B = zoh(AC, BC, self.dt)
        C = np.zeros((2, 4))
        C[0, 1] = C[1, 3] = 1.0
        self.Q = C.T @ np.diag([100.0, 100.0]) @ C
        self.R = 0.01 * np.eye(2)

    def initial_state(self):
        return np.zeros(4)

    def input_bounds(self):
        u = float(self.params["u_max"])
        return np.full(2, -u), np.full(2, u)

    def state_bounds(self):
        a = float(self.params["attack_max"])
        return np.array([-np.inf, -a, -np.inf, -np.inf]), np.array([np.inf, a, np.inf, np.inf])

    def reference(self, t):
        x = np.zeros(4)
        x[3] = float(self.params["pitch_step"]) if t < float(self.params["switch_time"]) else 0.0
        return x, np.zeros(2)

    def own_metrics(self, t, x, u):
        pitch_ref = np.array([self.reference(float(tk))[0][3] for tk in t])
        e = x[1:, 3] - pitch_ref
        return {"pitch_rmse": float(np.sqrt(np.mean(e * e))),
                "attack_max": float(np.max(np.abs(x[:, 1])))}
