"""The seed's cascade: velocity-loop MPC (any QP backend) over the sliding-mode inner loop.

Each outer step (period ``T_s``, the MPC's sampling time):

1. **Operating point.** ``psi_d`` and its rate from the reference. Roll/pitch
   cannot be chosen freely (seed-notes 1-2), so ``phi_d, theta_d`` come from
   ``attitude_reference``: ``"inner"`` = the SMC's last force-direction attitude
   (:attr:`~mpcbench.model.smc.SMC.attitude_command`, what the thrust direction is being driven to;
   the flat attitude at the first step of a run, before the inner loop has run),
   or ``"flat"`` = the tilt that produces ``m a_ref - G`` at the reference yaw
   (differential flatness). The desired body velocity is
   ``v_d = T(delta_d)' V_ref`` and the desired body rates
   ``omega_d = R(phi_d, theta_d)^-1 delta_d'`` with ``delta_d'`` the flat
   attitude rate (from the reference jerk; the inner loop's attitude command has
   no known derivative, so it is used as the feed-forward in both cases).
2. **Error state.** ``eta_e = [X - X_ref; wrap(delta - delta_d)]`` from the
   measurement; ``xi = [eta_e; u_prev]`` where ``u_prev`` is the MPC's *own*
   previous error-velocity command ``vartheta_e(t-1)``, not a measured velocity
   (seed-notes 5).
3. **QP** (:class:`~mpcbench.control.mpc.QPBuilder`) solved by the backend, warm-started
   with the previous solution shifted by one move (zeros appended).
4. **Receding horizon.** ``vartheta_e(t) = u_prev + dU*(t|t)`` (the seed's
   ``vartheta_d(t) = vartheta_d(t-1) + d vartheta_e*(t|t)`` read in error
   coordinates) and the command ``vartheta_cmd = vartheta_d + vartheta_e(t)``.
   **Fallback:** if the solve fails (``not result.ok``), or its point violates the
   QP by more than :data:`~mpcbench.core.qp.VIOLATION_TOL` whatever status it came
   with, the increment is zero, i.e. the previous error command is held (the
   shifted plan's first move is not used: a failing solver says nothing about it);
   ``info["fallback"] = 1``. Every step logs ``info["violation"]``, the QP's own
   violation of the backend's point (inf without one), for every backend.
5. **Command.** The SMC tracks an *inertial* velocity, so the body-frame command
   is rotated by ``T`` of the measured attitude (``velocity_frame="measured"``:
   the MPC's own model ``X' = T(delta) v``, so what the MPC predicts is what it
   asks for) or of ``delta_d`` (``"desired"``). Feed-forward acceleration
   ``a_ref`` (the inner loop also ramps the command with it over the period). Yaw and
   yaw rate from the reference. Body rates ``omega_d + omega_e`` only with
   ``rate_command`` (the seed's structure); otherwise the SMC's attitude loop makes the
   rate command.

``score_against="daqp"`` (any exact backend) solves every QP a second time with
that backend, *after* the backend under test, on its own state, and logs
``cost_gap``, ``first_move_error`` and ``evaluations`` into
``Command.info``, measured against that backend's answer only when its certificate holds
(:mod:`mpcbench.core.certificate`; otherwise NaN and ``reference_failed = 1``); the control and
``Command.solve`` are those of the backend under test alone.

**Certificates.** Every step of an exact backend that returns a point logs its certificate:
``uncertified`` (1 when the point's optimality conditions, computed from the QP the backend
solved, do not hold at the backend's accuracy profile), ``dual_residual_rel`` and ``gap_rel``
(the relative dual residual and duality gap). Computed after the solve's timing.

:func:`mpc_qp` returns the QP of one step for a given state and reference without
flying (the first step of a run: flat attitude reference, no previous command).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpcbench.backends.base import Backend, Kind
from mpcbench.control.base import Command, Controller, exact_scorer, resolve_backend
from mpcbench.control.mpc.builder import QPBuilder
from mpcbench.control.mpc.operating import _pose_error, _ReferenceCache, operating_point
from mpcbench.control.mpc.settings import MPCSettings
from mpcbench.core.qp import QP, VIOLATION_TOL
from mpcbench.core.scoring import score
from mpcbench.core.transform import COORDINATES, Coordinates
from mpcbench.errors import ParameterError
from mpcbench.model.kinematics import nb_rotation
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.references import Reference
from mpcbench.model.smc import SMC, SMCGains

__all__ = ["MPCSMC", "PRESETS", "CascadePreset", "check_formulation", "make_mpc_smc", "mpc_qp",
           "operating_point"]


@dataclass(frozen=True)
class CascadePreset:
    """A named cascade configuration: MPC settings and SMC gains."""

    name: str
    mpc: MPCSettings
    gains: SMCGains
    description: str = ""


def _presets() -> dict[str, CascadePreset]:
    return {
        "seed": CascadePreset("seed", MPCSettings.seed(), SMCGains.seed(),
                              "the seed's numbers and structure (MPC angular channel as the "
                              "body-rate command)"),
        "tuned": CascadePreset("tuned", MPCSettings.tuned(), SMCGains.tuned(),
                               "separated in bandwidth, 30 variables (docs/tuning.md)"),
        "tuned-attitude": CascadePreset(
            "tuned-attitude", MPCSettings.tuned(rate_command=False), SMCGains.tuned(),
            "the tuned MPC, body rates from the SMC's attitude loop instead of the MPC's angular "
            "channel (the structure that tolerates inexact solvers, docs/tuning.md)"),
    }


#: the cascade presets by name
PRESETS: dict[str, CascadePreset] = _presets()


def check_formulation(formulation: str, backend: str, kind: Kind,
                      coordinates: str = "as-posed") -> None:
    """``ParameterError`` unless the cascade can hand its QPs to ``backend`` (of ``kind``) in
    ``formulation`` and ``coordinates``: the sparse form needs an exact QP backend (a search
    backend samples increments, which only the condensed form parametrises) and the QP as posed."""
    if formulation != "condensed" and kind is not Kind.EXACT_QP:
        raise ParameterError(f"formulation '{formulation}' needs an exact QP backend; "
                             f"'{backend}' is a {kind.value} backend, which stays on the "
                             f"condensed form (it searches the increments)")
    if formulation != "condensed" and coordinates != "as-posed":
        raise ParameterError(f"coordinates '{coordinates}' need the condensed formulation, got "
                             f"formulation '{formulation}'")


class MPCSMC(Controller):
    """The MPC-SMC cascade with any QP backend.

    Parameters
    ----------
    backend : Backend or str
        A backend instance, or a registered name (``"daqp"``, ``"ssa"``, ...)
        built with ``backend_options``.
    settings : MPCSettings, optional
        Default :meth:`MPCSettings.tuned`.
    believed : QuadrotorParams, optional
        Parameters the SMC believes in (default: the seed's airframe).
    gains : SMCGains, optional
        Inner-loop gains (default :meth:`SMCGains.tuned`).
    backend_options : dict, optional
        Options when ``backend`` is a name.
    score_against : str, optional
        An exact backend's name; every QP is also solved by it for scoring (see module doc).
    warm_start : bool
        Pass the previous solution shifted by one move (zeros appended) to
        ``backend.solve`` (default). ``False``: no point is passed; stateful
        backends still reuse their own state (e.g. DAQP's previous active set).
    coordinates : str
        ``"as-posed"`` (default), ``"shifted"`` or ``"rotated"``: the coordinates in which
        every QP is handed to a search backend (:mod:`mpcbench.core.transform`, transform
        seed 0, built from the first QP of a run). The answer is mapped back before it is
        checked, applied and scored, so an exact backend flies the same trajectory (to
        rounding); a ``baseline`` backend (``hold``) always gets the QP as posed.
    formulation : str
        ``"condensed"`` (default: the seed's QP in the increments) or ``"sparse"`` (states and
        increments, the dynamics as equality rows; :mod:`mpcbench.control.mpc.ocp`). The sparse
        form needs an exact QP backend and the coordinates as posed: a search backend samples
        increments, which only the condensed form parametrises.
    validate_qp : bool
        ``True``: every QP goes through :class:`~mpcbench.QP`'s validating
        constructor; ``False`` (default): only the first of a run does, later ones
        use the builder's trusted fast path (same arrays, checked finite).
    name : str, optional
        Name for tables (default ``"mpc-smc:<backend>"``).
    """

    inner: SMC  # always set: the cascade's velocity loop

    def __init__(self, backend: Backend | str = "daqp", settings: MPCSettings | None = None, *,
                 believed: QuadrotorParams | None = None, gains: SMCGains | None = None,
                 backend_options: dict[str, Any] | None = None, score_against: str | None = None,
                 warm_start: bool = True, coordinates: str = "as-posed",
                 formulation: str = "condensed", validate_qp: bool = False,
                 name: str | None = None) -> None:
        backend = resolve_backend(backend, backend_options)
        self.backend = backend
        self.settings = settings or MPCSettings.tuned()
        if not isinstance(self.settings, MPCSettings):
            raise ParameterError(f"settings must be an MPCSettings, got "
                                 f"{type(self.settings).__name__}")
        self.believed = believed or QuadrotorParams()
        self.inner = SMC(self.believed, gains or SMCGains.tuned())
        self.period = self.settings.sample_time
        self.builder = QPBuilder(self.settings, validate=validate_qp, formulation=formulation)
        self.formulation = formulation
        check_formulation(formulation, backend.name, backend.kind, coordinates)
        self.reference_backend: Backend | None = exact_scorer(score_against)
        self.score_against = score_against
        self.warm_start = bool(warm_start)
        if coordinates not in COORDINATES:
            raise ParameterError(f"coordinates must be one of {', '.join(COORDINATES)}, got "
                                 f"{coordinates!r}")
        self.coordinates = coordinates if backend.kind is not Kind.BASELINE else "as-posed"
        self.name = name or f"mpc-smc:{backend.name}"
        self._exact = backend.kind is Kind.EXACT_QP
        self._T = np.empty((3, 3))
        self._Td = np.empty((3, 3))
        self._ref = _ReferenceCache(self.period)
        self.reset_state()

    # ------------------------------------------------------------------ state
    def reset_state(self) -> None:
        self.u_prev = np.zeros(6)
        self._x_prev: np.ndarray | None = None
        self._first = True
        self._coords: Coordinates | None = None

    def reset(self, reference: Reference, state0: np.ndarray) -> None:
        super().reset(reference, state0)
        self.backend.reset()
        if self.reference_backend is not None:
            self.reference_backend.reset()
        self.builder.reset()
        self._ref.reset(reference)
        self.reset_state()

    # ------------------------------------------------------------------- step
    def operating_point(self, t: float, reference: Reference):
        """``(X_ref, V_ref, a_ref, delta_d, vartheta_d, psi_d')`` at time ``t`` (see module doc)."""
        attitude = None
        if self.settings.attitude_reference == "inner" and not self._first:
            att = self.inner.attitude_command
            attitude = (float(att[0]), float(att[1]))
        return operating_point(self._ref(t, reference), self.believed.gravity, attitude, self._Td)

    def step(self, t: float, state: np.ndarray, reference: Reference) -> Command:
        s = self.settings
        pos, _vel, acc, delta_d, vd, dpsi = self.operating_point(t, reference)
        eta_e = _pose_error(state, pos, delta_d)
        eta_d = np.concatenate([pos, delta_d])
        qp = self.builder.build(eta_e, self.u_prev, eta_d, vd)
        warm = None
        if self.warm_start and self._x_prev is not None:
            warm = self.builder.shift(self._x_prev)
        if self.coordinates == "as-posed":
            result = self.backend.solve(qp, warm_start=warm)
            violation = result.violation if result.ok else math.inf  # the QP's own
            x_new = result.x
        else:  # the same QP in other coordinates; the answer judged in the original ones
            if self._coords is None:
                self._coords = Coordinates.make(self.coordinates, qp, seed=0)
            c = self._coords
            result = self.backend.solve(c.pose(qp),
                                        warm_start=None if warm is None else c.to_y(warm))
            x_new = c.to_x(result.x) if result.ok else None
            violation = qp.violation(x_new) if result.ok else math.inf
        info: dict[str, float] = {"build_time": self.builder.last_build_time}
        cert = result.certificate if self._exact and result.ok else None
        if cert is not None:  # the step's certificate, from the QP the backend solved
            info.update(uncertified=0.0 if result.certified else 1.0,
                        dual_residual_rel=cert.dual_rel, gap_rel=cert.gap_rel)
        if violation <= VIOLATION_TOL:  # a usable status and a point that satisfies the QP
            x = x_new
            du = x[:6]
            self._x_prev = x
            info.update(fallback=0.0, violation=violation)
        else:
            x = None
            du = np.zeros(6)
            self._x_prev = None
            info.update(fallback=1.0, violation=violation)
        if self.reference_backend is not None:
            ref = self.reference_backend.solve(qp)
            trusted = ref.ok and ref.certified  # a gap is measured against a certified optimum
            if trusted:
                sc = score(qp, x, ref.x, 6)
                info.update(cost_gap=sc.cost_gap, hold_gap=sc.hold_gap,
                            first_move_error=sc.first_move_error)
            else:
                info.update(cost_gap=math.nan, hold_gap=math.nan, first_move_error=math.nan)
            info["evaluations"] = float(result.evaluations)
            info["reference_failed"] = 0.0 if trusted else 1.0
        self.u_prev = self.u_prev + du
        cmd = vd + self.u_prev
        if s.velocity_frame == "measured":
            nb_rotation(state[3], state[4], state[5], self._T)
            T = self._T
        else:
            T = self._Td
        v_cmd = T @ cmd[:3]
        a_cmd = acc.copy()
        self._first = False
        return Command(velocity=v_cmd, acceleration=a_cmd, yaw=float(delta_d[2]), yaw_rate=dpsi,
                       body_rates=cmd[3:].copy() if s.rate_command else None, solve=result,
                       info=info)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "period": self.period, "backend": self.backend.name,
                "score_against": self.score_against,
                "warm_start": self.warm_start, "coordinates": self.coordinates,
                "formulation": self.formulation,
                **{f"mpc_{k}": v for k, v in self.settings.describe().items()},
                **self.inner.describe()}


def make_mpc_smc(preset: str = "tuned", backend: Backend | str = "daqp", *,
                 believed: QuadrotorParams | None = None, gains: SMCGains | None = None,
                 switching: str | None = None, score_against: str | None = None,
                 warm_start: bool = True, coordinates: str = "as-posed",
                 formulation: str = "condensed", settings: MPCSettings | None = None,
                 **backend_options) -> MPCSMC:
    """The MPC-SMC cascade of a named preset (``"seed"`` or ``"tuned"``) with a backend.

    Parameters
    ----------
    preset : str
        ``"seed"`` or ``"tuned"`` (:data:`PRESETS`, ``docs/tuning.md``).
    backend : Backend or str
        A backend instance or a registered name.
    believed : QuadrotorParams, optional
        Parameters the SMC believes in (default: the seed's airframe).
    gains : SMCGains, optional
        Replaces the preset's SMC gains.
    switching : str, optional
        ``"sat"`` or ``"sign"``: the switching function of the (preset's or given) gains.
    score_against, warm_start, coordinates, formulation
        See :class:`MPCSMC`.
    settings : MPCSettings, optional
        Replaces the preset's MPC settings (e.g. another horizon).
    **backend_options
        Options of the backend when it is given by name.
    """
    try:
        p = PRESETS[preset]
    except KeyError:
        raise ParameterError(f"unknown preset '{preset}'; known: {', '.join(PRESETS)}") from None
    if not isinstance(backend, str) and backend_options:
        raise ParameterError("backend options are only used when backend is given by name")
    g = gains or p.gains
    if switching is not None:
        g = dataclasses.replace(g, switching=switching)
    label = backend if isinstance(backend, str) else backend.name
    return MPCSMC(backend, settings or p.mpc, believed=believed, gains=g,
                  backend_options=backend_options or None, score_against=score_against,
                  warm_start=warm_start, coordinates=coordinates, formulation=formulation,
                  name=f"mpc-smc[{preset}]:{label}")


def mpc_qp(state, reference: Reference, t: float = 0.0, *, preset: str = "tuned",
           settings: MPCSettings | None = None, u_prev=None, gravity: float = 9.81) -> QP:
    """The QP the cascade's MPC solves at time ``t`` for the measured ``state`` on ``reference``.

    As at the first step of a run: the roll/pitch reference is the flat attitude of the
    reference (the inner loop has not run yet) and the MPC's previous error-velocity command
    is ``u_prev`` (default zero). ``mpcbench.get_solver(name).solve(mpc_qp(...))`` solves it.

    Parameters
    ----------
    state : (12,) array_like
        The measured state ``[x, y, z, phi, theta, psi, vx, vy, vz (body), p, q, r]``.
    reference : Reference
    t : float
        Time (s).
    preset : str
        A cascade preset (:data:`PRESETS`) whose MPC settings are used, unless ``settings``.
    settings : MPCSettings, optional
    u_prev : (6,) array_like, optional
        The previous error-velocity command ``vartheta_e(t-1)``.
    gravity : float
        Gravity of the flat attitude (m/s^2).
    """
    if settings is None:
        if preset not in PRESETS:
            raise ParameterError(f"unknown preset '{preset}'; known: {', '.join(PRESETS)}")
        settings = PRESETS[preset].mpc
    x = np.asarray(state, dtype=np.float64)
    if x.shape != (12,) or not np.all(np.isfinite(x)):
        raise ParameterError(f"state must be a finite vector of shape (12,), got shape "
                             f"{np.shape(state)}")
    r = reference.evaluate(float(t))
    sample = (r.pos[0], r.vel[0], r.acc[0], r.jerk[0], float(r.yaw[0]), float(r.yaw_rate[0]))
    pos, _, _, delta_d, vd, _ = operating_point(sample, gravity, None, np.empty((3, 3)))
    u = np.zeros(6) if u_prev is None else np.asarray(u_prev, dtype=np.float64)
    return QPBuilder(settings).build(_pose_error(x, pos, delta_d), u,
                                     np.concatenate([pos, delta_d]), vd)
