"""The standalone NMPC controller: the shifted plan, failures, the disturbance estimate."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mpcbench.backends.base import SolveResult, Status
from mpcbench.backends.registry import get_solver
from mpcbench.control.base import Command, Controller
from mpcbench.control.nmpc.backend import NMPCBackend
from mpcbench.control.nmpc.estimator import DisturbanceEstimator
from mpcbench.control.nmpc.model import NU
from mpcbench.control.nmpc.preview import reference_preview
from mpcbench.errors import ParameterError
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.references import Reference

__all__ = ["NMPCController", "make_nmpc", "nmpc_backends"]


def nmpc_backends() -> list[str]:
    """Names of the installed NMPC backends (kind ``NLP``), e.g. ``nmpc-ipopt``, ``nmpc-rti``."""
    from mpcbench.backends.base import Kind
    from mpcbench.backends.registry import available_solvers, solver_class

    return [n for n in available_solvers() if solver_class(n).kind is Kind.NLP]


def _backend_name(method: str) -> str:
    """``"rti"`` -> ``"nmpc-rti"``; an NMPC backend's full name is kept."""
    names = nmpc_backends()
    name = method if method in names else f"nmpc-{method}"
    if name not in names:
        short = ", ".join(n.removeprefix("nmpc-") for n in names)
        raise ParameterError(f"method must be one of {short} (or a backend name: "
                             f"{', '.join(names)}), got {method!r}")
    return name


class NMPCController(Controller):
    """Standalone NMPC commanding the four rotor thrusts (no inner loop).

    Parameters
    ----------
    believed : QuadrotorParams, optional
        The parameters of the controller's model (default: the seed's airframe).
    method : str
        ``"ipopt"`` (``nmpc-ipopt``: IPOPT to convergence), ``"rti"`` (``nmpc-rti``: one SQP
        step), or the name of any installed NMPC backend (:func:`nmpc_backends`), built
        through the registry.
    **options
        Options of that backend (its ``Options`` derive from
        :class:`~mpcbench.control.nmpc.options.NMPCOptions`), e.g. ``horizon``, ``step``,
        weights. Unknown names raise ``OptionError``.

    The period is the NMPC step ``h`` (default 0.05 s; it must be a multiple of the
    simulator's ``dt``). Per step it logs (``Command.info``) ``fallback`` (1 if the
    shifted previous plan was applied), ``plan_thrust_min``/``plan_thrust_max`` (of the
    planned inputs used), ``cost`` and ``nlp_violation`` (the problem's own violation of the
    backend's point, whatever status it came with: dynamics and initial-state defects,
    thrust-bound excess; inf when the plan was not renewed; recorded, not acted on: a
    real-time iteration's point is not NLP-feasible by design); with
    ``disturbance_estimation`` (the default)
    also the estimate used by that step's predictions, ``dist_fx``, ``dist_fy``,
    ``dist_fz`` (N, inertial), ``dist_mx``, ``dist_my``, ``dist_mz`` (N m, body), and
    ``dist_force_norm`` (see :class:`DisturbanceEstimator`).
    """

    inner = None

    def __init__(self, believed: QuadrotorParams | None = None, method: str = "ipopt",
                 **options: Any) -> None:
        name = _backend_name(method)
        backend = get_solver(name, believed=believed, **options)
        if not isinstance(backend, NMPCBackend):
            raise ParameterError(f"backend '{name}' is not an NMPC backend (derive it from "
                                 f"NMPCBackend)")
        self.method = name.removeprefix("nmpc-")
        self.backend = backend
        self.formulation = backend.formulation
        self.params = self.formulation.params
        self.period = self.formulation.h
        self.name = name
        self.estimator = DisturbanceEstimator(self.formulation) \
            if self.formulation.options.disturbance_estimation else None
        #: seconds spent building the backend's solver here, outside every timed step (CasADi
        #: generates and compiles nothing at run time, but IPOPT's and the RTI's setup take
        #: tens to hundreds of milliseconds, which a first step would otherwise count)
        self.build_time = backend.prepare()
        self._clear()

    def _clear(self) -> None:
        self._w: np.ndarray | None = None          # warm start (shifted previous solution)
        self._lam: tuple | None = None             # shifted duals
        self._plan: np.ndarray | None = None       # remaining planned inputs (k, 4)
        self._u_prev = np.full(NU, self.params.hover_thrust)
        self._failures = 0
        self.last_result: SolveResult | None = None
        if self.estimator is not None:
            self.estimator.reset()

    def reset(self, reference: Reference, state0: np.ndarray) -> None:
        self.backend.reset()
        self._clear()

    def step(self, t: float, state: np.ndarray, reference: Reference) -> Command:
        f = self.formulation
        P = self.params
        est = self.estimator
        d = None
        if est is not None:
            try:
                d = est.update(t, state).copy()
            except Exception:  # noqa: BLE001 - keep the last estimate
                d = est.estimate.copy()
        try:
            preview = reference_preview(reference, t, f, float(state[5]),
                                        None if d is None else d[:3])
            lam_x, lam_g = self._lam if self._lam is not None else (None, None)
            problem = f.problem(state, preview, self._u_prev, lam_x, lam_g, d)
            res = self.backend.solve(problem, warm_start=self._w)
        except Exception as exc:  # noqa: BLE001 - a failing step falls back, never raises
            res = SolveResult(None, Status.ERROR, math.nan, math.inf, 0, 0.0, 0.0, 0.0,
                              extras={"error": f"{type(exc).__name__}: {exc}"})
        self.last_result = res
        info: dict[str, float] = {}
        if res.ok:
            _X, U = f.unpack(res.x)
            self._plan = U
            self._failures = 0
            try:
                self._w = f.shift(res.x, d)
                lx, lg = res.extras.get("lam_x"), res.extras.get("lam_g")
                self._lam = f.shift_duals(lx, lg) if lx is not None and lg is not None else None
            except Exception:  # noqa: BLE001
                self._w, self._lam = None, None
            info.update(fallback=0.0, cost=res.cost, nlp_violation=res.violation)
        else:
            self._failures += 1
            if self._plan is not None and len(self._plan) > 1:
                self._plan = self._plan[1:]
            else:
                self._plan = np.full((1, NU), P.hover_thrust)
            if self._w is not None:
                self._w = f.shift(self._w, d) if self._failures < 3 else None
            self._lam = None
            info.update(fallback=1.0, cost=math.nan, nlp_violation=math.inf)  # no point used
        u = np.clip(self._plan[0], P.thrust_min, P.thrust_max)
        info.update(plan_thrust_min=float(np.min(self._plan)),
                    plan_thrust_max=float(np.max(self._plan)))
        self._u_prev = u
        if "step_norm" in res.extras:
            info["step_norm"] = float(res.extras["step_norm"])
        if est is not None:
            est.record(t, state, u)
            assert d is not None  # estimated above whenever there is an estimator
            info.update(zip(("dist_fx", "dist_fy", "dist_fz", "dist_mx", "dist_my", "dist_mz"),
                            map(float, d), strict=True))
            info["dist_force_norm"] = float(np.linalg.norm(d[:3]))
        return Command(thrusts=u, solve=res, info=info)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "period": self.period, "method": self.method,
                **self.formulation.describe()}


def make_nmpc(method: str = "ipopt", believed: QuadrotorParams | None = None,
              **options: Any) -> NMPCController:
    """A standalone NMPC controller: ``make_nmpc("rti", horizon=20, step=0.05)``.

    ``method`` is ``"ipopt"`` (IPOPT to convergence), ``"rti"`` (real-time iteration) or an
    NMPC backend's name; ``options`` are the backend's (the problem's
    :class:`~mpcbench.control.nmpc.options.NMPCOptions` fields and the method's own).
    """
    return NMPCController(believed=believed, method=method, **options)
