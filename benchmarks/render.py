"""The one renderer: every `benchmarks/results/<name>.json` → `results/<name>.md`, and the
index `benchmarks/RESULTS.md`.

    python benchmarks/render.py            # all pages and the index
    python benchmarks/render.py sweep      # one page (and the index)

A result file (written through `_common.Result`) holds: name, question, script, command,
source (measured by the script, or the old page and date its numbers were taken from), date,
machine, load {start, end}, values (headline numbers), headline (one line each), tables
[{title, note, columns, rows}], notes, raw, and optionally sections [{title, lines}]:
dated hand-written sections (a round's side-by-side measurement), rendered after the notes
as written and kept by `_common.Result.save` when the script reruns. Pages under results/
without a JSON (hand-written reports) are listed in the index as they are and never touched.
"""

from __future__ import annotations

import glob
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")

# the order of the index; names not listed follow alphabetically
ORDER = ("sweep", "compile", "step_cost", "memory", "batching", "solvers", "distributed",
         "core", "metrics_accuracy", "derivatives", "vehicle", "vehicle_design", "dyno", "fit",
         "figures", "smoothing", "sweep_issue9", "sweep_profile_before", "sweep_profile_after")


def fmt(v, spec: str = "") -> str:
    """A cell: `spec` (a format spec) if given and the value is a number; else ints with
    thousands separators, floats to 3 significant digits (no digits below 1000 dropped above
    it), None as a dash, anything else as written."""
    if spec and isinstance(v, (int, float)) and not isinstance(v, bool):
        return format(v, spec)
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        if v != v:
            return "nan"
        a = abs(v)
        if a == 0:
            return "0"
        if a >= 1000:
            return f"{v:,.0f}"
        return f"{v:.3g}"
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x) for x in v)
    return str(v)


def md_table(t: dict) -> list:
    L = [f"## {t['title']}", ""]
    if t.get("note"):
        L += [t["note"], ""]
    L.append("| " + " | ".join(t["columns"]) + " |")
    L.append("|" + "|".join("---" for _ in t["columns"]) + "|")
    specs = t.get("formats") or [""] * len(t["columns"])
    for r in t["rows"]:
        L.append("| " + " | ".join(fmt(c, f) for c, f in zip(r, specs)) + " |")
    return L + [""]


def machine_line(d: dict) -> str:
    m = d.get("machine", {})
    parts = [f"{m.get('machine', '?')}, {m.get('cpus', '?')} CPUs"]
    parts += [f"{k} {m[k]}" for k in ("python", "jax", "diffrax", "numpy", "scipy") if k in m]
    if m.get("commit"):
        parts.append(f"code at `{m['commit']}`")
    ld = d.get("load", {})
    load = ", ".join(f"{k} {ld[k]}" for k in ("start", "end") if ld.get(k) is not None)
    return ("Machine: " + ", ".join(parts) + (f"; 1-min load average {load}" if load else "")
            + " (the machine is shared with other jobs: wall times are upper bounds, CPU "
            "seconds and ratios measured side by side are the comparable figures).")


def render(d: dict) -> str:
    L = [f"# {d['name']}: {d['question']}", "",
         f"`{d['command']}` ({d['script']}); {d['date']}. "
         f"Source: {d.get('source', 'measured by the script')}.", "",
         machine_line(d), ""]
    if d.get("headline"):
        L += [f"- {h}" for h in d["headline"]] + [""]
    for t in d.get("tables", []):
        L += md_table(t)
    if d.get("notes"):
        L += ["## Notes", ""] + [f"* {n}" for n in d["notes"]] + [""]
    for s in d.get("sections", []):  # dated, hand-written sections: markdown lines as written
        L += [f"## {s['title']}", ""] + list(s["lines"]) + [""]
    L.append(f"_Rendered by `benchmarks/render.py` from `results/{d['name']}.json` "
             "(raw samples there)._")
    return "\n".join(L) + "\n"


def render_file(path: str) -> str:
    with open(path) as fh:
        d = json.load(fh)
    out = os.path.join(os.path.dirname(os.path.abspath(path)), d["name"] + ".md")
    with open(out, "w") as fh:
        fh.write(render(d))
    return out


def _or(v, dash="not recorded"):
    return dash if v is None else v


def _key(name):
    return (ORDER.index(name) if name in ORDER else len(ORDER), name)


def write_index() -> str:
    data = {}
    for p in glob.glob(os.path.join(RESULTS, "*.json")):
        with open(p) as fh:
            d = json.load(fh)
        if "question" in d:
            data[d["name"]] = d
    L = ["# Benchmark results", "",
         "One question per script; each writes `results/<name>.json` (the numbers, the machine, "
         "the load, raw samples) and `python benchmarks/render.py` turns them into the pages "
         "below and this index. Machine: the project's 2-core CPU machine, shared with other "
         "jobs, unless a page says otherwise. Ratios are measured side by side in one run.", "",
         "| question | page | script | measured | source |", "|---|---|---|---|---|"]
    for name in sorted(data, key=_key):
        d = data[name]
        src = "script" if d.get("source", "").startswith("measured by") else d["source"]
        L.append(f"| {d['question']} | [{name}](results/{name}.md) | `{d['script']}` | "
                 f"{d['date'][:10]}, load {_or(d.get('load', {}).get('start'))} | {src} |")
    L += [""]
    for name in sorted(data, key=_key):
        if data[name].get("headline"):
            L += [f"**{name}**: " + " ".join(data[name]["headline"]), ""]
    other = sorted(os.path.basename(p)[:-3] for p in glob.glob(os.path.join(RESULTS, "*.md"))
                   if os.path.basename(p)[:-3] not in data)
    if other:
        L += ["## Pages without a JSON (hand-written reports, kept as they are)", ""]
        L += [f"- [{n}](results/{n}.md)" for n in sorted(other, key=_key)] + [""]
    path = os.path.join(HERE, "RESULTS.md")
    with open(path, "w") as fh:
        fh.write("\n".join(L))
    return path


def main(argv=None):
    names = (argv if argv is not None else sys.argv[1:]) or None
    for p in sorted(glob.glob(os.path.join(RESULTS, "*.json"))):
        with open(p) as fh:
            d = json.load(fh)
        if "question" not in d:
            print(f"skipped {os.path.basename(p)}: not a result file", file=sys.stderr)
            continue
        if names is None or d["name"] in names:
            print(render_file(p))
    print(write_index())


if __name__ == "__main__":
    main()
