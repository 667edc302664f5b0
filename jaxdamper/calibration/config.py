"""The fit configuration (`jaxdamper fit --config FIT.toml`), read by `jaxdamper.toml_io`.

```toml
model = "quasi-static-valve"        # or full, compressible, valve-flow
free = ["d", "beta", "x_pre"]       # default: DEFAULT_FREE[model]
separate_valves = true              # compression and rebound valves (reb_* names)
starts = 4                          # start points screened; `refine` best iterated by LM
refine = 2
max_iter = 40
rtol = 1e-6
atol = 1e-8
[params]                            # start values of free and values of fixed parameters (SI)
A = 4.9e-4
[bounds]                            # log-scale boxes of free parameters
d = [1e-4, 5e-3]
[recording]                         # read_recording keys for every recording
skip_cycles = 1
[recordings."run_150psi.csv"]       # per recording (file name): same keys, plus `set`
set = { p_gas = 1.034e6 }
```
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from typing import Optional

from jaxdamper.calibration.recording import check_recording_config
from jaxdamper.models.registry import COMPLIANCE_LAWS, FRICTION_LAWS
from jaxdamper.params import Params
from jaxdamper.toml_io import ConfigError, read_toml, reject_unknown

__all__ = ["FitConfig", "load_fit_config", "DYNO_START", "LOG_ROD", "recording_config_for", "PSI"]

TOP_KEYS = ("model", "free", "separate_valves", "starts", "refine", "max_iter", "rtol", "atol",
            "seed", "params", "bounds", "recording", "recordings", "adjusters", "sample_every",
            "max_cycles", "friction", "weighting", "ftol", "compliance",
            "valve", "measured", "adjuster_starts", "stage_cycles", "load_cell_zero")
LOG_KEYS_INFO = ("speed", "cycles", "note", "run", "date", "temperature")
PSI = 6894.757293168  # Pa

# Start values for a small dyno damper (~100–600 N at 0.15 m/s; the paper's reference set is
# sized for ~20 kN): a 25 mm piston, 25 cm³ chambers, a ~1 mm bleed orifice, a soft valve whose
# preload opens at a few hundred newtons, an 8 mm rod on a 20 cm³ gas reservoir, an oil column
# made soft by entrained air and hose/rig compliance (β 30× the paper's). docs/calibration.md.
# A test log's rod section when the config names neither `free` nor `measured` (docs §17–§18):
# held, as geometry, at the section of a 7.2 mm rod, the shared log's damper (its full-data
# `air` fit, §14); a damper with another rod gives its own, [params] A_rod = ...
LOG_ROD = 4.08e-5
DYNO_START = dict(A=4.9e-4, V=2.5e-5, d=0.9e-3, beta=5e-8, k=2.0e4, x_pre=2.0e-3, A_v=4.9e-5,
                  d_v=5e-3, gamma=4.0e3, m_v=2e-3, delta=5.0, V_gas=2.0e-5, n_gas=1.0,
                  A_rod=5.0e-5, f_c=10.0)


@dataclasses.dataclass
class FitConfig:
    model: str = "quasi-static-valve"
    free: Optional[tuple] = None
    separate_valves: Optional[bool] = None
    starts: int = 4
    refine: Optional[int] = None  # None: 2, or 1 in a two-stage log fit's first stage (§18)
    max_iter: int = 40
    rtol: float = 1e-6
    atol: float = 1e-8
    seed: int = 0
    params: dict = dataclasses.field(default_factory=dict)
    bounds: dict = dataclasses.field(default_factory=dict)
    recording: dict = dataclasses.field(default_factory=dict)
    recordings: dict = dataclasses.field(default_factory=dict)
    adjusters: dict = dataclasses.field(default_factory=dict)
    sample_every: int = 1
    max_cycles: Optional[float] = None
    friction: Optional[str] = None  # None: "tanh", "dahl" for a test log (docs §10)
    weighting: Optional[str] = None
    ftol: Optional[float] = None
    compliance: Optional[str] = None  # None: "constant"; "air": entrained air (docs §13)
    valve: str = "static"  # "lag": delta/k (§14); "hysteresis", "progressive" (§15)
    measured: tuple = ()  # parameters held at their [params] value, never fitted (docs §14)
    adjuster_starts: dict = dataclasses.field(default_factory=dict)  # c_<adjuster> (docs §18)
    stage_cycles: Optional[float] = None  # None: 3 for a test log, 0 (one stage) otherwise (§18)
    load_cell_zero: Optional[str] = None  # "fitted": one per recording (docs §21), or "none"
    source: Optional[str] = None

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["free"] = list(self.free) if self.free is not None else None
        return d


def _int(path, name, v, lo):
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ConfigError(f"{path}: {name}={v!r}: must be an integer >= {lo}")
    return v


def _tol(path, name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < 1):
        raise ConfigError(f"{path}: {name}={v!r}: must be a number in (0, 1)")
    return float(v)


def load_fit_config(path: Optional[str]) -> FitConfig:
    """Read and check a fit TOML (keys above); `None` gives the defaults."""
    if path is None:
        return FitConfig()
    raw = read_toml(path)
    reject_unknown(path, raw, TOP_KEYS, "key")
    cfg = FitConfig(source=os.path.abspath(path))
    from jaxdamper.calibration.fit import FIT_MODELS

    if "model" in raw:
        if raw["model"] not in FIT_MODELS:
            raise ConfigError(f"{path}: model={raw['model']!r}: allowed are "
                              f"{', '.join(FIT_MODELS)}")
        cfg.model = raw["model"]
    if "free" in raw:
        if not (isinstance(raw["free"], list) and all(isinstance(n, str) for n in raw["free"])):
            raise ConfigError(f"{path}: free must be a list of parameter names")
        cfg.free = tuple(raw["free"])
    if "separate_valves" in raw:
        if not isinstance(raw["separate_valves"], bool):
            raise ConfigError(f"{path}: separate_valves must be true or false")
        cfg.separate_valves = raw["separate_valves"]
    for name, lo in (("starts", 1), ("refine", 1), ("max_iter", 1), ("seed", 0),
                     ("sample_every", 1)):
        if name in raw:
            setattr(cfg, name, _int(path, name, raw[name], lo))
    from jaxdamper.calibration.fit import MAX_SAMPLE_EVERY, MAX_STARTS

    for name, hi in (("starts", MAX_STARTS), ("sample_every", MAX_SAMPLE_EVERY)):
        if getattr(cfg, name) > hi:
            raise ConfigError(f"{path}: {name}={getattr(cfg, name)!r}: must be an integer from 1 "
                              f"to {hi}")
    if "max_cycles" in raw:
        v = raw["max_cycles"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 1e6:
            raise ConfigError(f"{path}: max_cycles={v!r}: must be a number > 0")
        cfg.max_cycles = float(v)
    if "friction" in raw:
        if raw["friction"] not in FRICTION_LAWS:
            raise ConfigError(f"{path}: friction={raw['friction']!r}: allowed are \"tanh\" "
                              "(smoothed sign), \"dahl\" (presliding), \"dahl_p\" (presliding, "
                              "pressure-loaded seal), \"dahl_r\" (presliding, relaxing lip)")
        cfg.friction = raw["friction"]
    if "compliance" in raw:
        if raw["compliance"] not in COMPLIANCE_LAWS:
            raise ConfigError(f"{path}: compliance={raw['compliance']!r}: allowed are "
                              "\"constant\", \"air\" (entrained air, beta ~ 1/p^2), "
                              "\"air_m\" (beta ~ 1/p^m_air)")
        cfg.compliance = raw["compliance"]
    if "valve" in raw:
        if raw["valve"] not in ("static", "lag", "hysteresis", "progressive"):
            raise ConfigError(f"{path}: valve={raw['valve']!r}: allowed are \"static\" (the "
                              "valve at its static lift), \"lag\" (lift lags by delta/k), "
                              "\"hysteresis\" (opens p_hys above, recloses p_hys below), "
                              "\"progressive\" (a knee 2 p_knee wide)")
        cfg.valve = raw["valve"]
    if "weighting" in raw:
        if raw["weighting"] not in ("samples", "recordings"):
            raise ConfigError(f"{path}: weighting={raw['weighting']!r}: allowed are \"samples\", "
                              "\"recordings\"")
        cfg.weighting = raw["weighting"]
    if "load_cell_zero" in raw:
        if raw["load_cell_zero"] not in ("none", "fitted"):
            raise ConfigError(f"{path}: load_cell_zero={raw['load_cell_zero']!r}: allowed are "
                              "\"none\" (the recorded force as it is), \"fitted\" (one zero per "
                              "recording)")
        cfg.load_cell_zero = raw["load_cell_zero"]
    if "ftol" in raw:
        cfg.ftol = _tol(path, "ftol", raw["ftol"])
    if "adjusters" in raw:
        cfg.adjusters = check_adjusters_table(raw["adjusters"], f"{path}: [adjusters]")
    for name in ("rtol", "atol"):
        if name in raw:
            setattr(cfg, name, _tol(path, name, raw[name]))
    for table in ("params", "bounds", "recording", "recordings"):
        if table in raw and not isinstance(raw[table], dict):
            raise ConfigError(f"{path}: [{table}] must be a table")
    cfg.params = dict(raw.get("params", {}))
    for k, v in cfg.params.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{path}: [params] {k}={v!r}: must be a number")
    for k, v in raw.get("bounds", {}).items():
        if not (isinstance(v, list) and len(v) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
                and 0 < v[0] < v[1] and math.isfinite(v[1])):
            raise ConfigError(f"{path}: [bounds] {k}={v!r}: must be [lo, hi] with 0 < lo < hi")
        cfg.bounds[k] = (float(v[0]), float(v[1]))
    if "measured" in raw:
        m = raw["measured"]
        if not (isinstance(m, list) and all(isinstance(n, str) for n in m)):
            raise ConfigError(f"{path}: measured must be a list of parameter names")
        for n in m:
            if n not in cfg.params:
                raise ConfigError(f"{path}: measured parameter {n!r} has no value: give it in "
                                  f"[params] ({n} = ...)")
            if cfg.free is not None and n in cfg.free:
                raise ConfigError(f"{path}: {n!r} is both measured and free: leave it out of "
                                  "free")
        cfg.measured = tuple(m)
    if "stage_cycles" in raw:
        v = raw["stage_cycles"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1e6:
            raise ConfigError(f"{path}: stage_cycles={v!r}: must be a number >= 0 (0: one stage)")
        cfg.stage_cycles = float(v)
    if "adjuster_starts" in raw:
        cfg.adjuster_starts = check_adjuster_starts(raw["adjuster_starts"],
                                                    f"{path}: [adjuster_starts]")
    cfg.recording = check_recording_config(raw.get("recording", {}), f"{path}: [recording]")
    for name, table in raw.get("recordings", {}).items():
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: [recordings.{name!r}] must be a table")
        cfg.recordings[name] = check_recording_config(table, f"{path}: [recordings.{name!r}]")
    return cfg


def check_adjuster_starts(table, where: str) -> dict:
    """`[adjuster_starts] c_hsc = 0.63 …`: start values of adjuster coefficients, named as
    fit.json names them in `free` (c_<adjuster>, or c_<adjuster>_<parameter> for an adjuster
    that moves several), so that a second fit starts where a first ended (docs/calibration.md
    §18). Finite numbers; whether each name is a coefficient of the log's adjuster model is
    checked once the log is read (`check_coef_start`)."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table c_<adjuster> = number")
    out = {}
    for name, v in table.items():
        if not re.fullmatch(r"c_[A-Za-z0-9_]+", name):
            raise ConfigError(f"{where} {name!r}: not an adjuster coefficient's name (fit.json "
                              "names them c_<adjuster>, e.g. c_hsc)")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{where} {name}={v!r}: must be a finite number")
        out[name] = float(v)
    return out


def check_adjusters_table(table, where: str) -> dict:
    """`[adjusters] name = {parameter = "d", law = "exp"}` (or a list of such tables: the
    adjuster moves each): name → [(parameter, law), …]."""
    from jaxdamper.calibration.adjusters import LAWS
    from jaxdamper.params import ALL_NAMES

    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table name = {{parameter = ..., law = ...}}")
    out = {}
    for name, specs in table.items():
        specs = specs if isinstance(specs, list) else [specs]
        out[name] = []
        for spec in specs:
            if not isinstance(spec, dict):
                raise ConfigError(f"{where} {name}: must be a table {{parameter = ..., law = "
                                  "...}} or a list of them")
            reject_unknown(where, spec, ("parameter", "law"), "key", f" of adjuster {name!r}")
            par = spec.get("parameter")
            law = spec.get("law", "exp")
            if par not in ALL_NAMES:
                raise ConfigError(f"{where} {name}: parameter={par!r} is not a parameter name")
            if law not in LAWS:
                raise ConfigError(f"{where} {name}: law={law!r}: allowed are {', '.join(LAWS)}")
            out[name].append((par, law))
    return out


@dataclasses.dataclass
class LogEntry:
    """One `[[recording]]` of a test log: the file (absolute), its gas pressure (or None), its
    adjuster positions and the informational keys."""

    file: str
    p_gas: Optional[float]
    positions: dict
    info: dict


def load_test_log(path: str, adjuster_names=None) -> list:
    """Read a test log TOML (`[[recording]]` tables with `file` relative to the log, `p_gas`
    [Pa], adjuster positions `hsc`, `hsr`, `lsc`, `lsr` or the names in `adjuster_names`, and
    informational keys). Every file must exist; every entry must give the same adjusters."""
    from jaxdamper.calibration.adjusters import ADJUSTERS

    raw = read_toml(path)
    names = tuple(ADJUSTERS) + tuple(n for n in (adjuster_names or ()) if n not in ADJUSTERS)
    reject_unknown(path, raw, ("recording",), "key")
    entries = raw.get("recording")
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict)
                                                                for e in entries):
        raise ConfigError(f"{path}: a test log needs [[recording]] tables (one per run)")
    folder = os.path.dirname(os.path.abspath(path))
    out = []
    for i, e in enumerate(entries):
        where = f"{path}: [[recording]] {i + 1}"
        reject_unknown(where, e, ("file", "p_gas") + names + LOG_KEYS_INFO, "key")
        f = e.get("file")
        if not isinstance(f, str) or not f:
            raise ConfigError(f"{where}: file = \"...\" (relative to the log) is required")
        full = os.path.normpath(os.path.join(folder, f))
        if not os.path.isfile(full):
            raise ConfigError(f"{where}: file {f!r} not found (looked for {full!r})")
        pg = e.get("p_gas")
        if pg is not None and (isinstance(pg, bool) or not isinstance(pg, (int, float))
                               or not (math.isfinite(pg) and pg >= 0)):
            raise ConfigError(f"{where}: p_gas={pg!r}: must be a finite number >= 0 (Pa, gauge)")
        pos = {}
        for n in names:
            if n in e:
                v = e[n]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"{where}: {n}={v!r}: an adjuster position must be a "
                                      "finite number")
                pos[n] = float(v)
        out.append(LogEntry(file=full, p_gas=None if pg is None else float(pg), positions=pos,
                            info={k: e[k] for k in LOG_KEYS_INFO if k in e}))
    first = set(out[0].positions)
    for i, e in enumerate(out[1:], 2):
        if set(e.positions) != first:
            diff = sorted(first ^ set(e.positions))[0]
            raise ConfigError(f"{path}: [[recording]] {i} and 1 differ in adjuster {diff!r}: "
                              "every run of a log must give the same adjusters")
    seen = set()
    for e in out:
        if e.file in seen:
            raise ConfigError(f"{path}: file {os.path.basename(e.file)!r} appears twice")
        seen.add(e.file)
    return out


def recording_config_for(cfg: FitConfig, path: str, gas_from_name: bool = True) -> dict:
    """The `[recording]` keys for one file: the common table, then its own table (by file
    name); a `NNNpsi` in the file name sets its `p_gas` (the rig logs the gas pressure per run)
    unless the config sets it, for this run or in `[params]`, or `gas_from_name` is False
    (the caller's `--set p_gas=…` is explicit)."""
    out = dict(cfg.recording)
    own = cfg.recordings.get(os.path.basename(path), cfg.recordings.get(path, {}))
    out.update({k: v for k, v in own.items() if k != "set"})
    st = dict(cfg.recording.get("set", {}))
    st.update(own.get("set", {}))
    if "p_gas" not in st and "p_gas" not in cfg.params and gas_from_name:
        p = gas_pressure_from_name(path)
        if p is not None:
            st["p_gas"] = p
    out["set"] = st
    return out


def gas_pressure_from_name(path: str) -> Optional[float]:
    """p_gas [Pa, gauge] from a `…_100psi.csv` / `…_6.9bar.csv` file name, else None."""
    name = os.path.basename(path).lower()
    m = re.search(r"(?<![0-9.])(\d+(?:\.\d+)?)\s*psi", name)
    if m:
        return float(m.group(1)) * PSI
    m = re.search(r"(?<![0-9.])(\d+(?:\.\d+)?)\s*bar", name)
    if m:
        return float(m.group(1)) * 1e5
    return None


def start_params(cfg: FitConfig, set_pairs: Optional[dict] = None) -> Params:
    """Reference set (§4) ← DYNO_START ← [params] ← --set."""
    from jaxdamper.params import params_from_mapping

    values = dict(DYNO_START)
    values.update(cfg.params)
    values.update(set_pairs or {})
    return params_from_mapping(values)
