"""Deprecated name of `jaxdamper.toml_io` (the TOML reader), kept so that existing imports
keep working; import `jaxdamper.toml_io` instead."""

import warnings

from jaxdamper.toml_io import ConfigError, read_toml, refuse_compressed, reject_unknown

warnings.warn("jaxdamper.config is renamed jaxdamper.toml_io", DeprecationWarning, stacklevel=2)

__all__ = ["ConfigError", "read_toml", "reject_unknown", "refuse_compressed"]
