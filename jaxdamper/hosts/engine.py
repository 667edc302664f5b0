"""The force-driven hosts (the drop test, the storey; docs/models.md §10) in batches: one
jitted, vmapped kernel per setting that the sweep (`hosts.sweep`), the sensitivities and Sobol
indices (`hosts.sensitivity`) and the design (`hosts.design`) share, as the quarter-car's
`vehicle_batch` serves its engines.

A point is a flat mapping of names: the host's own (`DROP_FIELDS`, `STOREY_FIELDS`) and the
damper's (docs/models.md §1), both traced, so one compile serves every grid point, every
optimisation step and every finite-difference neighbour. Its metrics are the host's
(`drop_metrics`, `storey_metrics`), taken from the integration by `HostMonitor`, with
`n_steps` and `status`; derivatives by forward mode through the solve (`diffrax.ForwardMode`,
the valve seats included).

The storey's drive, one string (`input`): a ground-acceleration record `csv:PATH` (columns
t,a; s, m/s²) or `kanai-tajimi[:PGA[:SEED[:DURATION]]]` (as `simulate --host storey
--record`), or a force on the mass `force-sine:F0_N:OMEGA_RAD_S` (F0·sin(ωt)). The drop test has
no drive (its mass arrives at the sink speed).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Callable, Mapping, Optional, Sequence

import numpy as np

from jaxdamper.hosts.drop import DROP_FIELDS, DROP_UNITS, DropParams, DropTest, drop_metrics
from jaxdamper.hosts.records import parse_record
from jaxdamper.hosts.storey import (
    STOREY_FIELDS,
    STOREY_UNITS,
    SineForce,
    Storey,
    StoreyParams,
    storey_metrics,
)
from jaxdamper.metrics import check_heated

__all__ = ["HOST_SPECS", "HostSpec", "host_spec", "host_names", "build_host", "parse_drive",
           "check_drive", "host_kernel", "host_batch", "host_base_values", "DROP_METRICS",
           "THERMAL_UNITS", "check_host_metrics",
           "STOREY_METRICS", "HOST_DAMPER_MODELS"]

DROP_METRICS = ("acceleration_max_g", "stroke_max", "strut_force_max", "tyre_force_max",
                "energy_absorbed", "efficiency", "damper_energy")
DROP_METRIC_UNITS = dict(acceleration_max_g="g", stroke_max="m", strut_force_max="N",
                         tyre_force_max="N", energy_absorbed="J", efficiency="1",
                         damper_energy="J")
STOREY_METRICS = ("drift_max", "abs_acceleration_max_g", "damper_force_max", "energy_input",
                  "damper_energy", "damper_share")
STOREY_METRIC_UNITS = dict(drift_max="m", abs_acceleration_max_g="g", damper_force_max="N",
                           energy_input="J", damper_energy="J", damper_share="1")
# with self-heating (a damper with C_th, docs/models.md §10.3) every host also reports these
THERMAL_UNITS = dict(temperature_max="K", temperature_end="K", temperature_rise="K")
DROP_METRIC_UNITS.update(THERMAL_UNITS)
STOREY_METRIC_UNITS.update(THERMAL_UNITS)


def _ode_models():
    from jaxdamper.models.registry import ODE_MODELS

    return ODE_MODELS


# the damper models a host can carry: those with an ODE (the algebraic ones have no states
# to integrate with the host's)
HOST_DAMPER_MODELS = _ode_models()


@dataclasses.dataclass(frozen=True)
class HostSpec:
    """What the engines need to know of one force-driven host."""

    name: str
    cls: type
    params_cls: type
    fields: tuple
    units: dict
    metrics: tuple
    metric_units: dict
    metrics_fn: Callable
    t_end: Optional[float]    # default run length [s] (None: the record's duration)
    drive: bool               # whether it needs an `input`

    @property
    def allowed_metrics(self) -> tuple:
        """The host's metrics and, with self-heating, the temperature metrics."""
        return self.metrics + tuple(THERMAL_UNITS)


def check_host_metrics(name: str, metrics, heated: bool, what: str = "metric") -> tuple:
    """`metrics` validated for host `name`: each one of the host's or a temperature metric,
    which needs self-heating (`heated`: C_th given in the base, the grid or the variables).
    One-line `ValueError`s naming the item and what is allowed."""
    spec = host_spec(name)
    metrics = tuple(metrics)
    for m in metrics:
        if m not in spec.allowed_metrics:
            raise ValueError(f"unknown {name} {what} {m!r}: allowed are "
                             f"{', '.join(spec.allowed_metrics)}")
    check_heated(metrics, heated, f"{name} {what}")
    return metrics


HOST_SPECS = {
    "drop-test": HostSpec("drop-test", DropTest, DropParams, DROP_FIELDS, DROP_UNITS,
                          DROP_METRICS, DROP_METRIC_UNITS, drop_metrics, 0.6, False),
    "storey": HostSpec("storey", Storey, StoreyParams, STOREY_FIELDS, STOREY_UNITS,
                       STOREY_METRICS, STOREY_METRIC_UNITS, storey_metrics, None, True),
}


def host_spec(name: str) -> HostSpec:
    if name not in HOST_SPECS:
        raise ValueError(f"unknown host {name!r}: allowed are {', '.join(HOST_SPECS)}")
    return HOST_SPECS[name]


def host_names(name: str) -> tuple:
    """Every parameter name of a point of host `name`: the damper's, then the host's."""
    from jaxdamper.params import ALL_NAMES

    return tuple(ALL_NAMES) + host_spec(name).fields


def check_damper_model(host: str, damper_model) -> str:
    if damper_model not in HOST_DAMPER_MODELS:
        raise ValueError(f"damper_model={damper_model!r} is invalid for the {host}: allowed "
                         f"are the ODE models {', '.join(HOST_DAMPER_MODELS)}")
    return damper_model


def build_host(name: str, values: Mapping[str, Any], params=None):
    """(host parameters, damper `Params`) of a flat mapping over the defaults (or `params`
    for the damper); an unknown name or a value out of range is a one-line `ValueError`.
    Values may be traced."""
    from jaxdamper.params import Params, replace_params

    spec = host_spec(name)
    allowed = host_names(name)
    bad = [k for k in values if k not in allowed]
    if bad:
        raise ValueError(f"unknown parameter {bad[0]!r} for the {name}: allowed names are "
                         f"{', '.join(allowed)}")
    hv = {k: v for k, v in values.items() if k in spec.fields}
    dv = {k: v for k, v in values.items() if k not in spec.fields}
    hp = spec.params_cls(**hv)
    p = replace_params(params if params is not None else Params(), dv)
    return hp, p


def parse_drive(name: str, spec: Optional[str]):
    """(ground record or None, force or None) of a host's `input` (module docstring)."""
    hs = host_spec(name)
    if not hs.drive:
        if spec not in (None, ""):
            raise ValueError(f"input={spec!r}: the drop test has no input (its mass arrives "
                             "at v_sink); leave input out")
        return None, None
    if not isinstance(spec, str) or not spec:
        raise ValueError("the storey needs an input: a ground record csv:PATH or "
                         "kanai-tajimi[:PGA[:SEED[:DURATION]]], or a force "
                         "force-sine:F0_N:OMEGA_RAD_S")
    if spec.startswith("force-sine"):
        parts = spec.split(":")[1:]
        try:
            f0, om = (float(x) for x in parts)
        except ValueError:
            raise ValueError(f"input={spec!r} is invalid: force-sine:F0_N:OMEGA_RAD_S") from None
        if not (math.isfinite(f0) and math.isfinite(om) and om > 0):
            raise ValueError(f"input={spec!r} is invalid: F0 finite, OMEGA > 0 rad/s")
        return None, SineForce(F0=f0, omega=om)
    if spec.startswith("csv:"):
        from jaxdamper.toml_io import refuse_compressed

        refuse_compressed(spec[4:], "input")
    return parse_record(spec), None


def check_drive(name: str, spec: Optional[str], t_end) -> float:
    """Validate a host's `input` and `t_end` together; returns the run length [s] (for a
    record, default its duration)."""
    ground, force = parse_drive(name, spec)
    if t_end is None:
        if host_spec(name).t_end is not None:
            return float(host_spec(name).t_end)
        if force is not None:
            raise ValueError(f"input={spec!r}: a force input needs t_end (s)")
        return float(ground.t[-1])
    if isinstance(t_end, bool) or not isinstance(t_end, (int, float)) \
            or not (math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end={t_end!r} is invalid: must be a number > 0 (s)")
    return float(t_end)


def host_point(name: str, host, hp, p, drive, t_end, *, solver=None, rtol=1e-6, atol=1e-8,
               max_steps=200_000, adjoint=None, n_save: int = 2) -> dict:
    """One run's metrics (the host's, from the integration) plus `n_steps` and `status`."""
    import jax.numpy as jnp

    from jaxdamper.hosts.core import solve_host

    spec = host_spec(name)
    ground, force = drive
    args = (host.make_args(hp, p) if not spec.drive
            else host.make_args(hp, p, ground=ground, force=force))
    ts = jnp.linspace(0.0, t_end, n_save)
    _, out, peaks, stats = solve_host(host, args, ts, solver=solver, rtol=rtol, atol=atol,
                                      max_steps=max_steps, adjoint=adjoint)
    met = dict(spec.metrics_fn(peaks, out))
    met["n_steps"] = stats["n_steps"]
    met["status"] = stats["result"]
    return met


@functools.lru_cache(maxsize=None)
def host_kernel(name: str, damper_model: str, separate: bool, drive_spec: Optional[str],
                metrics: tuple, sens: tuple, solver: str, t_end: float, max_steps: int):
    """One jitted, vmapped function per static setting: `fn(base_values, grid_values, rtol,
    atol)`, `base_values` {name: scalar} and `grid_values` {name: [n]} (host and damper names
    alike, traced); returns {metric: [n], d_<metric>_d_<param>: [n], n_steps, status}, NaN
    metrics where the solve failed (status != 0) or a value is not finite (`point_outputs`)."""
    import diffrax

    from jaxdamper._kernel_store import spec_digest, stored_kernel
    from jaxdamper.batch import named_point, vmap_points
    from jaxdamper.models.registry import damper_model as make_damper
    from jaxdamper.solve import solver_by_name

    spec = host_spec(name)
    host = spec.cls(damper=make_damper(damper_model, separate_valves=separate))
    drive = parse_drive(name, drive_spec)
    solver_obj = solver_by_name(solver)
    adjoint = diffrax.ForwardMode() if sens else None

    def run(vals, rtol, atol):
        hp, p = build_host(name, vals)
        return host_point(name, host, hp, p, drive, t_end, solver=solver_obj, rtol=rtol,
                          atol=atol, max_steps=max_steps, adjoint=adjoint)

    point = named_point(run, metrics, sens)

    # the traced kernel kept on disk for the next worker and sweep (jaxdamper._kernel_store)
    return stored_kernel(vmap_points(point), ("hosts.engine", name, damper_model, separate,
                                              spec_digest(drive_spec or ""), metrics, sens,
                                              solver, t_end, max_steps))


def host_base_values(name: str, base: Mapping[str, float], names: Sequence[str] = ()) -> dict:
    """Concrete values of every name the kernel traces: the host's and the damper's
    parameters (the defaults under `base`); `names` must all have one."""
    from jaxdamper.params import params_as_dict

    hp, p = build_host(name, dict(base))
    out = {n: float(getattr(hp, n)) for n in host_spec(name).fields}
    out.update(params_as_dict(p))
    out.update({k: float(x) for k, x in base.items()})
    missing = [n for n in names if n not in out]
    if missing:
        raise ValueError(f"parameter {missing[0]!r} has no value in the reference set: give "
                         "it in the base")
    return out


def is_separate(names) -> bool:
    """Separate compression and rebound valves when a `reb_*` name is given."""
    return any(n.startswith("reb_") for n in names)


def kernel_inputs(name: str, base: Mapping[str, float], grid_names, sens=()) -> dict:
    """The kernel's base values: everything `host_base_values` knows that is not a grid
    column (the rebound valve's only with separate valves)."""
    separate = is_separate(list(grid_names) + list(base))
    # a parameter of the sensitivities that is a grid column takes its value from there
    bv = host_base_values(name, base, [s for s in sens if s not in grid_names])
    return {k: v for k, v in bv.items() if k not in grid_names
            and (separate or not k.startswith("reb_"))}


def host_batch(name: str, values: Mapping[str, Sequence[float]],
               base: Optional[Mapping[str, float]] = None, *, input: Optional[str] = None,
               damper_model: str = "full", metrics: Optional[Sequence[str]] = None,
               t_end: Optional[float] = None, solver: str = "tsit5", rtol: float = 1e-6,
               atol: float = 1e-8, max_steps: int = 200_000, chunk: int = 64,
               sensitivities: Sequence[str] = ()) -> dict:
    """Host metrics at a batch of points: `values` {name: [n]} over `base` {name: v} (host and
    damper names), the storey under `input` (module docstring). Cut into vmapped chunks of
    `chunk` points (the last padded), one compile per setting.

    **Returns:** {metric: np.ndarray [n], …, d_<metric>_d_<param> …, n_steps, status}.
    """
    import jax.numpy as jnp

    from jaxdamper.batch import run_chunked

    spec = host_spec(name)
    check_damper_model(name, damper_model)
    base = dict(base or {})
    metrics = check_host_metrics(name, spec.metrics if metrics is None else metrics,
                                 "C_th" in base or "C_th" in values)
    cols = {k: np.asarray(v, dtype=float) for k, v in values.items()}
    build_host(name, {k: float(v[0]) for k, v in cols.items()} | base)   # validate values
    t_end = check_drive(name, input, t_end)
    separate = is_separate(list(cols) + list(base))
    bv = {k: jnp.asarray(v) for k, v in kernel_inputs(name, base, cols, sensitivities).items()}
    fn = host_kernel(name, damper_model, separate, input or None, metrics, tuple(sensitivities),
                     solver, float(t_end), int(max_steps))
    rt, at = jnp.asarray(rtol), jnp.asarray(atol)
    return run_chunked(lambda part: fn(bv, part, rt, at), cols, chunk)
