"""The adjuster model (MODELS.md §9): the four adjuster positions of a four-way adjustable
damper mapped to physical parameters of the fitted model, coefficients fitted jointly over a
test log (`jaxdamper fit --recordings LOG.toml`, docs/calibration.md §9).

**Public interface** (issue 19 builds its click search on it)::

    adjusted_params(fit_or_model, positions: dict[str, float | jax array],
                    params: Params | None = None) -> Params

`fit_or_model` is a fit.json dict (its `"params"` are the damper at the reference positions,
its `"adjusters"` the laws) or an `AdjusterModel` with `params` given. `positions` maps
adjuster names (`hsc`, `hsr`, `lsc`, `lsr`) to positions as logged (clicks/turns, floats or
traced JAX scalars); a name left out stays at its reference position. The result is a pure,
differentiable function of the positions (no Python branching on their values), so
`jax.grad`/`jax.jit` over positions work.

**Laws.** Each adjuster moves one parameter ("target") by one law, with Δ = position −
reference and c the fitted coefficient:

* `"exp"`: v = v_ref·exp(c·Δ) — a constant fraction per click. Default for the low-speed
  adjusters: the needle of a bleed orifice in parallel with the valve (MODELS.md §9) changes
  the bleed's flow area by a fraction per click; we let `lsc` move the compression orifice
  diameter `d` and `lsr` the rebound orifice `d_reb` (in the quasi-static-valve model the
  orifice *is* the bleed path in parallel with the blow-off valve, eq 36). Positive for every
  position, so extrapolation can never give a negative diameter.
* `"linear"`: v = v_ref·(1 + c·Δ), floored smoothly at 1 % of v_ref — a screw that preloads
  the blow-off spring or shim stack moves its precompression by a fixed length per turn.
  Default for `hsc` (compression valve preload `x_pre`) and `hsr` (rebound `reb_x_pre`).
* `"log"`: v = v_ref·(1 + c·ln(p/p_ref)) (p the position itself, > 0), floored as linear —
  a preload that grows ever less per position: a screw on a degressive (softening) stack
  characteristic, such as coned-disc (Belleville-like) shims flattening. One coefficient:
  the preload vanishes at p₀ = p_ref·e^{−1/c}. The rebound knee read off the curves,
  ≈ 70 → 235 → 330 N over hsr 1 → 2 → 3 (0.30 : 1 : 1.40 of the middle), is followed by it
  with c ≈ 1.0 from either end alone, but the joint fit and leave-one-setting-out are worse
  with it than with "linear" (docs/calibration.md §14): an option, not the default.

An adjuster may move several parameters (each with its own law and coefficient; a parameter is
moved by one adjuster at most): in `AdjusterModel` it then appears once per parameter in
`names`; in fit.json its first law is at the top of its entry, the others under `"also"`.

Coefficients are fitted as plain numbers (not log scales) within `COEF_BOUNDS`. The choice
between laws is a config key (`[adjusters] lsc = {parameter = "d", law = "exp"}`) and was
made on the leave-one-setting-out errors (docs/calibration.md §9).
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, Optional

import jax.numpy as jnp

from jaxdamper.params import Params

__all__ = ["ADJUSTERS", "DEFAULT_LAWS", "LAWS", "AdjusterModel", "adjusted_params",
           "adjuster_model_from_fit", "adjuster_model_for_log", "extrapolation_warnings",
           "positions_from_name",
           "COEF_BOUNDS", "split_positions"]

ADJUSTERS = ("hsc", "hsr", "lsc", "lsr")
LAWS = ("exp", "linear", "log")
DEFAULT_LAWS = {"hsc": ("x_pre", "linear"), "hsr": ("reb_x_pre", "linear"),
                "lsc": ("d", "exp"), "lsr": ("d_reb", "exp")}
# per position unit: exp ±1 is a factor e per click; linear ±0.45 keeps 1 + cΔ > 0 over Δ = ±2
# log 3: over positions 1..3 about 2, 1 + c·ln(p/2) spans the floor .. 2.2 (a 3-fold knee range)
COEF_BOUNDS = {"exp": (-1.0, 1.0), "linear": (-0.45, 2.0), "log": (-1.0, 3.0)}
_FLOOR = 0.01


def _value(p: Params, name: str):
    if name.startswith("reb_"):
        return getattr(p.rebound_valve, name[4:])
    v = getattr(p, name)
    if v is None and name in ("d_reb", "l_reb"):
        v = getattr(p, name[:-4])
    return v


@dataclasses.dataclass(frozen=True)
class AdjusterModel:
    """Which adjusters act (`names`), the parameter each moves (`targets`), by which law
    (`laws`, `"exp"` or `"linear"`), about which reference position (`reference`), and the
    range of positions the coefficients were fitted over (`lo`, `hi`). Hashable: a static
    part of the compiled residual."""

    names: tuple
    targets: tuple
    laws: tuple
    reference: tuple
    lo: tuple
    hi: tuple

    def __post_init__(self):
        n = len(self.names)
        if not all(len(x) == n for x in (self.targets, self.laws, self.reference, self.lo,
                                         self.hi)):
            raise ValueError("AdjusterModel: names, targets, laws, reference, lo, hi must have "
                             "one entry per adjuster")
        for name, law, lo, ref in zip(self.names, self.laws, self.lo, self.reference):
            if law not in LAWS:
                raise ValueError(f"adjuster {name}: law {law!r} is not allowed: use one of "
                                 f"{', '.join(LAWS)}")
            if law == "log" and min(lo, ref) <= 0:
                raise ValueError(f"adjuster {name}: law \"log\" needs positions > 0 (counted "
                                 "from the zero-preload stop); use \"linear\" or \"exp\"")
        if len(set(self.targets)) != n:
            raise ValueError("adjusters: each parameter can be moved by one adjuster only")

    @property
    def adjusters(self) -> tuple:
        """The adjuster names, once each, in order (an adjuster may move several parameters:
        it then appears once per parameter in `names`)."""
        return tuple(dict.fromkeys(self.names))

    def coef_names(self) -> tuple:
        out = []
        for n, t in zip(self.names, self.targets):
            out.append(f"c_{n}" if self.names.count(n) == 1 else f"c_{n}_{t}")
        return tuple(out)

    def apply(self, p: Params, coef, positions) -> Params:
        """`p` (the damper at the reference positions) moved to `positions` (a sequence in
        the order of `names`, floats or tracers) with coefficients `coef` (same order)."""
        changes = {}
        for i, (tgt, law, ref) in enumerate(zip(self.targets, self.laws, self.reference)):
            v0 = _value(p, tgt)
            dx = jnp.asarray(positions[i], dtype=jnp.float64) - ref
            c = coef[i]
            if law == "exp":
                changes[tgt] = v0 * jnp.exp(c * dx)
                continue
            if law == "linear":
                u = 1.0 + c * dx
            else:  # log: 1 + c·ln(p/p_ref); p ≤ 0 has no logarithm: clipped at 1e-6·p_ref
                pos = jnp.maximum(dx + ref, 1e-6 * ref)
                u = 1.0 + c * jnp.log(pos / ref)
            # a smooth floor at _FLOOR·v0 (softplus, width 1 % of v0)
            changes[tgt] = v0 * (_FLOOR + _FLOOR * jnp.logaddexp(0.0, (u - _FLOOR) / _FLOOR))
        if any(t.startswith("reb_") for t in self.targets):
            p = p.with_rebound_valve()
        return p.replace(**changes)

    def coef_bounds(self):
        return [COEF_BOUNDS[law] for law in self.laws]

    def as_json(self, coef, stderr=None) -> dict:
        """fit.json's `"adjusters"`: per adjuster its first law (`parameter`, `law`,
        `coefficient`, …) and, when it moves more parameters, the others under `"also"`."""
        out = {}
        for i, (n, tgt, law, ref, lo, hi) in enumerate(zip(self.names, self.targets, self.laws,
                                                           self.reference, self.lo, self.hi)):
            formula = {"exp": f"{tgt} = {tgt}_ref * exp(c * ({n} - {ref:g}))",
                       "linear": f"{tgt} = {tgt}_ref * (1 + c * ({n} - {ref:g}))",
                       "log": f"{tgt} = {tgt}_ref * (1 + c * ln({n} / {ref:g}))"}[law]
            e = dict(parameter=tgt, law=law, formula=formula, coefficient=float(coef[i]))
            if stderr is not None:
                e["stderr"] = float(stderr[i])
            if n in out:
                out[n].setdefault("also", []).append(e)
            else:
                out[n] = dict(e, reference=float(ref), fitted_range=[float(lo), float(hi)])
        return out

    def coefficients_from_json(self, adj: dict) -> list:
        out, seen = [], {}
        for n in self.names:
            k = seen.get(n, 0)
            seen[n] = k + 1
            e = adj[n] if k == 0 else adj[n]["also"][k - 1]
            out.append(float(e["coefficient"]))
        return out


def adjuster_model_from_fit(fit: dict) -> Optional[AdjusterModel]:
    """The `AdjusterModel` and coefficients of a fit.json's `"adjusters"` (None if absent)."""
    adj = fit.get("adjusters")
    if not adj:
        return None
    try:
        rows = []
        for n, a in adj.items():
            ref, lo, hi = (float(a["reference"]), float(a["fitted_range"][0]),
                           float(a["fitted_range"][1]))
            for e in [a] + list(a.get("also", [])):
                rows.append((n, e["parameter"], e["law"], ref, lo, hi))
        return AdjusterModel(*(tuple(c) for c in zip(*rows)))
    except (KeyError, TypeError, IndexError, ValueError, AttributeError) as e:
        raise ValueError(f"fit.json \"adjusters\" is malformed ({e!r}): write it with "
                         "jaxdamper fit --recordings") from None


def adjuster_model_for_log(entries, laws: Optional[Mapping] = None):
    """The adjuster model of a test log (`config.load_test_log` entries): every adjuster the log
    gives whose position varies, moving its `DEFAULT_LAWS` parameter or the ones `laws` names
    (name → [(parameter, law), …]), the reference at the middle of the logged range.
    Returns (AdjusterModel or None, positions per entry, notes on adjusters left out)."""
    laws = dict(laws or {})
    notes, use = [], []
    for n in entries[0].positions:
        vals = [e.positions[n] for e in entries]
        if max(vals) == min(vals):
            notes.append(f"adjuster {n} is at {vals[0]:g} in every run: not fitted (its law "
                         "needs two positions)")
            continue
        if n not in DEFAULT_LAWS and n not in laws:
            raise ValueError(f"adjuster {n!r} has no law: declare it in the config, [adjusters] "
                             f"{n} = {{parameter = \"...\", law = \"exp\"}}")
        use.append(n)
    if not use:
        return None, None, notes
    rows = []
    for n in use:
        lo = min(e.positions[n] for e in entries)
        hi = max(e.positions[n] for e in entries)
        for t, law in laws.get(n, [DEFAULT_LAWS[n]]):
            rows.append((n, t, law, 0.5 * (lo + hi), lo, hi))
    am = AdjusterModel(*(tuple(c) for c in zip(*rows)))
    return am, [{n: e.positions[n] for n in use} for e in entries], notes


def split_positions(values: Mapping[str, float], adjusters=ADJUSTERS):
    """(positions, the rest) of a `--set`-style mapping."""
    pos = {k: v for k, v in values.items() if k in adjusters}
    return pos, {k: v for k, v in values.items() if k not in adjusters}


def adjusted_params(fit_or_model, positions: Mapping[str, object],
                    params: Optional[Params] = None, coef=None) -> Params:
    """The damper's parameters at adjuster `positions` (see the module docstring).

    `fit_or_model`: a fit.json dict with `"adjusters"` (then `params` defaults to its
    `"params"`, `coef` to its coefficients), or an `AdjusterModel` (then `params`, the damper at
    the reference positions, and `coef`, one per adjuster, are required). Unknown names in
    `positions` raise `ValueError`; missing ones stay at the reference."""
    if isinstance(fit_or_model, AdjusterModel):
        am = fit_or_model
        if params is None or coef is None:
            raise ValueError("adjusted_params with an AdjusterModel needs params and coef")
    else:
        from jaxdamper.params import params_from_mapping

        am = adjuster_model_from_fit(fit_or_model)
        if params is None:
            params = params_from_mapping(fit_or_model["params"])
        if am is None:
            if positions:
                raise ValueError(f"adjuster {sorted(positions)[0]!r}: this fit has no adjuster "
                                 "model (fit a test log: jaxdamper fit --recordings LOG.toml)")
            return params
        if coef is None:
            coef = am.coefficients_from_json(fit_or_model["adjusters"])
    bad = set(positions) - set(am.names)
    if bad:
        raise ValueError(f"adjuster {sorted(bad)[0]!r} is not in this fit's adjuster model: "
                         f"it has {', '.join(am.adjusters) or 'none'}")
    pos = [positions.get(n, ref) for n, ref in zip(am.names, am.reference)]
    return am.apply(params, coef, pos)


def extrapolation_warnings(am: Optional[AdjusterModel], positions: Mapping[str, float]) -> list:
    """One line per concrete position outside the range its coefficient was fitted over."""
    out = []
    if am is None:
        return out
    seen = set()
    for n, lo, hi in zip(am.names, am.lo, am.hi):
        if n in positions and n not in seen:
            seen.add(n)
            v = float(positions[n])
            if v < lo - 1e-9 or v > hi + 1e-9:
                out.append(f"{n}={v:g} is outside the fitted range [{lo:g}, {hi:g}]: "
                           "extrapolated by the adjuster law")
    return out


def positions_from_name(path: str) -> dict:
    """`t<run>_<hsc>_<hsr>_<lsc>_<lsr>_…` in a dyno file name (the dataset's convention) →
    positions, else {}."""
    import os
    import re

    m = re.match(r"^t\d+_(\d+(?:\.\d+)?)_(\d+(?:\.\d+)?)_(\d+(?:\.\d+)?)_(\d+(?:\.\d+)?)(?:_|\.|$)",
                 os.path.basename(path))
    if not m:
        return {}
    return {n: float(v) for n, v in zip(ADJUSTERS, m.groups())}


