"""Bench files by name or path: the packaged ones (``bench_configs/``) and the user's.

``resolve("paper_setpoint")`` is the packaged file, found through the installed package
(so it works from any directory); ``resolve("my.toml")`` or any path that exists is that
file.  A name that is neither is a ConfigError listing the packaged benches.
"""
from __future__ import annotations

import importlib.resources
from pathlib import Path

from drivers.errors import ConfigError
from hil.bench import toml_bounds

DEFAULT = "virtual_rig"          # the bench of ``sma-hil run`` with no argument


def packaged_dir() -> Path:
    return Path(str(importlib.resources.files("bench_configs")))


def names() -> list[str]:
    return sorted(p.stem for p in packaged_dir().glob("*.toml"))


def resolve(name_or_path: str | None) -> str:
    """The path of a bench file; ``None`` means the default bench."""
    text = DEFAULT if name_or_path is None else str(name_or_path)
    p = Path(text).expanduser()
    if p.is_file():
        return str(p)
    stem = text[:-5] if text.endswith(".toml") else text
    if "/" not in text:
        q = packaged_dir() / f"{stem}.toml"
        if q.is_file():
            return str(q)
    if p.exists():
        raise ConfigError(text, "(file)", "is not a file")
    raise ConfigError(text, "(file)", "no such file, and not a packaged bench; packaged: "
                      + ", ".join(names()) + " (sma-hil benches lists them)")


def describe() -> list[tuple[str, str]]:
    """(name, description) of every packaged bench."""
    out = []
    for n in names():
        try:
            d = toml_bounds.load_file(packaged_dir() / f"{n}.toml").get("description", "")
        except ConfigError as err:
            d = f"(unreadable: {err.problem})"
        out.append((n, str(d)))
    return out
