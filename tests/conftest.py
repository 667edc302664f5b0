"""Test-session setup: float64, one host device, and what keeps the suite fast.

* **A persistent compilation cache** (issue 21): JAX writes every executable that took over
  `MIN_COMPILE_S` to compile to `.jax_cache/` in the repository (git-ignored), or to
  `$JAXDAMPER_TEST_JAX_CACHE` (empty: off). The sweep workers, CLI subprocesses and Dask workers
  the tests start get the same directory (`JAXDAMPER_JAX_CACHE`), so a kernel compiled once —
  by an xdist worker, a spawned sweep worker, or an earlier run — is loaded, not recompiled.
  The key is JAX's own (the HLO, the compile options, the jax/jaxlib versions and the device),
  so a cached executable is the one a fresh compile would make.
* **Groups for xdist**: `-n 2` runs as `--dist loadgroup` (set below unless `--dist` is given).
  The process-spawning tests (local sweep workers, signals sent to subprocesses, the Dask
  cluster) form one group, `procs`, run one after another by one xdist worker, so two
  multi-process tests never fight over the two cores (and the signal tests' timeouts hold);
  every other module is a group of its own (`_group`), handed out costliest first.
* `JAXDAMPER_TEST_CPU=FILE` writes the CPU seconds of every test (this process and its reaped
  children, setup and teardown included) to `FILE.<worker>.json`: the shared machine's load
  moves wall times more than CPU times (benchmarks/results/tests.md). Beside them, from
  `jax.monitoring`, this process's compiles of the test: how many backend compiles, their
  seconds (XLA), the seconds of tracing and lowering, and the persistent-cache hits:
  `{nodeid: [cpu_s, wall_s, n_compiles, compile_s, trace_lower_s, cache_hits]}`.
"""

import json
import os
import pathlib
import resource
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
MIN_COMPILE_S = 0.2

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
_CACHE = os.environ.get("JAXDAMPER_TEST_JAX_CACHE", str(ROOT / ".jax_cache"))
if _CACHE:
    # sweep workers, CLI subprocesses and Dask workers started by the tests (sweep/chunk.py)
    os.environ.setdefault("JAXDAMPER_JAX_CACHE", _CACHE)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
if _CACHE:
    os.makedirs(_CACHE, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)

import matplotlib  # noqa: E402

matplotlib.use("Agg")

# Modules whose tests start processes that compute (sweep workers, subprocess sweeps sent
# signals, a Dask cluster): one xdist group, run by one worker, one test at a time.
PROCESS_MODULES = ("test_distributed.py", "test_hardening_signals.py")
# Single tests elsewhere that start worker processes (module file name, test name prefix).
PROCESS_TESTS = (("test_sweep.py", "test_worker_processes_give_identical_values"),)
# Every other test is grouped by its module: a module's compiled kernels, module-scoped
# fixtures and stored references are made once, by one worker (under `--dist load` a module's
# tests were spread over both workers, and each compiled them and built the fixtures). Modules
# go to the workers costliest first (CPU seconds of the default selection measured in
# benchmarks/results/tests.md), so the last group to start is a short one (longest first:
# xdist hands a worker the next group when it is nearly out of tests); a module not listed
# (under ~1 CPU-s) goes after these.
COST_ORDER = (  # CPU-s per group of the default selection, issue 21 round 6's full run of
    # its branch (benchmarks/results/tests.md); round 7's two new modules (one kernel pair
    # each, ~35-45 s a test under load 8) placed among the groups of their size, not last
    "test_calibration.py", "test_gradients.py", "procs", "test_figures.py", "test_physics.py",
    "test_vehicle_metrics.py", "test_hardening.py", "test_metrics_exact.py", "test_vehicle.py",
    "test_cli_core.py", "test_references.py", "test_tsit5_unrolled.py", "test_models.py",
    "test_seat_landing.py", "test_design.py", "test_sweep.py", "test_dyno.py",
    "test_hosts_engines.py", "test_hosts.py", "test_vehicle_cli.py", "test_vehicle_backlash.py",
    "test_lean_loop.py", "test_calibration_jacobian.py", "test_inputs_shared.py",
    "test_self_heating_hosts.py", "test_calibration_friction.py",
    "test_calibration_flow.py", "test_vehicle_sweep.py", "test_hardening_preflight.py",
    "test_vehicle_sobol.py", "test_vehicle_roads.py", "test_fit_log.py", "test_sobol.py",
    "test_calibration_seal.py", "test_hardening_stores.py", "test_hardening_property.py",
    "test_recording_smoothing.py", "test_model_protocol.py", "test_optimum_linear.py",
    "test_architecture.py", "test_inputs_sincos.py", "test_kernel_store.py", "test_provenance.py",
    "test_adjuster_laws.py", "test_hardening_probe.py",
)


@pytest.hookimpl(tryfirst=True)  # before xdist's own pytest_configure starts its session
def pytest_configure(config):
    """`-n N` without `--dist`: `--dist loadgroup`, so the groups below hold (xdist's default,
    `load`, ignores them: until issue 21's second round this docstring's promise was not kept,
    and a module's tests, fixtures and kernels were spread over both workers)."""
    worker = getattr(config, "workerinput", None)
    if worker is not None:  # an xdist worker: send the groups (xdist decided before this hook)
        if worker.get("jaxdamper_loadgroup"):
            config.option.loadgroup = True
        return
    args = [str(a) for a in config.invocation_params.args]
    given = any(a == "--dist" or a.startswith("--dist=") for a in args)
    if not given and getattr(config.option, "dist", None) == "load":
        config.option.dist = "loadgroup"
    # xdist >= 3.6 re-sorts the groups by their number of tests (`--loadscope-reorder`, on by
    # default), which threw COST_ORDER away: the modules of many cheap tests went first and
    # the costliest groups last, one worker idle at the end. Keep the order of COST_ORDER
    # unless the reordering is asked for by name.
    if getattr(config.option, "dist", None) == "loadgroup" and "--loadscope-reorder" not in args \
            and hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


@pytest.hookimpl(optionalhook=True)  # an xdist hook: absent under -p no:xdist
def pytest_configure_node(node):
    node.workerinput["jaxdamper_loadgroup"] = node.config.getvalue("dist") == "loadgroup"


def _group(item) -> str:
    name = item.path.name
    if name in PROCESS_MODULES or any(name == m and item.name.startswith(t)
                                       for m, t in PROCESS_TESTS):
        return "procs"
    return name


@pytest.hookimpl(tryfirst=True)  # before xdist reads the groups (3.3: in this hook)
def pytest_collection_modifyitems(config, items):
    rank = {n: i for i, n in enumerate(COST_ORDER)}
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))
    # stable: collection order inside a group; xdist hands the groups out in this order
    items.sort(key=lambda it: rank.get(_group(it), len(rank)))


_CPU = {}
_JAX_EVENTS = {"compile": [0, 0.0], "trace": [0, 0.0], "hits": [0, 0.0]}
_EVENT_KIND = {"/jax/core/compile/backend_compile_duration": "compile",
               "/jax/core/compile/jaxpr_trace_duration": "trace",
               "/jax/core/compile/jaxpr_to_mlir_module_duration": "trace",
               "/jax/compilation_cache/cache_retrieval_time_sec": "hits"}


def _on_jax_duration(event, secs, **_):
    kind = _EVENT_KIND.get(event)
    if kind is not None:
        _JAX_EVENTS[kind][0] += 1
        _JAX_EVENTS[kind][1] += secs


if os.environ.get("JAXDAMPER_TEST_CPU"):
    import jax.monitoring  # noqa: E402

    jax.monitoring.register_event_duration_secs_listener(_on_jax_duration)


def _jax_events() -> tuple:
    return (_JAX_EVENTS["compile"][0], _JAX_EVENTS["compile"][1], _JAX_EVENTS["trace"][1],
            _JAX_EVENTS["hits"][0])


def _cpu_now() -> float:
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not os.environ.get("JAXDAMPER_TEST_CPU"):
        yield
        return
    c0, w0, e0 = _cpu_now(), time.perf_counter(), _jax_events()
    yield
    e1 = _jax_events()
    _CPU[item.nodeid] = row = (_cpu_now() - c0, time.perf_counter() - w0,
                               *(b - a for a, b in zip(e0, e1)))
    # and one line per test as it ends, so a run stopped by a timeout still tells
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    with open(f"{os.environ['JAXDAMPER_TEST_CPU']}.{worker}.jsonl", "a") as fh:
        fh.write(json.dumps([item.nodeid, *row]) + "\n")


def pytest_sessionfinish(session, exitstatus):
    path = os.environ.get("JAXDAMPER_TEST_CPU")
    if path and _CPU:
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        with open(f"{path}.{worker}.json", "w") as fh:
            json.dump(_CPU, fh, indent=0)
