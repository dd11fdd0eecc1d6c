"""``mpcbench systems``: the registered systems (docs/systems.md)."""

from __future__ import annotations

__all__ = ["add_parser", "cmd_systems"]


def cmd_systems(args) -> int:
    from tabulate import tabulate

    from mpcbench.control.registry import controller_types
    from mpcbench.systems.registry import available_systems, flies, system_class

    rows: list[tuple] = []
    for name in available_systems():
        try:
            cls = system_class(name)
        except Exception as exc:  # noqa: BLE001 - a broken plugin is listed as such
            rows.append((name, "-", "-", "-", "-", "-", "-", f"cannot be loaded: {exc}"))
            continue
        params = ", ".join(f"{k}={v!r}" for k, v in cls.parameters().items()) or "-"
        types = ", ".join(t.name for t in controller_types().values() if flies(t, cls))
        rows.append((name, len(cls.state_names), len(cls.input_names), f"{cls.dt:g}", types,
                     params, ", ".join(cls.plants) or "-", cls.description))
    print(tabulate(rows, headers=["system", "states", "inputs", "period (s)", "controller types",
                                  "parameters (defaults)", "other plants", "description"]))
    if args.sources:
        print()
        for name in available_systems():
            try:
                print(f"{name}: {system_class(name).source or '-'}")
            except Exception:  # noqa: BLE001 - listed above as broken
                continue
    return 0


def add_parser(sub) -> None:
    """The ``systems`` subcommand."""
    p = sub.add_parser("systems", help="list the registered systems (docs/systems.md)",
                       description="List the systems a study's scenario can name: the seed's "
                                   "quadrotor and every system of the entry-point group "
                                   "mpcbench.systems, with sizes, period and parameters.")
    p.add_argument("--sources", action="store_true", help="also print where each model is from")
    p.set_defaults(func=cmd_systems)
