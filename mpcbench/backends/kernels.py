"""Compiled helpers that the metaheuristic kernels share (numba, cached on disk).

Random integers and samples drawn from a ``numpy.random.Generator`` inside compiled code,
arg-min and arg-max, and the deadline clock of the deadline mode (``time_limit``): a
``perf_counter`` read from compiled code (an object-mode call, about 1 us) made once per
iteration, and only when a limit is set. :mod:`mpcbench.backends.population` re-exports them
for plugins. After editing one, delete the backend modules' numba caches
(``solvers/__pycache__/*.nbi``, ``*.nbc``): a kernel that calls it is not recompiled otherwise.
"""

from __future__ import annotations

import time

import numba
import numpy as np

__all__ = ["DEADLINE_RESERVE", "argmax", "argmin", "clock", "copy_row", "past_deadline", "randint",
           "sample_without_replacement", "start_clock"]


@numba.njit(cache=True)
def randint(rng, n):
    """Uniform integer in ``[0, n)`` from one ``rng.random()`` (numba's ``integers`` is ~10x
    slower)."""
    k = int(rng.random() * n)
    return k if k < n else n - 1


@numba.njit(cache=True)
def sample_without_replacement(rng, n, k):
    """``k`` distinct integers of ``[0, n)`` in random order (partial Fisher-Yates shuffle)."""
    perm = np.arange(n)
    for i in range(k):
        j = i + randint(rng, n - i)
        t = perm[i]
        perm[i] = perm[j]
        perm[j] = t
    return perm[:k].copy()


@numba.njit(cache=True)
def clock():
    """``time.perf_counter()`` from compiled code (an object-mode call, about 1 us)."""
    with numba.objmode(t="float64"):
        t = time.perf_counter()
    return t


@numba.njit(cache=True)
def start_clock(deadline):
    """The time an iteration starts from, for :func:`past_deadline` (no clock read without a
    deadline, ``deadline <= 0``)."""
    return clock() if deadline > 0.0 else 0.0


#: time kept in hand at a deadline for the rest of the solve call after the search (seconds)
DEADLINE_RESERVE = 5e-5


@numba.njit(cache=True)
def past_deadline(deadline, t_last):
    """``(stop, now)`` at the top of an iteration: with a deadline (``perf_counter`` seconds,
    > 0), stop unless an iteration as long as the last one (since ``t_last``) still ends before
    it with a reserve for the return (the larger of that iteration and 50 us) left; without one,
    never stop (and no clock read)."""
    if deadline <= 0.0:
        return False, 0.0
    now = clock()
    it = now - t_last
    return now + it + max(it, DEADLINE_RESERVE) > deadline, now


@numba.njit(cache=True)
def copy_row(dst, src):
    """``dst[:] = src`` for 1-D arrays of one length, by a loop: a slice assignment makes numba
    compile its shape-mismatch messages, seconds of every first run on a machine."""
    for j in range(dst.shape[0]):
        dst[j] = src[j]


@numba.njit(cache=True)
def argmin(F):
    best = 0
    for i in range(1, F.shape[0]):
        if F[i] < F[best]:
            best = i
    return best


@numba.njit(cache=True)
def argmax(F):
    worst = 0
    for i in range(1, F.shape[0]):
        if F[i] > F[worst]:
            worst = i
    return worst
