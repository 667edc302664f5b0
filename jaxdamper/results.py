"""Typed results with mapping access: what the public functions return.

A result is a frozen dataclass (or an `equinox.Module`, itself one, when it travels through
`jax.vmap`/`jax.jit` as a pytree) with attribute access (`r.energy`) and, through
`MappingResult`, the mapping access of the dicts these functions used to return
(`r["energy"]`, `r.keys()`, `dict(r)`, `r.to_dict()`), so JSON writers and existing callers
stay the same. Optional fields (`_optional`) that are None are absent from the mapping, as
from the dicts they replace.

The results themselves live with the functions that make them: `metrics.PeriodMetrics`,
`sweep.SweepSummary`, `design.DesignResult` / `design.DesignCheck`,
`derivatives.SobolResult`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Iterator

__all__ = ["MappingResult"]


class MappingResult:
    """Read-only mapping access over a dataclass's fields (module docstring)."""

    _optional: ClassVar[tuple] = ()

    def keys(self) -> tuple:
        return tuple(f.name for f in dataclasses.fields(self)
                     if not (f.name in self._optional and getattr(self, f.name) is None))

    def __getitem__(self, key: str) -> Any:
        if key not in self.keys():
            raise KeyError(key)
        return getattr(self, key)

    def __contains__(self, key) -> bool:
        return key in self.keys()

    def __iter__(self) -> Iterator[str]:
        return iter(self.keys())

    def __len__(self) -> int:
        return len(self.keys())

    def get(self, key: str, default: Any = None) -> Any:
        return getattr(self, key) if key in self.keys() else default

    def items(self):
        return tuple((k, getattr(self, k)) for k in self.keys())

    def values(self):
        return tuple(getattr(self, k) for k in self.keys())

    def to_dict(self) -> dict:
        """The result as a plain dict (what a JSON writer takes)."""
        return dict(self.items())
