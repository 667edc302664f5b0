"""What produced an output: the versions that move results (values change at ~1e-6 with XLA
and diffrax releases) and the configuration that was run.

Every output records `provenance(config)`: sweep store attributes, fit/optimize/vehicle JSON,
and a `# jaxdamper …` comment line or JSON sidecar next to CSV files.
"""

from __future__ import annotations

import hashlib
import json
import platform
from importlib import metadata
from typing import Any, Optional

__all__ = ["versions", "provenance", "config_digest"]

_PACKAGES = ("jaxdamper", "jax", "jaxlib", "diffrax", "equinox", "numpy")


def versions() -> dict:
    """Installed versions of jaxdamper and the packages its numbers depend on."""
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:  # pragma: no cover - source tree, not installed
            out[name] = "unknown"
    out["python"] = platform.python_version()
    return out


def config_digest(config: Any) -> str:
    """SHA-256 (first 16 hex digits) of a JSON-serialisable configuration."""
    text = json.dumps(config, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def provenance(config: Optional[Any] = None) -> dict:
    """`{"versions": {...}, "config": config, "config_digest": ...}` for an output file."""
    out: dict = {"versions": versions()}
    if config is not None:
        out["config"] = config
        out["config_digest"] = config_digest(config)
    return out


def csv_comment(config: Optional[Any] = None) -> str:
    """One `# jaxdamper ...` comment line (no newline) for the top of a CSV file."""
    v = versions()
    text = " ".join(f"{k}={v[k]}" for k in ("jaxdamper", "jax", "diffrax"))
    if config is not None:
        text += " config=" + json.dumps(config, sort_keys=True, default=str)
    return "# " + text

