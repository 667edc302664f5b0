"""Sweep configuration: a TOML grid of any parameters → a validated `SweepConfig`.

`load_config` (TOML → `SweepConfig.from_dict`) validates everything before any work starts
(bad input: a one-line `ValueError`). A `SweepConfig` knows its grid (`dims`, `coords`), the
compute order of its points (`order_index`: by `jaxdamper.sweep.cost.predicted_cost`, see
there) and the cut into chunks of `chunk_size` points (`chunk_points`, `chunk_solver`).

Status codes in the dataset: 0 = success, 1…13 = diffrax's result code (1 = max steps reached),
`STATUS_NONFINITE` (100) = the solver reported success but a metric is NaN/inf. The metrics of a
failed point are NaN; its neighbours are unaffected.

Sweep models of a host layer (the quarter-car) are in `HOST_MODELS` (name -> (config_from_dict,
run_chunk)), filled by `jaxdamper.extensions.register_hosts` (explicitly, in one place; no
module registers itself on import); `SweepConfig.from_dict` and
`jaxdamper.sweep.chunk.run_chunk` hand them on.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from typing import Any, Mapping

import numpy as np

from jaxdamper.batch import STATUS_NONFINITE, sens_name  # noqa: F401 (re-exported)
from jaxdamper.metrics import METRICS, THERMAL_METRICS, check_heated
from jaxdamper.models.registry import ODE_MODELS
from jaxdamper.sweep.cost import predicted_cost, stiffness_ratio

CONFIG_KEYS = ("model", "periods", "input", "metrics", "base", "grid", "sensitivities", "rtol",
               "atol", "max_steps", "chunk_size", "solver", "order",
               "stiff_threshold", "title")
SOLVERS = ("tsit5", "kvaerno5", "auto")
ORDERS = ("cost", "grid")
SWEEP_MODELS = ODE_MODELS  # `jaxdamper.models.registry`
# Sweep models that a host layer provides: name -> (config_from_dict, run_chunk); filled by
# `jaxdamper.extensions.register_hosts` ("quarter-car": the damper in a vehicle,
# docs/vehicle.md), through `register_host_model`.
HOST_MODELS: dict = {}


def register_host_model(name: str, from_dict, run_chunk) -> None:
    """Make the sweep engine hand configs with `model = name` to `from_dict` and their chunks
    to `run_chunk(config, chunk_index)` (`jaxdamper.extensions` calls this)."""
    HOST_MODELS[name] = (from_dict, run_chunk)
DEFAULTS = dict(periods=2.0, input="eq41", metrics=list(METRICS), rtol=1e-5, atol=1e-7,
                max_steps=200_000, chunk_size=128, solver="tsit5",
                order="cost", stiff_threshold=1e6, sensitivities=[], title="")
SPACINGS = ("logspace", "linspace", "values")

# Units of every parameter of docs/models.md §1 (the coordinates of a sweep dataset).
_VALVE_UNITS = dict(m_v="kg", delta="N s/m", k="N/m", x_pre="m", A_v="m^2", d_v="m",
                    alpha="rad", C_v="1", gamma="1/m")
PARAM_UNITS = dict(eta="Pa s", rho="kg/m^3", beta="1/Pa", zeta="1", V="m^3", A="m^2", m="kg",
                   f_c="N", d="m", l="m", c_h="1", d_reb="m", l_reb="m", d_b="m", l_b="m",
                   f_crit="N", backlash="m", p_gas="Pa", A_rod="m^2", V_gas="m^3", n_gas="1",
                   v_f="m/s", eta_T="1", T_ref="K", E_eta="K", k_f="N/m",
                   # docs/models.md §10 (off unless given)
                   e_seat="1", D_c="m", t_c="m", E_c="Pa", p_vap="Pa", p_atm="Pa", C_th="J/K",
                   hA_th="W/K", T_amb="K", T0="K", **_VALVE_UNITS,
                   **{"reb_" + k: v for k, v in _VALVE_UNITS.items()})
LONG_NAMES = dict(energy="energy dissipated over the last input period",
                  force_max="largest force over the last period",
                  force_min="smallest force over the last period",
                  valve_open_fraction="share of the last period with the valve off its seat",
                  valve_openings="valve openings in the last period (chatter measure)",
                  valve_travel_max="largest valve lift in the last period",
                  valve_impacts="landings of a valve on its seat in the last period, "
                                "bounces included",
                  valve_impact_velocity_max="largest closing speed of a valve at a landing",
                  n_steps="accepted solver steps",
                  status="0 = success, 1-13 diffrax result code, 100 = non-finite metric")


def _err(msg: str) -> ValueError:
    return ValueError(msg)


def _number(where: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(f"{where}={v!r} is invalid: must be a number")
    v = float(v)
    if not math.isfinite(v):
        raise _err(f"{where}={v!r} is invalid: must be a finite number")
    return v


def _grid_axis(name: str, spec) -> np.ndarray:
    """Coordinate values of one `[grid]` entry: {logspace|linspace = [lo, hi, n]} or {values}."""
    where = f"grid.{name}"
    if not isinstance(spec, Mapping) or len(spec) != 1 or next(iter(spec)) not in SPACINGS:
        raise _err(f"{where} is invalid: must be one of {{logspace = [lo, hi, n]}}, "
                   f"{{linspace = [lo, hi, n]}}, {{values = [v1, v2, ...]}}")
    kind, val = next(iter(spec.items()))
    if not isinstance(val, list):
        raise _err(f"{where}.{kind}={val!r} is invalid: must be a list")
    if kind == "values":
        if not val:
            raise _err(f"{where}.values is empty: give at least one value")
        return np.array([_number(f"{where}.values[{i}]", v) for i, v in enumerate(val)])
    if len(val) != 3:
        raise _err(f"{where}.{kind}={val!r} is invalid: must be [lo, hi, n]")
    lo, hi = _number(f"{where}.{kind}[0]", val[0]), _number(f"{where}.{kind}[1]", val[1])
    n = val[2]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise _err(f"{where}.{kind} count n={n!r} is invalid: must be an integer >= 1 "
                   f"(an empty grid has no points)")
    from jaxdamper._limits import check_memory

    check_memory(f"{where}.{kind} with n={n}", n * (HOST_BYTES_PER_POINT + 8),
                 "use fewer grid points")
    if kind == "logspace":
        if lo <= 0 or hi <= 0:
            raise _err(f"{where}.logspace bounds [{lo!r}, {hi!r}] are invalid: both must be > 0 "
                       f"(values, not exponents)")
        return np.geomspace(lo, hi, n)
    return np.linspace(lo, hi, n)


def check_metrics(metrics, allowed, what: str = "metric") -> None:
    """`metrics` of a sweep config: a non-empty list of names in `allowed` (one-line error)."""
    if not isinstance(metrics, list) or not metrics:
        raise _err(f"metrics={metrics!r} is invalid: must be a non-empty list of "
                   f"{', '.join(allowed)}")
    for m in metrics:
        if m not in allowed:
            raise _err(f"unknown {what} {m!r}: allowed are {', '.join(allowed)}")
    dup = next((m for i, m in enumerate(metrics) if m in metrics[:i]), None)
    if dup is not None:
        raise _err(f"metrics lists {dup!r} twice: give each metric once")


def check_base(base, check_key=None) -> None:
    """`[base]` of a sweep config: a flat table of name = value; `check_key(name, value)`
    checks each entry further (raising the one-line error itself)."""
    if not isinstance(base, Mapping):
        raise _err("[base] must be a table of name = value")
    for k, v in base.items():
        if isinstance(v, Mapping):
            raise _err(f"base.{k} is a table: [base] must be flat name = value")
        if check_key is not None:
            check_key(k, v)


def parse_grid(grid, allowed, base, check, example: str):
    """The `[grid]` table of a sweep config as `(dims, coords)`: every name in `allowed` and
    not also in `[base]`, every axis parsed by `_grid_axis`, and both ends of it checked by
    `check(name, value)` (which raises `ValueError` for a value out of its physical range).
    Shared by the damper's and the quarter-car's sweep configs."""
    if not isinstance(grid, Mapping) or not grid:
        raise _err(f"[grid] is missing or empty: give at least one parameter, e.g. {example}")
    dims, coords = [], []
    for name, spec in grid.items():
        if name not in allowed:
            raise _err(f"unknown parameter {name!r} in [grid]: allowed names are "
                       f"{', '.join(allowed)}")
        if name in base:
            raise _err(f"parameter {name!r} is both in [base] and [grid]: keep one")
        vals = _grid_axis(name, spec)
        for v in (vals.min(), vals.max()):
            try:
                check(name, float(v))
            except ValueError as e:
                raise _err(f"grid.{name}: {e}") from None
        dims.append(name)
        coords.append(vals)
    return dims, coords


def check_run_settings(cfg: Mapping) -> tuple:
    """The solve settings of a sweep config (the damper's, the quarter-car's, the force-driven
    hosts'): `rtol`, `atol` (numbers, `solve._check_tolerances`), `max_steps` and
    `chunk_size` (integers >= 1), `solver` (`SOLVERS`), `order` (`ORDERS`); one-line errors.
    **Returns:** (rtol, atol, {max_steps, chunk_size})."""
    from jaxdamper.solve import _check_tolerances

    rtol, atol = _number("rtol", cfg["rtol"]), _number("atol", cfg["atol"])
    _check_tolerances(rtol, atol)
    ints = {}
    for key, lo in (("max_steps", 1), ("chunk_size", 1)):
        v = cfg[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise _err(f"{key}={v!r} is invalid: must be an integer >= {lo}")
        ints[key] = v
    if cfg["solver"] not in SOLVERS:
        raise _err(f"solver={cfg['solver']!r} is invalid: allowed are {', '.join(SOLVERS)}")
    if cfg["order"] not in ORDERS:
        raise _err(f"order={cfg['order']!r} is invalid: allowed are {', '.join(ORDERS)}")
    return rtol, atol, ints


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """A validated sweep definition (see `sweeps/*.toml` and the README).

    **Attributes:** `model` (an ODE model name), `periods` of the input (the last is measured),
    `input` spec (`eq41`, `sine:A:OMEGA`, `csv:PATH`), `metrics` (names from
    `jaxdamper.metrics.METRICS`), `base` fixed parameters (SI), `dims` grid parameter names in
    order, `coords` their values (tuple of 1-D arrays), `sensitivities` parameter names for
    forward-mode derivatives, solver settings `rtol`, `atol`, `max_steps`,
    `solver` (`tsit5`, `kvaerno5`, `auto`), `order` (`cost` or `grid`), `chunk_size`,
    `stiff_threshold` (for `auto`: periods·t_period/T above which Kvaerno5 is used).
    """

    model: str
    periods: float
    input: str
    metrics: tuple
    base: tuple  # ((name, value), ...)
    dims: tuple
    coords: tuple
    sensitivities: tuple
    rtol: float
    atol: float
    max_steps: int
    chunk_size: int
    solver: str
    order: str
    stiff_threshold: float
    title: str = ""

    # ---- construction -----------------------------------------------------------------
    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> "SweepConfig":
        """Validate a parsed TOML mapping; bad input raises `ValueError` with one line."""
        from jaxdamper.params import ALL_NAMES, params_from_mapping

        if not isinstance(d, Mapping):
            raise _err("sweep config must be a TOML table")
        model = d.get("model", "full")
        if not isinstance(model, str):
            raise _err(f"model={model!r} is invalid: must be one of "
                       f"{', '.join(SWEEP_MODELS + tuple(HOST_MODELS))}")
        if model in HOST_MODELS:
            return HOST_MODELS[model][0](d)
        from jaxdamper.toml_io import drop_deprecated

        d = drop_deprecated(d, "sweep config")
        unknown = [k for k in d if k not in CONFIG_KEYS]
        if unknown:
            raise _err(f"unknown sweep key {unknown[0]!r}: allowed keys are "
                       f"{', '.join(CONFIG_KEYS)}")
        cfg = {**DEFAULTS, **d}
        model = cfg.get("model", "full")
        if model not in SWEEP_MODELS:
            raise _err(f"model={model!r} is invalid: allowed are "
                       f"{', '.join(SWEEP_MODELS + tuple(HOST_MODELS))}")
        periods = _number("periods", cfg["periods"])
        if periods < 1:
            raise _err(f"periods={periods!r} is invalid: must be >= 1 (the last period is "
                       f"measured)")
        if not isinstance(cfg["input"], str):
            raise _err(f"input={cfg['input']!r} is invalid: must be a string like eq41")
        from jaxdamper.inputs import parse_input
        from jaxdamper.toml_io import refuse_compressed

        if cfg["input"].startswith("csv:"):
            refuse_compressed(cfg["input"][4:], "input")
        parse_input(cfg["input"])  # raises a one-line ValueError if malformed
        metrics = cfg["metrics"]
        check_metrics(metrics, METRICS + THERMAL_METRICS)
        base = cfg.get("base", {})
        check_base(base)
        base_params = params_from_mapping(base)  # validates names and values
        dims, coords = parse_grid(cfg.get("grid"), ALL_NAMES, base,
                                  lambda n, v: base_params.replace(**{n: v}),
                                  "beta = { logspace = [1e-10, 1e-8, 10] }")
        check_heated(metrics, base_params.has_heating or "C_th" in dims,
                     give="in [base] or [grid]")
        sens = cfg["sensitivities"]
        if not isinstance(sens, list):
            raise _err(f"sensitivities={sens!r} is invalid: must be a list of parameter names")
        for s in sens:
            if s not in ALL_NAMES:
                raise _err(f"unknown parameter {s!r} in sensitivities: allowed names are "
                           f"{', '.join(ALL_NAMES)}")
            if s.startswith("reb_") or (getattr(base_params, s, 0) is None and s not in dims):
                raise _err(f"sensitivity to {s!r} is not supported: it has no value in the "
                           f"reference set; set it in [base] or [grid]")
        if len(set(sens)) != len(sens):
            raise _err("sensitivities lists a parameter twice")
        rtol, atol, ints = check_run_settings(cfg)
        thr = _number("stiff_threshold", cfg["stiff_threshold"])
        shape = tuple(len(c) for c in coords)
        n_points = math.prod(shape)
        # a chunk never holds more points than the grid (chunk_size = 1e9 on 12 points is 12)
        ints["chunk_size"] = min(ints["chunk_size"], n_points)
        check_sizes(shape, ints["chunk_size"], len(sens))
        return SweepConfig(model=model, periods=periods, input=cfg["input"],
                           metrics=tuple(metrics),
                           base=tuple((k, float(v)) for k, v in base.items()),
                           dims=tuple(dims), coords=tuple(coords), sensitivities=tuple(sens),
                           rtol=rtol, atol=atol, solver=cfg["solver"], order=cfg["order"],
                           stiff_threshold=thr, title=str(cfg["title"]), **ints)

    # ---- shape ------------------------------------------------------------------------
    @property
    def shape(self) -> tuple:
        return tuple(len(c) for c in self.coords)

    @property
    def n_points(self) -> int:
        return int(np.prod(self.shape))

    @property
    def n_chunks(self) -> int:
        return -(-self.n_points // self.chunk_size)

    @property
    def variables(self) -> tuple:
        """Names of the data variables, in dataset order."""
        sens = tuple(sens_name(m, p) for p in self.sensitivities for m in self.metrics)
        return self.metrics + sens + ("n_steps", "status")

    def to_dict(self) -> dict:
        """The config as a plain (JSON/TOML-able) mapping; `from_dict` round-trips it."""
        grid = {n: {"values": [float(v) for v in c]} for n, c in zip(self.dims, self.coords)}
        return dict(model=self.model, periods=self.periods, input=self.input,
                    metrics=list(self.metrics), base=dict(self.base), grid=grid,
                    sensitivities=list(self.sensitivities), rtol=self.rtol, atol=self.atol,
                    max_steps=self.max_steps, chunk_size=self.chunk_size, solver=self.solver,
                    order=self.order,
                    stiff_threshold=self.stiff_threshold, title=self.title)

    @functools.cached_property
    def digest(self) -> str:
        """Hash of everything that determines the values (a resumed store must match it): the
        config without its title and chunk size (neither changes a value), plus the content
        of a `csv:` input file (editing the file changes the sweep)."""
        return self.digest_with()

    def digest_with(self, **legacy) -> str:
        """The digest with `legacy` keys added to the config, as a store written by an older
        version hashed them (`n_per_period`, which changed no value either: a store written
        before it was deprecated resumes, `storage.check_resumable`)."""
        d = self.to_dict()
        d.pop("title")
        d.pop("chunk_size", None)
        d.update(legacy)
        content = input_content_digest(self.input)
        if content is not None:
            d["input_sha256"] = content
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    # ---- derived objects --------------------------------------------------------------
    def base_params(self):
        from jaxdamper.params import params_from_mapping

        return params_from_mapping(dict(self.base))

    def drive(self):
        from jaxdamper.inputs import parse_input

        return parse_input(self.input)

    @functools.cached_property
    def order_index(self) -> np.ndarray:
        """Flat (C-order) grid indices in compute order: chunk i is `order_index[i*cs:(i+1)*cs]`."""
        if self.order == "grid":
            return np.arange(self.n_points)
        # costliest first: with several workers the cheap chunks fill in at the end
        # (longest-processing-time-first scheduling), so no worker is left with a slow tail
        return np.argsort(-self.point_costs(), kind="stable")

    def point_costs(self) -> np.ndarray:
        """`predicted_cost` of every grid point (flat, C order), on the host in float64."""
        cols = self.flat_columns(np.arange(self.n_points))
        return predicted_cost(self.base_params(), cols, self.periods, self.drive().period)

    def flat_columns(self, flat: np.ndarray) -> dict:
        """Grid values of flat indices `flat`: {name: array like flat}."""
        idx = np.unravel_index(np.asarray(flat), self.shape)
        return {n: c[i] for n, c, i in zip(self.dims, self.coords, idx)}

    def chunk_points(self, chunk_index: int) -> np.ndarray:
        """Flat grid indices of the points of chunk `chunk_index`."""
        if not (0 <= chunk_index < self.n_chunks):
            raise _err(f"chunk index {chunk_index} is out of range: 0..{self.n_chunks - 1}")
        cs = self.chunk_size
        return self.order_index[chunk_index * cs:(chunk_index + 1) * cs]

    def chunk_solver(self, chunk_index: int) -> str:
        """Solver name for a chunk: the configured one, or for `auto` Kvaerno5 when the chunk's
        stiffest point has more than `stiff_threshold` pressure time scales T in the run."""
        if self.solver != "auto":
            return self.solver
        cols = self.flat_columns(self.chunk_points(chunk_index))
        ratio = stiffness_ratio(self.base_params(), cols, self.periods, self.drive().period)
        return "kvaerno5" if float(np.max(ratio)) > self.stiff_threshold else "tsit5"


# Memory a sweep holds per grid point on the host (the cost order, the grid columns and
# their temporaries, the store's index, finalize's buffers) and per chunk point inside the
# solve (the solver's stages, its dense output and the monitor's values, and the tangents of
# the sensitivities; nothing is saved on a grid): generous upper bounds, see
# `jaxdamper._limits`.
HOST_BYTES_PER_POINT = 8 * 24


def _chunk_point_bytes(n_sens: int) -> int:
    return 8 * 32 * 64 * (1 + n_sens)


def check_sizes(shape: tuple, chunk_size: int, n_sens: int) -> None:
    """Refuse, with one line saying how much memory it needs, a grid or chunk too large for
    this machine (before anything is allocated)."""
    from jaxdamper._limits import check_memory

    n = math.prod(shape)
    check_memory(f"a grid of {n} points ({' x '.join(map(str, shape))})",
                 n * (HOST_BYTES_PER_POINT + 8 * len(shape)),
                 "use fewer grid points or split the sweep into several configs")
    check_memory(f"chunk_size={chunk_size} (with {n_sens} sensitivities)",
                 chunk_size * _chunk_point_bytes(n_sens),
                 "use a smaller chunk_size")


def input_content_digest(spec) -> "str | None":
    """SHA-256 of the file of a `csv:PATH` input (None for other inputs or a file that cannot
    be read: reading it reports that)."""
    if not (isinstance(spec, str) and spec.startswith("csv:")):
        return None
    try:
        with open(spec[4:], "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()
    except OSError:
        return None


def load_config(path: str) -> SweepConfig:
    """Read and validate a sweep TOML file."""
    from jaxdamper.toml_io import read_toml

    d = read_toml(path)
    try:
        return SweepConfig.from_dict(d)
    except ValueError as e:
        raise _err(f"{path}: {e}") from None



@functools.lru_cache(maxsize=4)
def config_from_json(text: str) -> SweepConfig:
    """`SweepConfig.from_dict` of JSON text (of `to_dict`), parsed once per process: how a
    worker process (local pool or Dask) receives its sweep."""
    return SweepConfig.from_dict(json.loads(text))
