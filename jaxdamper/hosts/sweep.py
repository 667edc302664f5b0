"""`model = "drop-test"` and `model = "storey"` for sweeps: a force-driven host (docs/models.md
§10) over a grid of host *and* damper parameters, into the sweep engine's labelled zarr store.

The sweep engine (`jaxdamper.sweep`) hands a config whose `model` is a host's to
`HostSweepConfig.from_dict` and a chunk of it to `run_host_chunk` (`jaxdamper.extensions`
registers both); everything else (chunking, cost order, worker processes, the store, resume,
Dask) is the engine's. One module for both hosts, parametrised by `engine.HOST_SPECS`.

Config keys beyond the damper sweep's: `damper_model` (default `full`, an ODE model),
`t_end` [s] (the drop test: default 0.6 s; the storey: default the record's duration, needed
for a force), and `input`, the storey's drive (`engine.parse_drive`: `csv:PATH`,
`kanai-tajimi[:PGA[:SEED[:DURATION]]]`, `force-sine:F0_N:OMEGA_RAD_S`; the drop test has none).
Metrics: the host's (`engine.DROP_METRICS`, `engine.STOREY_METRICS`), taken from the
integration, plus `n_steps` and `status`. `periods` and `stiff_threshold` do not apply.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

from jaxdamper.hosts.engine import (
    check_damper_model,
    check_drive,
    host_base_values,
    host_kernel,
    host_names,
    host_spec,
    is_separate,
    kernel_inputs,
)
from jaxdamper.sweep.config import SweepConfig

__all__ = ["HostSweepConfig", "run_host_chunk", "HOST_CONFIG_KEYS"]

HOST_CONFIG_KEYS = ("model", "damper_model", "input", "t_end", "metrics", "base", "grid",
                    "sensitivities", "rtol", "atol", "max_steps", "chunk_size", "solver",
                    "order", "title", "periods", "stiff_threshold")
HOST_DEFAULTS = dict(damper_model="full", input=None, t_end=None, rtol=1e-6, atol=1e-8,
                     max_steps=200_000, chunk_size=32, solver="tsit5", order="cost",
                     sensitivities=[], title="")


@dataclasses.dataclass(frozen=True)
class HostSweepConfig(SweepConfig):
    """A validated host sweep (module docstring): the engine's fields, plus `damper_model`
    and `t_end` (resolved: the storey's record duration when not given). `input` is the
    storey's drive ("" for the drop test)."""

    damper_model: str = "full"
    t_end: float = 0.6

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> "HostSweepConfig":
        from jaxdamper.sweep.config import (
            _number,
            check_base,
            check_metrics,
            check_run_settings,
            check_sizes,
            parse_grid,
        )
        from jaxdamper.toml_io import drop_deprecated

        if not isinstance(d, Mapping):
            raise ValueError("sweep config must be a TOML table")
        name = d.get("model")
        spec = host_spec(name)
        d = drop_deprecated(d, f"{name} sweep config")
        unknown = [k for k in d if k not in HOST_CONFIG_KEYS]
        if unknown:
            raise ValueError(f"unknown {name} sweep key {unknown[0]!r}: allowed keys are "
                             f"{', '.join(HOST_CONFIG_KEYS)}")
        cfg = {**HOST_DEFAULTS, "metrics": list(spec.metrics), **d}
        dm = check_damper_model(name, cfg["damper_model"])
        inp = cfg["input"]
        if inp is not None and not isinstance(inp, str):
            raise ValueError(f"input={inp!r} is invalid: must be a string like "
                             "kanai-tajimi:3.0:0:10")
        t_end = check_drive(name, inp, cfg["t_end"])
        metrics = cfg["metrics"]
        check_metrics(metrics, spec.allowed_metrics, f"{name} metric")
        base = cfg.get("base", {})
        allowed = host_names(name)

        def check_key(k, v):
            if k not in allowed:
                raise ValueError(f"unknown parameter {k!r} in [base]: allowed names are "
                                 f"{', '.join(allowed)}")
            _number(f"base.{k}", v)

        check_base(base, check_key)
        from jaxdamper.hosts.engine import build_host

        hp0, p0 = build_host(name, {k: float(v) for k, v in base.items()})
        dims, coords = parse_grid(cfg.get("grid"), allowed, base,
                                  lambda n, v: build_host(name, {**dict(base), n: v}),
                                  "d = { linspace = [1e-3, 3e-3, 5] }")
        from jaxdamper.hosts.engine import check_host_metrics

        check_host_metrics(name, metrics, "C_th" in base or "C_th" in dims)
        sens = cfg["sensitivities"]
        if not isinstance(sens, list):
            raise ValueError(f"sensitivities={sens!r} is invalid: must be a list of parameter "
                             "names")
        for s in sens:
            if s not in allowed or s.startswith("reb_"):
                raise ValueError(f"sensitivity to {s!r} is not supported: allowed are "
                                 + ", ".join(n for n in allowed if not n.startswith("reb_")))
            if s not in spec.fields and getattr(p0, s, 0) is None and s not in dims:
                raise ValueError(f"sensitivity to {s!r} is not supported: it has no value in "
                                 "the reference set; set it in [base] or [grid]")
        if len(set(sens)) != len(sens):
            raise ValueError("sensitivities lists a parameter twice")
        rtol, atol, ints = check_run_settings(cfg)
        shape = tuple(len(c) for c in coords)
        ints["chunk_size"] = min(ints["chunk_size"], int(np.prod(shape)))
        check_sizes(shape, ints["chunk_size"], len(sens))
        return HostSweepConfig(
            model=name, periods=1.0, input=inp or "", metrics=tuple(metrics),
            base=tuple((k, float(v)) for k, v in base.items()), dims=tuple(dims),
            coords=tuple(coords), sensitivities=tuple(sens), rtol=rtol, atol=atol,
            solver=cfg["solver"], order=cfg["order"], stiff_threshold=1e6,
            title=str(cfg["title"]), damper_model=dm, t_end=t_end, **ints)

    def to_dict(self) -> dict:
        grid = {n: {"values": [float(v) for v in c]} for n, c in zip(self.dims, self.coords)}
        out = dict(model=self.model, damper_model=self.damper_model, t_end=self.t_end,
                   metrics=list(self.metrics), base=dict(self.base), grid=grid,
                   sensitivities=list(self.sensitivities), rtol=self.rtol, atol=self.atol,
                   max_steps=self.max_steps, chunk_size=self.chunk_size, solver=self.solver,
                   order=self.order, title=self.title)
        if self.input:
            out["input"] = self.input
        return out

    @property
    def param_units(self) -> dict:
        """The host's parameters' units (the store's coordinates; `sweep.storage.finalize`)."""
        return dict(host_spec(self.model).units)

    @property
    def metric_units(self) -> dict:
        """The host's metrics' units (the store's variables)."""
        return dict(host_spec(self.model).metric_units)

    # the damper's Params (host names removed), for code that asks
    def base_params(self):
        from jaxdamper.hosts.engine import build_host

        return build_host(self.model, dict(self.base))[1]

    def host_params(self):
        from jaxdamper.hosts.engine import build_host

        return build_host(self.model, dict(self.base))[0]

    def drive(self):
        from jaxdamper.hosts.engine import parse_drive

        return parse_drive(self.model, self.input or None)

    def point_costs(self) -> np.ndarray:
        """Sort key ~ explicit-solver work, the quarter-car's form with the host's load: a
        valve that stays open is stepped at its own stiff rate, so the cost grows with the
        load relative to the blow-off force A·k·x_pre/A_v. The load: the drop test's
        M·(g + v_sink·√(k_t/(M + m_w))) (the tyre's impact), the storey's mass times the
        record's peak acceleration, or the force amplitude. A heuristic (the order only
        balances the workers; no value depends on it)."""
        from jaxdamper.hosts.core import GRAVITY

        n = self.n_points
        vals = host_base_values(self.model, dict(self.base))
        full = {k: np.broadcast_to(np.asarray(v, float), (n,)) for k, v in vals.items()}
        full.update({k: np.asarray(v, float) for k, v in
                     self.flat_columns(np.arange(n)).items()})
        f_crit = full["A"] * full["k"] * full["x_pre"] / full["A_v"]
        if self.model == "drop-test":
            load = full["M"] * (GRAVITY + full["v_sink"]
                                * np.sqrt(full["k_t"] / (full["M"] + full["m_w"])))
        else:
            ground, force = self.drive()
            load = (full["m_st"] * float(np.max(np.abs(np.asarray(ground.a))))
                    if ground is not None else np.abs(float(force.F0)) + 0.0 * full["m_st"])
        cost = self.t_end * (1.0 + load / f_crit)
        return np.broadcast_to(np.asarray(cost, float), (n,)).copy()

    def chunk_solver(self, chunk_index: int) -> str:
        return "tsit5" if self.solver == "auto" else self.solver


def run_host_chunk(config: HostSweepConfig, chunk_index: int) -> dict:
    """Compute chunk `chunk_index` of a host sweep (the engine's `run_chunk` contract: padded
    to `chunk_size`, {variable: np.ndarray of the chunk's point count})."""
    import jax.numpy as jnp

    from jaxdamper.batch import pad_rows, stored

    flat = config.chunk_points(chunk_index)
    n = len(flat)
    padded = pad_rows(flat, config.chunk_size)
    cols = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in config.flat_columns(padded).items()}
    base = dict(config.base)
    bv = kernel_inputs(config.model, base, cols, config.sensitivities)
    fn = host_kernel(config.model, config.damper_model, is_separate(list(cols) + list(base)),
                     config.input or None, config.metrics, config.sensitivities,
                     config.chunk_solver(chunk_index), config.t_end, config.max_steps)
    out = fn({k: jnp.asarray(v) for k, v in bv.items()}, cols, jnp.asarray(config.rtol),
             jnp.asarray(config.atol))
    return stored(out, n, config.variables)
