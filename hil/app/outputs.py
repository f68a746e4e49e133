"""Output paths checked before any work: a run's results are never lost to a typo.

Each ``--json``/``--csv``/``--plot``/``--trace``/``--series`` path must name a file (not
a directory) in a directory that exists and is writable, with a suffix this command can
write; otherwise a ConfigError (exit status 2) names the option, the path and what is
allowed.  Nothing is created here.
"""
from __future__ import annotations

import os
from pathlib import Path

from drivers.errors import ConfigError

# matplotlib's savefig formats with the Agg backend (no screen); checked without
# importing matplotlib (slow, and memory a real-time process does not need until the end)
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg",
                 ".tif", ".tiff", ".webp")
TEXT_SUFFIXES = {"json": (".json",), "csv": (".csv",), "series": (".npz",),
                 "parquet": (".parquet",)}


def trace_suffixes() -> tuple[str, ...]:
    """python-can's writers by suffix (.log candump, .asc, .blf, ...), .gz allowed on top."""
    from can.io.logger import MESSAGE_WRITERS
    return tuple(sorted(MESSAGE_WRITERS))


def check(option: str, path: str | None, kind: str) -> str | None:
    """``kind``: json, csv, series, parquet, plot or trace.  Returns the path (or None)."""
    if path is None:
        return None
    p = Path(path).expanduser()
    if p.is_dir():
        raise ConfigError(option, path, "is a directory; give a file name")
    if kind == "plot":
        allowed = PLOT_SUFFIXES
    elif kind == "trace":
        allowed = trace_suffixes()
    else:
        allowed = TEXT_SUFFIXES[kind]
    suffixes = [s.lower() for s in p.suffixes]
    suffix = suffixes[-2] if kind == "trace" and suffixes[-1:] == [".gz"] and len(suffixes) > 1 \
        else (suffixes[-1] if suffixes else "")
    if suffix not in allowed:
        raise ConfigError(option, path, f"suffix {suffix or '(none)'!r} not allowed; allowed: "
                          + ", ".join(allowed) + (" (optionally .gz)" if kind == "trace" else ""))
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(option, path, f"directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ConfigError(option, path, "not writable")
    return str(p)
