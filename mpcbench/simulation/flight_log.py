"""What the controller gave at every outer step of a quadrotor flight
(:func:`mpcbench.simulation.simulate.simulate`): :class:`OuterLog`, and why a step's solve failed;
:func:`record_numbers` keeps any flight's per-step numbers.
What the inner loop and the plant write at every inner step is the compiled loop's
(:class:`mpcbench.simulation.loop.Log`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mpcbench.core.qp import VIOLATION_TOL

__all__ = ["MAX_FAILURE_MESSAGES", "OuterLog", "failure_message", "record_numbers"]

#: distinct failure messages a run keeps (:attr:`SimLog.failure_messages`)
MAX_FAILURE_MESSAGES = 5


def failure_message(solve, info: dict) -> str | None:
    """Why the step's solve failed (:attr:`SimLog.failure_messages`), or None if it did not."""
    if solve.ok:
        v = info.get("violation")
        if v is None or not v > VIOLATION_TOL:
            return None
        status = solve.status.value
        if solve.claimed_status is not solve.status:  # a claim its certificate refutes
            status = f"{status} (claimed {solve.claimed_status.value})"
        msg = f"{status} with a point violating the QP by more than {VIOLATION_TOL:g}"
    else:
        extras = solve.extras or {}
        msg = extras.get("error") or extras.get("raw_status") or solve.status.value
    return " ".join(str(msg).split())[:300]


def record_numbers(store: dict[str, np.ndarray], n: int, k: int, numbers: dict) -> None:
    """Step ``k`` of a controller's per-step numbers into ``store`` (name -> ``(n,)`` array, NaN
    where a step gave no such number; created at a name's first step)."""
    for key, val in numbers.items():
        arr = store.get(key)
        if arr is None:
            arr = store[key] = np.full(n, np.nan)
        arr[k] = val


@dataclass
class OuterLog:
    """Per controller step: its time, the velocity and body-rate commands, the solve's wall
    time, status and iterations, the controller's per-step numbers and the failure messages
    (message -> steps, in the order of first occurrence)."""

    t: np.ndarray
    velocity_cmd: np.ndarray
    rate_cmd: np.ndarray
    solve_time: np.ndarray
    solve_status: list
    iterations: np.ndarray
    info: dict = field(default_factory=dict)
    failures: dict = field(default_factory=dict)

    @classmethod
    def empty(cls, n_outer: int, period: float) -> OuterLog:
        return cls(np.arange(n_outer) * period, np.full((n_outer, 3), np.nan),
                   np.full((n_outer, 3), np.nan), np.full(n_outer, np.nan), [""] * n_outer,
                   np.zeros(n_outer, dtype=np.int64))

    def record(self, k: int, cmd) -> None:
        """Step ``k``'s command (a :class:`~mpcbench.control.base.Command`)."""
        if cmd.velocity is not None:
            self.velocity_cmd[k] = cmd.velocity
        if cmd.body_rates is not None:
            self.rate_cmd[k] = cmd.body_rates
        if cmd.solve is not None:
            self.solve_time[k] = cmd.solve.wall_time
            self.solve_status[k] = cmd.solve.status.value
            self.iterations[k] = cmd.solve.iterations
            msg = failure_message(cmd.solve, cmd.info)
            if msg is not None and (msg in self.failures
                                    or len(self.failures) < MAX_FAILURE_MESSAGES):
                self.failures[msg] = self.failures.get(msg, 0) + 1
        record_numbers(self.info, self.t.size, k, cmd.info)
