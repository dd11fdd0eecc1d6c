"""The system registry, filled from the entry-point group ``mpcbench.systems``.

An entry point names a :class:`~mpcbench.systems.base.System` subclass, registered under the
entry point's name. The shipped systems are declared in mpcbench's own ``pyproject.toml``
exactly as a third-party package's would be (``docs/systems.md``); :func:`register` adds one for
this process only (notebooks, tests).
"""

from __future__ import annotations

import difflib
import importlib.metadata
from functools import cache, lru_cache
from typing import Any

from mpcbench.errors import ParameterError
from mpcbench.systems.base import System, SystemContractError, check_system

__all__ = ["ENTRY_POINT_GROUP", "available_systems", "flies", "get_system", "register",
           "system_class", "unregister"]

ENTRY_POINT_GROUP = "mpcbench.systems"

_REGISTERED: dict[str, type[System]] = {}


def register(name: str, cls: type[System]) -> None:
    """Register a System subclass under ``name`` for this process only (worker processes started
    with ``spawn`` do not see it: use an entry point for studies with workers)."""
    if not (isinstance(cls, type) and issubclass(cls, System)):
        raise TypeError(f"register({name!r}, ...) needs a System subclass, got {cls!r}")
    _REGISTERED[name.strip().lower()] = cls


def unregister(name: str) -> None:
    """Remove a system added with :func:`register`."""
    _REGISTERED.pop(name.strip().lower(), None)


@lru_cache(maxsize=1)
def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name.lower(): ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


@cache
def _load(name: str) -> type[System] | str:
    """The class of entry point ``name``, or a one-line reason it cannot be used."""
    ep = _entry_points()[name]
    try:
        obj = ep.load()
    except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the registry
        return f"its entry point '{ep.value}' failed to import: {type(exc).__name__}: {exc}"
    if not (isinstance(obj, type) and issubclass(obj, System)):
        return f"its entry point '{ep.value}' is not a mpcbench.systems.System subclass"
    return obj


def available_systems() -> list[str]:
    """Names of the registered systems (entry points and :func:`register`), sorted."""
    return sorted(set(_entry_points()) | set(_REGISTERED))


def system_class(name: str) -> type[System]:
    """The System subclass registered as ``name``; ``ParameterError`` (one line, with the known
    names) if there is none or its plugin is broken."""
    key = str(name).strip().lower()
    if key in _REGISTERED:
        return _REGISTERED[key]
    if key not in _entry_points():
        known = available_systems()
        close = difflib.get_close_matches(key, known, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise ParameterError(f"unknown system '{name}'{hint}; known: {', '.join(known)}")
    obj = _load(key)
    if isinstance(obj, str):
        raise ParameterError(f"system '{key}' cannot be loaded: {obj}")
    return obj


def get_system(name: str, **params: Any) -> System:
    """An instance of system ``name`` with ``params``, held to the contract
    (:func:`~mpcbench.systems.base.check_system`)."""
    cls = system_class(name)
    system = cls(**params)
    try:
        check_system(system)
    except SystemContractError:
        raise
    except Exception as exc:  # noqa: BLE001 - a plugin's method that raises is its error
        raise SystemContractError(f"system class {cls.__name__}: {type(exc).__name__} while "
                                  f"checking it: {exc}") from None
    return system


def flies(ctype, cls: type[System]) -> bool:
    """Whether the controller type ``ctype`` (a :class:`~mpcbench.control.registry.ControllerType`)
    flies the system class ``cls``: a system with its own simulator (the quadrotor) is flown by
    the types of that simulator (``ctype.quadrotor``), every other one by the types that build
    a controller for a system (``ctype.system_build``) when it implements what they need
    (``ctype.needs``)."""
    if cls.own_simulator:
        return bool(ctype.quadrotor)
    return ctype.system_build is not None and all(
        getattr(cls, m) is not getattr(System, m) for m in ctype.needs)
