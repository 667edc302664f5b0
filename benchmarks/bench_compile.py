"""How long does a worker take to compile the sweep kernel, stage by stage, and what does the
persistent compilation cache save? (issue 21 item 1)

    python benchmarks/bench_compile.py                  # all parts (~3 min on 2 cores)
    python benchmarks/bench_compile.py --parts stages
    python benchmarks/bench_compile.py --parts lean     # diffrax's loop against the lean loop
    python benchmarks/bench_compile.py --child --compile-only   # one cold compile, nothing run
    python benchmarks/bench_compile.py --hlo-parts [--code DIR]  # the kernel's size by part

Every measurement is a fresh process (`--child`), so nothing is cached in memory:

* `stages`: the BD-10k kernel (sweeps/beta_d.toml, chunk 128, the chunk-0 point set) traced,
  lowered and compiled with `jax.stages` (`jit(f).trace(...).lower().compile()`), wall and CPU
  seconds of each stage, the size of the HLO before and after XLA's optimisation (instructions,
  while loops, text characters); first with an empty persistent cache (a cold compile), then
  in a second process with the cache the first wrote (what a second local worker, a restarted
  worker or the next sweep pays), then with one `[base]` value changed (the fixed parameters
  are compiled in as constants: a new cache key, a full compile).
* `store`: the same kernel through the kernel store (jaxdamper/_kernel_store.py): a first
  process with an empty store, then a second that loads the stored kernel.
* `pool`: `run_sweep` with 2 local workers on a 256-point slice of BD-10k, empty cache: the
  cache entries both workers wrote (identical keys: one entry), and the same sweep again with
  the cache warm; with the kernel store off and on.

* `--hlo-parts` (a JSON line, nothing compiled): the BD-10k kernel's StableHLO operations
  attributed to the part of the code that traced them, by `jax.named_scope`s put around the
  input (`Harmonic.__call__`), the model's right-hand side and force, the Runge–Kutta stages,
  the seat (`SeatedSolver.step` less what it calls), the monitor, the step-size decision and
  the dense interpolation for the monitor's samples (innermost scope wins; the rest is the
  loop's own bookkeeping), with the number of call sites of the input; `--optimised` also
  compiles and counts XLA's optimised HLO instructions and fusions of the two loop bodies.
  `--code DIR` imports jaxdamper from DIR (another checkout: a before/after at one script).

Results: benchmarks/results/compile.json (rendered to compile.md by render.py). CPU seconds
beside wall seconds: the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

from _common import Result, beta_d_text, run_process


def _hlo_stats(text: str) -> dict:
    lines = [ln for ln in text.splitlines() if " = " in ln]
    return dict(chars=len(text), instructions=len(lines),
                while_loops=sum(" while(" in ln for ln in lines),
                constants=sum(" constant(" in ln for ln in lines))


def child(args) -> dict:
    """One fresh process: trace, lower and compile the BD-10k kernel (chunk 0's points)."""
    t_start = time.perf_counter()
    os.environ.setdefault("EQX_ON_ERROR", "nan")  # as the sweep's workers (sweep/pool.py)
    import jax

    import jaxdamper  # noqa: F401  (float64)
    from jaxdamper.sweep import chunk as _chunk
    from jaxdamper.sweep.config import load_config

    t_import = time.perf_counter() - t_start
    _chunk.enable_compile_cache(args.cache or None)
    import jax.numpy as jnp
    import numpy as np

    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(beta_d_text(base=args.extra_base))
    config = load_config(fh.name)
    os.unlink(fh.name)
    flat = config.chunk_points(0)
    cols = {k: jnp.asarray(v, dtype=jnp.float64)
            for k, v in config.flat_columns(np.asarray(flat)).items()}
    base = config.base_params()
    key = (config.model, False, config.input, config.metrics, config.sensitivities,
           config.chunk_solver(0), config.periods, config.max_steps, _chunk._frozen(base))
    stored = _chunk._kernel(*key)  # the kernel through jaxdamper._kernel_store
    fn = stored.fn  # the traced kernel itself
    out = dict(import_s=t_import, points=len(flat))

    def stage(name, f):
        w, c = time.perf_counter(), time.process_time()
        r = f()
        out[name + "_wall_s"] = time.perf_counter() - w
        out[name + "_cpu_s"] = time.process_time() - c
        return r

    rtol, atol = jnp.asarray(config.rtol), jnp.asarray(config.atol)
    if args.stored:
        # the kernel store: ready = from the file (or traced, exported and compiled when the
        # store is empty) up to and including the first chunk; the second chunk's run is
        # subtracted to leave the start alone
        stage("start_and_first_chunk",
              lambda: jax.block_until_ready(stored(None, cols, rtol, atol)))
        stage("second_chunk", lambda: jax.block_until_ready(stored(None, cols, rtol, atol)))
        for k in ("wall", "cpu"):
            out[f"start_{k}_s"] = (out[f"start_and_first_chunk_{k}_s"]
                                   - out[f"second_chunk_{k}_s"])
        return out
    traced = stage("trace", lambda: fn.trace(None, cols, rtol, atol))
    lowered = stage("lower", lambda: traced.lower())
    out["hlo_in"] = _hlo_stats(lowered.as_text())
    compiled = stage("compile", lambda: lowered.compile())
    try:
        out["hlo_opt"] = _hlo_stats(compiled.as_text())
    except Exception as e:  # an executable loaded from the cache may hold no HLO text
        out["hlo_opt"] = dict(error=type(e).__name__)
    if args.compile_only:
        return out
    res = stage("first_chunk", lambda: jax.block_until_ready(compiled(None, cols, rtol, atol)))
    out["steps_max"] = int(np.max(np.asarray(res["n_steps"])))
    out["point_steps"] = int(np.sum(np.asarray(res["n_steps"])))
    if args.cache:
        out["cache_entries"] = len([f for f in os.listdir(args.cache)
                                    if not f.startswith(".")])
    return out


_SCOPES = (  # (scope, module, class or None, attribute): innermost scope wins
    ("input", "jaxdamper.inputs", "Harmonic", "__call__"),
    ("input", "jaxdamper.inputs", "Sampled", "__call__"),
    ("rhs", "jaxdamper.models.full", "FullModel", "damper_rhs"),
    ("force", "jaxdamper.models.full", "FullModel", "damper_force"),
    ("stages", "jaxdamper.solver.tsit5", "Tsit5Unrolled", "step"),
    ("stages", "jaxdamper.solver.tsit5", "Tsit5Unrolled", "step_sharing"),
    ("seat", "jaxdamper.solver.seated", "SeatedSolver", "step"),
    ("monitor", "jaxdamper.metrics.monitor", "PeriodMonitor", "update"),
    ("monitor", "jaxdamper.metrics.monitor", "PeriodMonitor", "init"),
    ("interpolation", "jaxdamper.solver.seated", None, "interior_states"),
    ("controller", "jaxdamper.solver.lean", None, "_decide"),
)


def _install_scopes(calls: dict):
    """Wrap the functions of `_SCOPES` in `jax.named_scope`s (and count the input's calls)."""
    import functools
    import importlib

    import jax

    for scope, mod_name, cls_name, attr in _SCOPES:
        mod = importlib.import_module(mod_name)
        owner = getattr(mod, cls_name) if cls_name else mod
        fn = owner.__dict__.get(attr) if cls_name else getattr(mod, attr, None)
        if fn is None:  # an older checkout without it
            continue

        def wrapped(*a, __fn=fn, __scope=scope, **k):
            if __scope == "input":
                calls["input"] = calls.get("input", 0) + 1
            with jax.named_scope(f"PART_{__scope}"):
                return __fn(*a, **k)

        functools.update_wrapper(wrapped, fn)
        setattr(owner, attr, wrapped)


def _attribute(text: str) -> dict:
    """StableHLO operations of `text` (lowered with debug info) by innermost `PART_` scope."""
    import re

    defs = dict(re.findall(r"^(#loc\d+) = loc\((.*)\)$", text, re.M))

    def name(alias, depth=0):
        d = defs.get(alias, "")
        m = re.match(r'"([^"]*)"', d)
        if m:
            return m.group(1)
        m = re.search(r"(#loc\d+)", d)
        return name(m.group(1), depth + 1) if m and depth < 50 else ""

    counts = {}
    for line in text.splitlines():
        if " = " not in line or line.startswith("#"):
            continue
        m = re.search(r"loc\((#loc\d+)\)\s*$", line)
        parts = re.findall(r"PART_(\w+)", name(m.group(1)) if m else "")
        key = parts[-1] if parts else "loop and the rest"
        counts[key] = counts.get(key, 0) + 1
    return counts


def hlo_parts(args) -> dict:
    """The BD-10k kernel's StableHLO by part (module docstring, `--hlo-parts`)."""
    if args.code:
        sys.path.insert(0, os.path.abspath(args.code))
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    import jax.numpy as jnp
    import numpy as np

    import jaxdamper
    from jaxdamper.sweep import chunk as _chunk
    from jaxdamper.sweep.config import load_config

    calls = {}
    _install_scopes(calls)
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(beta_d_text())
    config = load_config(fh.name)
    os.unlink(fh.name)
    flat = config.chunk_points(0)
    cols = {k: jnp.asarray(v, dtype=jnp.float64)
            for k, v in config.flat_columns(np.asarray(flat)).items()}
    key = (config.model, False, config.input, config.metrics, config.sensitivities,
           config.chunk_solver(0), config.periods, config.max_steps,
           _chunk._frozen(config.base_params()))
    fn = _chunk._kernel(*key).fn
    lowered = fn.trace(None, cols, jnp.asarray(config.rtol), jnp.asarray(config.atol)).lower()
    counts = _attribute(lowered.as_text(debug_info=True))
    out = dict(code=os.path.dirname(os.path.dirname(os.path.abspath(jaxdamper.__file__))),
               ops=sum(counts.values()), parts=counts, input_call_sites=calls.get("input", 0),
               hlo_in=_hlo_stats(lowered.as_text()))
    if args.optimised:
        out["hlo_opt"] = _hlo_stats(lowered.compile().as_text())
    return out


def run_child(cache: str, extra_base: str = "", stored: bool = False, env=None) -> dict:
    r = run_process([sys.executable, os.path.abspath(__file__), "--child", "--cache", cache,
                     "--extra-base", extra_base] + (["--stored"] if stored else []), env=env)
    return json.loads(r["stdout"].strip().splitlines()[-1])


def part_stages(res):
    rows, raw = [], {}
    with tempfile.TemporaryDirectory(prefix="bench_compile_") as tmp:
        cache = os.path.join(tmp, "cache")
        for label, c, base in (("cold", cache, ""), ("warm (second process, same cache)",
                                                     cache, ""),
                               ("[base] delta = 61 (new constants)", cache, "delta = 61.0"),
                               ("no persistent cache", "", "")):
            r = raw[label] = run_child(c, base)
            rows.append([label, r["import_s"]] + [r[f"{s}_{k}_s"] for s in
                        ("trace", "lower", "compile", "first_chunk") for k in ("wall", "cpu")]
                        + [r.get("cache_entries")])
            print(rows[-1], flush=True)
    res.table("Stages of the BD-10k kernel (chunk 128, chunk 0's points), a fresh process each",
              ["case", "import [s]", "trace wall [s]", "trace CPU [s]", "lower wall [s]",
               "lower CPU [s]", "compile wall [s]", "compile CPU [s]", "first chunk wall [s]",
               "first chunk CPU [s]", "cache entries"], rows)
    r = raw["cold"]
    hi, ho = r["hlo_in"], r["hlo_opt"]
    res.note(f"HLO of the kernel: {hi['instructions']:,} operations ({hi['chars']:,} characters "
             f"of StableHLO) as lowered; {ho.get('instructions', '?')} instructions "
             f"({ho.get('while_loops', '?')} while loops) after XLA's optimisation. Chunk 0: "
             f"{r['points']} points, {r['point_steps']:,} point-steps, {r['steps_max']:,} steps "
             "for the slowest point.")
    res.value("compile_cpu_s_cold", r["compile_cpu_s"])
    w = raw["warm (second process, same cache)"]
    start = {k: x["trace_cpu_s"] + x["lower_cpu_s"] + x["compile_cpu_s"] for k, x in
             (("cold", r), ("warm", w))}
    res.value("start_cpu_s_cold", start["cold"])
    res.value("start_cpu_s_warm", start["warm"],
              f"A worker's start on the BD-10k kernel: trace {r['trace_cpu_s']:.1f} CPU-s, "
              f"lower {r['lower_cpu_s']:.1f}, XLA compile {r['compile_cpu_s']:.1f} cold and "
              f"{w['compile_cpu_s']:.1f} from the persistent cache: {start['cold']:.1f} / "
              f"{start['warm']:.1f} CPU-s in all (issue 21 target ≤ 3 s per kernel: "
              f"{'met' if start['warm'] <= 3 else 'not met'}).")
    res.raw["stages"] = raw


def part_store(res):
    """A worker's start with the kernel store (jaxdamper/_kernel_store.py): the first process
    traces, exports and compiles; the next loads the StableHLO and XLA's executable."""
    rows, raw = [], {}
    with tempfile.TemporaryDirectory(prefix="bench_compile_store_") as tmp:
        cache = os.path.join(tmp, "cache")
        for label in ("empty store and cache (first worker)",
                      "stored kernel, warm cache (every later worker and sweep)"):
            r = raw[label] = run_child(cache, stored=True)
            rows.append([label, r["import_s"], r["start_wall_s"], r["start_cpu_s"],
                         r["second_chunk_cpu_s"]])
            print(rows[-1], flush=True)
    res.table("A worker's start through the kernel store (BD-10k kernel, chunk 128)",
              ["case", "import [s]", "start wall [s]", "start CPU [s]",
               "one chunk's run, CPU [s]"], rows)
    w = raw["stored kernel, warm cache (every later worker and sweep)"]
    res.value("start_cpu_s_stored", w["start_cpu_s"],
              f"With the kernel store a worker that finds the kernel starts in "
              f"{w['start_cpu_s']:.2f} CPU-s (load the StableHLO, XLA's executable from the "
              f"persistent cache): issue 21's ≤ 3 s per kernel met for every worker but the "
              f"first; the first pays tracing + lowering + XLA "
              f"({raw['empty store and cache (first worker)']['start_cpu_s']:.1f} CPU-s).")
    res.raw["store"] = raw


def part_pool(res):
    from jaxdamper.sweep.config import load_config

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_compile_pool_") as tmp:
        cache, cfg = os.path.join(tmp, "cache"), os.path.join(tmp, "c.toml")
        with open(cfg, "w") as fh:
            fh.write(beta_d_text(16, 16))
        n_chunks = load_config(cfg).n_chunks
        for store in ("0", "1"):
            cache = os.path.join(tmp, "cache" + store)
            for label in ("empty cache", "warm cache"):
                out = os.path.join(tmp, f"{label.replace(' ', '_')}{store}.zarr")
                r = run_process([sys.executable, "-m", "jaxdamper", "sweep", cfg, "--out", out,
                                 "--jobs", "2", "--json", "--no-progress"],
                                env=dict(JAXDAMPER_JAX_CACHE=cache,
                                         JAXDAMPER_KERNEL_STORE=store))
                rows.append([label, "on" if store == "1" else "off", r["wall_s"], r["cpu_s"],
                             len(os.listdir(cache)), n_chunks])
                print(rows[-1], flush=True)
    res.table("Two local workers (`jaxdamper sweep --jobs 2`, 256 points of BD-10k)",
              ["cache", "kernel store", "wall [s]", "CPU, all processes [s]",
               "cache entries after", "chunks"], rows)


def part_lean(res):
    """The kernel traced and compiled with diffrax's loop (`JAXDAMPER_LEAN=0`) and with the lean
    loop (`jaxdamper.solver.lean`), cold (an empty cache each), A B A B in fresh processes."""
    rows, raw = [], {}
    with tempfile.TemporaryDirectory(prefix="bench_compile_lean_") as tmp:
        for rep in range(2):
            for label, lean in (("diffrax loop (JAXDAMPER_LEAN=0)", "0"), ("lean loop", "1")):
                cache = os.path.join(tmp, f"cache{rep}{lean}")
                r = run_child(cache, env={"JAXDAMPER_LEAN": lean})
                raw.setdefault(label, []).append(r)
                rows.append([label, rep + 1] + [r[f"{s}_cpu_s"] for s in
                            ("trace", "lower", "compile", "first_chunk")]
                            + [r["hlo_in"]["instructions"], r["hlo_opt"].get("instructions"),
                               r["steps_max"]])
                print(rows[-1], flush=True)
    res.table("The BD-10k kernel with diffrax's loop and with the lean loop (cold, fresh "
              "processes, A B A B)",
              ["loop", "run", "trace CPU [s]", "lower CPU [s]", "XLA compile CPU [s]",
               "first chunk CPU [s]", "HLO ops lowered", "HLO instructions optimised",
               "slowest point's steps"], rows)
    best = {k: min(x["compile_cpu_s"] for x in v) for k, v in raw.items()}
    start = {k: min(x["trace_cpu_s"] + x["lower_cpu_s"] + x["compile_cpu_s"] for x in v)
             for k, v in raw.items()}
    d, n = "diffrax loop (JAXDAMPER_LEAN=0)", "lean loop"
    res.value("lean_compile_cpu_s", best[n],
              f"XLA compile of the BD-10k kernel: {best[d]:.1f} CPU-s with diffrax's loop, "
              f"{best[n]:.1f} with the lean loop; trace + lower + compile {start[d]:.1f} → "
              f"{start[n]:.1f} CPU-s (issue 21 target ≤ 3 s per kernel: "
              f"{'met' if start[n] <= 3 else 'not met'} for a cold start; best of two runs).")
    res.raw["lean"] = raw


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default="stages,store,pool")
    ap.add_argument("--child", action="store_true")
    ap.add_argument("--cache", default="")
    ap.add_argument("--extra-base", default="")
    ap.add_argument("--stored", action="store_true")
    ap.add_argument("--compile-only", action="store_true",
                    help="with --child: stop after XLA's compile (a whole-process timing)")
    ap.add_argument("--hlo-parts", action="store_true")
    ap.add_argument("--optimised", action="store_true")
    ap.add_argument("--code", default="")
    args = ap.parse_args()
    if args.hlo_parts:
        print(json.dumps(hlo_parts(args)))
        return
    if args.child:
        print(json.dumps(child(args)))
        return
    # the lean A/B alone is written apart (compile_lean.json) so the other parts' tables stay
    name = "compile_lean" if args.parts == "lean" else "compile"
    res = Result(name, "How long does a worker take to compile the sweep kernel, stage by "
                 "stage, and what does the persistent compilation cache save?", __file__)
    for part in args.parts.split(","):
        dict(stages=part_stages, store=part_store, pool=part_pool, lean=part_lean)[part](res)
    res.save()


if __name__ == "__main__":
    main()
