"""The backend registry, filled from the entry-point group ``mpcbench.solvers``.

An entry point either names a :class:`~mpcbench.backend.Backend` subclass,
registered under the entry point's name, or a
:class:`~mpcbench.backend.BackendFamily` (class or instance), whose members are
registered as ``<entry point name>:<member>``. The built-in backends in
``solvers/`` are declared in mpcbench's own ``pyproject.toml`` exactly like a
third-party plugin's would be.
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from .backend import Backend, BackendFamily
from .errors import SolverNotFound, SolverNotInstalled

__all__ = ["ENTRY_POINT_GROUP", "available_solvers", "get_solver", "solver_class", "solver_info", "BackendInfo"]

ENTRY_POINT_GROUP = "mpcbench.solvers"

# Backends registered in-process with register() (notebooks, tests); entry points are the way for packages.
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


@lru_cache(maxsize=None)
def _load(name: str):
    try:
        obj = _entry_points()[name].load()
    except Exception as exc:  # a broken plugin must not break the registry
        return BrokenPlugin(name, exc)
    if isinstance(obj, type) and issubclass(obj, BackendFamily):
        obj = obj()
    if not (isinstance(obj, BackendFamily) or (isinstance(obj, type) and issubclass(obj, Backend))):
        raise TypeError(f"entry point '{name}' in group {ENTRY_POINT_GROUP} must name a Backend subclass "
                        f"or a BackendFamily, got {obj!r}")
    return obj


def refresh() -> None:
    """Re-read the entry points (after installing a plugin in a running process)."""
    _entry_points.cache_clear()
    _load.cache_clear()


def _all_names(installed_only: bool) -> list[str]:
    names = []
    for ep_name in sorted(_entry_points()):
        obj = _load(ep_name)
        if isinstance(obj, BrokenPlugin):
            continue
        if isinstance(obj, BackendFamily):
            try:
                members = obj.members()
            except ImportError:
                members = []
            names.extend(f"{ep_name}:{m}" for m in members)
        elif not installed_only or obj.is_installed():
            names.append(ep_name)
    names.extend(n for n, c in sorted(_REGISTERED.items()) if n not in names and (not installed_only or c.is_installed()))
    return names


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
            try:
                members = family.members()
            except ImportError:
                members = []
            if not members and family.requires:
                hint = f"pip install 'mpcbench[{family.extra}]'" if family.extra else f"pip install {family.requires[0]}"
                raise SolverNotInstalled(f"backend '{name}' needs the Python package "
                                         f"'{family.requires[0]}', which is not installed: {hint}")
            if member in members:
                return family.backend_class(member)
            raise SolverNotFound(f"unknown backend '{name}': '{prefix}' has members "
                                 f"{', '.join(members) or 'none installed'}")
    raise SolverNotFound(f"unknown backend '{name}'; available: {', '.join(available_solvers(False))}")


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
    name: str
    kind: str
    version: str
    warm_starts: bool
    stochastic: bool
    installed: bool
    extra: str | None


def solver_info(installed_only: bool = False) -> list[BackendInfo]:
    """One :class:`BackendInfo` per registered backend (families expanded)."""
    rows = []
    for ep_name in sorted(_entry_points()):
        obj = _load(ep_name)
        if isinstance(obj, BrokenPlugin):
            if not installed_only:
                rows.append(BackendInfo(ep_name, "broken: " + obj.error, "-", False, False, False, None))
            continue
        if isinstance(obj, BackendFamily):
            try:
                members = obj.members()
            except ImportError:
                members = []
            if not members and not installed_only:
                rows.append(BackendInfo(f"{ep_name}:<name>", obj.kind.value, "-", False, False, False, obj.extra))
            for m in members:
                c = obj.backend_class(m)
                rows.append(BackendInfo(c.name, c.kind.value, c.version(), c.warm_starts, c.stochastic, True, c.extra))
        else:
            inst = obj.is_installed()
            if inst or not installed_only:
                rows.append(BackendInfo(obj.name or ep_name, obj.kind.value, obj.version() if inst else "-",
                                        obj.warm_starts, obj.stochastic, inst, obj.extra))
    for n, c in sorted(_REGISTERED.items()):
        rows.append(BackendInfo(n, c.kind.value, c.version(), c.warm_starts, c.stochastic, c.is_installed(), c.extra))
    return rows
