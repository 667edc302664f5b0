"""What every benchmark script shares: timing (median of N, interleaved rounds, wall and CPU
seconds), the machine and its load, a fresh-process CLI run with peak memory, and the result file.

A script answers one question and writes `benchmarks/results/<name>.json`:

    res = Result("sweep", "How long does BD-10k take ...?", __file__)
    res.table("End to end", ["run", "wall [s]"], rows, note="...")
    res.value("cold_wall_s", 38.6)      # headline numbers (RESULTS.md quotes them)
    res.raw["samples"] = [...]          # raw samples, kept as measured
    res.save()                          # writes the JSON and renders its page (render.py)

`python benchmarks/render.py` turns every JSON into `results/<name>.md` and the index
`benchmarks/RESULTS.md`; nothing else writes those pages.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
# JAXDAMPER_BENCH_RESULTS redirects a run's JSON and page (a smoke test must not overwrite
# the measured results); the index is only rewritten for the real results folder
DEFAULT_RESULTS = os.path.join(HERE, "results")
RESULTS = os.environ.get("JAXDAMPER_BENCH_RESULTS") or DEFAULT_RESULTS
BETA_D = os.path.join(ROOT, "sweeps", "beta_d.toml")


def load() -> float:
    """1-minute load average (the machine is shared: quote it beside every wall time)."""
    return round(os.getloadavg()[0], 2)


def machine() -> dict:
    out = dict(machine=platform.machine(), system=platform.system(), cpus=os.cpu_count(),
               python=platform.python_version())
    for mod in ("jax", "jaxlib", "diffrax", "equinox", "numpy", "scipy"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # not installed or no version: leave it out
            pass
    try:
        out["commit"] = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"],
                                       capture_output=True, text=True).stdout.strip()
    except OSError:
        pass
    return out


class Clock:
    """`with Clock() as c: ...` then c.wall, c.cpu (this process, all threads, seconds)."""

    def __enter__(self):
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self._w
        self.cpu = time.process_time() - self._c


def timed(fn):
    """(wall, cpu, result) of one call."""
    with Clock() as c:
        out = fn()
    return c.wall, c.cpu, out


def median_of(fn, n: int = 3) -> tuple[float, list]:
    """Median wall seconds of n calls and the samples."""
    ts = [timed(fn)[0] for _ in range(n)]
    return statistics.median(ts), ts


def interleaved(fns: dict, n: int = 5) -> dict:
    """Wall and CPU samples of each callable, timed in interleaved rounds so that a change of
    load during the run affects every entry alike: {name: {"wall": [...], "cpu": [...]}}."""
    out = {k: dict(wall=[], cpu=[]) for k in fns}
    for _ in range(n):
        for k, fn in fns.items():
            w, c, _ = timed(fn)
            out[k]["wall"].append(w)
            out[k]["cpu"].append(c)
    return out


def med(xs):
    return statistics.median(xs)


def _tree_rss(ps) -> int:
    import psutil

    try:
        procs = [ps] + ps.children(recursive=True)
    except psutil.NoSuchProcess:
        return 0
    total = 0
    for p in procs:
        try:
            total += p.memory_info().rss
        except psutil.NoSuchProcess:
            pass
    return total


def run_process(cmd: list, env: dict | None = None, cwd: str | None = None) -> dict:
    """Run `cmd` in a fresh process: wall, CPU of the process and its reaped children, peak RSS
    of the whole process tree (sampled every 0.1 s) and its stdout."""
    import psutil

    env = dict(os.environ, **(env or {}))
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    load0, t0 = load(), time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=cwd)
    ps, peak = psutil.Process(proc.pid), [0]

    def sample():
        while proc.poll() is None:
            peak[0] = max(peak[0], _tree_rss(ps))
            time.sleep(0.1)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    th.join()
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[:4]} failed ({proc.returncode}): {err.strip()[-1500:]}")
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    return dict(wall_s=wall, cpu_s=cpu, peak_rss_mb=peak[0] / 2**20, load_start=load0,
                stdout=out)


def run_sweep_cli(config_text: str, cache: str | None = None, extra=(), keep=()) -> dict:
    """`jaxdamper sweep` of `config_text` in a fresh process; `cache`: the persistent compile
    cache directory (None: a new empty one, i.e. a cold start). The CLI's JSON summary plus
    wall_s, cpu_s, peak_rss_mb, load_start, the summed solver steps and, under "arrays", the
    store variables named in `keep` (flat, C order of the grid)."""
    tmp = tempfile.mkdtemp(prefix="bench_")
    try:
        cfg = os.path.join(tmp, "c.toml")
        with open(cfg, "w") as fh:
            fh.write(config_text)
        store = os.path.join(tmp, "o.zarr")
        r = run_process([sys.executable, "-m", "jaxdamper", "sweep", cfg, "--out", store,
                         "--json", "--no-progress", *extra],
                        env=dict(JAXDAMPER_JAX_CACHE=cache or os.path.join(tmp, "cache")))
        r.update(json.loads(r.pop("stdout")))
        import xarray as xr

        ds = xr.open_zarr(store)
        r["steps_total"] = int(ds.n_steps.sum())
        r["arrays"] = {k: ds[k].values.ravel() for k in keep}
        return r
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def beta_d_text(nb=100, nd=100, beta=(1e-10, 1e-8), periods=2, chunk=None, base="") -> str:
    """sweeps/beta_d.toml (BD-10k) with another grid size, β range, periods, chunk size or
    extra `[base]` lines."""
    import re

    text = open(BETA_D).read()
    text = text.replace("logspace = [1e-10, 1e-8, 100]",
                        f"logspace = [{beta[0]!r}, {beta[1]!r}, {nb}]")
    text = text.replace("linspace = [1e-4, 2.5e-3, 100]", f"linspace = [1e-4, 2.5e-3, {nd}]")
    text = text.replace("periods = 2", f"periods = {periods}")
    if chunk is not None:
        text = text.replace("chunk_size = 128", f"chunk_size = {chunk}")
    if base:  # the [base] line carries a comment
        text = re.sub(r"^\[base\].*$", lambda m: m.group(0) + "\n" + base, text, count=1,
                      flags=re.M)
    return text


def beta_d_config(nb=100, nd=100, **kw):
    """BD-10k as a `SweepConfig` (in-process runs), other fields replaced by `kw`."""
    import jaxdamper as jd

    d = jd.load_config(BETA_D).to_dict()
    d["grid"] = {"beta": {"logspace": [1e-10, 1e-8, nb]}, "d": {"linspace": [1e-4, 2.5e-3, nd]}}
    d.update(kw)
    return jd.SweepConfig.from_dict(d)


def dump_json(d: dict, path: str):
    """Indented JSON with lists of plain numbers on one line (raw samples stay readable)."""
    import re

    text = json.dumps(d, indent=1, default=float)
    text = re.sub(r"\[\s*([-+.\deE]+(?:,\s*[-+.\deE]+)*)\s*\]",
                  lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]", text)
    with open(path, "w") as fh:
        fh.write(text + "\n")


class Result:
    """The data one script writes: question, machine, load, tables, headline values, raw."""

    def __init__(self, name: str, question: str, script: str, command: str = ""):
        script = os.path.relpath(os.path.abspath(script), ROOT)
        self.d = dict(name=name, question=question, script=script,
                      command=command or " ".join(["python", script, *sys.argv[1:]]),
                      source="measured by the script",
                      date=datetime.datetime.now(datetime.timezone.utc).isoformat("T", "seconds"),
                      machine=machine(), load=dict(start=load()), values={}, tables=[],
                      notes=[], raw={})
        self.raw = self.d["raw"]

    def value(self, key: str, v, text: str = ""):
        """A headline number (with a one-line reading of it, quoted in RESULTS.md)."""
        self.d["values"][key] = v
        if text:
            self.d.setdefault("headline", []).append(text)

    def table(self, title: str, columns: list, rows: list, note: str = "", formats=None):
        """`formats`: optional format specs per column (".3f", ",d", "+.1e"; "" = default)."""
        t = dict(title=title, note=note, columns=list(columns), rows=[list(r) for r in rows])
        if formats:
            t["formats"] = list(formats)
        self.d["tables"].append(t)

    def note(self, text: str):
        self.d["notes"].append(text)

    def previous(self) -> dict:
        """This result's file as it is now ({} if none): its `raw` holds the parts measured
        before, which a script that reruns only some parts keeps."""
        path = os.path.join(RESULTS, self.d["name"] + ".json")
        if not os.path.exists(path):
            return {}
        with open(path) as fh:
            old = json.load(fh)
        return old if "question" in old else {}

    def kept(self, parts, old: dict):
        """Say which raw parts were kept from `old` (measured earlier, not in this run)."""
        if parts:
            self.note(f"Kept from the run of {old.get('date', '?')[:10]} (source: "
                      f"{old.get('source', '?')}), not rerun: {', '.join(sorted(parts))}.")

    def rebuilt_from(self, old: dict):
        """Tables rebuilt from `old`'s raw parts (no new measurement): keep its provenance
        (date, machine, load, source, command) and its notes."""
        for k in ("date", "machine", "load", "source", "command"):
            if k in old:
                self.d[k] = old[k]
        self._old_notes = old.get("notes", [])

    def save(self) -> str:
        self.d["notes"] += [n for n in getattr(self, "_old_notes", []) if n not in self.d["notes"]]
        if "sections" not in self.d:  # dated hand-written sections (render.py) outlive a rerun
            kept = self.previous().get("sections")
            if kept:
                self.d["sections"] = kept
        self.d["load"].setdefault("end", load())
        os.makedirs(RESULTS, exist_ok=True)
        path = os.path.join(RESULTS, self.d["name"] + ".json")
        dump_json(self.d, path)
        sys.path.insert(0, HERE)
        import render

        render.render_file(path)
        if os.path.abspath(RESULTS) == os.path.abspath(DEFAULT_RESULTS):
            render.write_index()
        print(f"wrote {path}", flush=True)
        return path
