"""The NMPC of any system with CasADi dynamics (``System.casadi_dynamics``): multiple shooting,
the system's own weights, bounds and references, solved to convergence by IPOPT or fatrop.

The NLP at time ``t`` from the measured state ``x``, in stage order (``w = [x_0, u_0, x_1, u_1,
..., x_N]``, the order fatrop's structure detection needs)::

    minimise    sum_k ||x_k - xr_k||_Q^2 + ||u_k - ur_k||_R^2 + ||x_N - xr_N||_P^2
    subject to  x_0 = x,   x_{k+1} - f(x_k, u_k) = 0,   u_lo <= u_k <= u_hi,
                x_lo <= x_k <= x_hi (k >= 1)

with ``f`` the system's discrete dynamics over one period and ``(Q, R, P)`` its
``stage_weights()``: the problem its linear MPC poses, without the linearisation. The solver is
built once per controller (before the flight, untimed); every step starts from the previous
solution moved one stage on, with its multipliers, and the solve call is the step's
``solve_time``. The backend names the method: ``nmpc-ipopt`` (IPOPT, exact Hessian, MUMPS) or
``nmpc-fatrop`` (fatrop's Riccati-based interior point on the stage structure); their options
for the quadrotor's NLP do not apply here, and the real-time iteration (``nmpc-rti``) is the
linear MPC's LTV form for a system (``linear-mpc``).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from mpcbench.errors import ParameterError

__all__ = ["METHODS", "SystemNMPC", "build_system_nmpc", "check_system_nmpc"]

#: the NMPC backends that fly a system, and the CasADi nlpsol plugin of each
METHODS = {"nmpc-ipopt": "ipopt", "nmpc-fatrop": "fatrop"}


def check_system_nmpc(backend: str, options: dict[str, Any]) -> None:
    """``ParameterError`` unless ``backend`` flies a system with ``options`` (none)."""
    if backend not in METHODS:
        raise ParameterError(f"backend '{backend}' does not fly a system of mpcbench.systems in "
                             f"an nmpc controller (those that do: {', '.join(METHODS)}; the "
                             f"real-time iteration of a system is its linear-mpc)")
    if options:
        raise ParameterError(f"no options for '{backend}' on a system of mpcbench.systems (its "
                             f"NLP is posed from the system), got {', '.join(sorted(options))}")


class SystemNMPC:
    """NMPC of ``system`` (it must have ``casadi_dynamics``) with ``method`` (see the module
    docstring)."""

    def __init__(self, system: Any, backend: str = "nmpc-ipopt", *, horizon: int | None = None,
                 max_iter: int = 100, tol: float = 1e-8) -> None:
        check_system_nmpc(backend, {})
        f = system.casadi_dynamics()
        if f is None:
            raise ParameterError(f"system '{system.name}' has no CasADi dynamics "
                                 f"(casadi_dynamics): it has no NMPC")
        self.system, self.backend_name = system, backend
        self.horizon = int(horizon if horizon is not None else system.horizon)
        self.period = float(system.dt)
        self.name = f"nmpc:{backend}"
        self._build(f, max_iter, tol)
        self.reset()

    def _build(self, f, max_iter: int, tol: float) -> None:
        import casadi as ca

        s, N = self.system, self.horizon
        nx, nu = s.nx, s.nu
        Q, R, P = (np.asarray(m, dtype=np.float64) for m in s.stage_weights())
        X = [ca.SX.sym(f"x{k}", nx) for k in range(N + 1)]
        U = [ca.SX.sym(f"u{k}", nu) for k in range(N)]
        p = ca.SX.sym("p", nx + (N + 1) * nx + N * nu)  # [x, x_ref (N+1), u_ref (N)]
        xm = p[:nx]
        xr = [p[nx + k * nx:nx + (k + 1) * nx] for k in range(N + 1)]
        ur = [p[nx + (N + 1) * nx + k * nu:nx + (N + 1) * nx + (k + 1) * nu] for k in range(N)]
        J: Any = 0
        g, w = [X[0] - xm], []
        for k in range(N):
            e, du = X[k] - xr[k], U[k] - ur[k]
            J += ca.mtimes([e.T, Q, e]) + ca.mtimes([du.T, R, du])
            g.append(X[k + 1] - f(X[k], U[k]))  # the sign fatrop requires
            w += [X[k], U[k]]
        eN = X[N] - xr[N]
        J += ca.mtimes([eN.T, P, eN])
        w.append(X[N])
        nlp: dict[str, Any] = {"x": ca.vertcat(*w), "f": J, "g": ca.vertcat(*g), "p": p}
        method = METHODS[self.backend_name]
        n_g = nx * (N + 1)
        if method == "ipopt":
            opts: dict[str, Any] = {"print_time": False, "error_on_fail": False,
                                    "ipopt": {"print_level": 0, "sb": "yes", "max_iter": max_iter,
                                              "tol": tol, "warm_start_init_point": "yes"}}
        else:
            opts = {"print_time": False, "error_on_fail": False, "expand": True,
                    "structure_detection": "auto", "equality": [True] * n_g,
                    "fatrop": {"print_level": 0, "max_iter": max_iter, "tolerance": tol}}
        self._solver = ca.nlpsol(f"system_nmpc_{method}", method, nlp, opts)
        u_lo, u_hi = s.input_bounds()
        x_lo, x_hi = s.state_bounds()
        lbw, ubw = [], []
        for k in range(N):
            lbw += [np.full(nx, -np.inf) if k == 0 else x_lo, u_lo]
            ubw += [np.full(nx, np.inf) if k == 0 else x_hi, u_hi]
        lbw.append(x_lo)
        ubw.append(x_hi)
        self._lbw, self._ubw = np.concatenate(lbw), np.concatenate(ubw)
        self._n_g = n_g
        self._stage = nx + nu

    def reset(self) -> None:
        self._w: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None

    def _shift(self, v: np.ndarray, block: int, tail: int) -> np.ndarray:
        """``v`` (N stages of ``block`` entries and a ``tail``) moved one stage on."""
        N = self.horizon
        stages = v[:N * block].reshape(N, block)
        moved = np.concatenate([stages[1:], stages[-1:]]).reshape(-1)
        return np.concatenate([moved, v[N * block:]]) if tail else moved

    def step(self, t: float, x: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
        s, N = self.system, self.horizon
        nx, nu = s.nx, s.nu
        refs = [s.reference(t + k * s.dt) for k in range(N + 1)]
        p = np.concatenate([x, *(r[0] for r in refs), *(r[1] for r in refs[:N])])
        if self._w is None or self._lam_x is None or self._lam_g is None:  # a cold start: the
            # state held, the input reference
            w0 = np.concatenate([np.concatenate([x, refs[k][1]]) for k in range(N)] + [x])
            args: dict[str, Any] = {}
        else:
            w0 = self._shift(self._w, self._stage, nx)
            args = {"lam_x0": self._shift(self._lam_x, self._stage, nx),
                    "lam_g0": self._shift(self._lam_g, nx, nx)}
        t0 = time.perf_counter()
        sol = self._solver(x0=w0, p=p, lbx=self._lbw, ubx=self._ubw, lbg=0.0, ubg=0.0, **args)
        solve = time.perf_counter() - t0
        stats = self._solver.stats()
        w = np.asarray(sol["x"]).ravel()
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
        info: dict[str, float] = {"solve_time": solve,
                                  "iterations": float(stats.get("iter_count", 0))}
        lo, hi = s.input_bounds()
        if ok:
            self._w = w
            self._lam_x = np.asarray(sol["lam_x"]).ravel()
            self._lam_g = np.asarray(sol["lam_g"]).ravel()
            u = w[nx:nx + nu].copy()
            info.update(fallback=0.0, cost=float(sol["f"]))
        else:  # the previous plan's next input, or the input reference
            if self._w is not None:
                u = self._w[self._stage + nx:self._stage + nx + nu].copy()
            else:
                u = np.clip(refs[0][1], lo, hi)
            self.reset()
            info.update(fallback=1.0, cost=math.nan)
        return np.clip(u, lo, hi), info

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "period": self.period, "backend": self.backend_name,
                "horizon": self.horizon}


def build_system_nmpc(req) -> SystemNMPC:
    """The controller of an nmpc run on a system (a
    :class:`~mpcbench.control.registry.SystemRequest`)."""
    check_system_nmpc(req.backend, {k: v for k, v in req.options.items() if k != "seed"})
    return SystemNMPC(req.system, req.backend)
