"""What `jaxdamper optimize` writes: the history in long form (CSV/JSON), the final JSON
object and the history plot."""

from __future__ import annotations

from typing import Optional

import numpy as np

from jaxdamper.design.energy import DesignProblem
from jaxdamper.params import params_as_dict


def history_rows(result: dict, problem: DesignProblem) -> tuple:
    """(header, rows) of the history in long form: one row per iteration and start."""
    names = list(problem.names)
    cons = list(problem.constraint_names)
    header = (["iteration", "start", "energy", "force_max", "force_min", "objective"] + names
              + [f"g_{c}" for c in cons] + [f"lambda_{c}" for c in cons]
              + ["mu", "lagrangian", "grad_norm", "valve_openings", "status"])
    rows = []
    for rec in result["history"]:
        for s in range(rec["x"].shape[0]):
            rows.append([rec["iteration"], s, rec["aux"]["energy"][s], rec["aux"]["force_max"][s],
                         rec["aux"]["force_min"][s], rec["objective"][s],
                         *np.exp(rec["x"][s]), *rec["constraints"][s], *rec["lam"][s],
                         rec["mu"][s], rec["lagrangian"][s], rec["grad_norm"][s],
                         rec["aux"]["valve_openings"][s], rec["aux"]["status"][s]])
    return header, rows


def final_json(result: dict, problem: DesignProblem, check: Optional[dict] = None) -> dict:
    """The `--json` object: `params`, `energy`, `force_max` (+ diagnostics)."""
    b = result["best"]
    out = dict(params=result["params"], energy=result["energy"], force_max=result["force_max"],
               force_min=result["force_min"], feasible=bool(result["feasible"][b]),
               limits={"force_max": problem.force_max_limit,
                       "force_min": problem.force_min_limit},
               best_start=b, iterations=int(result["iterations"]),
               converged=bool(result["converged"]),
               wall_time_s=float(result["wall_time_s"]),
               starts=[dict(params={n: float(v) for n, v in zip(problem.names,
                                                                 np.exp(result["x"][s]))},
                            energy=float(result["aux"]["energy"][s]),
                            force_max=float(result["aux"]["force_max"][s]),
                            feasible=bool(result["feasible"][s]))
                       for s in range(result["x"].shape[0])],
               all_params=params_as_dict(result["base"]))
    if problem.temperature_limit is not None:   # self-heating (docs/models.md §10)
        out["limits"]["temperature_max"] = problem.temperature_limit
        out["temperature_max"] = result["temperature_max"]
    if check is not None:
        out["check"] = dict(check)
    return out


def plot_history(result: dict, problem: DesignProblem, path: str) -> None:
    """Energy, peak force / limit and the design variables against iteration, every start."""
    from jaxdamper._mpl import pyplot as _pyplot

    plt = _pyplot()
    hist = result["history"]
    it = np.array([r["iteration"] for r in hist])
    n_s = hist[0]["x"].shape[0]
    nv = len(problem.names)
    fig, axes = plt.subplots(1, 2 + nv, figsize=(4 * (2 + nv), 3.6))
    for s in range(n_s):
        lw = 2.0 if s == result["best"] else 0.9
        axes[0].plot(it, [r["aux"]["energy"][s] for r in hist], lw=lw, label=f"start {s}")
        for c, lim, sign in (("force_max", problem.force_max_limit, 1.0),
                             ("force_min", problem.force_min_limit, -1.0)):
            if lim is not None:
                axes[1].plot(it, [sign * r["aux"][c][s] / lim for r in hist], lw=lw,
                             ls="-" if sign > 0 else ":")
        for j in range(nv):
            axes[2 + j].plot(it, [np.exp(r["x"][s, j]) for r in hist], lw=lw)
    axes[0].set(xlabel="iteration", ylabel="energy per cycle [J]", title="objective")
    axes[0].legend(fontsize=7)
    axes[1].axhline(1.0, color="k", lw=0.8)
    axes[1].set(xlabel="iteration", ylabel="peak force / limit", title="constraint")
    for j, n in enumerate(problem.names):
        axes[2 + j].set(xlabel="iteration", ylabel=f"{n} [SI]", yscale="log", title=n)
        axes[2 + j].axhline(problem.lower[j], color="0.6", lw=0.6)
        axes[2 + j].axhline(problem.upper[j], color="0.6", lw=0.6)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
