"""The seed's velocity-loop MPC, posed once per step and handed over as a QP: :class:`QPBuilder`.

``QPBuilder(settings).pose(eta_e, u_prev, eta_d, vartheta_d)`` is the step's optimal-control
problem (:class:`~mpcbench.control.mpc.ocp.VelocityOCP`); ``build(...)`` returns it as a QP in the
builder's formulation: ``"condensed"`` (default, the seed's QP in the increments ``dU``, ``6 N_c``
variables, ``12 N_c`` rows) or ``"sparse"`` (states and increments, the dynamics as equality rows,
:mod:`mpcbench.control.mpc.sparse`); in both, ``cost`` is the seed's J exactly. The maths
(linearisation of ``eta' = J(eta) vartheta``, exact ZOH, the augmented model, the prediction
and the cost) is written out in :mod:`mpcbench.control.mpc.kernels`,
which also holds the compiled code; :mod:`mpcbench.control.mpc.analysis` forms the
prediction matrices explicitly. A controller that wants the QP of a given state and
reference without flying (the README's example) calls :func:`mpcbench.mpc_qp`.
"""

from __future__ import annotations

import time

import numpy as np

from mpcbench.control.mpc.kernels import nb_build, nb_jacobian, nb_velocity_rows, nb_zoh
from mpcbench.control.mpc.ocp import FORMULATIONS, VelocityOCP
from mpcbench.control.mpc.settings import MPCSettings
from mpcbench.core.qp import QP
from mpcbench.errors import ParameterError

__all__ = ["QPBuilder", "discretise", "kinematics_jacobians"]


def _vec(name: str, v, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} must be a finite vector of shape ({n},), got shape "
                             f"{np.shape(v)}")
    return a


def kinematics_jacobians(eta_d, vartheta_d) -> tuple[np.ndarray, np.ndarray]:
    """``(A_c, B_c)`` of the kinematics linearised at ``(eta_d, vartheta_d)`` (6-vectors)."""
    eta_d, vartheta_d = _vec("eta_d", eta_d, 6), _vec("vartheta_d", vartheta_d, 6)
    A, B = np.empty((6, 6)), np.empty((6, 6))
    nb_jacobian(eta_d[3], eta_d[4], eta_d[5], vartheta_d, A, B)
    return A, B


def discretise(Ac, Bc, ts: float, method: str = "series") -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation ``(A, B)`` of ``x' = A_c x + B_c u`` at ``ts`` (s)."""
    Ac = np.ascontiguousarray(Ac, dtype=np.float64)
    Bc = np.ascontiguousarray(Bc, dtype=np.float64)
    n, m = Ac.shape[0], Bc.shape[1]
    if method == "expm":
        from scipy.linalg import expm

        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = Ac, Bc
        E = expm(M * ts)
        return E[:n, :n].copy(), E[:n, n:].copy()
    if method != "series":
        raise ParameterError(f"discretisation must be 'series' or 'expm', got {method!r}")
    if Ac.shape != (n, n) or Bc.shape != (n, n):
        raise ParameterError(f"the series discretisation needs square A_c and B_c of equal size, "
                             f"got {Ac.shape} and {Bc.shape}")
    Ad, Bd = np.empty((n, n)), np.empty((n, n))
    nb_zoh(Ac, Bc, float(ts), Ad, Bd)
    return Ad, Bd


class QPBuilder:
    """Builds the seed's QP at each step; everything constant is cached.

    Parameters
    ----------
    settings : MPCSettings
    validate : bool
        ``True`` (default): every QP goes through the validating constructor
        :class:`~mpcbench.QP` (about 37 us for the seed's 30 x 60 QP, its convexity
        check included: more than the rest of the build). ``False``: the first QP
        after construction or :meth:`reset` does, later ones are assembled directly
        from the compiled builder's arrays, which are symmetric, shaped and ordered (``lb <= ub``)
        by construction and checked finite by the kernel (a non-finite build
        falls back to the validating constructor, which raises
        :class:`~mpcbench.ProblemError`).

    formulation : str
        ``"condensed"`` (default) or ``"sparse"`` (:mod:`mpcbench.control.mpc.ocp`).

    Attributes
    ----------
    A_inq : (12 N_c, 6 N_c) ndarray
        Constraint matrix of the condensed QP, shared by every one built (velocity rows, then
        increment rows).
    A, B : (6, 6) ndarray
        The discrete model of the last :meth:`build`.
    last_build_time : float
        Seconds spent in the last :meth:`build` (model, H, g, bounds and QP constructor).
    """

    def __init__(self, settings: MPCSettings | None = None, *, validate: bool = True,
                 formulation: str = "condensed") -> None:
        s = settings or MPCSettings.seed()
        self.settings = s
        if formulation not in FORMULATIONS:
            raise ParameterError(f"formulation must be one of {', '.join(map(repr, FORMULATIONS))}"
                                 f", got {formulation!r}")
        self.formulation = formulation
        self.validate = bool(validate)
        self._checked = False
        Np, Nc = s.prediction_horizon, s.control_horizon
        self.Np, self.Nc, self.n, self.m = Np, Nc, 6 * Nc, 12 * Nc
        cum = np.kron(np.tril(np.ones((Nc, Nc))), np.eye(6))
        self.A_inq = np.ascontiguousarray(np.vstack([cum, np.eye(6 * Nc)]))
        self._q = np.array(s.q)
        self._r = np.array(s.r)
        self._vb = np.array(s.velocity_bound)
        self._db = np.array(s.increment_bound)
        self._bound_cmd = s.bound_on == "command"
        self._series = s.discretisation == "series"
        self._ts = s.sample_time
        self._Ac = np.empty((6, 6))
        self._Bc = np.empty((6, 6))
        self.A = np.eye(6)
        self.B = np.zeros((6, 6))
        self._S = np.empty((6 * Np, 6))
        self._QS = np.empty((6 * Np, 6))
        self._QE = np.empty(6 * Np)
        self.last_build_time = float("nan")
        self._sparse = None
        if formulation == "sparse":
            from mpcbench.control.mpc.sparse import SparseFormulation

            self._sparse = SparseFormulation(Np, Nc, self._q, self._r)
        self.last_ocp: VelocityOCP | None = None

    def reset(self) -> None:
        """Validate the next QP built (with ``validate=False``)."""
        self._checked = False

    @property
    def Qbar(self) -> np.ndarray:
        return np.kron(np.eye(self.Np), np.diag(self._q))

    @property
    def Rbar(self) -> np.ndarray:
        return np.kron(np.eye(self.Nc), np.diag(self._r))

    def linearise(self, eta_d, vartheta_d) -> tuple[np.ndarray, np.ndarray]:
        """Discrete ``(A, B)`` at ``(eta_d, vartheta_d)``, stored as :attr:`A`, :attr:`B`."""
        nb_jacobian(float(eta_d[3]), float(eta_d[4]), float(eta_d[5]), vartheta_d, self._Ac,
                    self._Bc)
        if self._series:
            A, B = np.empty((6, 6)), np.empty((6, 6))
            nb_zoh(self._Ac, self._Bc, self._ts, A, B)
        else:
            A, B = discretise(self._Ac, self._Bc, self._ts, "expm")
        self.A, self.B = A, B
        return A, B

    def pose(self, eta_e, u_prev, eta_d, vartheta_d) -> VelocityOCP:
        """The step's optimal-control problem (arguments as :meth:`build`), also kept as
        :attr:`last_ocp`."""
        eta_e = np.asarray(eta_e, dtype=np.float64)
        u_prev = np.asarray(u_prev, dtype=np.float64)
        vd = np.asarray(vartheta_d, dtype=np.float64)
        A, B = self.linearise(eta_d, vd)
        lo = np.empty(self.n)
        hi = np.empty(self.n)
        nb_velocity_rows(u_prev, vd, self._vb, self._db, self._bound_cmd, self.Nc, lo, hi)
        prev = np.tile(u_prev, self.Nc)  # bounds of sum dU -> bounds of vartheta_e = u_prev + sum
        lo += prev
        hi += prev
        ocp = VelocityOCP(A, B, np.concatenate([eta_e, u_prev]), self._q, self._r, self.Np,
                        self.Nc, lo, hi, self._db)
        self.last_ocp = ocp
        return ocp

    def build(self, eta_e, u_prev, eta_d, vartheta_d) -> QP:
        """The QP of the current step in the builder's formulation.

        Parameters
        ----------
        eta_e : (6,) array_like
            Pose error ``eta - eta_d`` (m, rad; angles wrapped).
        u_prev : (6,) array_like
            The MPC's own previous error-velocity command ``vartheta_e(t-1)``.
        eta_d : (6,) array_like
            Desired pose (only the attitude enters the model).
        vartheta_d : (6,) array_like
            Desired body velocity and body rates (m/s, rad/s).
        """
        t0 = time.perf_counter()
        if self._sparse is not None:
            ocp = self.pose(eta_e, u_prev, eta_d, vartheta_d)
            qp = self._sparse.build(ocp, validate=self.validate or not self._checked)
            self._checked = True
            self.last_build_time = time.perf_counter() - t0
            return qp
        eta_e = np.asarray(eta_e, dtype=np.float64)
        u_prev = np.asarray(u_prev, dtype=np.float64)
        vd = np.asarray(vartheta_d, dtype=np.float64)
        A, B = self.linearise(eta_d, vd)
        H = np.empty((self.n, self.n))
        g = np.empty(self.n)
        lb = np.empty(self.m)
        ub = np.empty(self.m)
        offset, finite = nb_build(A, B, eta_e, u_prev, vd, self._q, self._r, self._vb, self._db,
                                  self._bound_cmd, self.Np, self.Nc, self._S, self._QS, self._QE,
                                  H, g, lb, ub)
        if self.validate or not self._checked or not finite:
            qp = QP(H, g, self.A_inq, lb, ub, offset=offset)
            self._checked = True
        else:
            qp = QP.trusted(H, g, self.A_inq, lb, ub, offset)
        self.last_build_time = time.perf_counter() - t0
        return qp

    def shift(self, x: np.ndarray) -> np.ndarray:
        """A solution of the last QP moved one move on (the last move zero): the next warm start."""
        if self._sparse is not None:
            return self._sparse.shift(x)
        return np.concatenate([x[6:], np.zeros(6)])

    def prediction_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Psi, Theta)`` of the last linearisation (explicit, for checks)."""
        from mpcbench.control.mpc.analysis import prediction_matrices

        return prediction_matrices(self.A, self.B, self.Np, self.Nc)
