"""The reference as the NMPC's preview: position, velocity, flat attitude, body rates, thrust.

*Frames.* The velocity reference is the **inertial** velocity (the state keeps the
body-frame ``v`` of the plant). *Attitude reference.* The roll/pitch reference is the
attitude that produces the reference acceleration against gravity at the reference yaw
(differential flatness, :func:`mpcbench.model.kinematics.reference_attitude`); the
body-rate reference is the reference yaw rate expressed in the body frame at that
attitude. *Yaw.* The state's yaw is the plant's continuous (unwrapped) angle and the
helix's reference yaw grows without bound (``psi_r = 0.2 t``): each preview is shifted by
the multiple of 2 pi that puts its first sample within pi of the measured yaw, so the
quadratic yaw error is the wrapped error and stays smooth along the horizon.
"""

from __future__ import annotations

import math

import numpy as np

from mpcbench.control.nmpc.formulation import NMPCFormulation
from mpcbench.control.nmpc.model import NREF
from mpcbench.model.kinematics import body_rates, reference_attitude
from mpcbench.model.references import Reference

__all__ = ["reference_preview"]


def reference_preview(reference: Reference, t: float, formulation: NMPCFormulation,
                      yaw_now: float | None = None, force=None) -> np.ndarray:
    """The reference sampled at ``t + k h``, k = 0..N, as the NLP's (N+1, 13) preview.

    Yaw is shifted by the multiple of 2 pi that puts its first sample within pi of
    ``yaw_now``; roll/pitch come from the reference acceleration (flatness), the
    body rates are the reference yaw rate at that attitude, the thrust reference is hover.

    With ``force`` (a disturbance-force estimate, inertial, N) the roll/pitch and thrust
    references are the steady-state target of offset-free MPC: the attitude and the
    per-rotor thrust ``|m (a_r + g e_z) - force| / 4`` whose thrust vector produces the
    reference acceleration against gravity *and* that force (flatness with
    ``a_r - force / m``). ``force=None`` is the plain NMPC's preview.
    """
    N, h, P = formulation.N, formulation.h, formulation.params
    s = reference.evaluate(t + h * np.arange(N + 1))
    yaw = np.asarray(s.yaw, dtype=np.float64)
    if yaw_now is not None and math.isfinite(yaw_now):
        yaw = yaw + 2 * math.pi * round((yaw_now - yaw[0]) / (2 * math.pi))
    acc = np.asarray(s.acc, dtype=np.float64)
    if force is not None:
        acc = acc - np.asarray(force, dtype=np.float64).reshape(1, 3) / P.mass
    att = reference_attitude(acc, yaw, P.gravity)
    phi, theta = att[:, 0], att[:, 1]
    out = np.empty((N + 1, NREF))
    out[:, 0:3] = s.pos
    out[:, 3:6] = s.vel
    out[:, 6] = phi
    out[:, 7] = theta
    out[:, 8] = yaw
    out[:, 9], out[:, 10], out[:, 11] = body_rates(np.cos(phi), np.sin(phi), np.cos(theta),
                                                    np.sin(theta), 0.0, 0.0, s.yaw_rate)
    if force is None:
        out[:, 12] = P.hover_thrust
    else:
        out[:, 12] = 0.25 * P.mass * np.linalg.norm(acc + np.array([0.0, 0.0, P.gravity]), axis=1)
    return out
