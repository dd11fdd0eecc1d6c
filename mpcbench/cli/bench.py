"""``mpcbench bench``: the performance benchmarks (sim, runner, meta, portable, store), each a
ratio against its reference in one run."""

from __future__ import annotations

from pathlib import Path

from mpcbench.cli.arguments import check_out, control_horizon, positive_float, positive_int
from mpcbench.errors import MpcbenchError

__all__ = ["add_parser", "cmd_bench"]


def cmd_bench(args) -> int:
    from mpcbench.bench.sim import bench_sim

    args.backend_given, args.duration_given = args.backend, args.duration

    if args.what == "sim" and args.system is not None:
        from mpcbench.bench.system_sim import bench_system_sim

        if args.controller != "smc" or args.plant != "mpcbench" or args.formulation \
                or args.prediction_horizon or args.control_horizon:
            raise MpcbenchError("--system flies the linear MPC of a system of mpcbench.systems: "
                                "--controller, --plant, --formulation and the horizons are the "
                                "quadrotor's options")
        print(bench_system_sim(args.system, backend=args.backend_given,
                               duration=args.duration_given, repeat=args.repeat))
    elif args.what == "sim":
        mpc = {k: v for k, v in (("formulation", args.formulation),
                                 ("prediction_horizon", args.prediction_horizon),
                                 ("control_horizon", args.control_horizon)) if v is not None}
        print(bench_sim(duration=args.duration or 60.0, dt=args.dt, repeat=args.repeat,
                        controller=args.controller, backend=args.backend or "daqp",
                        plant=args.plant,
                        mpc=mpc or None, preset=args.preset))
    elif args.what == "meta":
        from mpcbench.bench.meta import meta_report

        if args.out:
            check_out(Path(args.out), "--out", runs=False)
        from mpcbench.cli import _progress_line

        text, frames = meta_report(n_qps=args.qps, progress=_progress_line)
        print(text)
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            for preset, df in frames.items():
                df.to_csv(out / f"bench_meta_{preset}.csv")
            (out / "bench_meta.md").write_text(text)
    elif args.what == "runner":
        from mpcbench.bench.sim import bench_runner

        print(bench_runner(duration=args.duration or 60.0))
    elif args.what == "portable":
        from mpcbench.bench.portable import bench_portable

        print(bench_portable(duration=min(args.duration or 60.0, 20.0)))
    elif args.what == "store":
        from mpcbench.bench.store import bench_large_store, bench_store, bench_study_scale

        if args.large:
            print(bench_large_store(args.large))
        else:
            print(bench_store())
            print()
            print(bench_study_scale())
    return 0


def add_parser(sub) -> None:
    """The ``bench`` subcommand."""
    b = sub.add_parser("bench",
                       help="performance benchmarks (ratios against their reference, one run)",
                       description="Performance benchmarks. 'sim': 60 s of the standalone SMC on "
                                   "the helix at a 1 kHz inner rate against real time. 'runner': "
                                   "an 8-run study with 1 and 2 workers. 'meta': SSA/GA/PSO "
                                   "against mealpy.")
    b.add_argument("what", choices=["sim", "runner", "meta", "portable", "store"],
                   help="which benchmark: sim (real-time factor), runner (throughput with 1 and 2 "
                        "workers), meta (SSA/GA/PSO against mealpy on the seed's QPs), portable "
                        "(the same flights natively, with another CPU's kernels and with "
                        "--portable: bits and cost; --duration at most 20 s), store (the "
                        "coordinator's cost per stored run at 1,000 to 100,000 records)")
    b.add_argument("--large", type=positive_int, default=None, metavar="RUNS",
                   help="store: instead, a study of RUNS tiny runs stored, then report, "
                        "run --resume and frontier on it, each timed")
    b.add_argument("--qps", type=positive_int, default=20,
                   help="meta: number of recorded QPs (default 20)")
    b.add_argument("--out", help="meta: directory for bench_meta.md and bench_meta_<preset>.csv")
    b.add_argument("--duration", type=positive_float, default=None,
                   help="simulated seconds (default 60; sim --system: the system's flight)")
    b.add_argument("--dt", type=positive_float, default=1e-3, help="inner step (s, default 0.001)")
    b.add_argument("--repeat", type=positive_int, default=3, help="timed repetitions (default 3)")
    b.add_argument("--controller", choices=["smc", "mpc-smc", "se3"], default="smc",
                   help="sim: standalone SMC (default), the tuned MPC-SMC cascade or the SE(3) "
                        "controller")
    from mpcbench.systems.quadrotor import Quadrotor

    b.add_argument("--plant", choices=["mpcbench", *Quadrotor.plants], default="mpcbench",
                   help="sim: mpcbench's plant alone (default), or RotorPy's Multirotor (with "
                        "aerodynamics and motor dynamics) beside mpcbench's plant in one run")
    b.add_argument("--backend", default=None,
                   help="sim with mpc-smc: the QP backend (default daqp); sim --system: one "
                        "backend instead of every exact one in both formulations")
    b.add_argument("--system", default=None,
                   help="sim: a system of mpcbench.systems (mpcbench systems) flown by the linear "
                        "MPC with every exact backend (or --backend), against real time")
    b.add_argument("--preset", choices=["seed", "tuned", "tuned-attitude"], default="tuned",
                   help="sim with mpc-smc: the cascade's preset (default tuned)")
    b.add_argument("--formulation", choices=["condensed", "sparse"],
                   help="sim with mpc-smc: the QP's formulation (default condensed)")
    b.add_argument("--prediction-horizon", type=positive_int,
                   help="sim with mpc-smc: N_p (default the tuned preset's, 100)")
    b.add_argument("--control-horizon", type=control_horizon,
                   help="sim with mpc-smc: N_c, or 'full' for N_c = N_p (default 5)")
    b.set_defaults(func=cmd_bench)
