"""Tests that police the design (in the style of python-control's docstring and kwargs tests):
the layering of the package, the backend contract over the registry, documented options,
rejected unknown keywords, and the size of modules."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap
from pathlib import Path

import pytest

import mpcbench
from mpcbench import Kind, OptionError, ParameterError
from mpcbench.backends.registry import available_solvers, solver_class

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "mpcbench"
PLUGINS = ROOT / "solvers"
MODULES = sorted(PACKAGE.rglob("*.py"))

# The layers of the framework, lowest first: a module may import its own layer and those below it.
LAYERS = ["errors", "core", "backends", "model", "control", "systems", "simulation", "study",
          "bench", "cli"]


def _imports(path: Path) -> list[tuple[str, int]]:
    """Every module imported by ``path`` (absolute names; relative imports resolved), anywhere in
    it."""
    tree = ast.parse(path.read_text())
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                name = f"{base}.{node.module}" if node.module else base
            else:
                name = node.module or ""
            out.append((name, node.lineno))
    return out


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "mpcbench" and parts[1] in LAYERS else None


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_framework_never_imports_its_plugin_package(path):
    for name, line in _imports(path):
        top = name.split(".")[0]
        assert top not in ("solvers", "mpcbench_solvers"), \
            f"{path.relative_to(ROOT)}:{line} imports {name}: the framework reaches backends " \
            f"only through the registry"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_import_only_their_own_layer_and_lower_ones(path):
    rel = path.relative_to(PACKAGE).parts
    if len(rel) == 1 and rel[0] == "__init__.py":
        return  # the package root re-exports from every layer
    own = rel[0].removesuffix(".py")
    for name, line in _imports(path):
        layer = _layer(name)
        if name == "mpcbench":  # the root, for __version__
            continue
        if layer is not None:
            assert LAYERS.index(layer) <= LAYERS.index(own), \
                f"{path.relative_to(ROOT)}:{line}: layer '{own}' imports {name} " \
                f"(layer '{layer}', above it)"


@pytest.mark.parametrize("path", sorted(PLUGINS.glob("*.py")), ids=lambda p: p.name)
def test_the_plugin_package_holds_only_backends(path):
    """Each module of solvers/ defines backend classes (and their options and kernels), nothing
    the framework needs: no controller, no study machinery."""
    for name, line in _imports(path):
        layer = _layer(name)
        assert layer in (None, "errors", "core", "backends", "control", "model"), \
            f"solvers/{path.name}:{line} imports {name}"


@pytest.mark.parametrize("path", MODULES + sorted(PLUGINS.glob("*.py")),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_is_over_400_lines(path):
    n = len(path.read_text().splitlines())
    assert n <= 400, f"{path.relative_to(ROOT)} has {n} lines: split it by concern"


# ------------------------------------------------------------------ backend contract
ALL = available_solvers(installed_only=True)


def _documented_fields(cls: type) -> dict[str, bool]:
    """field name -> whether it has an attribute docstring or a ``#:`` comment, for every
    dataclass field, looked up in the class of the MRO that declares it."""
    out: dict[str, bool] = {}
    for klass in cls.__mro__:
        if not dataclasses.is_dataclass(klass) or klass is object:
            continue
        try:
            src = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):  # a class made with type(): its fields come from a base
            continue
        lines = src.splitlines()
        body = ast.parse(src).body[0].body
        for i, node in enumerate(body):
            if not isinstance(node, ast.AnnAssign) or not isinstance(node.target, ast.Name):
                continue
            name = node.target.id
            if name in out:
                continue
            after = i + 1 < len(body) and isinstance(body[i + 1], ast.Expr) \
                and isinstance(body[i + 1].value, ast.Constant) \
                and isinstance(body[i + 1].value.value, str)
            before = node.lineno >= 2 and lines[node.lineno - 2].strip().startswith("#:")
            out[name] = after or before
    return out


def _options_classes():
    seen = {}
    for name in ALL:
        cls = solver_class(name).Options
        seen.setdefault(cls, name)
    return sorted(seen.items(), key=lambda kv: kv[1])


@pytest.mark.parametrize("options,backend", _options_classes(),
                         ids=[b for _, b in _options_classes()])
def test_every_options_field_is_documented(options, backend):
    fields = {f.name for f in dataclasses.fields(options)}
    documented = _documented_fields(options)
    missing = sorted(f for f in fields if not documented.get(f, False))
    assert not missing, f"backend '{backend}': options {missing} of {options.__name__} have no " \
                        f"docstring or #: comment"


@pytest.mark.parametrize("cls_path", ["mpcbench.model.params:QuadrotorParams",
                                      "mpcbench.model.smc:SMCGains",
                                      "mpcbench.control.mpc.settings:MPCSettings",
                                      "mpcbench.control.nmpc.options:NMPCOptions",
                                      "mpcbench.simulation.simulate:DivergenceLimits",
                                      "mpcbench.backends.population:PopulationOptions"])
def test_every_parameter_field_is_documented(cls_path):
    import importlib

    module, name = cls_path.split(":")
    cls = getattr(importlib.import_module(module), name)
    documented = _documented_fields(cls)
    missing = sorted(f.name for f in dataclasses.fields(cls) if not documented.get(f.name, False))
    assert not missing, f"{cls_path}: fields {missing} have no docstring or #: comment"


@pytest.mark.parametrize("name", ALL)
def test_every_stochastic_backend_declares_a_seed(name):
    cls = solver_class(name)
    if cls.stochastic:
        assert "seed" in cls.option_names(), \
            f"backend '{name}' is stochastic but has no option 'seed'"
        assert get_int_field_default(cls, "seed") is not None


def get_int_field_default(cls, field_name):
    f = {f.name: f for f in dataclasses.fields(cls.Options)}[field_name]
    return f.default if f.default is not dataclasses.MISSING else None


@pytest.mark.parametrize("name", [n for n in ALL if solver_class(n).kind is Kind.METAHEURISTIC])
def test_every_metaheuristic_takes_the_budget_options(name):
    """Studies and benchmarks set seed, population and iterations on every metaheuristic."""
    cls = solver_class(name)
    assert cls.stochastic
    assert {"seed", "population", "iterations"} <= set(cls.option_names())
    backend = mpcbench.get_solver(name, seed=1, population=10, iterations=2)
    assert (backend.options.seed, backend.options.population,
            backend.options.iterations) == (1, 10, 2)


@pytest.mark.parametrize("name", ALL)
def test_every_backend_declares_a_known_kind_and_problem_type(name):
    cls = solver_class(name)
    assert isinstance(cls.kind, Kind) and cls.name == name
    assert cls.problem_type is mpcbench.QP or cls.kind is Kind.NLP
    if cls.__module__.startswith("mpcbench_solvers."):  # the built-in ones: mpcbench provides them
        assert cls.provider() is not None and cls.provider()[0] == "mpcbench"


def test_a_backend_refuses_a_problem_of_another_type():
    from mpcbench.control.nmpc import NMPCFormulation

    qp = mpcbench.QP([[1.0]], [0.0])
    with pytest.raises(mpcbench.ProblemError, match="solves NMPCProblem problems, got QP"):
        mpcbench.get_solver("nmpc-rti").solve(qp)
    assert NMPCFormulation  # imported: the NMPC problem type exists
    with pytest.raises(mpcbench.ProblemError, match="solves QP problems"):
        mpcbench.get_solver("osqp").solve(object())


# ------------------------------------------------------------------ **kwargs functions
@pytest.mark.parametrize("call, needle", [
    (lambda: mpcbench.get_solver("osqp", eps_absolute=1.0), "eps_absolute"),
    (lambda: mpcbench.make_mpc_smc("tuned", "daqp", eps=1.0), "eps"),
    (lambda: mpcbench.make_nmpc("rti", horizn=10), "horizn"),
    (lambda: mpcbench.make_reference("helix", radiuss=1.0), "radiuss"),
    (lambda: mpcbench.make_disturbance("seed", scal=1.0), "scal"),
    (lambda: mpcbench.SMCGains.tuned(kv=1.0), "kv"),
    (lambda: mpcbench.MPCSettings.tuned(horizon=5), "horizon"),
], ids=["get_solver", "make_mpc_smc", "make_nmpc", "make_reference", "make_disturbance",
        "SMCGains.tuned", "MPCSettings.tuned"])
def test_functions_taking_kwargs_reject_unknown_keywords(call, needle):
    with pytest.raises((OptionError, ParameterError, TypeError), match=needle):
        call()


def test_public_names_resolve():
    """Every name mpcbench exports is importable (the lazy ones included)."""
    for name in mpcbench.__all__:
        assert getattr(mpcbench, name) is not None, name
    with pytest.raises(AttributeError):
        mpcbench.no_such_name
