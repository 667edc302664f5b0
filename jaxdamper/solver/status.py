"""`Status`: how a solve ended, jaxdamper's own codes (stored in sweeps, returned by every
metric function as `status`).

The codes 0–13 mean what diffrax's `RESULTS` items of the same name mean (diffrax 0.7; the
numbers are the ones stores written before this enum carry, so old stores read the same);
`NONFINITE_VALUES` marks a point whose solver succeeded but whose values are not finite (a
sweep's own check), `UNKNOWN` a diffrax result this table does not name. `status_code` maps a
diffrax result to the code through diffrax's public comparison of results (traceable, vmaps),
not through the enumeration's private integer.
"""

from __future__ import annotations

import enum
import functools

import diffrax
import jax.numpy as jnp


class Status(enum.IntEnum):
    SUCCESS = 0
    MAX_STEPS_REACHED = 1
    SINGULAR = 2
    BREAKDOWN = 3
    STAGNATION = 4
    CONLIM = 5
    NONFINITE_INPUT = 6
    NONLINEAR_MAX_STEPS_REACHED = 7
    NONLINEAR_DIVERGENCE = 8
    NONFINITE = 9
    DT_MIN_REACHED = 10
    EVENT_OCCURRED = 11
    MAX_STEPS_REJECTED = 12
    INTERNAL_ERROR = 13
    UNKNOWN = 99
    NONFINITE_VALUES = 100

    @property
    def ok(self) -> bool:
        return self is Status.SUCCESS


# our code -> the diffrax RESULTS item of that name (those this diffrax has)
_DIFFRAX = {Status.SUCCESS: diffrax.RESULTS.successful}
_DIFFRAX.update({s: getattr(diffrax.RESULTS, s.name.lower()) for s in Status
                 if hasattr(diffrax.RESULTS, s.name.lower())})


def status_code(result) -> jnp.ndarray:
    """The `Status` code (int32 array, traceable) of a diffrax solution's `result`."""
    return functools.reduce(
        lambda acc, item: jnp.where(result == item[1], jnp.int32(item[0]), acc),
        _DIFFRAX.items(), jnp.int32(Status.UNKNOWN))


def describe(code: int) -> str:
    """`3` -> `"breakdown"`: the name of a status code, for messages and reports."""
    try:
        return Status(int(code)).name.lower()
    except ValueError:
        return f"unknown status {int(code)}"
