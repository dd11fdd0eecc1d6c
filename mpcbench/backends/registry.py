"""The backend registry, filled from the entry-point group ``mpcbench.solvers``.

An entry point either names a :class:`~mpcbench.backends.base.Backend` subclass,
registered under the entry point's name, or a
:class:`~mpcbench.backends.base.BackendFamily` (class or instance), whose members are
registered as ``<entry point name>:<member>``. The built-in backends (the folder
``solvers/`` of the repository, installed as the package ``mpcbench_solvers``) are
declared in mpcbench's own ``pyproject.toml`` exactly like a third-party plugin's
would be; the framework reaches them only through this registry. The registry
records which installed package provides each backend (the entry point's
distribution), for ``mpcbench solvers``, install hints and ``provenance.json``.
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass
from functools import cache, lru_cache
from typing import Any

from mpcbench.backends.base import Backend, BackendFamily, provider_of_module
from mpcbench.errors import SolverNotFound, SolverNotInstalled

__all__ = ["ENTRY_POINT_GROUP", "BackendInfo", "available_solvers", "backend_info", "get_solver",
           "solver_class", "solver_info"]

ENTRY_POINT_GROUP = "mpcbench.solvers"

# Backends registered in-process with register() (notebooks, tests); entry points are the way
# for packages.
_REGISTERED: dict[str, type[Backend]] = {}


def register(name: str, cls: type[Backend]) -> None:
    """Register a Backend subclass under ``name`` for this process only.

    Packages should declare an entry point instead (see the README); this is for
    interactive work and tests. Worker processes started with ``spawn`` do not
    see it, so use it with ``workers=1``.
    """
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        raise TypeError(f"register({name!r}, ...) needs a Backend subclass, got {cls!r}")
    _REGISTERED[name.strip().lower()] = cls


def unregister(name: str) -> None:
    """Remove a backend added with :func:`register`."""
    _REGISTERED.pop(name.strip().lower(), None)


@lru_cache(maxsize=1)
def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return {ep.name.lower(): ep for ep in eps}


class BrokenPlugin:
    """Stands for an entry point whose module failed to import."""

    def __init__(self, name: str, error: BaseException) -> None:
        self.name = name
        self.error = f"{type(error).__name__}: {error}"


def _distribution(ep: importlib.metadata.EntryPoint) -> tuple[str, str] | None:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return None
    return dist.metadata["Name"], dist.version


@cache
def _load(name: str):
    ep = _entry_points()[name]
    try:
        obj = ep.load()
    except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the registry
        return BrokenPlugin(name, exc)
    try:
        if isinstance(obj, type) and issubclass(obj, BackendFamily):
            obj = obj()
    except Exception as exc:  # noqa: BLE001 - a family that cannot be built is a broken plugin
        return BrokenPlugin(name, exc)
    if not (isinstance(obj, BackendFamily) or (isinstance(obj, type) and issubclass(obj, Backend))):
        return BrokenPlugin(name, TypeError(f"entry point '{name}' in group {ENTRY_POINT_GROUP} "
                                            f"must name a Backend subclass or a BackendFamily, "
                                            f"got {obj!r}"))
    target = type(obj) if isinstance(obj, BackendFamily) else obj
    if "_provider" not in vars(target):  # the package that declared the entry point provides it
        target._provider = _distribution(ep)
    return obj


def refresh() -> None:
    """Re-read the entry points (after installing a plugin in a running process)."""
    _entry_points.cache_clear()
    _load.cache_clear()


def _all_names(installed_only: bool) -> list[str]:
    names: list[str] = []
    for ep_name in sorted(_entry_points()):
        obj = _load(ep_name)
        if isinstance(obj, BrokenPlugin):
            continue
        if isinstance(obj, BackendFamily):
            names.extend(f"{ep_name}:{m}" for m in _members(obj))
        elif not installed_only or obj.is_installed():
            names.append(ep_name)
    names.extend(n for n, c in sorted(_REGISTERED.items())
                 if n not in names and (not installed_only or c.is_installed()))
    return names


def _members(family: BackendFamily) -> list[str]:
    """A family's members; none when its library is missing or listing them fails."""
    try:
        return list(family.members())
    except Exception:  # noqa: BLE001 - a failing family must not break the registry
        return []


def available_solvers(installed_only: bool = True) -> list[str]:
    """Names of the registered backends (by default only those whose library is installed)."""
    return _all_names(installed_only)


def solver_class(name: str) -> type[Backend]:
    """The Backend class registered as ``name`` (looked up before anything is called)."""
    key = name.strip().lower()
    if key in _REGISTERED:
        return _REGISTERED[key]
    eps = _entry_points()
    if key in eps:
        obj = _load(key)
        if isinstance(obj, BrokenPlugin):
            raise SolverNotInstalled(f"backend '{name}' failed to load: {obj.error}")
        if isinstance(obj, type):
            return obj
        raise SolverNotFound(f"'{name}' is a backend family: use '{key}:<member>', one of "
                             f"{', '.join(_all_names(True)) or 'none installed'}")
    prefix, sep, member = key.partition(":")
    if sep and prefix in eps:
        family = _load(prefix)
        if isinstance(family, BrokenPlugin):
            raise SolverNotInstalled(f"backend '{name}' failed to load: {family.error}")
        if isinstance(family, BackendFamily):
            members = _members(family)
            if not members and family.requires:
                raise SolverNotInstalled(f"backend '{name}' needs the Python package "
                                         f"'{family.requires[0]}', which is not installed: "
                                         f"{family.install_hint()}")
            if member in members:
                cls = family.backend_class(member)
                if "_provider" not in vars(cls):
                    cls._provider = type(family)._provider
                return cls
            raise SolverNotFound(f"unknown backend '{name}': '{prefix}' has members "
                                 f"{', '.join(members) or 'none installed'}")
    import difflib

    known = available_solvers(False)
    close = difflib.get_close_matches(name, known, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    raise SolverNotFound(f"unknown backend '{name}'{hint}; available: {', '.join(known)}")


def get_solver(name: str, **options: Any) -> Backend:
    """A new backend instance: ``get_solver("osqp", eps_abs=1e-9)``.

    Raises
    ------
    SolverNotFound
        No backend of that name (the message lists the available ones).
    SolverNotInstalled
        The backend's library is missing (the message names the extra).
    OptionError
        An unknown option or a wrong type.
    """
    cls = solver_class(name)  # look up first: errors inside a backend are not "not found"
    return cls(**options)


@dataclass(frozen=True)
class BackendInfo:
    """One registered backend as ``mpcbench solvers`` lists it."""

    name: str
    kind: str
    version: str
    """Version of the solver library (``-`` when missing)."""
    warm_starts: bool
    stochastic: bool
    installed: bool
    package: str
    """The installed package that provides the backend and its version, e.g. ``mpcbench 0.2.0``."""
    install_hint: str
    """What to run to install the missing library (empty when installed)."""
    warm_start_note: str = ""
    """What the warm start does, as the backend states it (``Backend.warm_start_note``)."""


def _package(prov: tuple[str, str] | None, module: str) -> str:
    prov = prov or provider_of_module(module)
    return f"{prov[0]} {prov[1]}" if prov else module.partition(".")[0]


def _info(cls: type[Backend]) -> BackendInfo:
    missing = cls.missing_requirements()
    return BackendInfo(cls.name, cls.kind.value, cls.version() if not missing else "-",
                       cls.warm_starts, cls.stochastic, not missing,
                       _package(cls.provider(), cls.__module__),
                       cls.install_hint(missing[0]) if missing else "", cls.warm_start_note)


def backend_info(name: str) -> BackendInfo:
    """The :class:`BackendInfo` of one backend (a family member by its full name), importing only
    that backend's library: what a study's provenance records for each backend it runs."""
    return _info(solver_class(name))


def solver_info(installed_only: bool = False) -> list[BackendInfo]:
    """One :class:`BackendInfo` per registered backend (families expanded)."""
    rows = []
    for ep_name in sorted(_entry_points()):
        obj = _load(ep_name)
        if isinstance(obj, BrokenPlugin):
            if not installed_only:
                rows.append(BackendInfo(ep_name, "broken: " + obj.error, "-", False, False, False,
                                        _package(_distribution(_entry_points()[ep_name]), ep_name),
                                        ""))
            continue
        if isinstance(obj, BackendFamily):
            members = _members(obj)
            if not members and not installed_only:
                rows.append(BackendInfo(f"{ep_name}:<name>", obj.kind.value, "-", False, False,
                                        False, _package(type(obj)._provider, type(obj).__module__),
                                        obj.install_hint()))
            rows.extend(_info(solver_class(f"{ep_name}:{m}")) for m in members)
        elif obj.is_installed() or not installed_only:
            rows.append(_info(obj))
    # a backend registered in-process shadows an entry point of the same name (solver_class uses it)
    by_name = {r.name: r for r in rows}
    for n, c in sorted(_REGISTERED.items()):
        if c.is_installed() or not installed_only:
            by_name[n] = _info(c)
    return list(by_name.values())
