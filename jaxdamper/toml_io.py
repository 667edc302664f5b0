"""One reader for the project's TOML configuration files (sweep, design, Sobol, fit, vehicle).

Every config is read by `read_toml`, and every table's keys are checked by `reject_unknown`,
so a misspelt key is refused the same way everywhere: exit 2 and one line naming the key and
the keys allowed there.
"""

from __future__ import annotations

import tomllib

__all__ = ["ConfigError", "read_toml", "reject_unknown", "refuse_compressed", "DEPRECATED_KEYS",
           "drop_deprecated"]

# magic numbers of compressed files a user may hand over unpacked by mistake
_COMPRESSED = ((b"\x1f\x8b", "gzip", "gunzip"), (b"BZh", "bzip2", "bunzip2"),
               (b"\xfd7zXZ\x00", "xz", "unxz"), (b"PK\x03\x04", "zip", "unzip"),
               (b"\x28\xb5\x2f\xfd", "zstd", "unzstd"))


class ConfigError(ValueError):
    """A configuration file that cannot be used; reported as one line, exit status 2."""


def refuse_compressed(path: str, what: str = "file") -> None:
    """`ConfigError` naming the format when `path` is a compressed file (issue 23: a gzip
    file was reported as "not UTF-8" or "not a number"); nothing when it cannot be read."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError:
        return
    for magic, name, tool in _COMPRESSED:
        if head.startswith(magic):
            raise ConfigError(f"{what} {path!r} is {name}-compressed: decompress it first "
                              f"({tool} {path})")


def read_toml(path: str) -> dict:
    """Parse the TOML file at `path`, raising `ConfigError` with one line on any failure."""
    refuse_compressed(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"file {path!r} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path!r} is a directory, not a TOML file") from None
    except PermissionError:
        raise ConfigError(f"file {path!r} is not readable (permission denied)") from None
    except UnicodeDecodeError:
        raise ConfigError(f"file {path!r} is not valid TOML: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"file {path!r} is not valid TOML: {e}") from None


def reject_unknown(path: str, found, allowed, what: str, where: str = "") -> None:
    """Raise `ConfigError` for the first name in `found` not in `allowed`."""
    bad = set(found) - set(allowed)
    if bad:
        raise ConfigError(f"{path}: unknown {what} {sorted(bad)[0]!r}{where}: allowed are "
                          f"{', '.join(allowed)}")


# Keys a config may still carry from an older version: accepted with a warning and ignored
# (they change no value, so they are in no digest); refused by a later version.
DEPRECATED_KEYS = {
    "n_per_period": "the metrics are taken by the integration itself, on no output grid",
}


def drop_deprecated(d, where: str) -> dict:
    """`d` (a config table) without its `DEPRECATED_KEYS`; each one found is warned about
    (a `FutureWarning`, shown by default: one line naming the key and why it is ignored)."""
    import warnings

    out = dict(d)
    for key, why in DEPRECATED_KEYS.items():
        if key in out:
            del out[key]
            warnings.warn(f"{where}: {key} is deprecated and ignored ({why}); remove it",
                          FutureWarning, stacklevel=3)
    return out
