"""Issue 11, property-based: random sweep configs, `--set` values and input CSVs thrown at the
config and input layers. Whatever comes in, the command ends with exit 0, or with exit 2 and
exactly one line on stderr; never a traceback (exit 1), and never a file left behind.

Only cheap paths run (no ODE solve): `groups`, sweep config loading (the sweep itself is
replaced by a stub that records the validated config), `simulate --model algebraic`.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from jaxdamper.cli import main  # noqa: E402
from jaxdamper.params import ALL_NAMES  # noqa: E402

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def assert_clean(rc, out, err):
    hypothesis.event(f"exit {rc}")
    assert "Traceback" not in err, err
    assert rc in (0, 2), (rc, err)
    if rc == 2:
        assert out == "", out
        lines = err.strip("\n").split("\n")
        assert len(lines) == 1 and lines[0].startswith("jaxdamper: error:"), err


# ---- strategies -------------------------------------------------------------------------
numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=1e-12, max_value=1e3),
    st.sampled_from([0.0, -1.0, 1e-100, 1e-300, 1e300, 5e-324, 1.9e-9, 5e-4, 0.0136, 1.0]),
    st.integers(min_value=-10, max_value=10**12),
)
number_text = st.one_of(numbers.map(repr), st.text(max_size=6),
                        st.sampled_from(["nan", "inf", "-inf", "1e999", "", "0x10", "1_0"]))
names = st.one_of(st.sampled_from(ALL_NAMES), st.sampled_from(["bogus", "", "Beta", "reb_"]))


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


scalars = st.one_of(numbers, st.booleans(), st.text(max_size=8),
                    st.sampled_from(["full", "compressible", "valve-flow", "algebraic", "eq41",
                                     "sine:0.005:30", "sine:-1:30", "csv:/nonexistent.csv",
                                     "tsit5", "auto", "cost", "grid", "energy"]))
values = st.one_of(scalars, st.lists(scalars, max_size=3),
                   st.lists(st.sampled_from(["energy", "force_max", "status", "nope"]),
                            max_size=3))
counts = st.one_of(st.integers(-2, 4), st.sampled_from([10**5, 10**9, 10**12]))
axis = st.one_of(
    st.sampled_from(["logspace", "linspace"]).flatmap(
        lambda kind: st.fixed_dictionaries({kind: st.tuples(numbers, numbers, counts)
                                            .map(list)})),
    st.fixed_dictionaries({"logspace": st.tuples(st.floats(1e-10, 1e-8),
                                                 st.floats(1e-10, 1e-8), st.integers(1, 3))
                           .map(list)}),
    st.fixed_dictionaries({"values": st.lists(numbers, max_size=4)}),
    scalars,
    st.dictionaries(st.sampled_from(["logspace", "values", "bogus"]), values, max_size=2),
)


# per key, values that are mostly sensible (so that some configs pass) and some that are not
KEY_VALUES = dict(
    model=st.sampled_from(["full", "compressible", "valve-flow", "algebraic", ""]),
    periods=st.sampled_from([1, 2.0, 0.5, -1, 1e300]),
    input=st.sampled_from(["eq41", "sine:0.005:30", "sine:0:30", "csv:/nonexistent.csv", "x"]),
    metrics=st.lists(st.sampled_from(["energy", "force_max", "valve_openings", "nope"]),
                     max_size=3),
    sensitivities=st.lists(st.sampled_from(["beta", "d", "reb_k", "bogus"]), max_size=2),
    rtol=st.sampled_from([1e-5, 0.0, 2.0, 1e-12]), atol=st.sampled_from([1e-7, -1.0]),
    max_steps=st.sampled_from([1, 1000, 0, 2.5]), n_per_period=st.sampled_from([2, 50, 1]),
    chunk_size=st.sampled_from([1, 2, 10**9, 10**15, 0, True]),
    solver=st.sampled_from(["tsit5", "kvaerno5", "auto", "euler"]),
    order=st.sampled_from(["cost", "grid", "random"]),
    stiff_threshold=st.sampled_from([1e6, float("nan")]), title=st.text(max_size=5),
)


@st.composite
def sweep_configs(draw) -> str:
    keys = draw(st.lists(st.sampled_from(list(KEY_VALUES) + ["bogus"]), max_size=5,
                         unique=True))
    top = {}
    for k in keys:
        junk = k == "bogus" or draw(st.integers(0, 9)) == 0
        top[k] = draw(values if junk else KEY_VALUES[k])
    lines = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in top.items()]
    base = draw(st.dictionaries(names, st.one_of(numbers, scalars), max_size=1))
    if base:
        lines.append("[base]")
        lines += [f"{json.dumps(k)} = {toml_value(v)}" for k, v in base.items()]
    grid = draw(st.dictionaries(names, axis, max_size=1))
    if draw(st.integers(0, 3)):  # mostly one sensible axis
        grid["beta"] = {"logspace": [1e-10, 1e-8, draw(st.integers(1, 3))]}
    if grid or draw(st.booleans()):
        lines.append("[grid]")
        lines += [f"{json.dumps(k)} = {toml_value(v)}" for k, v in grid.items()]
    return "\n".join(lines) + "\n"


# ---- properties -------------------------------------------------------------------------
@SETTINGS
@given(pairs=st.lists(st.tuples(names, number_text), min_size=1, max_size=3),
       as_json=st.booleans())
def test_groups_with_random_set_values(pairs, as_json):
    argv = ["groups"] + (["--json"] if as_json else [])
    for name, text in pairs:
        argv += ["--set", f"{name}={text}"]
    rc, out, err = run(argv)
    assert_clean(rc, out, err)
    if rc == 0 and as_json:
        obj = json.loads(out)
        assert all(math.isfinite(v) for v in obj.values())


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(text=sweep_configs())
def test_random_sweep_configs(text):
    import jaxdamper.sweep.pool as pool
    from jaxdamper.sweep.config import SweepConfig

    seen = []

    def stub(config, out, **kw):  # the validated config arrives here; nothing is computed
        assert isinstance(config, SweepConfig)
        assert 1 <= config.chunk_size <= config.n_points
        seen.append(config)
        return dict(points=config.n_points, chunks=config.n_chunks, chunks_computed=0,
                    chunks_skipped=0, points_computed=0, seconds=0.0, points_per_s=0.0,
                    failures=None, complete=False, out=out)

    with tempfile.TemporaryDirectory() as d, pytest.MonkeyPatch.context() as mp:
        mp.setattr(pool, "run_sweep", stub)
        mp.setenv("JAXDAMPER_MAX_MEMORY", "2G")
        cfg = os.path.join(d, "c.toml")
        with open(cfg, "w", encoding="utf-8", errors="surrogatepass") as fh:
            fh.write(text)
        rc, out, err = run(["sweep", cfg, "--out", os.path.join(d, "o.zarr"), "--no-progress"])
        assert_clean(rc, out, err)
        assert (rc == 0) == bool(seen)
        assert os.listdir(d) == ["c.toml"]  # no store, no probe, no temporary


cells = st.one_of(numbers.map(repr), st.sampled_from(["", "x", "nan", " 1.0 ", "1e999"]))


@st.composite
def csv_texts(draw) -> str:
    kind = draw(st.sampled_from(["valid", "junk"]))
    if kind == "valid":  # a strictly increasing time column: solved by the algebraic model
        n = draw(st.sampled_from([4, 6, 9]))
        dt = draw(st.floats(min_value=1e-4, max_value=0.1))
        amp = draw(st.floats(min_value=1e-5, max_value=1e-2))
        rows = [f"{i * dt!r},{amp * math.sin(7.0 * i * dt)!r}" for i in range(n)]
        return "t,y\n" + "\n".join(rows) + "\n"
    header = draw(st.sampled_from(["t,y", "y,t", "t", "a,b", "t,y,z", "", "# c\nt,y"]))
    rows = draw(st.lists(st.lists(cells, min_size=0, max_size=3).map(",".join), max_size=7))
    return header + "\n" + "\n".join(rows) + draw(st.sampled_from(["", "\n", "\n\n"]))


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(text=csv_texts())
def test_random_input_csvs(text):
    with tempfile.TemporaryDirectory() as d:
        src = os.path.join(d, "in.csv")
        with open(src, "w") as fh:
            fh.write(text)
        out_csv = os.path.join(d, "o.csv")
        rc, out, err = run(["simulate", "--model", "algebraic", "--input", f"csv:{src}",
                            "--n-save", "11", "--out", out_csv])
        assert_clean(rc, out, err)
        left = sorted(os.listdir(d))
        assert left == (["in.csv", "o.csv", "o.csv.meta.json"] if rc == 0 else ["in.csv"]), (
            rc, err, left)
