"""The ``[[controllers]]`` entries of a study file: type, presets, settings, backends (aliases
expanded, names case-insensitive) and their options, each checked against the controller type
and the backend registry before anything runs (one line naming the key on the first problem)."""

from __future__ import annotations

from typing import Any

from mpcbench.backends.base import Kind
from mpcbench.errors import MpcbenchError, StudyError
from mpcbench.study.schema import CONTROLLER_KEYS, NO_PRESET, ControllerGroup, sweep_label
from mpcbench.study.values import (
    Ctx,
    check_keys,
    distinct,
    expand_backends,
    settings_table,
    str_list,
    sweep_table,
)

__all__ = ["BACKEND_ALIASES", "controller_group"]

#: a backend name in a study that stands for every installed backend of a kind
BACKEND_ALIASES = {"exact": Kind.EXACT_QP}


def _validate_backend(ctx, key, name: str, ctype, options: dict,
                      presets: tuple[str, ...] = ()) -> None:
    """An installed backend of a kind ``ctype`` takes, with valid settings and options."""
    from mpcbench.backends.registry import solver_class

    try:
        cls = solver_class(name)
        cls.check_installed()
    except MpcbenchError as exc:
        raise StudyError(f"{ctx.path}: {key}: {exc}") from None
    if cls.kind not in ctype.backend_kinds:
        kinds = " or ".join(sorted(k.value for k in ctype.backend_kinds))
        ctx.fail(key, f"a backend of kind {kinds} for an {ctype.name} controller ('{name}' is "
                      f"{cls.kind.value})")
    own, options = ctype.split_options(options)
    try:
        cls.parse_options(dict(options))
        if ctype.check_settings is not None:
            for preset in presets:
                ctype.check_settings(preset, name, own)
    except MpcbenchError as exc:
        raise StudyError(f"{ctx.path}: {key}: {exc}") from None


def controller_group(ctx: Ctx, key: str, c: Any) -> ControllerGroup:
    """One ``[[controllers]]`` entry, validated (``key``: its place, ``controllers[i]``)."""
    from mpcbench.control.registry import controller_types

    check_keys(ctx, c, key, CONTROLLER_KEYS)
    types = controller_types()
    if not isinstance(c["type"], str) or c["type"] not in types:
        ctx.fail(f"{key}.type", f"one of {', '.join(types)}", c["type"])
    ctype = types[c["type"]]
    presets = _presets(ctx, key, c, ctype)
    settings = settings_table(ctx, key, c.get("settings", {}), ctype)
    options = _backend_options(ctx, key, c)
    backends = _backends(ctx, key, c, ctype, {**settings}, options, presets)
    _check_option_owners(ctx, key, options, ctype, backends)
    group = ControllerGroup(ctype.name, presets, backends,
                            {k: dict(v) for k, v in options.items()},
                            sweep_table(ctx, key, c.get("sweep"), ctype), dict(settings))
    for b in backends:
        for point in group.points() if group.sweep else ():
            _validate_backend(ctx, f"{key}.sweep ({sweep_label(b, point)})", b, ctype,
                              {**settings, **options.get(b, {}), **point}, presets)
    return group


def _presets(ctx: Ctx, key: str, c: dict, ctype) -> tuple[str, ...]:
    """The entry's presets: the type's defaults unless given, each one of the type's; none for a
    type without presets."""
    if not ctype.presets:
        if "presets" in c:
            ctx.fail(f"{key}.presets",
                     f"no presets for an {ctype.name} controller (set its backend options)")
        return (NO_PRESET,)
    presets = str_list(ctx, f"{key}.presets", c.get("presets", list(ctype.default_presets)))
    for p in presets:
        if p not in ctype.presets:
            ctx.fail(f"{key}.presets", f"presets among {', '.join(ctype.presets)}", p)
    distinct(ctx, f"{key}.presets", presets, "presets")
    return presets


def _backend_options(ctx: Ctx, key: str, c: dict) -> dict[str, dict]:
    """The per-backend option tables under the registered, lower-case backend names (backend
    names are case-insensitive, as in the registry: run ids and options use that name)."""
    options = c.get("options", {})
    if not isinstance(options, dict) or not all(isinstance(v, dict) for v in options.values()):
        ctx.fail(f"{key}.options", "a table of per-backend option tables", options)
    normalised: dict[str, dict] = {}
    for b, o in options.items():
        nb = _backend_key(b)
        if nb in normalised:
            ctx.fail(f"{key}.options.{b}", f"one option table per backend ('{nb}' has two; "
                                           f"backend names ignore case)")
        normalised[nb] = o
    return normalised


def _backends(ctx: Ctx, key: str, c: dict, ctype, settings: dict, options: dict[str, dict],
              presets: tuple[str, ...]) -> tuple[str, ...]:
    """The entry's backends (aliases expanded, each validated with its options); none for a type
    without an optimiser, which then takes no options either."""
    if not ctype.backend_kinds:
        if "backends" in c:
            ctx.fail(f"{key}.backends",
                     f"no backends for an {ctype.name} controller (it has no optimiser)",
                     c["backends"])
        if options:
            ctx.fail(f"{key}.options",
                     f"no options for an {ctype.name} controller (it has no backends)", options)
        return ()
    if "backends" not in c:
        raise StudyError(f"{ctx.path}: {key}.backends: missing required key "
                         f"(a {ctype.name} controller needs backends)")
    raw = str_list(ctx, f"{key}.backends", c["backends"])
    distinct(ctx, f"{key}.backends", [_backend_key(b) for b in raw],
              "backend names (ignoring case)")
    backends = tuple(expand_backends([_backend_key(b) for b in raw], BACKEND_ALIASES))
    if not backends:
        ctx.fail(f"{key}.backends", "at least one installed backend", list(raw))
    for j, b in enumerate(backends):
        _validate_backend(ctx, f"{key}.backends[{j}]", b, ctype,
                          {**settings, **options.get(b, {})}, presets)
    return backends


def _check_option_owners(ctx: Ctx, key: str, options: dict[str, dict], ctype,
                         backends: tuple[str, ...]) -> None:
    """Each option table belongs to one listed backend and holds no controller setting."""
    for b, o in options.items():
        for name in set(o) & set(ctype.settings):
            ctx.fail(f"{key}.options.{b}.{name}", f"the controller's setting '{name}' in "
                     f"{key}.settings (or its sweep), not in a backend's options")
        if b in BACKEND_ALIASES:
            ctx.fail(f"{key}.options.{b}", f"options under each backend's own name ('{b}' stands "
                                           f"for several backends and takes no options)")
        if b not in backends:
            ctx.fail(f"{key}.options.{b}",
                     f"options only for the listed backends ({', '.join(backends) or 'none'})")


def _backend_key(name: str) -> str:
    """A backend name as the registry keys it (``" DAQP"`` -> ``"daqp"``)."""
    return name.strip().lower()
