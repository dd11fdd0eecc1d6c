"""Analysis of the MPC: the augmented model, explicit prediction matrices, the unconstrained
receding-horizon gain and the closed-loop poles it gives on the kinematic model.

Explicit and slow (the QP builder never forms these): for tests, checks and ``docs/tuning.md``.
"""

from __future__ import annotations

import numpy as np

from mpcbench.control.mpc.builder import discretise, kinematics_jacobians
from mpcbench.control.mpc.settings import MPCSettings

__all__ = ["augmented_model", "closed_loop_poles", "condense", "prediction_matrices",
           "unconstrained_gain"]


def augmented_model(A, B) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A~, B~, C~)`` of the model in ``xi = [eta_e; vartheta_e(k-1)]``, input the increment."""
    n, m = A.shape[0], B.shape[1]
    At = np.block([[A, B], [np.zeros((m, n)), np.eye(m)]])
    Bt = np.vstack([B, np.eye(m)])
    Ct = np.hstack([np.eye(n), np.zeros((n, m))])
    return At, Bt, Ct


def prediction_matrices(A, B, Np: int, Nc: int) -> tuple[np.ndarray, np.ndarray]:
    """``(Psi, Theta)`` with ``Y = Psi xi + Theta dU`` (explicit powers of the augmented model)."""
    At, Bt, Ct = augmented_model(np.asarray(A, float), np.asarray(B, float))
    ny, nx, nu = Ct.shape[0], At.shape[0], Bt.shape[1]
    Psi = np.zeros((Np * ny, nx))
    Theta = np.zeros((Np * ny, Nc * nu))
    powers = [np.eye(nx)]
    for _ in range(Np):
        powers.append(powers[-1] @ At)
    for i in range(1, Np + 1):
        Psi[(i - 1) * ny:i * ny] = Ct @ powers[i]
        for j in range(min(i, Nc)):
            Theta[(i - 1) * ny:i * ny, j * nu:(j + 1) * nu] = Ct @ powers[i - 1 - j] @ Bt
    return Psi, Theta


def unconstrained_gain(A, B, settings: MPCSettings) -> np.ndarray:
    """``K`` (6 x 12) of the unconstrained receding-horizon law ``dU(t|t) = -K xi``."""
    s = settings
    Psi, Theta = prediction_matrices(A, B, s.prediction_horizon, s.control_horizon)
    Qbar = np.kron(np.eye(s.prediction_horizon), np.diag(s.q))
    Rbar = np.kron(np.eye(s.control_horizon), np.diag(s.r))
    H = Theta.T @ Qbar @ Theta + Rbar
    return np.linalg.solve(H, Theta.T @ Qbar @ Psi)[:6]


def closed_loop_poles(settings: MPCSettings, eta_d=None, vartheta_d=None) -> np.ndarray:
    """Continuous-equivalent poles ``ln(z) / T_s`` (1/s) of the unconstrained MPC
    closed on its own kinematic model (linearised at the given point, default hover)."""
    eta_d = np.zeros(6) if eta_d is None else eta_d
    vartheta_d = np.zeros(6) if vartheta_d is None else vartheta_d
    Ac, Bc = kinematics_jacobians(eta_d, vartheta_d)
    A, B = discretise(Ac, Bc, settings.sample_time)
    K = unconstrained_gain(A, B, settings)
    At, Bt, _ = augmented_model(A, B)
    z = np.linalg.eigvals(At - Bt @ K)
    return np.log(z.astype(complex)) / settings.sample_time


def condense(ocp) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """``(H, g, A, lb, ub, offset)`` of ``ocp`` (a :class:`~mpcbench.control.mpc.ocp.VelocityOCP`)
    condensed with explicit prediction matrices: the textbook construction the compiled builder
    must reproduce (``tests/test_formulations.py``)."""
    Np, Nc = ocp.Np, ocp.Nc
    Psi, Theta = prediction_matrices(ocp.A, ocp.B, Np, Nc)
    Qbar = np.kron(np.eye(Np), np.diag(ocp.q))
    Rbar = np.kron(np.eye(Nc), np.diag(ocp.r))
    free = Psi @ ocp.xi0
    H = 2.0 * (Theta.T @ Qbar @ Theta + Rbar)
    g = 2.0 * Theta.T @ Qbar @ free
    offset = float(free @ Qbar @ free)
    cum = np.kron(np.tril(np.ones((Nc, Nc))), np.eye(6))
    A = np.vstack([cum, np.eye(6 * Nc)])
    prev = np.tile(ocp.xi0[6:], Nc)
    db = np.tile(ocp.du_bound, Nc)
    lb = np.concatenate([ocp.vel_lo - prev, -db])
    ub = np.concatenate([ocp.vel_hi - prev, db])
    return H, g, A, lb, ub, offset
