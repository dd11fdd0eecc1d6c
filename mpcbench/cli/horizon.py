"""``mpcbench bench-horizon``: the open-loop half of the horizon-scaling study."""

from __future__ import annotations

import sys
from pathlib import Path

from mpcbench.cli.arguments import add_memory_limit, positive_float, positive_int, workers
from mpcbench.errors import MpcbenchError

__all__ = ["add_parser", "cmd_bench_horizon"]


def _horizons(text: str) -> tuple[int, ...]:
    import argparse

    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers >= 1, got "
                                         f"{text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers >= 1, got {text!r}")
    return values


def cmd_bench_horizon(args) -> int:
    import pandas as pd

    from mpcbench.backends.base import Kind
    from mpcbench.backends.registry import solver_class
    from mpcbench.bench.horizon import (
        bench_horizon,
        crossovers,
        fit_exponents,
        format_horizon,
        plot_horizon,
    )
    from mpcbench.cli.arguments import backend_names, check_out, memory_bytes
    from mpcbench.study.storage import write_table

    names = None
    if args.backends is not None:
        names = backend_names(args.backends, lower=True)
        for n in names:
            cls = solver_class(n)
            if cls.kind is not Kind.EXACT_QP:
                raise MpcbenchError(f"--backends: {n} is a {cls.kind.value} backend; "
                                    f"bench-horizon times exact QP backends")
    if args.system is not None:
        from mpcbench.systems.registry import system_class

        system_class(args.system)  # an unknown system: one line, before anything is written
    out = Path(args.out) if args.out else None
    if out is not None:
        check_out(out, "--out")

    rows: list[dict] = []

    def progress(row) -> None:  # each configuration's row kept (and written) as it finishes
        rows.append(row)
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            write_table(pd.DataFrame(rows), out / "horizon.csv")
        if not args.quiet:
            print(f"{row['backend']:>10} {row['formulation']:>9} Nc={row['nc']:>2} "
                  f"Np={row['Np']:>3}: {row.get('status')}", file=sys.stderr)

    try:  # each configuration in a supervised worker
        df = bench_horizon(names, horizons=args.horizons, steps=args.steps, cap=args.cap,
                           workers=args.workers, progress=progress,
                           memory_limit=memory_bytes(args.memory_limit, args.workers),
                           system=args.system)
    except KeyboardInterrupt:
        where = f"; kept in {out}/horizon.csv" if out is not None and rows else ""
        print(f"mpcbench bench-horizon: interrupted after {len(rows)} configurations{where}",
              file=sys.stderr)
        return 130
    fits, cross = fit_exponents(df), crossovers(df)
    text = format_horizon(df, fits, cross, steps=args.steps, cap=args.cap)
    print(text)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_table(df, out / "horizon.csv")
        write_table(fits, out / "horizon_fit.csv")
        (out / "horizon.md").write_text(text)
        period = 0.01
        if args.system is not None:
            from mpcbench.systems.registry import system_class

            period = float(system_class(args.system).dt)
        plot_horizon(df, out / "horizon.png", period=period,
                     title="" if args.system is None else
                     f"Horizon scaling, {args.system} (x: stopped at the time budget; open: "
                     f"some steps failed)")
        print(f"wrote {out}/horizon.csv, horizon_fit.csv, horizon.md, horizon.png")
    return 0


def add_parser(sub) -> None:
    from mpcbench.bench.horizon import HORIZONS

    h = sub.add_parser("bench-horizon",
                       help="horizon scaling: every exact backend, condensed and sparse, "
                            "N_p from 5 to 400",
                       description="Open-loop horizon scaling on recorded MPC steps: build + "
                                   "warm solve per step for every exact backend, both "
                                   "formulations, N_c = 5 and N_c = N_p; growth exponents, "
                                   "crossover horizons, memory per QP, a log-log figure.")
    h.add_argument("--system",
                   help="instead of the quadrotor: a system of mpcbench.systems (mpcbench "
                        "systems), its steps recorded along its linear MPC's flight with DAQP; "
                        "the horizon is the OCP's, in the system's periods (N_c = N_p)")
    h.add_argument("--backends", help="comma-separated backend names (default: every installed "
                                      "native exact QP backend)")
    h.add_argument("--horizons", type=_horizons, default=HORIZONS,
                   help=f"comma-separated N_p (default {','.join(map(str, HORIZONS))})")
    h.add_argument("--steps", type=positive_int, default=50,
                   help="recorded MPC steps per configuration (default 50)")
    h.add_argument("--cap", type=positive_float, default=5.0,
                   help="time budget per configuration (s, default 5)")
    h.add_argument("--workers", type=workers, default=2, help="worker processes (default 2)")
    h.add_argument("--out", help="directory for horizon.csv/.md/.png")
    h.add_argument("--quiet", action="store_true", help="no progress lines")
    add_memory_limit(h, "a configuration", "--workers")
    h.set_defaults(func=cmd_bench_horizon)
