"""Sparrow Search Algorithm (SSA), the seed paper's MPC solver, compiled with numba.

Algorithm: Xue, J. and Shen, B. (2020), "A novel swarm intelligence optimization
approach: sparrow search algorithm", Systems Science & Control Engineering 8(1),
22-34, doi:10.1080/21642583.2019.1708830, with the update rules exactly as the seed
(section "Sparrow Search Algorithm for Rolling Optimization") states them, and the
original paper's defaults: producers PD = 20 %, scouts SD = 10 %, safety threshold
ST = 0.8; the seed's budget: 20 sparrows, 50 iterations. Not warm-started by default
(the seed re-initialises the swarm every MPC step); see ``use_warm_start``.

One iteration, with the population sorted by fitness (rank ``i = 1..n``, best first),
``d`` the dimension and ``g_max`` the number of iterations:

1. Producers (the ``round(PD n)`` best, at least 1). One alarm value ``R2 ~ U[0,1)`` per
   iteration (Algorithm 1 of Xue & Shen draws it once per iteration). If ``R2 < ST``:
   ``X_i <- X_i exp(-i / (alpha g_max))``, ``alpha ~ U(0,1]`` per producer; else
   ``X_i <- X_i + Q L`` with ``Q ~ N(0,1)`` and ``L`` a row of ones (the same step on
   every coordinate).
2. Scroungers (ranks ``i > n_P``). ``X_P`` is the best producer after step 1 and
   ``X_worst`` the worst position of the population at that moment. If ``i > n/2``:
   ``X_i <- Q exp((X_worst - X_i) / i^2)``, ``Q ~ N(0,1)``; else
   ``X_i <- X_P + |X_i - X_P| A+ L`` with ``A`` a ``1 x d`` row of random +/-1 and
   ``A+ = A'(AA')^-1 = A'/d``, so the whole row moves by the scalar
   ``sum_j |X_ij - X_Pj| a_j / d``.
3. Scouts: ``round(SD n)`` sparrows (at least 1) drawn at random, without replacement,
   from the whole population. With ``f_g`` the best and ``f_w`` the worst current
   fitness: if ``f_i > f_g``: ``X_i <- X_best + beta * |X_i - X_best|`` with
   ``beta ~ N(0,1)`` drawn per coordinate (the paper does not say whether beta is a
   scalar or a vector); if ``f_i = f_g``:
   ``X_i <- X_i + K |X_i - X_worst| / ((f_i - f_w) + eps)``, ``K ~ U(-1,1)``, eps = 1e-50.
4. Every moved sparrow is clipped to the box and evaluated; it keeps its new position
   only if that is better ("if the new location is better than before, update it",
   Algorithm 1 of Xue & Shen), so the best sparrow is never lost.

That is the default ``variant = "phased"``: the greedy acceptance of step 4 is applied after
*each* phase, so the scroungers and scouts of an iteration already see the producers'
improvements, and ``X_worst`` is taken after the producers move. ``variant = "reference"``
runs Xue & Shen's own code instead (:func:`ssa_reference_kernel`): every phase moves a
sparrow from the position it held at the start of the iteration, ``X_worst`` is taken
then, a scout's move replaces the sparrow's candidate of the same iteration, and one greedy
selection ends the iteration. Both make the same evaluations (``docs/deviations.md`` has
the measured difference).

Where the seed's notation is ambiguous (alpha, ``A+ L``, ``X_P``, the scout branches,
the scrounger condition ``p > n/2``), the reading above follows Xue & Shen 2020. The
producer rule ``X exp(-i/(alpha g_max))`` shrinks positions towards the origin: SSA is
biased towards ``x = 0`` (seed-notes item 8), which the tests probe with problems whose
optimum is far from it.

Budget: ``population * (iterations + 1) + iterations * n_scouts`` fitness evaluations
(the initial population, then every sparrow once per iteration in steps 1-2 and the
scouts once more in step 3, as in Xue & Shen's algorithm): the seed's 20 x 50 is
20 * 51 + 50 * 2 = 1120, the default budget of every metaheuristic (``evaluations``), so
that by default SSA runs the seed's 50 iterations and GA and PSO 55 generations.
Constraints, search box, penalty, randomness: see :mod:`mpcbench.backends.population`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from mpcbench.backends.population import (
    PopulationBackend,
    PopulationOptions,
    SearchProblem,
    argmax,
    argmin,
    clip_row,
    copy_row,
    evaluate,
    init_population,
    past_deadline,
    sample_without_replacement,
    start_clock,
)

__all__ = ["VARIANTS", "SSABackend", "ssa_kernel", "ssa_reference_kernel"]

_EPS = 1e-50
VARIANTS = ("phased", "reference")


@dataclass(frozen=True)
class SSAOptions(PopulationOptions):
    """Options of the SSA backend (shared ones: see
    :class:`~mpcbench.backends.population.PopulationOptions`)."""

    producers: float = 0.2
    """PD: fraction of producers in (0, 1) (Xue & Shen: 0.2); at least one producer."""
    scouts: float = 0.1
    """SD: fraction of scouts in [0, 1] (Xue & Shen: 0.1); at least one if > 0."""
    safety_threshold: float = 0.8
    """ST in [0.5, 1] (Xue & Shen: 0.8): producers search widely when R2 >= ST."""
    variant: str = "phased"
    """``"phased"`` (default): greedy acceptance after each phase, so scroungers and scouts see
    the positions already improved in the same iteration; ``"reference"``: Xue & Shen's own
    code, every phase moves from the previous iteration's positions and one greedy selection
    ends the iteration (see the module doc and ``docs/deviations.md``)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.producers < 1.0:
            raise ValueError(f"option 'producers' must be in (0, 1), got {self.producers}")
        if not 0.0 <= self.scouts <= 1.0:
            raise ValueError(f"option 'scouts' must be in [0, 1], got {self.scouts}")
        if self.variant not in VARIANTS:
            raise ValueError(f"option 'variant' must be one of {VARIANTS}, got {self.variant!r}")
        if not 0.5 <= self.safety_threshold <= 1.0:
            raise ValueError(f"option 'safety_threshold' must be in [0.5, 1], got "
                             f"{self.safety_threshold}")
        super().__post_init__()  # after the fractions that evaluations_for uses are checked

    def evaluations_for(self, iterations: int) -> int:
        """The initial population, then every sparrow once and the scouts once more per
        iteration: ``population * (iterations + 1) + iterations * n_scouts``."""
        return self.population * (iterations + 1) + iterations * _counts(self)[1]


def _counts(options: SSAOptions) -> tuple[int, int]:
    n = options.population
    n_prod = min(max(1, round(options.producers * n)), n - 1)
    n_scout = 0 if options.scouts == 0 else min(max(1, round(options.scouts * n)), n)
    return n_prod, n_scout


@numba.njit(cache=True)
def _greedy(X, F, idx, Xn, Fn):
    """Sparrow ``idx[k]`` takes ``Xn[k]`` if that is better."""
    for k in range(idx.shape[0]):
        i = idx[k]
        if Fn[k] < F[i]:
            F[i] = Fn[k]
            copy_row(X[i], Xn[k])


@numba.njit(cache=True)
def _producers(rng, X, out, n_prod, n_iter, st, lo, hi):
    """Step 1, the same in both variants: rows ``out[:n_prod]`` from the producers
    ``X[:n_prod]`` (one alarm value ``R2`` per iteration)."""
    d = X.shape[1]
    r2 = rng.random()
    for i in range(n_prod):
        if r2 < st:
            alpha = 1.0 - rng.random()  # (0, 1]
            fac = np.exp(-(i + 1) / (alpha * n_iter))
            for j in range(d):
                out[i, j] = X[i, j] * fac
        else:
            q = rng.normal()
            for j in range(d):
                out[i, j] = X[i, j] + q
        clip_row(out[i], lo, hi)


@numba.njit(cache=True)
def ssa_kernel(rng, H, g, AgT, lg, ug, mu, l1, lo, hi, x0, has_x0,
               n_pop, n_iter, n_prod, n_scout, st, deadline):
    """The whole SSA run; returns (best x, best fitness, evaluations, iterations made)."""
    d = lo.shape[0]
    X = init_population(rng, lo, hi, n_pop, x0, has_x0)
    F = np.empty(n_pop)
    evaluate(X, H, g, AgT, lg, ug, mu, l1, F)
    nfe = n_pop
    n_scr = n_pop - n_prod
    Xp = np.empty((n_prod, d))
    Fp = np.empty(n_prod)
    Xs = np.empty((n_scr, d))
    Fs = np.empty(n_scr)
    Xc = np.empty((n_scout, d))
    Fc = np.empty(n_scout)
    prod_idx = np.arange(n_prod)
    scr_idx = np.arange(n_prod, n_pop)
    XP = np.empty(d)
    Xw = np.empty(d)
    Xb = np.empty(d)
    t_last = start_clock(deadline)
    done = 0
    for _ in range(n_iter):
        stop, t_last = past_deadline(deadline, t_last)
        if stop:
            break
        done += 1
        order = np.argsort(F, kind="mergesort")
        X = X[order]
        F = F[order]
        # 1. producers
        _producers(rng, X, Xp, n_prod, n_iter, st, lo, hi)
        evaluate(Xp, H, g, AgT, lg, ug, mu, l1, Fp)
        nfe += n_prod
        _greedy(X, F, prod_idx, Xp, Fp)
        # 2. scroungers
        copy_row(XP, X[argmin(F[:n_prod])])
        copy_row(Xw, X[argmax(F)])
        for k in range(n_scr):
            i = n_prod + k
            rank = i + 1
            if rank > n_pop / 2.0:
                q = rng.normal()
                for j in range(d):
                    Xs[k, j] = q * np.exp((Xw[j] - X[i, j]) / (rank * rank))
            else:
                s = 0.0
                for j in range(d):
                    a = 1.0 if rng.random() < 0.5 else -1.0
                    s += abs(X[i, j] - XP[j]) * a
                s /= d
                for j in range(d):
                    Xs[k, j] = XP[j] + s
            clip_row(Xs[k], lo, hi)
        evaluate(Xs, H, g, AgT, lg, ug, mu, l1, Fs)
        nfe += n_scr
        _greedy(X, F, scr_idx, Xs, Fs)
        # 3. scouts
        if n_scout > 0:
            b = argmin(F)
            w = argmax(F)
            fg = F[b]
            fw = F[w]
            copy_row(Xb, X[b])
            copy_row(Xw, X[w])
            chosen = sample_without_replacement(rng, n_pop, n_scout)
            for k in range(n_scout):
                i = chosen[k]
                if F[i] > fg:
                    for j in range(d):
                        Xc[k, j] = Xb[j] + rng.normal() * abs(X[i, j] - Xb[j])
                else:
                    kk = rng.uniform(-1.0, 1.0)
                    den = (F[i] - fw) + _EPS
                    for j in range(d):
                        Xc[k, j] = X[i, j] + kk * abs(X[i, j] - Xw[j]) / den
                clip_row(Xc[k], lo, hi)
            evaluate(Xc, H, g, AgT, lg, ug, mu, l1, Fc)
            nfe += n_scout
            _greedy(X, F, chosen, Xc, Fc)
    b = argmin(F)
    return X[b].copy(), F[b], nfe, done


# kept whole (C901): a numba kernel, one compiled loop; its results are pinned bit for
# bit by the committed studies, and a split would only add calls for LLVM to inline
@numba.njit(cache=True)
def ssa_reference_kernel(rng, H, g, AgT, lg, ug, mu, l1, lo, hi, x0, has_x0,  # noqa: C901
                         n_pop, n_iter, n_prod, n_scout, st, deadline):
    """SSA as Xue & Shen's code runs it; returns (best x, best fitness, evaluations, iterations).

    Every phase moves a sparrow from its position at the start of the iteration (``X``, the
    best it has held); ``X_worst`` is taken at the start of the iteration; ``X_P`` is the best
    of the producers' new positions; a scout's new position replaces whatever the sparrow was
    given in the same iteration (its earlier candidate was evaluated and is dropped); one
    greedy selection per sparrow ends the iteration."""
    d = lo.shape[0]
    X = init_population(rng, lo, hi, n_pop, x0, has_x0)
    F = np.empty(n_pop)
    evaluate(X, H, g, AgT, lg, ug, mu, l1, F)
    nfe = n_pop
    b0 = argmin(F)
    best_x = X[b0].copy()
    best_f = F[b0]
    Xn = np.empty((n_pop, d))
    Fn = np.empty(n_pop)
    Xc = np.empty((n_scout, d))
    Fc = np.empty(n_scout)
    XP = np.empty(d)
    Xw = np.empty(d)
    t_last = start_clock(deadline)
    done = 0
    for _ in range(n_iter):
        stop, t_last = past_deadline(deadline, t_last)
        if stop:
            break
        done += 1
        order = np.argsort(F, kind="mergesort")
        X = X[order]
        F = F[order]
        w = argmax(F)
        copy_row(Xw, X[w])
        fw = F[w]
        # 1. producers, from the previous positions
        _producers(rng, X, Xn, n_prod, n_iter, st, lo, hi)
        evaluate(Xn[:n_prod], H, g, AgT, lg, ug, mu, l1, Fn[:n_prod])
        nfe += n_prod
        copy_row(XP, Xn[argmin(Fn[:n_prod])])
        # 2. scroungers, from the previous positions
        for i in range(n_prod, n_pop):
            rank = i + 1
            if rank > n_pop / 2.0:
                q = rng.normal()
                for j in range(d):
                    Xn[i, j] = q * np.exp((Xw[j] - X[i, j]) / (rank * rank))
            else:
                sacc = 0.0
                for j in range(d):
                    a = 1.0 if rng.random() < 0.5 else -1.0
                    sacc += abs(X[i, j] - XP[j]) * a
                sacc /= d
                for j in range(d):
                    Xn[i, j] = XP[j] + sacc
            clip_row(Xn[i], lo, hi)
        evaluate(Xn[n_prod:], H, g, AgT, lg, ug, mu, l1, Fn[n_prod:])
        nfe += n_pop - n_prod
        # 3. scouts, from the previous positions, against the best so far
        if n_scout > 0:
            chosen = sample_without_replacement(rng, n_pop, n_scout)
            for k in range(n_scout):
                i = chosen[k]
                if F[i] > best_f:
                    for j in range(d):
                        Xc[k, j] = best_x[j] + rng.normal() * abs(X[i, j] - best_x[j])
                else:
                    kk = rng.uniform(-1.0, 1.0)
                    den = (F[i] - fw) + _EPS
                    for j in range(d):
                        Xc[k, j] = X[i, j] + kk * abs(X[i, j] - Xw[j]) / den
                clip_row(Xc[k], lo, hi)
            evaluate(Xc, H, g, AgT, lg, ug, mu, l1, Fc)
            nfe += n_scout
            for k in range(n_scout):
                i = chosen[k]
                copy_row(Xn[i], Xc[k])
                Fn[i] = Fc[k]
        # one greedy selection per sparrow
        for i in range(n_pop):
            if Fn[i] < F[i]:
                F[i] = Fn[i]
                copy_row(X[i], Xn[i])
            if F[i] < best_f:
                best_f = F[i]
                copy_row(best_x, X[i])
    return best_x, best_f, nfe, done


class SSABackend(PopulationBackend):
    """Sparrow Search Algorithm (Xue & Shen 2020) as the seed paper uses it; see the module doc."""

    name = "ssa"
    Options = SSAOptions

    def _run(self, prob: SearchProblem):
        o = self.options
        n_prod, n_scout = _counts(o)
        kernel = ssa_kernel if o.variant == "phased" else ssa_reference_kernel
        return kernel(self.rng, prob.H, prob.g, prob.AgT, prob.lg, prob.ug, prob.mu, prob.l1,
                          prob.lo, prob.hi, prob.x0, prob.has_x0, o.population, o.iterations,
                          n_prod, n_scout, o.safety_threshold, self.deadline)
