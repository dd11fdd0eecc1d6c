"""The velocity-loop MPC posed once, as a linear optimal-control problem: :class:`VelocityOCP`.

The seed's MPC at one step is the OCP (``xi = [eta_e; vartheta_e(k-1)]``, 12 states; input the
increment ``dU_k``, 6)::

    minimise    sum_{k=1..Np} ||eta_e(k)||_Q^2 + sum_{k=0..Nc-1} ||dU_k||_R^2
    subject to  xi_{k+1} = At xi_k + Bt dU_k        (dU_k = 0 for k >= Nc),  xi_0 given,
                At = [[A, B], [0, I]],  Bt = [[B], [I]],  eta_e(k) = [I 0] xi_k,
                lo_k <= vartheta_e(k) = xi_{k+1}[6:] <= hi_k    (velocity rows, k < Nc),
                |dU_k| <= increment_bound                       (increment rows, k < Nc)

with ``(A, B)`` the ZOH model of the kinematics linearised at the step's operating point (held
over the horizon). A backend receives it in one of two :data:`FORMULATIONS`:

* ``"condensed"``: the states eliminated, ``6 Nc`` variables and ``12 Nc`` rows, dense (the seed's
  QP in ``dU``; :mod:`mpcbench.control.mpc.kernels`), the constant part of J as ``offset``;
* ``"sparse"``: multiple shooting, states and inputs both decision variables (``6 Nc + 12 Np``),
  the dynamics as ``12 Np`` equality rows, CSC, ordered stage by stage
  (:mod:`mpcbench.control.mpc.sparse`); J has no constant part there.

Both are the same problem: at the optimum the first move ``x[:6]`` agrees and ``cost()`` equals J
in both (``tests/test_formulations.py``). The metaheuristics stay on the condensed form: they
sample a box of increments, and in the sparse form almost no sampled point satisfies the
``12 Np`` equality rows (their search space would be the dynamics' null space, which only the
condensed form parametrises).
"""

from __future__ import annotations

import numpy as np

__all__ = ["FORMULATIONS", "VelocityOCP"]

#: how the OCP is handed to a QP backend (``MPCSMC(formulation=...)``, a study's ``formulation``)
FORMULATIONS = ("condensed", "sparse")


class VelocityOCP:
    """One step's optimal-control problem (plain arrays; see the module docstring).

    Attributes
    ----------
    A, B : (6, 6) ndarray
        Discrete model ``eta_e(k+1) = A eta_e(k) + B vartheta_e(k)``.
    xi0 : (12,) ndarray
        ``[eta_e(0); vartheta_e(-1)]``: the pose error and the MPC's previous command.
    q, r : (6,) ndarray
        Diagonal weights of the pose error and of the increments.
    Np, Nc : int
        Prediction and control horizons.
    vel_lo, vel_hi : (6 Nc,) ndarray
        Bounds of ``vartheta_e(k)`` (relaxed where the previous command lies outside them).
    du_bound : (6,) ndarray
        ``|dU_k| <= du_bound``.
    """

    __slots__ = ("A", "B", "Nc", "Np", "du_bound", "q", "r", "vel_hi", "vel_lo", "xi0")

    def __init__(self, A, B, xi0, q, r, Np: int, Nc: int, vel_lo, vel_hi, du_bound) -> None:
        self.A, self.B, self.xi0 = A, B, xi0
        self.q, self.r = q, r
        self.Np, self.Nc = int(Np), int(Nc)
        self.vel_lo, self.vel_hi, self.du_bound = vel_lo, vel_hi, du_bound

    def augmented(self) -> tuple[np.ndarray, np.ndarray]:
        """``(At, Bt)`` of the 12-state increment model."""
        from mpcbench.control.mpc.analysis import augmented_model  # analysis imports the builder

        At, Bt, _ = augmented_model(self.A, self.B)
        return At, Bt

    def rollout(self, moves) -> np.ndarray:
        """States ``xi_1 .. xi_Np`` (``(Np, 12)``) for the ``Nc`` increments ``moves`` (6 Nc)."""
        du = np.asarray(moves, dtype=np.float64).reshape(self.Nc, 6)
        At, Bt = self.augmented()
        xs = np.empty((self.Np, 12))
        x = np.asarray(self.xi0, dtype=np.float64)
        for k in range(self.Np):
            x = At @ x + (Bt @ du[k] if k < self.Nc else 0.0)
            xs[k] = x
        return xs

    def cost(self, moves) -> float:
        """The seed's J of the increments ``moves``, whatever the formulation."""
        du = np.asarray(moves, dtype=np.float64).reshape(self.Nc, 6)
        e = self.rollout(du)[:, :6]
        return float(np.sum(self.q * e * e) + np.sum(self.r * du * du))

    def violation(self, moves) -> float:
        """Largest violation of the velocity and increment bounds by ``moves``."""
        du = np.asarray(moves, dtype=np.float64).reshape(self.Nc, 6)
        vel = (self.xi0[6:] + np.cumsum(du, axis=0)).reshape(-1)
        return float(max(0.0, np.max(self.vel_lo - vel), np.max(vel - self.vel_hi),
                         np.max(np.abs(du) - self.du_bound)))
