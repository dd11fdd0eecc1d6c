"""The documentation is held to the code: metric tables, the study schema, the backend contract,
the README's layout, and every Python block of the README, docs/backends.md and docs/usage.md
runs. The README stays a short entry page (a table of contents, no internal references, the real
installation), and every relative link of the README and of docs/*.md leads to a file."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import pytest

from mpcbench import Kind, RawSolution, SolveResult, Status
from mpcbench.backends.base import Backend
from mpcbench.control.registry import controller_types
from mpcbench.simulation.metrics import BASE_METRICS
from mpcbench.study import schema
from mpcbench.study.parse import parse_study

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"


def _section(text: str, heading: str) -> str:
    """The text under ``heading`` (a markdown heading line) up to the next heading of the same
    level."""
    level = heading.split(" ")[0]
    lines = text.splitlines()
    start = lines.index(heading) + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith(level + " ")),
               len(lines))
    return "\n".join(lines[start:end])


def _table(section: str) -> list[list[str]]:
    """The rows of the first markdown table in ``section`` (cells stripped, header and rule
    dropped)."""
    rows = [line for line in section.splitlines() if line.startswith("|")]
    return [[c.strip() for c in r.strip().strip("|").split("|")] for r in rows[2:]]


def _blocks(path: Path, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", path.read_text(), flags=re.S)


# ------------------------------------------------------------------------------ metrics
def test_metrics_page_lists_every_metric_as_the_table_defines_it():
    text = (DOCS / "metrics.md").read_text()
    rows = {r[0].strip("`"): r for r in _table(_section(text, "## Metrics of every run"))}
    assert list(rows) == [m.name for m in BASE_METRICS]
    for m in BASE_METRICS:
        _, unit, scope, aggregate, timing, definition = rows[m.name]
        assert (unit, scope, aggregate, timing) == (m.unit or "-", m.scope, m.aggregate,
                                                    "yes" if m.timing else "no"), m.name
        assert definition


def test_metrics_page_lists_every_per_step_number_of_every_controller_type():
    text = (DOCS / "metrics.md").read_text()
    rows = {r[0].strip("`"): r
            for r in _table(_section(text, "## Per-step numbers a controller logs"))}
    declared: dict[str, tuple] = {}
    for ctype in controller_types().values():
        for info in ctype.step_info:
            declared.setdefault(info.name, (info, []))[1].append(ctype.name)
    assert set(rows) == set(declared)
    for name, (info, types) in declared.items():
        _, unit, aggregate, timing, logged_by, definition = rows[name]
        assert (unit, aggregate, timing) == (info.unit or "-", info.aggregate,
                                             "yes" if info.timing else "no"), name
        assert sorted(t.strip() for t in logged_by.split(",")) == sorted(types), name
        assert definition


# ------------------------------------------------------------------------------ studies
@pytest.mark.parametrize("heading, keys", [
    ("## [study]", schema.STUDY_KEYS), ("## [[controllers]]", schema.CONTROLLER_KEYS),
    ("## [[scenarios]]", schema.SCENARIO_KEYS), ("## [[tables]]", schema.TABLE_KEYS),
])
def test_study_schema_page_documents_every_key(heading, keys):
    allowed, required = keys
    rows = {r[0].strip("`"): r
            for r in _table(_section((DOCS / "studies.md").read_text(), heading))}
    assert set(rows) == allowed
    for key, row in rows.items():
        assert (row[2] == "required") == (key in required), \
            f"{heading} {key}: default column {row[2]!r}"
        assert row[1] and row[3], f"{heading} {key}: type and meaning must be given"


def test_study_schema_examples_are_valid_studies():
    blocks = [b for b in _blocks(DOCS / "studies.md", "toml") if "[study]" in b]
    assert len(blocks) >= 3
    types = set()
    for text in blocks:
        study = parse_study(text, "docs/studies.md")
        assert study.runs()
        types |= {g.type for g in study.controllers}
    assert types >= set(controller_types())  # an example per controller type


# ------------------------------------------------------------------------------ backends
def test_backend_contract_names_every_status_kind_and_field():
    text = (DOCS / "backends.md").read_text()
    names = [s.value for s in Status] + [s.name for s in Status] + [k.name for k in Kind]
    names += [f.name for f in dataclasses.fields(RawSolution)]
    names += [s for s in SolveResult.__slots__ if not s.startswith("_")] \
        + ["cost", "violation", "ok"]
    names += ["name", "kind", "problem_type", "warm_starts", "stochastic", "requires",
              "distribution", "extra", "Options", "structure_key", "reset", "_solve", "seed",
              "population", "iterations"]
    missing = [n for n in names
               if f"`{n}`" not in text and f"`{n}=" not in text and f".{n}`" not in text]
    assert not missing, f"docs/backends.md does not mention {missing}"
    backend_attrs = [a for a in vars(Backend)
                     if not a.startswith("_") and not callable(getattr(Backend, a))]
    assert not [a for a in backend_attrs if f"`{a}`" not in text]


def _run_blocks(path: Path, tmp_path: Path) -> None:
    blocks = _blocks(path, "python")
    assert blocks, f"{path.name} has no Python block"
    for k, code in enumerate(blocks):
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              cwd=tmp_path, timeout=600)
        assert done.returncode == 0, f"{path.name}, Python block " \
                                     f"{k + 1}:\n{code}\n{done.stderr[-2000:]}"


def test_every_python_block_of_the_backend_contract_runs(tmp_path):
    _run_blocks(DOCS / "backends.md", tmp_path)


def test_every_python_block_of_the_readme_runs(tmp_path):
    _run_blocks(README, tmp_path)


def test_every_python_block_of_the_usage_page_runs(tmp_path):
    _run_blocks(DOCS / "usage.md", tmp_path)


def test_the_usage_page_example_study_is_valid():
    (text,) = [b for b in _blocks(DOCS / "usage.md", "toml") if "[study]" in b]
    assert parse_study(text, "docs/usage.md").runs()


# ------------------------------------------------------------------------------ README
def test_readme_plugin_example_is_the_packaged_example():
    """The README shows docs/plugin_example as it is (the package the tests install)."""
    text = README.read_text()
    section = _section(text, "## Writing a backend plugin")
    toml = re.search(r"```toml\n(.*?)```", section, flags=re.S).group(1)
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    assert toml == (DOCS / "plugin_example" / "pyproject.toml").read_text()
    assert code == (DOCS / "plugin_example" / "mpcbench_slsqp" / "__init__.py").read_text()


def test_readme_links_the_contracts():
    text = README.read_text()
    for page in ("docs/backends.md", "docs/studies.md", "docs/metrics.md", "docs/deviations.md"):
        assert f"]({page})" in text, page
        assert (ROOT / page).exists()


def test_readme_layout_matches_the_tree():
    """Every package of the framework is in the README's layout block, every folder named there
    exists, and so do the modules it names."""
    block = _section(README.read_text(), "## Layout and data flow")
    tree = re.search(r"```text\n(.*?)```", block, flags=re.S).group(1)
    listed = re.findall(r"^\s*([a-z_]+)/", tree, flags=re.M)
    packages = {p.parent.name for p in (ROOT / "mpcbench").rglob("__init__.py")}
    top = {"solvers", "studies", "results", "tests", "docs"}
    assert not sorted(packages - set(listed)), f"packages missing from the README's layout: " \
                                               f"{packages - set(listed)}"
    assert not sorted(set(listed) - packages - top), \
        f"folders in the README's layout that do not exist: {set(listed) - packages - top}"
    assert top <= set(listed) and all((ROOT / f).is_dir() for f in top)
    modules = {p.stem for p in (ROOT / "mpcbench").rglob("*.py")} \
        | {p.stem for p in (ROOT / "solvers").glob("*.py")}
    named = set(re.findall(r"\b([a-z_]+)\.py\b", tree))
    assert named <= modules, f"modules in the README's layout that do not exist: {named - modules}"


# ------------------------------------------------------------------- README as an entry page
README_MAX_LINES = 260


def _without_code(text: str) -> str:
    return re.sub(r"```.*?```", "", text, flags=re.S)


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_readme_is_short_and_opens_with_a_table_of_contents():
    text = README.read_text()
    lines = text.splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines"
    prose = _without_code(text).splitlines()
    anchors = {_anchor(line[3:]) for line in prose if line.startswith("## ")}
    linked = set(re.findall(r"\]\(#([^)\s]+)\)", _without_code(text)))
    assert not linked - anchors, f"links to no section of README.md: {linked - anchors}"
    first = next(i for i, line in enumerate(prose) if line.startswith("## "))
    toc = [line for line in prose[:first] if line.lstrip().startswith("- ")]
    contents = set(re.findall(r"\]\(#([^)\s]+)\)", "\n".join(toc)))
    assert len(contents & anchors) >= 6, f"table of contents before the first section: {contents}"


@pytest.mark.parametrize("page", ["README.md", *sorted(
    str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))])
def test_no_internal_references(page):
    """Issue numbers and the seed's internal notes mean nothing to a reader."""
    text = (ROOT / page).read_text()
    assert not re.findall(r".{0,40}\bissue \d.{0,20}", text, flags=re.I)
    assert not re.findall(r".{0,40}seed-notes.{0,20}", text)


def test_readme_describes_the_real_installation():
    """mpcbench is not on PyPI: the README installs the wheel built from the clone."""
    text = README.read_text()
    wrong = [line for line in text.splitlines() if re.search(r"pip install mpcbench\b", line)
             and ".whl" not in line and "dist/" not in line]
    assert not wrong, wrong
    assert "python -m pip wheel --no-deps -w dist ." in text
    assert "pip install dist/mpcbench-*.whl" in text


def _relative_links(path: Path) -> list[str]:
    targets = re.findall(r"\]\(([^)\s]+)\)", _without_code(path.read_text()))
    return [t for t in targets if not t.startswith(("http://", "https://", "mailto:", "#"))]


@pytest.mark.parametrize("path", [README, *sorted(DOCS.glob("*.md"))], ids=lambda p: p.name)
def test_every_relative_link_leads_to_a_file(path):
    broken = [t for t in _relative_links(path) if not (path.parent / t.split("#")[0]).exists()]
    assert not broken, f"{path.name} links to missing files: {broken}"


def test_metrics_page_lists_the_metrics_of_a_system_run_and_each_systems_own():
    from mpcbench.simulation.system_loop import SYSTEM_METRICS
    from mpcbench.systems import available_systems, system_class

    text = (DOCS / "metrics.md").read_text()
    section = _section(text, "## Metrics of a run on another system")
    rows = {r[0].strip("`"): r for r in _table(section)}
    for name, unit, aggregate, timing, _ in SYSTEM_METRICS:
        assert rows[name][1:4] == [unit or "-", aggregate, "yes" if timing else "no"], name
    own = _table(section[section.index("Each system adds"):])
    listed = {(r[0], r[1].strip("`")) for r in own}
    for sname in available_systems():
        if system_class(sname).__module__.startswith("mpcbench."):  # the shipped ones
            for metric in system_class(sname).metrics:
                assert (sname, metric) in listed, (sname, metric)
