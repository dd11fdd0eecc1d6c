"""Accuracy profiles: one set of tolerances, mapped to every exact backend's own knobs.

A profile names what a solve is asked for and what its certificate
(:mod:`mpcbench.core.certificate`) must then meet:

``default``
    mpcbench's own defaults for every backend (tight: they are tuned to agree with an exact
    solver to 1e-6); certified at ``1e-9 + 1e-6 x scale`` on each residual, i.e. to 1e-6
    relative to the size of its terms, with an absolute floor for QPs whose terms vanish. What
    studies run unless a controller entry says ``accuracy``.
``low``, ``mid``, ``high``
    qpbenchmark's settings: absolute tolerances 1e-3, 1e-6 and 1e-9 on the primal residual, the
    dual residual and the duality gap (no relative part), each backend's absolute tolerances set
    to that value and its relative ones to 0 where it has them.

A backend declares its mapping in :meth:`mpcbench.Backend.accuracy_options` (the options that
ask it for a profile; ``{}`` for a backend with nothing to set, such as an exact active-set
method; ``None`` when it has no mapping, and then the profile runs its defaults and reports say
``defaults`` beside the setting). Options given by hand win over the profile's.
:func:`accuracy_table` is the table of ``docs/backends.md``.
"""

from __future__ import annotations

from mpcbench.core.tolerance import Tolerance
from mpcbench.errors import OptionError

__all__ = ["PROFILES", "accuracy_table", "check_profile", "describe_knobs", "field_tolerance",
           "profile_tolerance"]

#: the accuracy profiles and what their certificates must meet
PROFILES: dict[str, Tolerance] = {
    "default": Tolerance(1e-9, 1e-6),
    "low": Tolerance(1e-3),
    "mid": Tolerance(1e-6),
    "high": Tolerance(1e-9),
}


def field_tolerance(profile: str) -> float | None:
    """The absolute tolerance of a field profile (``low``, ``mid``, ``high``: 1e-3, 1e-6, 1e-9),
    the value a backend's :meth:`~mpcbench.Backend.accuracy_options` sets its knobs to; None for
    ``default`` (and anything else)."""
    if profile in ("low", "mid", "high"):
        return PROFILES[profile].eps_abs
    return None


def check_profile(profile: str, what: str = "accuracy") -> str:
    """``profile`` if it names a profile, else an :class:`~mpcbench.errors.OptionError` naming
    ``what`` and the profiles."""
    if not isinstance(profile, str) or profile not in PROFILES:
        raise OptionError(f"{what} must be one of {', '.join(PROFILES)}, got {profile!r}")
    return profile


def profile_tolerance(profile: str) -> Tolerance:
    """The tolerance a certificate must meet at ``profile``."""
    return PROFILES[check_profile(profile)]


def _fmt(options, profile: str) -> str:
    if options is None:
        return "defaults (no mapping)"
    if not options:
        return "mpcbench's defaults" if profile == "default" else "nothing to set"
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in options.items())


def describe_knobs(cls, profile: str) -> str:
    """What ``profile`` sets on the backend class ``cls``, in words (the accuracy table's)."""
    return _fmt(cls.accuracy_knobs(profile), profile)


def accuracy_table(names=None) -> list[dict[str, str]]:
    """One row per exact backend (default: every installed one): the options of each profile
    (``docs/backends.md``, section "Accuracy profiles")."""
    from mpcbench.backends.base import Kind
    from mpcbench.backends.registry import available_solvers, solver_class

    if names is None:
        names = [n for n in available_solvers() if solver_class(n).kind is Kind.EXACT_QP]
    rows = []
    for name in names:
        cls = solver_class(name)
        row = {"backend": name}
        for profile in PROFILES:
            row[profile] = describe_knobs(cls, profile)
        rows.append(row)
    return rows
