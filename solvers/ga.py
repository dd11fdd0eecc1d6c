"""Real-coded genetic algorithm (GA), compiled with numba: the seed paper's GA baseline.

The seed compares SSA against "GA" without saying which; this is the standard
real-coded GA of Deb's textbook (K. Deb, *Multi-Objective Optimization using
Evolutionary Algorithms*, Wiley 2001, ch. 4), as used e.g. in NSGA-II:

- Selection: tournament of ``tournament_size`` individuals drawn with replacement
  (Goldberg & Deb 1991, "A comparative analysis of selection schemes used in genetic
  algorithms"), one tournament per parent slot.
- Crossover: simulated binary crossover, SBX (Deb & Agrawal 1995, "Simulated binary
  crossover for continuous search space", Complex Systems 9, 115-148), distribution
  index ``eta_c``; consecutive parents are paired, each pair crosses with probability
  ``crossover_rate``, and each coordinate of a crossing pair with probability 1/2.
  With ``u ~ U[0,1)``: ``b = (2u)^(1/(eta_c+1))`` if ``u <= 1/2`` else
  ``b = (1/(2(1-u)))^(1/(eta_c+1))``; children ``((1+b)p1 + (1-b)p2)/2`` and
  ``((1-b)p1 + (1+b)p2)/2``.
- Mutation: polynomial mutation (Deb & Goyal 1996, "A combined genetic adaptive search
  (GeneAS) for engineering design", Computer Science and Informatics 26(4), 30-45),
  distribution index ``eta_m``, per coordinate with probability ``mutation_rate``
  (``mutation_rate``; the gaps between mutated coordinates are drawn from the equivalent
  geometric distribution): ``x += delta (hi - lo)`` with ``delta = (2u)^(1/(eta_m+1)) - 1`` if
  ``u < 1/2`` else ``1 - (2(1-u))^(1/(eta_m+1))``.
- Children are clipped to the box (see :mod:`mpcbench.backends.population`).
- Elitism: the ``elites`` best parents replace the worst children (generational
  replacement otherwise), so the best individual is never lost.

Defaults: ``eta_c = 15`` and ``crossover_rate = 0.9`` are Deb's; ``tournament_size = 3``,
``mutation_rate = 0.1`` and ``eta_m = 5`` were chosen on synthetic MPC QPs
(:func:`mpcbench.bench_meta.synthetic_mpc_qps`) at the seed's small budget of 20 x 50:
there, Deb's textbook mutation (rate ``1/n``, ``eta_m = 20``) with binary tournaments gave
a median cost gap about 7 times larger (0.46 against 0.06), which would make the
baseline a straw man. ``mutation_rate=None`` restores the rate ``1/n``.

Budget: ``population * (iterations + 1)`` fitness evaluations (the initial population,
then ``population`` children per generation; elites are not re-evaluated).
Default: the common budget of 1120 evaluations (``evaluations``), i.e. 20 x 55.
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
    randint,
    start_clock,
)

__all__ = ["GABackend", "ga_kernel"]


@dataclass(frozen=True)
class GAOptions(PopulationOptions):
    """Options of the GA backend (shared ones: see
    :class:`~mpcbench.backends.population.PopulationOptions`)."""

    tournament_size: int = 3
    """Individuals per tournament (>= 1; 1 = random selection)."""
    crossover_rate: float = 0.9
    """Probability that a pair of parents crosses, in [0, 1]."""
    eta_c: float = 15.0
    """SBX distribution index (>= 0; larger = children closer to their parents)."""
    mutation_rate: float | None = 0.1
    """Per-coordinate mutation probability in [0, 1]; ``None`` = 1/n (Deb's textbook value)."""
    eta_m: float = 5.0
    """Polynomial-mutation distribution index (>= 0)."""
    elites: int = 1
    """Best parents carried into the next generation (0 <= elites < population)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.tournament_size < 1:
            raise ValueError(f"option 'tournament_size' must be >= 1, got {self.tournament_size}")
        if not 0.0 <= self.crossover_rate <= 1.0:
            raise ValueError(f"option 'crossover_rate' must be in [0, 1], "
                             f"got {self.crossover_rate}")
        if not self.eta_c >= 0.0:
            raise ValueError(f"option 'eta_c' must be >= 0, got {self.eta_c}")
        if self.mutation_rate is not None and not 0.0 <= self.mutation_rate <= 1.0:
            raise ValueError(f"option 'mutation_rate' must be in [0, 1] or None, got "
                             f"{self.mutation_rate}")
        if not self.eta_m >= 0.0:
            raise ValueError(f"option 'eta_m' must be >= 0, got {self.eta_m}")
        if not 0 <= self.elites < self.population:
            raise ValueError(f"option 'elites' must be in [0, population), got {self.elites}")


# kept whole (C901): a numba kernel, one compiled loop; its results are pinned bit for
# bit by the committed studies, and a split would only add calls for LLVM to inline
@numba.njit(cache=True)
def ga_kernel(rng, H, g, AgT, lg, ug, mu, l1, lo, hi, x0, has_x0,  # noqa: C901
              n_pop, n_iter, k_tour, pc, eta_c, pm, eta_m, n_elite, deadline):
    """The whole GA run; returns (best x, best fitness, evaluations, iterations made)."""
    d = lo.shape[0]
    X = init_population(rng, lo, hi, n_pop, x0, has_x0)
    F = np.empty(n_pop)
    evaluate(X, H, g, AgT, lg, ug, mu, l1, F)
    nfe = n_pop
    P = np.empty((n_pop, d))
    C = np.empty((n_pop, d))
    FC = np.empty(n_pop)
    ec = 1.0 / (eta_c + 1.0)
    em = 1.0 / (eta_m + 1.0)
    log_q = np.log(1.0 - pm) if 0.0 < pm < 1.0 else -1.0
    t_last = start_clock(deadline)
    done = 0
    for _ in range(n_iter):
        stop, t_last = past_deadline(deadline, t_last)
        if stop:
            break
        done += 1
        # tournament selection
        for i in range(n_pop):
            best = randint(rng, n_pop)
            for _k in range(k_tour - 1):
                c = randint(rng, n_pop)
                if F[c] < F[best]:
                    best = c
            copy_row(P[i], X[best])
        # SBX on consecutive pairs (an odd last parent is copied)
        for i in range(0, n_pop, 2):
            if i + 1 >= n_pop:
                copy_row(C[i], P[i])
                continue
            cross = rng.random() < pc
            for j in range(d):
                p1 = P[i, j]
                p2 = P[i + 1, j]
                if cross and rng.random() < 0.5:
                    u = rng.random()
                    if u <= 0.5:
                        b = (2.0 * u) ** ec
                    else:
                        b = (1.0 / (2.0 * (1.0 - u))) ** ec
                    C[i, j] = 0.5 * ((1.0 + b) * p1 + (1.0 - b) * p2)
                    C[i + 1, j] = 0.5 * ((1.0 - b) * p1 + (1.0 + b) * p2)
                else:
                    C[i, j] = p1
                    C[i + 1, j] = p2
        # polynomial mutation: each of the n_pop * d coordinates with probability pm; the gaps
        # between mutated coordinates are geometric, so they are drawn directly
        pos = -1
        total = n_pop * d
        while pm > 0.0:
            if pm < 1.0:
                pos += 1 + int(np.floor(np.log(1.0 - rng.random()) / log_q))
            else:
                pos += 1
            if pos >= total:
                break
            i = pos // d
            j = pos - i * d
            u = rng.random()
            if u < 0.5:
                delta = (2.0 * u) ** em - 1.0
            else:
                delta = 1.0 - (2.0 * (1.0 - u)) ** em
            C[i, j] += delta * (hi[j] - lo[j])
        # clip to the box
        for i in range(n_pop):
            for j in range(d):
                if C[i, j] < lo[j]:
                    C[i, j] = lo[j]
                elif C[i, j] > hi[j]:
                    C[i, j] = hi[j]
        evaluate(C, H, g, AgT, lg, ug, mu, l1, FC)
        nfe += n_pop
        # elitism: the best parents replace the worst children
        if n_elite > 0:
            po = np.argsort(F, kind="mergesort")
            co = np.argsort(FC, kind="mergesort")
            for e in range(n_elite):
                w = co[n_pop - 1 - e]
                C[w, :] = X[po[e]]
                FC[w] = F[po[e]]
        X, C = C, X
        F, FC = FC, F
    b = argmin(F)
    return X[b].copy(), F[b], nfe, done


class GABackend(PopulationBackend):
    """Real-coded GA: tournament selection, SBX, polynomial mutation, elitism; see the module
    doc."""

    name = "ga"
    Options = GAOptions

    def _run(self, prob: SearchProblem):
        o = self.options
        n = prob.lo.shape[0]
        pm = (1.0 / max(n, 1)) if o.mutation_rate is None else o.mutation_rate
        return ga_kernel(self.rng, prob.H, prob.g, prob.AgT, prob.lg, prob.ug, prob.mu, prob.l1,
                         prob.lo, prob.hi, prob.x0, prob.has_x0, o.population, o.iterations,
                         o.tournament_size, o.crossover_rate, o.eta_c, pm, o.eta_m, o.elites,
                         self.deadline)
