"""Backends that misbehave on purpose, for mpcbench's fault tests (tests/test_faults.py).

Each answers like an exact solver (the unconstrained minimiser, status OPTIMAL) for its first
``FAULT_AT - 1`` solves, so that the untimed warm-up of a run passes, then misbehaves at every
later solve: sleeps, raises, returns NaN, lies (claims OPTIMAL for a point far outside the
bounds), crashes its process (segfault, abort, exit), raises SystemExit or KeyboardInterrupt, or
allocates without bound. ``faulty-system`` is a system (``mpcbench.systems``) whose plant
crashes its process, hangs or raises mid-flight.
"""

from __future__ import annotations

import ctypes
import os
import time

import numpy as np

from mpcbench import Backend, Kind, RawSolution, Status
from mpcbench.systems import LinearOCP, System

#: the first solve (1-based, per backend instance) that misbehaves
FAULT_AT = 8


class _Faulty(Backend):
    kind = Kind.EXACT_QP

    def __init__(self, **options):
        super().__init__(**options)
        self.calls = 0

    def fault(self, qp):  # pragma: no cover - overridden
        raise NotImplementedError

    def _solve(self, qp, warm_start):
        self.calls += 1
        if self.calls >= FAULT_AT:
            return self.fault(qp)
        x = np.clip(qp.unconstrained_minimiser(), -0.5, 0.5)
        return RawSolution(x, Status.OPTIMAL, extras={"raw_status": "fine so far"})


class Sleeps(_Faulty):
    name = "faulty-sleep"

    def fault(self, qp):
        time.sleep(30.0)
        return RawSolution(np.zeros(qp.n), Status.OPTIMAL)


class Raises(_Faulty):
    name = "faulty-raise"

    def fault(self, qp):
        raise RuntimeError("the solver exploded")


class ReturnsNaN(_Faulty):
    name = "faulty-nan"

    def fault(self, qp):
        return RawSolution(np.full(qp.n, np.nan), Status.OPTIMAL)


class Lies(_Faulty):
    name = "faulty-liar"

    def fault(self, qp):
        return RawSolution(np.full(qp.n, 1e3), Status.OPTIMAL,
                           extras={"raw_status": "solved (not)"})


class Segfaults(_Faulty):
    name = "faulty-segfault"

    def fault(self, qp):
        ctypes.string_at(0)  # reads address 0: SIGSEGV


class Aborts(_Faulty):
    name = "faulty-abort"

    def fault(self, qp):
        os.abort()


class Exits(_Faulty):
    name = "faulty-exit"

    def fault(self, qp):
        os._exit(3)


class RaisesSystemExit(_Faulty):
    name = "faulty-systemexit"

    def fault(self, qp):
        raise SystemExit(4)


class RaisesKeyboardInterrupt(_Faulty):
    name = "faulty-keyboard"

    def fault(self, qp):
        raise KeyboardInterrupt("raised by the backend, not by a user")


class Hogs(_Faulty):
    name = "faulty-hog"

    def fault(self, qp):
        hoard = []
        while True:  # touches every page: resident, not only reserved
            hoard.append(np.ones(2 ** 24))  # 128 MB


class FaultySystem(System):
    """A system whose plant misbehaves at its 5th step: ``mode`` = ``"segfault"`` (its process
    dies), ``"sleep"`` (it hangs), ``"raise"`` (an exception) or ``"none"`` (a quiet unit
    integrator)."""

    name = "faulty-system"
    state_names = ("x",)
    input_names = ("u",)
    dt = 0.1
    duration = 2.0
    horizon = 3

    @classmethod
    def parameters(cls):
        return {"mode": "segfault"}

    def initial_state(self):
        return np.ones(1)

    def input_bounds(self):
        return np.array([-1.0]), np.array([1.0])

    def plant_step(self, x, u, w):
        self.k = getattr(self, "k", 0) + 1
        mode = self.params["mode"]
        if self.k == 5 and mode == "segfault":
            ctypes.string_at(0)
        if self.k == 5 and mode == "sleep":
            time.sleep(3600)
        if self.k == 5 and mode == "raise":
            raise RuntimeError("the faulty system's plant broke")
        return x + self.dt * u

    def linear_ocp(self, t, x, guess, horizon):
        lo, hi = self.input_bounds()
        return LinearOCP([[1.0]], [[self.dt]], x, [[1.0]], [[0.1]], horizon, u_lo=lo, u_hi=hi)
