"""Build a plain-data component (reference, disturbance) from its name and keyword parameters,
as study files do; unknown names and parameters fail with one line that lists the known ones."""

from __future__ import annotations

from dataclasses import fields

from mpcbench.errors import ParameterError


def make_named(kind: str, registry: dict[str, type], name: str, params: dict):
    """``registry[name](**params)``, with one-line errors naming the unknown name or parameter."""
    try:
        cls = registry[name]
    except KeyError:
        raise ParameterError(f"unknown {kind} '{name}'; known: {', '.join(registry)}") from None
    known = {f.name for f in fields(cls)} - {"name"}
    unknown = sorted(set(params) - known)
    if unknown:
        raise ParameterError(f"{kind} '{name}' has no parameter '{unknown[0]}' "
                             f"(parameters: {', '.join(sorted(known)) or 'none'})")
    return cls(**params)
