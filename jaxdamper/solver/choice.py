"""The solver and adjoint a solve is configured with: strategies as objects, chosen by name
from configs and the command line, with no silent substitution.

- `solver_by_name` / `default_solver`: `tsit5` (`Tsit5Unrolled`, diffrax's Tsit5 with its
  stage loop written out) or `kvaerno5` (L-stable ESDIRK, for stiff points).
- `Adjoint`: how derivatives pass through the solve, `Adjoint.FORWARD` (`jax.jacfwd` with
  `diffrax.ForwardMode`) or `Adjoint.REVERSE` (`jax.grad` with diffrax's checkpointed
  `RecursiveCheckpointAdjoint`); `Adjoint("forward")` reads the CLI's and configs' names.
- `solver_for_adjoint`: the (solver, diffrax adjoint) pair a solve runs with.
"""

from __future__ import annotations

import enum
import warnings

import diffrax
import jax

from jaxdamper.solver.tsit5 import Tsit5Unrolled

SOLVER_NAMES = ("tsit5", "kvaerno5")
DEFAULT_SOLVER = "tsit5"  # the name every config and CLI option defaults to


class Adjoint(str, enum.Enum):
    """How a derivative passes through the solve (docs/derivatives.md)."""

    FORWARD = "forward"
    REVERSE = "reverse"

    def diffrax_adjoint(self) -> diffrax.AbstractAdjoint:
        """The diffrax adjoint of this strategy."""
        if self is Adjoint.FORWARD:
            return diffrax.ForwardMode()
        return diffrax.RecursiveCheckpointAdjoint()

    @property
    def transform(self):
        """`jax.jacfwd` (forward) or `jax.grad` (reverse)."""
        return jax.jacfwd if self is Adjoint.FORWARD else jax.grad


ADJOINTS = tuple(a.value for a in Adjoint)


def adjoint_by_name(name) -> Adjoint:
    """`"forward"`/`"reverse"` (or an `Adjoint`) -> `Adjoint`; `ValueError` naming the
    allowed ones otherwise."""
    try:
        return Adjoint(name)
    except ValueError:
        raise ValueError(f"mode {name!r}: allowed are {', '.join(ADJOINTS)}") from None


def solver_by_name(name: str) -> diffrax.AbstractSolver:
    """The diffrax solver behind a configuration/CLI name: `tsit5` or `kvaerno5`."""
    if name not in SOLVER_NAMES:
        raise ValueError(f"solver {name!r}: allowed are {', '.join(SOLVER_NAMES)}")
    return default_solver(stiff=name == "kvaerno5")


def default_solver(stiff: bool = False, adjoint=None) -> diffrax.AbstractSolver:
    """Tsit5 (explicit, 5th order) or, for stiff points, Kvaerno5 (L-stable ESDIRK).

    Tsit5 is `Tsit5Unrolled` for the primal solve and forward mode, and diffrax's own
    `diffrax.Tsit5` (the same method) under a reverse-mode `adjoint`
    (`RecursiveCheckpointAdjoint`): checkpointed reverse mode recomputes steps and needs
    them to reproduce the forward pass bit for bit, which the unrolled stages, fused
    differently by XLA in the two passes, did not (a 7e-4 error in dW/dβ at the reference set,
    tests/test_gradients.py)."""
    if stiff:
        return diffrax.Kvaerno5()
    if isinstance(adjoint, diffrax.RecursiveCheckpointAdjoint):
        return diffrax.Tsit5()
    return Tsit5Unrolled()


def solver_for_adjoint(solver, adjoint):
    """The solver and diffrax adjoint a solve uses.

    No adjoint given: `diffrax.ForwardMode` for `Tsit5Unrolled` (it serves the primal solve and
    forward mode; `jax.grad` through it then fails loudly instead of silently), diffrax's
    `RecursiveCheckpointAdjoint` otherwise. A `Tsit5Unrolled` the caller passed together with
    reverse mode is not reproducible (see `default_solver`): it is replaced by `diffrax.Tsit5`,
    the same method, with a warning saying so (pass `diffrax.Tsit5()` or no solver to silence
    it)."""
    if isinstance(solver, Tsit5Unrolled):
        if adjoint is None:
            return solver, diffrax.ForwardMode()
        if isinstance(adjoint, diffrax.RecursiveCheckpointAdjoint):
            warnings.warn("Tsit5Unrolled under reverse mode (RecursiveCheckpointAdjoint) does not "
                          "reproduce its forward pass; solving with diffrax.Tsit5 (the same "
                          "method) instead. Pass diffrax.Tsit5() or no solver to silence this.",
                          UserWarning, stacklevel=3)
            return diffrax.Tsit5(), adjoint
    return solver, adjoint if adjoint is not None else diffrax.RecursiveCheckpointAdjoint()
