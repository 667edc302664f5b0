"""Global sensitivity: first-order and total Sobol indices of the period metrics.

Variance-based indices (Sobol 2001; Saltelli 2010 estimators as implemented by SALib): for a
metric Y = f(X₁…X_D) with independent inputs sampled over user ranges,
S1ᵢ = Var(E[Y|Xᵢ])/Var(Y) (the share of the variance Xᵢ explains alone) and
STᵢ = E[Var(Y|X₋ᵢ)]/Var(Y) (its share including all interactions). SALib draws the Saltelli
design (N·(D+2) points from a scrambled Sobol' sequence, N a power of 2) and evaluates the
estimators with bootstrap confidence intervals; jaxdamper evaluates the N·(D+2) damper runs
as vmapped, jitted batches of `period_metrics` (`jaxdamper.batch.batch_metrics`).

Ranges are uniform in the parameter, or uniform in its logarithm (`log = true`, for ranges
over decades such as β). The estimator is checked on the Ishigami function against its
analytic indices (`ishigami_indices`, tests/test_sobol.py).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Mapping, Optional, Sequence

import numpy as np

from jaxdamper.batch import SolveOptions, batch_metrics, check_names
from jaxdamper.inputs import parse_input
from jaxdamper.metrics import METRICS
from jaxdamper.params import Params
from jaxdamper.results import MappingResult
from jaxdamper.solve import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    DEFAULT_SOLVER,
    solver_by_name,
)


def _salib():
    try:
        from SALib.analyze import sobol as analyze
        from SALib.sample import sobol as sample
    except ImportError:  # pragma: no cover - SALib is in the `sobol` extra
        raise ValueError("Sobol indices need SALib: pip install 'jaxdamper[sobol]'") from None
    return sample, analyze


def parse_ranges(ranges: Mapping) -> tuple:
    """`{name: [low, high]}` or `{name: {low, high, log}}` → (names, lows, highs, log flags)."""
    if not ranges:
        raise ValueError("no ranges given: add at least one `name = [low, high]`")
    names, lo, hi, logs = [], [], [], []
    for name, spec in ranges.items():
        if isinstance(spec, Mapping):
            unknown = set(spec) - {"low", "high", "log"}
            if unknown:
                raise ValueError(f"range {name!r}: unknown key {sorted(unknown)[0]!r}: allowed "
                                 f"are low, high, log")
            if "low" not in spec or "high" not in spec:
                raise ValueError(f"range {name!r} needs low and high")
            a, b, lg = spec["low"], spec["high"], spec.get("log", False)
        elif isinstance(spec, (list, tuple)) and len(spec) == 2:
            a, b, lg = spec[0], spec[1], False
        else:
            raise ValueError(f"range {name!r} is malformed: use [low, high] or "
                             f"{{low = …, high = …, log = true}}")
        for v in (a, b):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"range {name!r}: bounds must be finite numbers, got {v!r}")
        if not a < b:
            raise ValueError(f"range {name!r}: low={a!r} must be smaller than high={b!r}")
        if not isinstance(lg, bool):
            raise ValueError(f"range {name!r}: log must be true or false")
        if lg and a <= 0:
            raise ValueError(f"range {name!r}: a log range needs low > 0, got {a!r}")
        names.append(name)
        lo.append(float(a))
        hi.append(float(b))
        logs.append(lg)
    return tuple(names), np.array(lo), np.array(hi), np.array(logs)


@dataclasses.dataclass(frozen=True)
class SobolResult(MappingResult):
    """Sobol indices (`sobol_indices`): `names` of the D parameters, `n_base` N, `n_evaluations`
    (N·(D+2)), `indices` `{output: {S1, S1_conf, ST, ST_conf}}` (lists of D floats; conf = 95 %
    bootstrap half-width); from a config also `metrics`, `ranges` (`{name: [low, high,
    log]}`), `n_failed`, and for the quarter-car `model`, `damper_model`, `road`. Mapping
    access as the dict it replaces (`r["indices"]`, `r.to_dict()` for JSON)."""

    _optional = ("metrics", "ranges", "n_failed", "model", "damper_model", "road")

    names: list
    n_base: int
    n_evaluations: int
    indices: dict
    metrics: Optional[list] = None
    ranges: Optional[dict] = None
    n_failed: Optional[int] = None
    model: Optional[str] = None
    damper_model: Optional[str] = None
    road: Optional[Any] = None


def check_range_ends(names, lows, highs, base) -> None:
    """Both ends of every range must be a valid parameter at the base point (the physical
    ranges of `jaxdamper.params`), checked before any solve (issue 23: a range outside them
    was accepted and solved)."""
    for n, a, b in zip(names, lows, highs):
        for v in (a, b):
            try:
                base.replace(**{n: float(v)})
            except ValueError as e:
                raise ValueError(f"range {n!r} = [{float(a):g}, {float(b):g}]: {e}") from None


def sobol_indices(func: Callable[[np.ndarray], Mapping[str, np.ndarray]], names: Sequence[str],
                  lows, highs, *, log=None, n_base: int = 256, seed: int = 0,
                  n_bootstrap: int = 200) -> SobolResult:
    """First-order and total Sobol indices of every output of `func`.

    **Arguments:** `func` maps points `X` `[M, D]` (in the parameters' own units) to a dict of
    `[M]` outputs; `names`, `lows`, `highs` the D ranges; `log` D booleans (uniform in ln);
    `n_base` N, a power of 2 (the design has N·(D+2) points); `seed` of the scrambled sequence.

    **Returns:** dict with `names`, `n_base`, `n_evaluations` and `indices`:
    `{output: {S1, S1_conf, ST, ST_conf}}` (lists of D floats; conf = 95 % bootstrap half-width).
    """
    sample, analyze = _salib()
    d = len(names)
    n = int(n_base)
    if n < 2 or n & (n - 1):
        raise ValueError(f"n_base={n_base!r} is invalid: must be a power of 2 (>= 2)")
    log = np.zeros(d, bool) if log is None else np.asarray(log, bool)
    lo, hi = np.asarray(lows, float), np.asarray(highs, float)
    bounds = [[math.log(a), math.log(b)] if lg else [a, b] for a, b, lg in zip(lo, hi, log)]
    problem = dict(num_vars=d, names=list(names), bounds=bounds)
    u = sample.sample(problem, n, calc_second_order=False, seed=seed)
    x = np.array(u, dtype=float)
    x[:, log] = np.exp(u[:, log])   # only the log columns (exp of a linear one may overflow)
    outputs = func(x)
    indices = {}
    for key, y in outputs.items():
        y = np.asarray(y, dtype=float)
        if y.shape != (x.shape[0],) or not np.all(np.isfinite(y)):
            raise ValueError(f"output {key!r} has non-finite values or the wrong shape")
        # a Generator, not the int: SALib tests `if seed:` and draws from the global numpy
        # state for seed = 0 (issue 23: seed = 0 twice gave different intervals)
        r = analyze.analyze(problem, y, calc_second_order=False, num_resamples=n_bootstrap,
                            seed=np.random.default_rng(seed), print_to_console=False)
        indices[key] = {k: [float(v) for v in r[k]] for k in ("S1", "S1_conf", "ST", "ST_conf")}
    return SobolResult(names=list(names), n_base=n, n_evaluations=int(x.shape[0]),
                       indices=indices)


def damper_sobol(ranges: Mapping, metrics: Sequence[str] = ("energy", "force_max"),
                 params: Optional[Params] = None, drive=None, *, model: str = "full",
                 options: Optional[SolveOptions] = None, n_base: int = 64, seed: int = 0,
                 chunk: int = 64) -> dict:
    """Sobol indices of damper metrics over parameter ranges (docs/models.md §1 names, SI).

    **Arguments:** `ranges` as in `parse_ranges`; `metrics` among `period_metrics`' keys
    (default energy per cycle [J] and peak force [N]); `params` the base point for the other
    parameters; `drive` the input (default eq 41); `options` how each point is solved.

    **Returns:** `sobol_indices`' dict plus `n_failed` (points whose solver did not finish:
    then no indices are computed and a `ValueError` says so).
    """
    names, lo, hi, logs = parse_ranges(ranges)
    check_names(names)
    check_range_ends(names, lo, hi, params if params is not None else Params())
    for m in metrics:
        if m not in METRICS:
            raise ValueError(f"unknown metric {m!r}: allowed are {', '.join(METRICS)}")
    def func(x):
        res = batch_metrics(names, x, params, drive, model=model, options=options, chunk=chunk)
        bad = np.asarray(res["status"]) != 0
        if np.any(bad):
            i = int(np.argmax(bad))
            point = ", ".join(f"{n}={v:.4g}" for n, v in zip(names, x[i]))
            raise ValueError(f"{int(bad.sum())} of {x.shape[0]} Sobol points did not solve "
                             f"(first: {point}): narrow the ranges, raise max_steps or use "
                             f"solver = \"kvaerno5\"")
        return {m: res[m] for m in metrics}

    out = sobol_indices(func, names, lo, hi, log=logs, n_base=n_base, seed=seed)
    return dataclasses.replace(out, metrics=list(metrics), n_failed=0,
                               ranges={n: [float(a), float(b), bool(g)]
                                       for n, a, b, g in zip(names, lo, hi, logs)})


# Models that a host layer provides: name -> function(path, config tables, base Params)
# returning a `SobolResult`; filled by `jaxdamper.extensions.register_hosts` ("quarter-car",
# jaxdamper/vehicle/sobol.py), through `register_host_model`.
HOST_MODELS: dict = {}


def batch_model(run: Callable[[dict], Mapping[str, np.ndarray]], names: Sequence[str],
                metrics: Sequence[str]) -> Callable[[np.ndarray], dict]:
    """The model function `sobol_indices` takes, from a host's batch evaluator (the
    quarter-car's `vehicle_batch`, the drop test's and the storey's `host_batch`): `run(values)`
    evaluates the points {name: [B]} and returns {metric: [B], status: [B], …}. A point that
    does not solve raises a one-line `ValueError` naming the first one (no index is estimated
    from a NaN)."""

    def func(x):
        res = run({n: x[:, i] for i, n in enumerate(names)})
        bad = np.asarray(res["status"]) != 0
        if np.any(bad):
            i = int(np.argmax(bad))
            point = ", ".join(f"{n}={v:.4g}" for n, v in zip(names, x[i]))
            raise ValueError(f"{int(bad.sum())} of {x.shape[0]} Sobol points did not solve "
                             f"(first: {point}): narrow the ranges or raise max_steps")
        return {m: res[m] for m in metrics}

    return func


def read_host_sobol(path: str, cfg: Mapping, keys: Sequence[str], base=None) -> tuple:
    """The common part of a host's `[sobol]` config (the quarter-car's, the drop test's, the
    storey's): the `[sobol]` table checked against `keys`, the base point (a flat `[params]`
    table of host and damper names over the damper `Params` `base`, the command line's
    options) and `num(key, default, kind=float)`, which reads a number of the table (a
    one-line `ValueError` naming the file and the key otherwise; an absent key with default
    None is None). **Returns:** (table, values, num)."""
    from jaxdamper.params import params_as_dict
    from jaxdamper.toml_io import reject_unknown

    s = cfg["sobol"]
    reject_unknown(path, s, sorted(keys), "key", " in [sobol]")
    params = cfg.get("params", {})
    if not isinstance(params, Mapping) or any(isinstance(v, Mapping) for v in params.values()):
        raise ValueError(f"{path}: [params] must be a flat table of name = value")
    values = dict(params_as_dict(base)) if base is not None else {}
    values.update(params)

    def num(key, default, kind=float):
        v = s.get(key, default)
        if v is None and default is None:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (
                kind is int and not isinstance(v, int)):
            raise ValueError(f"{path}: {key}={v!r} in [sobol] is invalid: must be "
                             f"{'an integer' if kind is int else 'a number'}")
        return kind(v)

    return s, values, num


def register_host_model(name: str, fn) -> None:
    """Make `sobol_from_config` hand a `[sobol]` table with `model = name` to `fn`."""
    HOST_MODELS[name] = fn

_CONFIG_KEYS = {"n_base", "metrics", "model", "input", "periods", "seed", "rtol", "atol",
                "max_steps", "solver", "chunk", "ranges"}


def sobol_from_config(path: str, base: Optional[Params] = None) -> dict:
    """Run `damper_sobol` from a TOML file: a `[sobol]` table (keys n_base, metrics, model,
    input, periods, seed, rtol, atol, max_steps, solver, chunk) with a `[sobol.ranges]` table
    and an optional flat `[params]` table for the base point (see README)."""

    from jaxdamper.params import params_from_mapping
    from jaxdamper.toml_io import read_toml, reject_unknown

    cfg = read_toml(path)
    reject_unknown(path, cfg, ("sobol", "params"), "table")
    s = cfg.get("sobol")
    if not isinstance(s, dict):
        raise ValueError(f"{path}: missing [sobol] table")
    if not isinstance(s.get("model", "full"), str):
        raise ValueError(f"{path}: model={s['model']!r} in [sobol] is invalid: must be a model "
                         "name such as full or quarter-car")
    if s.get("model") in HOST_MODELS:
        return HOST_MODELS[s["model"]](path, cfg, base)
    reject_unknown(path, s, sorted(_CONFIG_KEYS), "key", " in [sobol]")
    params = params_from_mapping(cfg.get("params", {}), base=base)
    try:
        solver = solver_by_name(s.get("solver", DEFAULT_SOLVER))
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    opts = SolveOptions(periods=float(s.get("periods", 2.0)),
                        solver=solver,
                        rtol=float(s.get("rtol", DEFAULT_RTOL)),
                        atol=float(s.get("atol", DEFAULT_ATOL)),
                        max_steps=int(s.get("max_steps", DEFAULT_MAX_STEPS)))
    return damper_sobol(s.get("ranges", {}), s.get("metrics", ["energy", "force_max"]), params,
                        parse_input(s.get("input", "eq41")), model=s.get("model", "full"),
                        options=opts, n_base=int(s.get("n_base", 64)), seed=int(s.get("seed", 0)),
                        chunk=int(s.get("chunk", 64)))


def ishigami(x, a: float = 7.0, b: float = 0.1):
    """Ishigami function f = sin x₁ + a sin² x₂ + b x₃⁴ sin x₁ on [−π, π]³ (`x` `[M, 3]`)."""
    x = np.asarray(x, float)
    return np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])


def ishigami_indices(a: float = 7.0, b: float = 0.1) -> dict:
    """Analytic first-order and total Sobol indices of the Ishigami function."""
    pi4 = math.pi**4
    v1 = 0.5 * (1 + b * pi4 / 5) ** 2
    v2 = a**2 / 8
    v13 = 8 * b**2 * pi4**2 / 225
    v = v1 + v2 + v13
    return dict(S1=[v1 / v, v2 / v, 0.0], ST=[(v1 + v13) / v, v2 / v, v13 / v])


def plot_indices(res: dict, path: str) -> None:
    """Bar chart of S1 and ST (with 95 % intervals), one panel per metric."""
    from jaxdamper._mpl import pyplot as _pyplot

    plt = _pyplot()
    metrics = list(res["indices"])
    names = res["names"]
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.5 * len(metrics), 3.8), squeeze=False)
    x = np.arange(len(names))
    for ax, m in zip(axes[0], metrics):
        ind = res["indices"][m]
        ax.bar(x - 0.2, ind["S1"], 0.4, yerr=ind["S1_conf"], label="first order S1", capsize=3)
        ax.bar(x + 0.2, ind["ST"], 0.4, yerr=ind["ST_conf"], label="total ST", capsize=3)
        ax.set_xticks(x, names)
        ax.set(title=m, ylim=(min(0, ax.get_ylim()[0]), max(1.05, ax.get_ylim()[1])))
        ax.axhline(0, color="k", lw=0.6)
    axes[0][0].legend()
    fig.suptitle(f"Sobol indices, N = {res['n_base']} ({res['n_evaluations']} runs)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
