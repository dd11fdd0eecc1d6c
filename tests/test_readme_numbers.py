"""The numbers the documentation quotes are the results files' numbers at this commit: each quoted
table row and range is computed here from the committed file it comes from and must appear as
written on every page that quotes it (the results in docs/results.md, the certificates' verdicts
in docs/verdicts.md, the store's benchmarks in docs/performance.md, and the optimisers table that
README.md repeats as its headline table; regenerate the results and those pages together)."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"


def _g(v: float, digits: int = 2) -> str:
    return f"{v:.{digits}g}"


def optimiser_cell(summary: pd.DataFrame, runs: pd.DataFrame, preset: str, backend: str) -> str:
    """One cell of the optimiser table: max position error / settling / runtime, with the
    95 % interval over seeds, or where and how many runs diverged."""
    row = summary[(summary.preset == preset) & (summary.backend == backend)
                  & (summary.scenario == "helix")].iloc[0]
    mine = runs[(runs.preset == preset) & (runs.backend == backend) & (runs.scenario == "helix")]
    n, done = len(mine), int((mine.status == "completed").sum())
    ends = sorted(mine[mine.status != "completed"].t_end)
    if done == 0:
        at = _g(ends[0]) if len(ends) == 1 else f"{_g(min(ends))}-{_g(max(ends))}"
        return f"diverges ({n}/{n}) at {at} s" if n > 1 else f"diverges at {at} s"

    def pm(col: str, digits: int = 2) -> str:
        v, ci = row[col], row.get(f"{col}_ci95", math.nan)
        return f"{_g(v, digits)} ± {_g(ci)}" if n > 1 and math.isfinite(ci) else _g(v, digits)

    settle = "never settles" if not math.isfinite(row.settling_time) \
        else f"{pm('settling_time', 3)} s"
    text = f"{pm('max_position_error')} m / {settle} / {_g(1e3 * row.solve_time_mean)} ms"
    if done < n:
        text = (f"{done} of {n} runs complete ({n - done} diverge at "
                f"{' and '.join(_g(t) for t in ends)} s): ") + text
    return text


OPTIMISER_ROWS = {"GA (1120 evaluations)": ("ga", "~1.8 m / >15 s / 152 ms"),
                  "PSO (1120 evaluations)": ("pso", "~0.9 m / ~8 s / 81 ms"),
                  "SSA (1120 evaluations)": ("ssa", "~0.4 m / ~5 s / 75 ms"),
                  "hold (no optimiser)": ("hold", "not compared"),
                  "DAQP (exact)": ("daqp", "not compared")}


def optimiser_rows() -> list[str]:
    summary = pd.read_csv(RESULTS / "optimisers" / "summary.csv")
    runs = pd.read_csv(RESULTS / "optimisers" / "runs.csv")
    return [f"| {label} | {seed} | {optimiser_cell(summary, runs, 'tuned-attitude', b)} | "
            f"{optimiser_cell(summary, runs, 'tuned', b)} |"
            for label, (b, seed) in OPTIMISER_ROWS.items()]


def horizon_ranges() -> list[str]:
    fit = pd.read_csv(RESULTS / "horizon" / "open-loop" / "horizon_fit.csv")
    fit["nc"] = fit["nc"].astype(str)
    five = fit[(fit.formulation == "condensed") & (fit.nc == "5")].exponent
    staged = fit[(fit.formulation == "sparse") & (fit.nc == "Np")
                 & fit.backend.isin(["riccati", "piqp", "hpipm", "qpalm", "clarabel", "osqp"])]
    return [f"every backend's growth exponent is {_f2(five.min())} to {_f2(five.max())}",
            f"(exponents {_f2(staged.exponent.min())}-{_f2(staged.exponent.max())} for `riccati`"]


def _f2(v: float) -> str:
    """Two decimals, with no negative zero (an exponent of -0.001 reads 0.00)."""
    text = f"{v:.2f}"
    return "0.00" if text == "-0.00" else text


VERDICT_BACKENDS = ("daqp", "piqp", "qpalm", "osqp", "clarabel", "proxqp", "highs", "hpipm",
                    "qpsolvers:cvxopt")


def verdict_rows() -> list[str]:
    s = pd.read_csv(RESULTS / "qpsets" / "problems_summary.csv")
    rows = []
    for b in VERDICT_BACKENDS:
        g = s[s.backend == b].set_index("setting")
        cells = [f"{100 * g.loc[k, 'success_rate']:.0f} % ({g.loc[k, 'time_ratio']:.3g})"
                 for k in ("default", "low", "mid", "high")]
        rows.append(f"| `{b}` | " + " | ".join(cells) + " |")
    return rows


def agreement_rows() -> list[str]:
    a = pd.read_csv(RESULTS / "qpsets" / "agreement.csv")
    rows = []
    for solver, g in a.groupby("solver", sort=True):
        g = g.set_index("setting")
        cells = [f"{100 * g.loc[k, 'mpcbench_success']:.0f} / "
                 f"{100 * g.loc[k, 'qpbenchmark_success']:.0f}" for k in ("low", "mid", "high")]
        rows.append(f"| {solver} | " + " | ".join(cells) + " |")
    return rows


NAMES = {"daqp": "DAQP", "qpoases": "qpOASES", "piqp": "PIQP", "hpipm": "HPIPM",
         "riccati": "riccati", "osqp": "OSQP", "clarabel": "Clarabel", "qpalm": "QPALM",
         "proxqp": "ProxQP", "highs": "HiGHS"}
HORIZON_COLUMNS = (("daqp", "condensed"), ("qpoases", "condensed"), ("piqp", "sparse"),
                   ("hpipm", "sparse"), ("riccati", "sparse"), ("osqp", "sparse"))
HORIZON_ROWS = (("5", 20), ("5", 100), ("5", 400), ("Np", 20), ("Np", 50), ("Np", 100),
                ("Np", 400))


def _step_cell(row) -> str:
    """A median MPC step in ms, or why there is none (a configuration over its budget keeps the
    median of the steps it finished)."""
    v = row.step_median_us / 1e3
    if row.status == "ok":
        return f"{v:.3g}"
    if row.status.startswith("time_limit") and math.isfinite(v):
        return f"{v:.3g} (time limit)"
    return row.status.split(":")[0]


def horizon_table() -> list[str]:
    """Section 8's table: the median step (build + solve) per horizon, from bench-horizon."""
    d = pd.read_csv(RESULTS / "horizon" / "open-loop" / "horizon.csv")
    d["nc"] = d["nc"].astype(str)
    rows = []
    for nc, n_p in HORIZON_ROWS:
        g = d[(d.nc == nc) & (d.Np == n_p)]
        ok = g[g.status == "ok"]
        best = ok.loc[ok.step_median_us.idxmin()]
        cells = [f"{NAMES[best.backend]} {best.formulation} {best.step_median_us / 1e3:.3g}"]
        for b, f in HORIZON_COLUMNS:
            cells.append(_step_cell(g[(g.backend == b) & (g.formulation == f)].iloc[0]))
        rows.append(f"| {'N_p' if nc == 'Np' else nc} | {n_p} | " + " | ".join(cells) + " |")
    return rows


def uncertified_counts() -> list[str]:
    """The closed loop's uncertified steps that docs/verdicts.md quotes (optimisers study, tuned,
    helix)."""
    runs = pd.read_csv(RESULTS / "optimisers" / "runs.csv").set_index("run_id")
    n = {b: int(runs.loc[f"mpc-smc.tuned.{b}.helix", "uncertified_steps"])
         for b in ("piqp", "hpipm")}
    return [f"on {n['piqp']} of PIQP's", f"and {n['hpipm']} of HPIPM's"]


def _md_rows(path: Path) -> list[list[str]]:
    lines = path.read_text().splitlines()
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines
            if line.startswith("| ") and not line.startswith(("| records", "| runs", "| command"))
            and "---" not in line]


def store_rows() -> list[str]:
    """The store's performance rows: results/bench/bench_store.md and bench_store_large.md."""
    text = (RESULTS / "bench" / "bench_store.md").read_text()
    rows = _md_rows(RESULTS / "bench" / "bench_store.md")
    at = {r[0]: r for r in rows if r[0][0].isdigit() and len(r) == 7}
    scale = {r[0]: r for r in rows if len(r) == 4 and r[0][0].isdigit()}
    ratio = text.split("the steady time per run")[0].rsplit(": ", 1)[1]
    large = {r[0]: float(r[1]) for r in _md_rows(RESULTS / "bench" / "bench_store_large.md")}
    return [f"{at['100,000'][4]} ms per run ({at['1,000'][4]} ms at 1,000 records), against "
            f"{float(at['100,000'][2]):.1f} s when runs.csv was rewritten after every run",
            f"{scale['3,000'][3]} ms against {scale['300'][3]} ms steady time per run, {ratio}",
            f"`run` {large['run']:.0f} s, `report` {large['report']:.0f} s (200 figures), `run "
            f"--resume` with nothing to run {large['run --resume (nothing to run)']:.0f} s, "
            f"`frontier` {large['frontier']:.0f} s"]


#: each maker and the pages that quote its lines
QUOTED_ON = {optimiser_rows: ("docs/results.md", "README.md"),
             horizon_ranges: ("docs/results.md",), horizon_table: ("docs/results.md",),
             verdict_rows: ("docs/verdicts.md",), agreement_rows: ("docs/verdicts.md",),
             uncertified_counts: ("docs/verdicts.md",), store_rows: ("docs/performance.md",)}


@pytest.mark.parametrize("make", list(QUOTED_ON), ids=lambda make: make.__name__)
def test_the_docs_quote_the_results_files(make):
    expected = make()
    for page in QUOTED_ON[make]:
        text = (ROOT / page).read_text()
        missing = [line for line in expected if line not in text]
        assert not missing, f"{page} differs from the results files; expected:\n" \
            + "\n".join(missing)


# --------------------------------------------------------------- the systems study
def test_the_systems_rankings_are_the_committed_summarys_and_the_readme_quotes_them():
    """results/systems/rankings.md is what the committed summary gives, and the README's answer
    (rank correlations, DAQP's median times, the metaheuristics' order) is read from it."""
    from mpcbench.study.parse import load_study
    from mpcbench.study.systems_report import rankings, spearman

    study = load_study(RESULTS / "systems" / "study.toml")
    summary = pd.read_csv(RESULTS / "systems" / "summary.csv")
    ranks, meta, text = rankings(summary, study)
    assert text == (RESULTS / "systems" / "rankings.md").read_text()
    readme = (ROOT / "README.md").read_text().replace("\n", " ")
    cond = ranks[ranks.formulation == "condensed"]
    quad = cond[cond.scenario == "quadrotor"].set_index("backend")["rank"]
    rhos = [spearman(quad, cond[cond.scenario == s].set_index("backend")["rank"])[0]
            for s in ("masses", "afti16", "cartpole")]
    assert (f"rho {rhos[0]:+.2f} (masses), {rhos[1]:+.2f} (AFTI-16), {rhos[2]:+.2f} "
            f"(cart-pole)") in readme
    fastest = [cond[cond.scenario == s].iloc[0] for s in ("quadrotor", "masses", "afti16",
                                                          "cartpole")]
    assert all(r.backend == "daqp" for r in fastest)
    us = ", ".join(f"{r.solve_time_median * 1e6:.0f}" for r in fastest)
    assert f"DAQP is the fastest on all four ({us} us)" in readme
    sparse = ranks[ranks.formulation == "sparse"]
    ref = sparse[sparse.scenario == "masses"].set_index("backend")["rank"]
    srho = [spearman(ref, sparse[sparse.scenario == s].set_index("backend")["rank"])[0]
            for s in ("afti16", "cartpole")]
    assert f"({srho[0]:+.2f} and {srho[1]:+.2f} against the masses'" in readme
    first = {s: meta[meta.scenario == s].iloc[0].backend for s in meta.scenario.unique()}
    last = {s: meta[meta.scenario == s].iloc[-1].backend for s in meta.scenario.unique()}
    assert first["quadrotor"] == first["cartpole"] == "ssa"
    assert last["masses"] == last["afti16"] == "ssa"
    assert "SSA has the smallest cost gap of the three metaheuristics on the quadrotor and the " \
           "cart-pole, the largest on the masses and the AFTI-16" in readme
    assert f"{len(pd.read_csv(RESULTS / 'systems' / 'runs.csv'))} runs" in readme


def test_the_systems_section_of_the_results_page_quotes_the_committed_numbers():
    from mpcbench.backends.registry import solver_class
    from mpcbench.study.systems_report import _base, _trusted, accuracy_column

    page = (ROOT / "docs" / "results.md").read_text().replace("\n  ", " ")
    summary = pd.read_csv(RESULTS / "systems" / "summary.csv")
    spread = {}
    for sc in ("quadrotor", "masses", "afti16", "cartpole"):
        g = summary[summary.scenario == sc]
        ex = g[[solver_class(_base(b)).kind.value == "exact QP" for b in g.backend]]
        acc = accuracy_column(ex[_trusted(ex)], sc == "quadrotor")
        spread[sc] = float((acc.max() - acc.min()) / acc.min())
    assert max(spread[s] for s in ("masses", "afti16", "cartpole")) < 3e-5
    assert spread["quadrotor"] < 6e-5
    assert "stage costs agree to within 3e-5 relative (the quadrotor's RMS position errors to " \
           "6e-5)" in page
    by = summary.set_index(["backend", "scenario"])
    for backend, text in (("ssa", "SSA's flights cost {:.0f}"), ("pso", "against PSO's {:.0f}"),
                          ("nmpc-ipopt", "whose stage cost ({:.2f})")):
        quoted = text.format(by.loc[(backend, "cartpole"), "stage_cost"])
        assert quoted in page, quoted


def test_the_system_sim_benchmark_row_quotes_its_committed_output():
    import re

    text = (RESULTS / "bench" / "system_sim.txt").read_text()
    found = re.findall(r"^(PASS|MISS) fastest: (\S+) \((\w+)\), real-time factor ([\d.]+)x", text,
                       flags=re.M)
    assert [(v, b, f) for v, b, f, _ in found] == [("PASS", "daqp", "condensed")] * 3
    masses, afti, cart = (float(r) for *_, r in found)
    row = next(line for line in (ROOT / "docs" / "performance.md").read_text().splitlines()
               if "bench sim --system NAME" in line)
    assert (f"masses {masses:.0f}x, AFTI-16 {afti:.0f}x, cart-pole {cart:.0f}x real time"
            in row), row
