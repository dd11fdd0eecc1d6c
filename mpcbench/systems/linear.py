"""Helpers of linear time-invariant systems: zero-order-hold discretisation and a base class."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from mpcbench.core.ocp import LinearOCP
from mpcbench.systems.base import System

__all__ = ["LTISystem", "zoh"]


def zoh(Ac: np.ndarray, Bc: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The zero-order-hold discretisation ``(A, B)`` of ``x' = Ac x + Bc u`` over ``h``: the
    exponential of the augmented matrix ``[[Ac, Bc], [0, 0]] h`` (Van Loan 1978), exact also for a
    singular ``Ac`` (no inverse is taken)."""
    nx, nu = Bc.shape
    M = np.zeros((nx + nu, nx + nu))
    M[:nx, :nx] = Ac
    M[:nx, nx:] = Bc
    E = expm(M * h)
    return E[:nx, :nx].copy(), E[:nx, nx:].copy()


class LTISystem(System):
    """A linear time-invariant system ``x+ = A x + B u + w`` whose MPC model is the plant itself.

    Subclasses set :attr:`A`, :attr:`B` (discrete, per controller period), :attr:`Q`, :attr:`R`
    (and optionally :attr:`P`) in ``__init__`` and implement :meth:`initial_state` and
    :meth:`input_bounds`; the disturbance enters additively.
    """

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray | None = None

    def plant_step(self, x, u, w):
        x = self.A @ x + self.B @ u
        return x + w if w.size else x

    def diverged(self, x) -> bool:
        return not bool(np.all(np.isfinite(x))) or float(np.max(np.abs(x))) > 1e6

    def linear_ocp(self, t, x, guess, horizon):
        N = int(horizon)
        refs = [self.reference(t + k * self.dt) for k in range(N + 1)]
        x_ref = np.array([r[0] for r in refs])
        u_ref = np.array([r[1] for r in refs[:N]])
        u_lo, u_hi = self.input_bounds()
        x_lo, x_hi = self.state_bounds()
        return LinearOCP(self.A, self.B, x, self.Q, self.R, N, P=self.P, x_ref=x_ref,
                         u_ref=u_ref, u_lo=u_lo, u_hi=u_hi, x_lo=x_lo, x_hi=x_hi,
                         time_invariant=True)
