"""The traced-kernel store (jaxdamper/_kernel_store.py): a kernel made by one process is loaded,
not traced, by the next; its values are the traced kernel's bit for bit; a changed key, a
damaged file or a store that is off fall back to tracing."""

import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdamper import _kernel_store as ks


@pytest.fixture
def cache(tmp_path, monkeypatch):
    old = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(tmp_path))
    yield tmp_path
    jax.config.update("jax_compilation_cache_dir", old)


def _toy():
    traced = []

    @jax.jit
    def f(a, cols):
        traced.append(1)  # Python runs only while tracing
        return {"y": jnp.sin(cols["x"]) * a + jnp.cumsum(cols["x"])}

    return f, traced


def _args():
    return jnp.asarray(1.5), {"x": jnp.linspace(0.0, 3.0, 7)}


def test_a_second_instance_loads_the_stored_kernel_without_tracing(cache, monkeypatch):
    f, traced = _toy()
    ref = f(*_args())["y"]
    n0 = len(traced)
    first = ks.stored_kernel(f, ("toy", 1))
    out1 = first(*_args())["y"]
    files = sorted(p.name for p in (cache / "jaxdamper-kernels").glob("*.jaxexport"))
    assert len(files) == 1
    # a new process would start from the file: forbid exporting, count the traces
    monkeypatch.setattr(jax.export, "export", lambda *a, **k: pytest.fail("traced again"))
    second = ks.stored_kernel(f, ("toy", 1))
    out2 = second(*_args())["y"]
    assert len(traced) == n0  # the toy's Python never ran again
    np.testing.assert_array_equal(np.asarray(out1), np.asarray(ref))
    np.testing.assert_array_equal(np.asarray(out2), np.asarray(ref))


def test_another_key_or_shape_is_another_kernel(cache):
    f, _ = _toy()
    ks.stored_kernel(f, ("toy", 1))(*_args())
    ks.stored_kernel(f, ("toy", 2))(*_args())
    a, cols = _args()
    ks.stored_kernel(f, ("toy", 1))(a, {"x": jnp.linspace(0.0, 3.0, 9)})
    assert len(list((cache / "jaxdamper-kernels").glob("*.jaxexport"))) == 3


def test_a_damaged_file_is_traced_again_and_replaced(cache, monkeypatch):
    f, _ = _toy()
    ref = np.asarray(f(*_args())["y"])
    ks.stored_kernel(f, ("toy", 3))(*_args())
    (path,) = (cache / "jaxdamper-kernels").glob("*.jaxexport")
    path.write_bytes(b"not a kernel")
    exports = []
    real = jax.export.export
    monkeypatch.setattr(jax.export, "export", lambda *a, **k: (exports.append(1),
                                                               real(*a, **k))[1])
    out = ks.stored_kernel(f, ("toy", 3))(*_args())["y"]
    np.testing.assert_array_equal(np.asarray(out), ref)
    assert exports == [1]
    assert path.read_bytes() != b"not a kernel"


def test_without_a_persistent_cache_the_store_is_off():
    old = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    try:
        assert ks.store_dir() is None
        _check_plain()
    finally:
        jax.config.update("jax_compilation_cache_dir", old)


def _check_plain():
    f, _ = _toy()
    k = ks.stored_kernel(f, ("toy", 4))
    out = k(*_args())
    assert k._calls and next(iter(k._calls.values())) is f
    np.testing.assert_array_equal(np.asarray(out["y"]), np.asarray(f(*_args())["y"]))


def test_a_csv_input_is_keyed_by_its_contents(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("t,x\n0,0\n1,1\n")
    a = ks.spec_digest(f"csv:{p}")
    p.write_text("t,x\n0,0\n1,2\n")
    assert ks.spec_digest(f"csv:{p}") != a
    assert ks.spec_digest("eq41") == "eq41"


def test_the_source_digest_follows_the_package_files():
    d = ks.source_digest()
    assert len(d) == 64 and d == ks.source_digest()


_CHILD = textwrap.dedent("""
    import json, sys
    import jax, numpy as np
    import jaxdamper as jd
    from jaxdamper.sweep import chunk
    jax.config.update("jax_compilation_cache_dir", sys.argv[1])
    cfg = jd.load_config(sys.argv[2])
    exports = []
    real = jax.export.export
    jax.export.export = lambda *a, **k: (exports.append(1), real(*a, **k))[1]
    out = {k: np.asarray(v).tolist() for k, v in chunk.run_chunk(cfg, 0).items()}
    print(json.dumps(dict(out, exports=len(exports))))
""")


@pytest.mark.slow
def test_the_sweep_kernel_from_the_store_gives_the_traced_values(tmp_path):
    """Two fresh processes on quick.toml's chunk 0 with one store: the second loads the first's
    kernel; both equal the traced kernel (store off) bit for bit."""
    import json
    import os
    import pathlib

    cfg = str(pathlib.Path(__file__).parents[1] / "sweeps" / "quick.toml")

    def run(cache, store="1"):
        env = dict(os.environ, JAXDAMPER_KERNEL_STORE=store)
        r = subprocess.run([sys.executable, "-c", _CHILD, str(cache), cfg], env=env,
                           capture_output=True, text=True, timeout=600, check=True)
        return json.loads(r.stdout.strip().splitlines()[-1])

    plain = run(tmp_path / "off", store="0")
    a = run(tmp_path / "on")
    assert list((tmp_path / "on" / "jaxdamper-kernels").glob("*.jaxexport"))
    b = run(tmp_path / "on")
    assert (plain.pop("exports"), a.pop("exports"), b.pop("exports")) == (0, 1, 0)
    for k in plain:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(plain[k]))
        np.testing.assert_array_equal(np.asarray(b[k]), np.asarray(plain[k]))
