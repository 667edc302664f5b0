"""Force-driven use of the damper (docs/models.md §10, the paper's use ii): hosts that carry an
ODE damper model and move its piston by Newton's law instead of a prescribed displacement.

- `drop`: the landing-gear drop test (mass, sink speed, strut, wheel, tyre, gravity) and its
  figures of merit (peak acceleration, stroke used, energy absorbed, efficiency).
- `storey`: a mass on the damper with a spring, driven by a ground acceleration record (a
  building storey on a damper brace) or by a force.
- `records`: ground-motion records (CSV `t,a`, synthetic Kanai–Tajimi).
- `core`: the shared solve, with the valve seats and a monitor that takes the peaks from the
  integration itself.
- the engines (docs/models.md §10.5): `engine` (one jitted, vmapped kernel per setting,
  `host_batch`), `sweep` (`model = "drop-test"/"storey"` sweep configs and chunks),
  `sensitivity` (forward-mode sensitivities with the finite-difference check, Sobol indices),
  `design` (gradient design with the project's augmented-Lagrangian optimizer).
"""

from jaxdamper.hosts.core import GRAVITY, HostMonitor, solve_host
from jaxdamper.hosts.design import (
    HostDesignProblem,
    check_host_design,
    load_host_design,
    optimize_host_design,
)
from jaxdamper.hosts.drop import DROP_FIELDS, DropParams, DropTest, drop_metrics
from jaxdamper.hosts.engine import DROP_METRICS, HOST_SPECS, STOREY_METRICS, host_batch
from jaxdamper.hosts.records import GroundRecord, kanai_tajimi, parse_record, read_record
from jaxdamper.hosts.sensitivity import host_sensitivity, host_sobol
from jaxdamper.hosts.storey import STOREY_FIELDS, SineForce, Storey, StoreyParams, storey_metrics
from jaxdamper.hosts.sweep import HostSweepConfig, run_host_chunk

__all__ = ["GRAVITY", "HostMonitor", "solve_host", "DROP_FIELDS", "DropParams", "DropTest",
           "drop_metrics", "GroundRecord", "kanai_tajimi", "parse_record", "read_record",
           "STOREY_FIELDS", "SineForce", "Storey", "StoreyParams", "storey_metrics",
           "drop_test", "storey_run", "DROP_METRICS", "STOREY_METRICS", "HOST_SPECS",
           "host_batch", "HostSweepConfig", "run_host_chunk", "host_sensitivity", "host_sobol",
           "HostDesignProblem", "optimize_host_design", "check_host_design", "load_host_design"]


def drop_test(params=None, hp=None, *, model="full", t_end=0.6, n_save=601, rtol=1e-6,
              atol=1e-8, max_steps=200_000):
    """Run the drop test; returns (outputs dict of numpy arrays, metrics dict of floats,
    stats dict)."""
    import numpy as np

    from jaxdamper.params import Params
    from jaxdamper.solve import ode_model, save_times

    host = DropTest(damper=ode_model(model))
    args = host.make_args(hp if hp is not None else DropParams(),
                          params if params is not None else Params())
    ts = save_times(float(t_end), n_save)
    _, out, peaks, stats = solve_host(host, args, ts, rtol=rtol, atol=atol, max_steps=max_steps)
    met = drop_metrics(peaks, out)
    return ({k: np.asarray(v) for k, v in out.items()}, {k: float(v) for k, v in met.items()},
            {k: int(v) for k, v in stats.items()})


def storey_run(params=None, hp=None, *, record=None, force=None, model="full", t_end=None,
               n_save=2001, rtol=1e-6, atol=1e-8, max_steps=400_000):
    """Run the storey host under a ground `record` (default: a Kanai–Tajimi record) or a
    `force`; returns (outputs, metrics, stats) as `drop_test`."""
    import numpy as np

    from jaxdamper.params import Params
    from jaxdamper.solve import ode_model, save_times

    if record is None and force is None:
        record = kanai_tajimi()
    host = Storey(damper=ode_model(model))
    args = host.make_args(hp if hp is not None else StoreyParams(),
                          params if params is not None else Params(), ground=record, force=force)
    if t_end is None:
        if record is None:
            raise ValueError("a force input needs t_end")
        t_end = float(record.t[-1])
    ts = save_times(float(t_end), n_save)
    _, out, peaks, stats = solve_host(host, args, ts, rtol=rtol, atol=atol, max_steps=max_steps)
    met = storey_metrics(peaks, out)
    return ({k: np.asarray(v) for k, v in out.items()}, {k: float(v) for k, v in met.items()},
            {k: int(v) for k, v in stats.items()})
