"""Recorded MPC QP sequences: the QPs of consecutive steps of a closed loop (the quadrotor's
cascade, or a system's linear MPC), with what built them and their reference optima, for the
open-loop benchmarks (``bench-qp``, ``bench-horizon``, ``bench meta``) and QP-set export."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mpcbench.core.conversions import to_qpsolvers_problem
from mpcbench.core.qp import QP

__all__ = ["RecordedSequence", "SystemSteps", "export_qpsolvers", "record_qps",
           "record_system_qps", "record_system_steps"]


@dataclass
class RecordedSequence:
    """QPs of consecutive MPC steps, the inputs that built them, and reference solutions."""

    preset: str
    qps: list[QP]
    inputs: list[Any]              # (eta_e, u_prev, eta_d, vartheta_d) per step; a system's: OCPs
    reference: list[np.ndarray]    # high-accuracy optimum per QP
    sample_time: float
    system: str | None = None      # a system of mpcbench.systems (None: the quadrotor's cascade)
    formulation: str = "condensed"
    n_first: int = 6               # the first move's length (the inputs of one stage)

    @property
    def tag(self) -> str:
        """The name of the sequence in file names: the preset, or the system (and its form)."""
        if self.system is None:
            return self.preset
        return self.system if self.formulation == "condensed" else f"{self.system}-sparse"

    def shift(self, x: np.ndarray) -> np.ndarray:
        """A warm start from the previous step's answer: one stage on."""
        if self.system is None:
            return np.concatenate([x[6:], np.zeros(6)])
        return self._poser().shift(x)

    def _poser(self):
        from mpcbench.core.ocp import Poser

        p = getattr(self, "_poser_obj", None)
        if p is None:
            p = self._poser_obj = Poser(self.formulation)
            p.build(self.inputs[0])
        return p

    @property
    def active_fraction(self) -> float:
        """Fraction of the QPs with at least one active constraint at the optimum."""
        n = 0
        for qp, x in zip(self.qps, self.reference, strict=True):
            Ax = qp.A @ x
            if np.any(np.minimum(Ax - qp.lb, qp.ub - Ax) < 1e-7):
                n += 1
        return n / max(1, len(self.qps))


def record_qps(n_steps: int = 2000, preset: str = "tuned", reference=None) -> RecordedSequence:
    """Record ``n_steps`` consecutive MPC QPs along the tuned cascade's closed loop on
    ``reference``."""
    from mpcbench.control.cascade import PRESETS, make_mpc_smc
    from mpcbench.control.mpc.builder import QPBuilder
    from mpcbench.core.problems import reference_solution
    from mpcbench.errors import ParameterError
    from mpcbench.model.references import Helix
    from mpcbench.simulation.simulate import simulate

    if preset not in PRESETS:

        raise ParameterError(f"unknown preset '{preset}'; known: {', '.join(PRESETS)}")
    reference = reference or Helix()
    ctrl = make_mpc_smc("tuned", "daqp")
    target = QPBuilder(PRESETS[preset].mpc, validate=True)
    qps, inputs = [], []
    original = ctrl.builder.build

    def build(eta_e, u_prev, eta_d, vd):
        args = tuple(np.array(a, dtype=float) for a in (eta_e, u_prev, eta_d, vd))
        qps.append(target.build(*args))
        inputs.append(args)
        return original(eta_e, u_prev, eta_d, vd)

    ctrl.builder.build = build  # type: ignore[method-assign]  # records every QP built
    log = simulate(ctrl, reference, duration=n_steps * ctrl.period)
    if log.status.value != "completed":
        raise RuntimeError(f"the recording run ended early: {log.status.value} ({log.reason})")
    qps, inputs = qps[:n_steps], inputs[:n_steps]
    return RecordedSequence(preset, qps, inputs, [reference_solution(q) for q in qps], ctrl.period)


def record_system_qps(system: str, n_steps: int = 200,
                      formulation: str = "condensed") -> RecordedSequence:
    """Record the QPs of ``n_steps`` consecutive steps (at most the system's flight) of the linear
    MPC with DAQP on the system's closed loop, in ``formulation``."""
    from mpcbench.control.linear_mpc import LinearMPC
    from mpcbench.core.problems import reference_solution
    from mpcbench.simulation.system_loop import fly
    from mpcbench.systems.registry import get_system

    s = get_system(system)
    ctrl = LinearMPC(s, "daqp", formulation=formulation)
    qps, ocps = [], []
    original_pose, original_build = s.linear_ocp, ctrl.poser.build

    def pose(t, x, guess, horizon):
        ocps.append(original_pose(t, x, guess, horizon))
        return ocps[-1]

    def build(ocp):
        qps.append(original_build(ocp))
        return qps[-1]

    s.linear_ocp = pose  # type: ignore[method-assign]  # records every OCP posed
    ctrl.poser.build = build  # type: ignore[method-assign]  # and every QP built
    log = fly(s, ctrl, duration=min(float(s.duration), n_steps * s.dt))
    if log.status != "completed":
        raise RuntimeError(f"the recording flight ended early: {log.status} ({log.reason})")
    qps, ocps = qps[:n_steps], ocps[:n_steps]
    return RecordedSequence(system, qps, ocps, [reference_solution(q) for q in qps], s.dt,
                            system=system, formulation=formulation, n_first=s.nu)


def export_qpsolvers(seq: RecordedSequence, directory: str | Path) -> list[Path]:
    """Write every QP as a ``qpsolvers.Problem`` ``.npz`` file (``P, q, G, h, A, b, lb, ub``),
    loadable with ``qpsolvers.Problem.load``, in the form of
    :func:`mpcbench.core.conversions.to_qpsolvers_problem`."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, qp in enumerate(seq.qps):
        p = directory / f"mpc_{seq.tag}_{k:05d}.npz"
        to_qpsolvers_problem(qp).save(str(p))
        paths.append(p)
    return paths


class SystemSteps:
    """The QP builder of a system's MPC step at horizon ``N``: the system's ``linear_ocp`` at a
    recorded ``(t, x, guess)`` (the plan resized to ``N`` stages, its last input repeated),
    posed in ``formulation``; ``build(t, x, guess)``, ``shift`` and ``reset`` as the cascade's
    builder has them. The linearisation is part of the build, as in the closed loop."""

    def __init__(self, system: str, N: int, formulation: str) -> None:
        from mpcbench.core.ocp import Poser
        from mpcbench.systems.registry import get_system

        self.system = get_system(system)
        self.system.prepare(N)
        self.N = N
        self.poser = Poser(formulation)

    def build(self, t: float, x: np.ndarray, guess: np.ndarray | None):
        if guess is not None and len(guess) != self.N:
            guess = np.concatenate([guess, np.repeat(guess[-1:], self.N, axis=0)])[:self.N]
        return self.poser.build(self.system.linear_ocp(t, x, guess, self.N))

    def shift(self, x: np.ndarray) -> np.ndarray:
        return self.poser.shift(x)

    def reset(self) -> None:
        self.poser.reset()


def record_system_steps(system: str, steps: int) -> list[tuple]:
    """``(t, x, guess)`` of ``steps`` consecutive steps (at most the system's flight) of its
    linear MPC's flight with DAQP at the system's own horizon."""
    from mpcbench.control.linear_mpc import LinearMPC
    from mpcbench.simulation.system_loop import fly
    from mpcbench.systems.registry import get_system

    s = get_system(system)
    inputs: list[tuple] = []
    original = s.linear_ocp

    def pose(t, x, guess, horizon):
        inputs.append((float(t), np.array(x), None if guess is None else np.array(guess)))
        return original(t, x, guess, horizon)

    s.linear_ocp = pose  # type: ignore[method-assign]  # records every step's inputs
    fly(s, LinearMPC(s, "daqp"), duration=min(float(s.duration), steps * s.dt))
    return inputs[:steps]
