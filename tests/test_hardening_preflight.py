"""Issue 23, the last rows: a signal while the program starts (before JAX is imported) and an
absurd-but-in-range quarter-car refused before any work."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from jaxdamper.vehicle.quarter_car import VehicleParams
from jaxdamper.vehicle.step_budget import (
    TSIT5_STABILITY_RADIUS,
    check_step_budget,
    linear_spectral_radius,
)


# ---- the step budget --------------------------------------------------------------------
def _tsit5_region_radius():
    """Largest |z| with |R(z)| <= 1 in the left half-plane, R Tsit5's stability function
    built from diffrax's own tableau (independent of the constant in step_budget.py)."""
    from diffrax._solver.tsit5 import _tsit5_tableau as tab

    s = len(tab.b_sol)
    A = np.zeros((s, s))
    for i, row in enumerate(tab.a_lower):
        A[i + 1, :i + 1] = np.asarray(row)
    b = np.asarray(tab.b_sol)

    def R(z):
        # (I − zA)⁻¹·1 by forward substitution (A is strictly lower triangular), for every z of
        # the array at once (a 7 × 7 solve per point in a Python loop took ~8 CPU-s)
        k = []
        for i in range(s):
            k.append(1 + z * sum((A[i, j] * k[j] for j in range(i)), np.zeros_like(z)))
        return 1 + z * sum(b[i] * k[i] for i in range(s))

    rs = np.linspace(0.01, 30.0, 3000)
    ths = np.linspace(np.pi / 2, np.pi, 91)
    inside = np.abs(R(rs[None, :] * np.exp(1j * ths)[:, None])) <= 1 + 1e-12
    return float(np.max(np.where(inside, rs[None, :], 0.0)))


def test_tsit5_stability_radius():
    r = _tsit5_region_radius()
    # the constant must not be below the region (a smaller one would refuse runs that fit)
    assert r <= TSIT5_STABILITY_RADIUS <= r + 0.02, r


def test_spectral_radius_closed_forms():
    # a rigid tyre-less limit: the wheel-hop frequency sqrt((k_s + k_t)/m_u) dominates
    v = VehicleParams(m_s=4500.0, m_u=1.0, k_s=4e5, k_t=2e8, c_t=0.0)
    body = np.sqrt(4e5 / 4500.0)
    hop = np.sqrt((4e5 + 2e8) / 1.0)
    rho = linear_spectral_radius(v)
    assert abs(rho - hop) / hop < 1e-3 and rho > body
    # tyre damping alone on a light wheel: the real eigenvalue -c_t/m_u
    v = VehicleParams(m_s=4500.0, m_u=1e-3, k_s=1.0, k_t=1.0, c_t=2e3)
    assert abs(linear_spectral_radius(v) - 2e3 / 1e-3) / 2e6 < 1e-6


def test_step_budget_refuses_only_beyond_max_steps():
    import diffrax

    light = VehicleParams(m_u=1e-6)
    with pytest.raises(ValueError, match=r"m_u=1e-06 kg.*max_steps=400000"):
        check_step_budget(light, 3.0, 400_000)
    check_step_budget(VehicleParams(), 12.0, 400_000)  # the reference truck corner runs
    check_step_budget(light, 3.0, 400_000, diffrax.Kvaerno5())  # implicit: no stability bound


def test_cli_refuses_an_absurd_wheel_before_solving(monkeypatch, capsys):
    import jaxdamper.vehicle.simulate as sim
    from jaxdamper.cli import main

    def never(*a, **k):
        raise AssertionError("solved before the check")

    monkeypatch.setattr(sim, "solve_vehicle", never)
    assert main(["vehicle", "--set", "m_u=1e-6", "--t-end", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fastest mode" in err[0] and "kvaerno5" in err[0]


# ---- a signal while the program starts ---------------------------------------------------
@pytest.mark.parametrize("sig,code,word", [(signal.SIGINT, 130, "interrupted"),
                                           (signal.SIGTERM, 143, "terminated")])
def test_startup_handler_leaves_with_one_line(sig, code, word):
    """The handler the package installs when it is the program, exercised deterministically:
    the child pretends to be the `jaxdamper` script, installs it, and signals itself."""
    child = textwrap.dedent(f"""\
        import os, signal, sys, time
        sys.argv[0] = "/usr/bin/jaxdamper"
        # a start from a terminal (a background shell job would inherit SIGINT ignored)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        from jaxdamper import _startup_signals
        _startup_signals.install()
        os.kill(os.getpid(), {int(sig)})
        time.sleep(30)
        """)
    r = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == code, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert lines == [f"jaxdamper: {word}{' (SIGTERM)' if code == 143 else ''} while starting: "
                     "nothing was computed"], r.stderr


def test_library_import_keeps_python_handlers():
    child = ("import signal; before = (signal.getsignal(signal.SIGINT), "
             "signal.getsignal(signal.SIGTERM)); import jaxdamper; "
             "assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) "
             "== before")
    r = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr


def _sigint_default():  # as from a terminal, even when this test runs in a background job
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("delay", [0.3, 1.0])
def test_ctrl_c_early_in_the_program_is_one_line(delay, tmp_path):
    """Ctrl-C while `python -m jaxdamper` imports JAX (0.3 s) or just after: exit 130 and one
    line either way, never a KeyboardInterrupt traceback (the default before this fix). A
    command that runs on for minutes after its import (a long `simulate`): `groups`, used
    before, now ends about when the later signal is sent, since the program leaves without
    the interpreter's shutdown, and the test skipped."""
    proc = subprocess.Popen([sys.executable, "-m", "jaxdamper", "simulate", "--periods", "3000",
                             "--max-steps", "100000000", "--n-save", "3000",
                             "--out", str(tmp_path / "sim.csv")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=_sigint_default)
    time.sleep(delay)
    if proc.poll() is not None:
        pytest.skip("the command ended before the signal")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the command ended before the signal was delivered")
    assert proc.returncode == 130, (proc.returncode, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxdamper: interrupted"), err
    assert "Traceback" not in err
