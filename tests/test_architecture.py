"""The layout is the pipeline: imports point only backwards along it, and the library never
imports the command line. Read off the source with `ast`, so a violation fails here before it
becomes an import cycle somewhere else."""

import ast
import pathlib

import pytest

import jaxdamper

ROOT = pathlib.Path(jaxdamper.__file__).parent

# params → inputs → solver → models → solve → metrics → batch → {sweep, derivatives →
# design → figures, calibration, vehicle} → plots → cli; a module may import its own layer's
# package and any earlier layer. Level-0 modules are utilities with no physics (files,
# config, versions).
LAYERS = [
    {"_atomic", "_kernel_store", "_limits", "_startup_signals", "_mpl", "_xla_pool", "provenance",
     "results", "toml_io"},
    {"config"},  # the deprecated name of toml_io, which it re-exports
    {"params"},
    {"groups"},
    {"inputs"},
    {"solver"},
    {"models"},
    {"solve"},
    {"metrics"},
    {"batch"},
    {"sweep", "derivatives", "dyno"},
    {"design"},
    {"figures", "calibration"},
    {"vehicle", "hosts"},
    {"extensions"},  # registers the hosts with the engines: the one place that ties them
    {"plots"},
    {"cli"},
]
LEVEL = {name: i for i, layer in enumerate(LAYERS) for name in layer}

# Inside a layer's package, the modules of a pipeline in order: a module imports only earlier
# ones (and never the package itself, whose `__init__` re-exports them all). The sweep: the
# cost model → the config (orders its points by cost) → the chunk kernel → the zarr store → the
# local pool (runs chunks, writes the store) → Dask (the same chunks; the pool's progress bar)
# → the heatmaps.
SUBLAYERS = {
    "solver": ["status", "tsit5", "seated", "landing", "lean", "choice"],
    "metrics": ["monitor", "period"],
    "sweep": ["cost", "config", "chunk", "storage", "pool", "distributed", "plots"],
}


def _part(module: str) -> str:
    """`jaxdamper.sweep.pool` → `sweep`."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _imports():
    for f in sorted(ROOT.rglob("*.py")):
        rel = f.relative_to(ROOT.parent).with_suffix("")
        mod = ".".join(rel.parts).removesuffix(".__init__")
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                    and node.module.startswith("jaxdamper."):
                pkg = ROOT.parent.joinpath(*node.module.split("."))
                for a in node.names:  # `from package import module` imports the module
                    sub = pkg / a.name
                    is_mod = sub.with_suffix(".py").is_file() or (sub / "__init__.py").is_file()
                    yield mod, f"{node.module}.{a.name}" if is_mod else node.module, node.lineno
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("jaxdamper."):
                        yield mod, a.name, node.lineno


def test_every_package_has_a_layer():
    tops = {p.stem if p.is_file() else p.name for p in ROOT.iterdir()
            if (p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").exists()))}
    assert tops - {"__init__", "__main__"} <= set(LEVEL), sorted(tops - set(LEVEL))


def test_imports_point_backwards_along_the_pipeline():
    bad = []
    for mod, target, line in _imports():
        src, dst = _part(mod), _part(target)
        if src in ("", "__main__") or src == dst:
            continue  # the package's re-exports; imports inside one layer's package
        if LEVEL[dst] > LEVEL[src] or (LEVEL[dst] == LEVEL[src] and dst != src):
            bad.append(f"{mod}:{line} imports {target}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", sorted(SUBLAYERS))
def test_modules_of_a_package_import_backwards_along_its_pipeline(package):
    order = SUBLAYERS[package]
    files = {p.stem for p in (ROOT / package).glob("*.py")} - {"__init__"}
    assert files == set(order), f"give every module of jaxdamper.{package} a place in SUBLAYERS"
    rank = {name: i for i, name in enumerate(order)}
    bad = []
    for mod, target, line in _imports():
        src, dst = mod.split("."), target.split(".")
        if len(src) < 3 or src[1] != package or dst[1] != package:
            continue  # not between two modules of this package
        if len(dst) == 2:
            bad.append(f"{mod}:{line} imports the package {target}: import the module")
        elif rank[dst[2]] > rank[src[2]]:
            bad.append(f"{mod}:{line} imports {target}, later in {order}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name", ["simulate", "period_metrics", "sensitivity", "run_sweep",
                                  "load_config", "open_dataset", "run_sweep_distributed",
                                  "optimum", "work_per_cycle", "figure_data", "Params",
                                  "FullModel", "eq41", "read_csv"])
def test_readme_names_are_public(name):
    assert hasattr(jaxdamper, name)


def test_no_module_registers_itself_on_import():
    """The engines' host tables are filled in `jaxdamper/extensions.py` only: no other module
    writes into a `HOST_MODELS` table or calls a `register_host_model` at import time."""
    bad = []
    for f in sorted(ROOT.rglob("*.py")):
        rel = f.relative_to(ROOT.parent).as_posix()
        if rel == "jaxdamper/extensions.py":
            continue
        for node in ast.parse(f.read_text()).body:  # module level: what runs on import
            for sub in ast.walk(node):
                if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                    break
                name = getattr(sub.func, "attr", getattr(sub.func, "id", "")) \
                    if isinstance(sub, ast.Call) else ""
                if "register" in name and not (rel == "jaxdamper/__init__.py"
                                               and name == "_register_hosts"):
                    bad.append(f"{rel}:{sub.lineno} calls {name}")
                if isinstance(sub, ast.Subscript) and isinstance(sub.ctx, ast.Store) \
                        and getattr(sub.value, "id", getattr(sub.value, "attr", "")) \
                        == "HOST_MODELS":
                    bad.append(f"{rel}:{sub.lineno}")
    assert not bad, bad


def test_the_hosts_are_registered_with_the_engines():
    import sys

    from jaxdamper.extensions import HOSTS

    assert set(HOSTS) == {"quarter-car", "drop-test", "storey"}
    for mod in ("jaxdamper.sweep.config", "jaxdamper.derivatives.sensitivity",
                "jaxdamper.derivatives.sobol"):
        table = sys.modules[mod].HOST_MODELS
        assert set(table) == {"quarter-car", "drop-test", "storey"}, mod


def test_subpackages_declare_their_public_names():
    import importlib

    for pkg in ("solver", "metrics", "models", "sweep", "derivatives", "design", "figures",
                "calibration", "vehicle", "hosts"):
        m = importlib.import_module(f"jaxdamper.{pkg}")
        assert m.__all__, pkg
        for n in m.__all__:
            assert hasattr(m, n), f"jaxdamper.{pkg}.{n}"
