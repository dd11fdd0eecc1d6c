"""Particle swarm optimisation (PSO) with constriction, compiled with numba: the seed's PSO
baseline.

Global-best PSO (Kennedy & Eberhart 1995, "Particle swarm optimization", Proc. ICNN)
with Clerc & Kennedy's constriction coefficients (M. Clerc and J. Kennedy 2002, "The
particle swarm - explosion, stability, and convergence in a multidimensional complex
space", IEEE Trans. Evol. Comput. 6(1), 58-73): ``chi = 0.7298`` for ``phi = 4.1``,
written in the equivalent inertia form (Eberhart & Shi 2000, "Comparing inertia weights
and constriction factors in particle swarm optimization", Proc. CEC)::

    v <- w v + c1 r1 (p_i - x) + c2 r2 (p_g - x),   w = chi = 0.7298,
                                                    c1 = c2 = chi * 2.05 = 1.49618,
    v <- clip(v, -v_max, v_max),                    v_max = vmax_fraction * (hi - lo),
    x <- clip(x + v, lo, hi),

with ``r1, r2 ~ U[0,1)`` drawn per coordinate, ``p_i`` the particle's best and ``p_g`` the
swarm's best position (updated synchronously once per iteration). Initial velocities are
zero (Engelbrecht 2012, "Particle swarm optimization: velocity initialization", Proc. CEC).
A coordinate clipped to the box has its velocity set to zero (an absorbing wall), so
particles do not keep pushing against a bound.

Budget: ``population * (iterations + 1)`` fitness evaluations (the initial swarm, then
every particle once per iteration). Default: the common budget of 1120 evaluations
(``evaluations``), i.e. 20 x 55.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from mpcbench.backends.population import (
    PopulationBackend,
    PopulationOptions,
    SearchProblem,
    argmin,
    copy_row,
    evaluate,
    init_population,
    past_deadline,
    start_clock,
)

__all__ = ["PSOBackend", "pso_kernel"]


@dataclass(frozen=True)
class PSOOptions(PopulationOptions):
    """Options of the PSO backend (shared ones: see
    :class:`~mpcbench.backends.population.PopulationOptions`)."""

    inertia: float = 0.7298
    """w (here Clerc & Kennedy's constriction factor chi), in [0, 1)."""
    c1: float = 1.49618
    """Cognitive coefficient (>= 0): chi * 2.05."""
    c2: float = 1.49618
    """Social coefficient (>= 0): chi * 2.05."""
    vmax_fraction: float = 0.5
    """Velocity clamp as a fraction of the box width (> 0)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.inertia < 1.0:
            raise ValueError(f"option 'inertia' must be in [0, 1), got {self.inertia}")
        if not self.c1 >= 0.0:
            raise ValueError(f"option 'c1' must be >= 0, got {self.c1}")
        if not self.c2 >= 0.0:
            raise ValueError(f"option 'c2' must be >= 0, got {self.c2}")
        if not (np.isfinite(self.vmax_fraction) and self.vmax_fraction > 0.0):
            raise ValueError(f"option 'vmax_fraction' must be finite and > 0, got "
                             f"{self.vmax_fraction}")


@numba.njit(cache=True)
def pso_kernel(rng, H, g, AgT, lg, ug, mu, l1, lo, hi, x0, has_x0,
               n_pop, n_iter, w, c1, c2, vfrac, deadline):
    """The whole PSO run; returns (best x, best fitness, evaluations, iterations made)."""
    d = lo.shape[0]
    X = init_population(rng, lo, hi, n_pop, x0, has_x0)
    F = np.empty(n_pop)
    evaluate(X, H, g, AgT, lg, ug, mu, l1, F)
    nfe = n_pop
    V = np.zeros((n_pop, d))
    P = X.copy()
    PF = F.copy()
    gb = argmin(PF)
    G = P[gb].copy()
    vmax = vfrac * (hi - lo)
    t_last = start_clock(deadline)
    done = 0
    for _ in range(n_iter):
        stop, t_last = past_deadline(deadline, t_last)
        if stop:
            break
        done += 1
        for i in range(n_pop):
            for j in range(d):
                v = (w * V[i, j] + c1 * rng.random() * (P[i, j] - X[i, j])
                     + c2 * rng.random() * (G[j] - X[i, j]))
                if v > vmax[j]:
                    v = vmax[j]
                elif v < -vmax[j]:
                    v = -vmax[j]
                x = X[i, j] + v
                if x < lo[j]:
                    x = lo[j]
                    v = 0.0
                elif x > hi[j]:
                    x = hi[j]
                    v = 0.0
                X[i, j] = x
                V[i, j] = v
        evaluate(X, H, g, AgT, lg, ug, mu, l1, F)
        nfe += n_pop
        for i in range(n_pop):
            if F[i] < PF[i]:
                PF[i] = F[i]
                copy_row(P[i], X[i])
        gb = argmin(PF)
        copy_row(G, P[gb])
    return G, PF[gb], nfe, done


class PSOBackend(PopulationBackend):
    """Global-best PSO with constriction coefficients and velocity clamping; see the module doc."""

    name = "pso"
    Options = PSOOptions

    def _run(self, prob: SearchProblem):
        o = self.options
        return pso_kernel(self.rng, prob.H, prob.g, prob.AgT, prob.lg, prob.ug, prob.mu, prob.l1,
                          prob.lo, prob.hi, prob.x0, prob.has_x0, o.population, o.iterations,
                          o.inertia, o.c1, o.c2, o.vmax_fraction, self.deadline)
