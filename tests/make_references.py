"""The SciPy reference solutions the default test selection compares against, computed once and
stored in tests/data/ (issue 21): `python tests/make_references.py` rewrites them.

Every value comes from tests/scipy_reference.py (event-located `solve_ivp` integrations written
from the equations of docs/models.md, not from jaxdamper's code); storing them saves the suite
the minutes those integrations take (a chatter point's period metrics ~10 CPU-s). The slow
selection recomputes every stored value and compares (`test_stored_references_are_current` in
tests/test_references.py), so a stored file that no longer matches its generator fails.

Files (text, JSON):

* `data/m7_period_metrics.json`: period metrics of M7 (`m7_period_metrics`, rtol 1e-10, 200 001
  dense samples of the last period) at every point of tests/test_metrics_exact.py, and each
  metric's spread over β·(1 ± 1e-6) (`BETA_PERTURBATION`), the conditioning that test allows;
* `data/m7_traces.json`, `m6_traces.json`, `m5_traces.json`: the M7 (4001 samples of two
  periods), M6 (2001) and M5 (1601) traces of the default-selection cases of
  tests/test_references.py, each column stored as integers in units of 1e-10 of the column's
  largest magnitude (5e-11 of it at most from the computed value; the tightest comparison, M6
  at rtol 1e-10, is 1e-6 of the peak).

* `data/storey_traces.json`: the drift (2001 samples) of tests/test_hosts.py's storey under its
  seeded Kanai–Tajimi record, from that module's SciPy reference (`storey_reference`);
* `data/gradient_fd.json`: every period metric of M7 at the four points of
  tests/test_gradients.py and at their eight central-difference neighbours ln p ± 1e-4 in
  (β, d, δ, k), from plain re-solves at rtol 1e-10 (jaxdamper's `period_metrics`, no
  differentiation: the reference of the forward-mode gradients; storing them saves the
  default selection a kernel and 36 tight solves, ~15 CPU-s).

* `data/sweep_refs.json`: the single `simulate` runs (40 001 samples of two periods) and the
  one-period energies at rtol 1e-10 that tests/test_sweep.py compares its sweeps with
  (`REFERENCES` there: plain re-solves on another code path than the sweep's), and the
  single quarter-car runs of tests/test_vehicle_sweep.py and the single drop-test runs of
  tests/test_hosts_engines.py (their `REFERENCES`).

`python tests/make_references.py --check` recomputes and compares without writing.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "data")
sys.path.insert(0, HERE)

from scipy_reference import (  # noqa: E402
    PERIOD,
    POINTS,
    REF,
    eq41_np,
    last_period_energy,
    m5_reference,
    m6_reference,
    m7_period_metrics,
    m7_reference,
    sine_np,
)

QUANTUM = 1e-10  # of a trace column's largest magnitude
BETA_PERTURBATION = 1e-6
SPREAD_METRICS = ("force_max", "force_min", "energy")

# ---- the points (tests/test_metrics_exact.py): name -> parameter change from the reference set
METRIC_POINTS = {
    "reference": {},
    "beta=1e-10 (issue)": dict(beta=1e-10),
    "beta=3e-10,d=0.4mm (issue)": dict(beta=3e-10, d=4e-4),
    "beta=2e-10,d=1.5mm (issue)": dict(beta=2e-10, d=1.5e-3),
    "beta=1e-10,k=1e5,delta=60,x_pre=1.1mm": dict(beta=1e-10, k=1e5, delta=60.0, x_pre=1.1e-3),
    "beta=3e-10,k=4e5,delta=60,x_pre=1.1mm": dict(beta=3e-10, k=4e5, delta=60.0, x_pre=1.1e-3),
    "beta=1e-9,k=8e5,delta=60,x_pre=1.1mm": dict(beta=1e-9, k=8e5, delta=60.0, x_pre=1.1e-3),
    "beta=3e-9,k=5e4,delta=60,x_pre=1.1mm": dict(beta=3e-9, k=5e4, delta=60.0, x_pre=1.1e-3),
    "beta=1e-8,k=2e5,delta=60,x_pre=1.1mm": dict(beta=1e-8, k=2e5, delta=60.0, x_pre=1.1e-3),
    "beta=1e-8": dict(beta=1e-8),
    "d=0.1mm": dict(d=1e-4),
    "d=2.5mm": dict(d=2.5e-3),
    "beta=1e-8,d=2.5mm": dict(beta=1e-8, d=2.5e-3),
    "beta=1e-10,d=0.1mm": dict(beta=1e-10, d=1e-4),
    "beta=1e-10,d=2.5mm": dict(beta=1e-10, d=2.5e-3),
    "delta=20": dict(delta=20.0),
    "delta=100": dict(delta=100.0),
    "k=1e5": dict(k=1e5),
    "k=8e5": dict(k=8e5),
    "x_pre=0.5mm": dict(x_pre=5e-4),
    "x_pre=2mm": dict(x_pre=2e-3),
    "beta=5e-10,d=1mm": dict(beta=5e-10, d=1e-3),
    "beta=1e-9,delta=10": dict(beta=1e-9, delta=10.0),
    "beta=2e-9,d=0.3mm,x_pre=1.5mm": dict(beta=2e-9, d=3e-4, x_pre=1.5e-3),
}

# ---- the trace cases (tests/test_references.py, default selection)
M7_TRACES = ("reference", "delta -60%")
M7_SAMPLES = 4001
M6_CASES = {  # name -> (change, input "eq41" or (amplitude, omega))
    "reference": ({}, "eq41"),
    # figure 11: compression and rebound orifices differ; β sweep value
    "sine-asymmetric": (dict(beta=5e-9, d_reb=4.0e-4, l_reb=0.02), (0.005, 30.0)),
}
M6_SAMPLES = 2001
M5_TRACES = ("reference",)
M5_SAMPLES = 1601


# ---- computations ------------------------------------------------------------------------------
def metric_point(name: str) -> dict:
    """The period metrics of M7 at `name` and their spread over β·(1 ± BETA_PERTURBATION)."""
    change = METRIC_POINTS[name]
    r0 = m7_period_metrics(change)
    beta = change.get("beta", REF["beta"])
    pert = [m7_period_metrics(dict(change, beta=beta * (1 + s * BETA_PERTURBATION)))
            for s in (1.0, -1.0)]
    spread = {m: max(abs(r[m] - r0[m]) for r in pert) for m in SPREAD_METRICS}
    return dict(change=change, metrics=r0, spread=spread)


def m7_trace(name: str) -> dict:
    p = dict(REF, **POINTS[name])
    ts = np.linspace(0.0, 2.0 * PERIOD, M7_SAMPLES)
    ref, openings = m7_reference(p, eq41_np, ts[-1], ts)
    return dict(change=POINTS[name], openings=int(openings),
                energy=float(last_period_energy(ts, ref[:, 3])), z=ref[:, 0], x=ref[:, 1])


def m6_trace(name: str) -> dict:
    change, drive = M6_CASES[name]
    drive_np = eq41_np if drive == "eq41" else sine_np(*drive)
    p = dict(REF, **change)
    ts = np.linspace(0.0, 2 * PERIOD, M6_SAMPLES)
    return dict(change=change, z=m6_reference(p, drive_np, ts))


def m5_trace(name: str) -> dict:
    p = dict(REF, **POINTS[name])
    ts = np.linspace(0.0, 2 * PERIOD, M5_SAMPLES)
    f_ref, xv = m5_reference(p, eq41_np, ts[-1], ts)
    return dict(change=POINTS[name], force=f_ref, x=xv[:, 0])


def storey_trace(name: str) -> dict:
    """The storey's drift under the seeded Kanai–Tajimi record (tests/test_hosts.py)."""
    import test_hosts  # the host's reference and its record are the test module's

    assert name == "kanai-tajimi"
    return dict(drift=test_hosts.storey_kanai_tajimi_drift())


TRACES = {"m7": (M7_TRACES, m7_trace), "m6": (tuple(M6_CASES), m6_trace),
          "m5": (M5_TRACES, m5_trace), "storey": (("kanai-tajimi",), storey_trace)}

# ---- the central-difference re-solves of tests/test_gradients.py (its POINTS)
GRADIENT_LABELS = ("reference", "onset", "closed", "sine")


def gradient_fd(label: str) -> dict:
    """{metric: [9]}: the metrics at the point `label` of tests/test_gradients.py's POINTS and
    at its neighbours (rows: +H e_i, −H e_i, then the point), plain re-solves."""
    import test_gradients  # the points and the re-solve are the test module's

    return test_gradients.solves_around(label)


# ---- encoding ----------------------------------------------------------------------------------
def encode(col) -> dict:
    col = np.asarray(col, dtype=float)
    scale = float(np.max(np.abs(col)))
    q = np.rint(col / (scale * QUANTUM)).astype(np.int64) if scale > 0 else np.zeros(len(col))
    return dict(scale=scale, quantum=QUANTUM, q=[int(v) for v in q])


def decode(d: dict) -> np.ndarray:
    return np.asarray(d["q"], dtype=float) * (d["scale"] * d["quantum"])


def _encoded(trace: dict) -> dict:
    return {k: encode(v) if isinstance(v, np.ndarray) else v for k, v in trace.items()}


def _versions() -> dict:
    import scipy

    return dict(numpy=np.__version__, scipy=scipy.__version__)


# ---- loading (the tests) -----------------------------------------------------------------------
_LOADED = {}


def _load(fname: str) -> dict:
    if fname not in _LOADED:
        with open(os.path.join(DATA, fname)) as fh:
            _LOADED[fname] = json.load(fh)
    return _LOADED[fname]


def stored_metric_points() -> dict:
    """{name: {"change", "metrics", "spread"}} of the stored points of METRIC_POINTS."""
    return _load("m7_period_metrics.json")["points"]


def stored_metric_point(name: str) -> dict:
    """{"change": ..., "metrics": ..., "spread": ...} of a stored point."""
    return stored_metric_points()[name]


def stored_trace(kind: str, name: str) -> dict:
    """A stored trace, columns decoded to float arrays."""
    d = _load(f"{kind}_traces.json")["cases"][name]
    return {k: decode(v) if isinstance(v, dict) and "q" in v else v for k, v in d.items()}


def sweep_references() -> dict:
    """{key: function, args} of the stored references of tests/test_sweep.py,
    tests/test_vehicle_sweep.py and tests/test_hosts_engines.py."""
    import test_hosts_engines
    import test_sweep  # the points and the runs are the test modules'
    import test_vehicle_sweep

    return {**test_sweep.REFERENCES, **test_vehicle_sweep.REFERENCES,
            **test_hosts_engines.REFERENCES}


def sweep_key(kind: str, *args) -> str:
    """The key of a stored sweep reference: its function's kind and its arguments
    (`"single_run:1e-09,0.0004,1e-08,1e-10"`)."""
    return kind + ":" + ",".join(f"{a:.12g}" for a in args)


def stored_sweep_reference(key: str) -> dict:
    return _load("sweep_refs.json")["references"][key]


def compare_sweep_reference(key: str, fresh: dict, stored: dict, rel: float = 1e-8) -> list:
    bad = []
    for m, v in fresh.items():
        s = stored[m]
        if m == "n_steps":
            if abs(v - s) > 0.01 * s:
                bad.append((key, m, v, s))
        elif isinstance(v, int):
            if v != s:
                bad.append((key, m, v, s))
        elif abs(v - s) > rel * max(abs(v), abs(s)):
            bad.append((key, m, v, s))
    return bad


def stored_gradient_fd(label: str) -> dict:
    """{metric: float array [9]} of a stored point of GRADIENT_LABELS."""
    return {k: np.asarray(v, dtype=float)
            for k, v in _load("gradient_fd.json")["points"][label].items()}


# ---- comparing a fresh computation with the stored values -------------------------------------
# the metrics whose central differences tests/test_gradients.py reads (smooth ones): the counts
# and fractions are stored too but follow the step sequence, which moves with the integration
# loop (diffrax's for one point, docs/benchmarks.md "The lean loop") and with XLA's version
FD_METRICS = ("energy", "force_max", "valve_travel_max")


def compare_gradient_fd(label: str, fresh: dict, stored: dict, rel: float = 1e-8,
                        h: float = 1e-4, rel_fd: float = 1e-4) -> list:
    """Differences between two sets of re-solves: a value beyond `rel` (the rtol-1e-10 solve's
    accuracy, which moves with XLA's fusion between versions), or a central difference
    (f₊ − f₋)/2h beyond `rel_fd` of the metric's largest one (the tests allow 1e-3)."""
    bad = []
    for m, v in fresh.items():
        if m not in FD_METRICS:
            continue
        v, s = np.asarray(v, dtype=float), np.asarray(stored[m], dtype=float)
        if v.shape != s.shape:
            bad.append((label, m, "shape", v.shape, s.shape))
            continue
        if np.any(np.abs(v - s) > rel * np.maximum(np.abs(v), np.abs(s))):
            bad.append((label, m, v.tolist(), s.tolist()))
        n = (len(v) - 1) // 2
        fd_v, fd_s = (v[:n] - v[n:2 * n]) / (2 * h), (s[:n] - s[n:2 * n]) / (2 * h)
        scale = max(float(np.max(np.abs(fd_v))), 1e-300)
        if np.any(np.abs(fd_v - fd_s) > rel_fd * scale):
            bad.append((label, m, "central differences", fd_v.tolist(), fd_s.tolist()))
    return bad


def compare_metric_point(name: str, fresh: dict, stored: dict, rel: float = 1e-9) -> list:
    """Differences beyond `rel` (relative; counts exactly) between two metric points."""
    bad = []
    for m, v in fresh["metrics"].items():
        s = stored["metrics"][m]
        if isinstance(v, int) and not isinstance(v, bool):
            if v != s:
                bad.append((name, m, v, s))
        # an ill-conditioned metric may move by its own spread with the rounding of the run
        elif abs(v - s) > rel * max(abs(v), abs(s)) + stored["spread"].get(m, 0.0):
            bad.append((name, m, v, s))
    for m, v in fresh["spread"].items():
        s = stored["spread"][m]
        scale = abs(fresh["metrics"][m])
        if abs(v - s) > rel * scale:
            bad.append((name, "spread " + m, v, s))
    return bad


def compare_trace(kind: str, name: str, fresh: dict, stored: dict, rel: float = 1e-9) -> list:
    bad = []
    for k, v in fresh.items():
        s = stored[k]
        if isinstance(v, np.ndarray):
            err = float(np.max(np.abs(v - s)))
            if err > rel * float(np.max(np.abs(v))):
                bad.append((kind, name, k, err))
        elif isinstance(v, float):
            if abs(v - s) > rel * abs(v):
                bad.append((kind, name, k, v, s))
        elif v != s:
            bad.append((kind, name, k, v, s))
    return bad


def _write(fname: str, out: dict, **dump):
    """`out` as tests/data/`fname` (JSON; `dump`: json.dump's layout, default indent 1)."""
    with open(os.path.join(DATA, fname), "w") as fh:
        json.dump(out, fh, **(dump or dict(indent=1)))
        fh.write("\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="recompute and compare, write nothing")
    ap.add_argument("--only", choices=("metrics", "traces", "gradients", "sweep"),
                    help="one of the four kinds")
    ap.add_argument("--points", help="metrics: only these points (';'-separated names), "
                    "added to the stored file")
    a = ap.parse_args(argv)
    os.makedirs(DATA, exist_ok=True)
    bad = []
    if a.only in (None, "traces"):
        for kind, (names, fn) in TRACES.items():
            out = dict(generator="tests/make_references.py", versions=_versions(),
                       quantum=QUANTUM, cases={})
            for name in names:
                fresh = fn(name)
                if a.check:
                    bad += compare_trace(kind, name, fresh, stored_trace(kind, name))
                out["cases"][name] = _encoded(fresh)
                print(kind, name, "done", flush=True)
            if not a.check:
                _write(f"{kind}_traces.json", out, separators=(",", ":"))
    if a.only in (None, "metrics"):
        path = os.path.join(DATA, "m7_period_metrics.json")
        out = dict(generator="tests/make_references.py", versions=_versions(), rtol=1e-10,
                   beta_perturbation=BETA_PERTURBATION, points={})
        names = a.points.split(";") if a.points else list(METRIC_POINTS)
        if not a.check and a.points and os.path.exists(path):
            out["points"] = _load("m7_period_metrics.json")["points"]  # add to the file
        for name in names:
            fresh = metric_point(name)
            if a.check:
                bad += compare_metric_point(name, fresh, stored_metric_point(name))
                continue
            out["points"][name] = fresh
            out["points"] = {n: out["points"][n] for n in METRIC_POINTS if n in out["points"]}
            _write("m7_period_metrics.json", out)  # after every point: a long run keeps it
            print("metrics", name, "done", flush=True)
    if a.only in (None, "gradients"):
        import jax

        out = dict(generator="tests/make_references.py (tests/test_gradients.py solves_around)",
                   versions=dict(_versions(), jax=jax.__version__), rtol=1e-10, points={})
        for label in GRADIENT_LABELS:
            fresh = gradient_fd(label)
            if a.check:
                bad += compare_gradient_fd(label, fresh, stored_gradient_fd(label))
            out["points"][label] = {k: [float(x) for x in v] for k, v in fresh.items()}
            print("gradients", label, "done", flush=True)
        if not a.check:
            _write("gradient_fd.json", out)
    if a.only in (None, "sweep"):
        import jax

        out = dict(generator="tests/make_references.py (tests/test_sweep.py REFERENCES)",
                   versions=dict(_versions(), jax=jax.__version__), references={})
        for key, (fn, args) in sweep_references().items():
            fresh = fn(*args)
            if a.check:
                bad += compare_sweep_reference(key, fresh, stored_sweep_reference(key))
            out["references"][key] = fresh
            print("sweep", key, "done", flush=True)
        if not a.check:
            _write("sweep_refs.json", out)
    for b in bad:
        print("differs:", *b)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
