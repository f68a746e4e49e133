"""Bench files by name or path: the packaged ones (``bench_configs/``) and the user's; the
other files the package carries (campaign specs, example data, the DBC), found by name.

``resolve("paper_setpoint")`` is the packaged file, found through the installed package
(so it works from any directory); ``resolve("my.toml")`` or any path that exists is that
file.  A name that is neither is a ConfigError listing the packaged benches.  Campaign
specs (``bench_configs/campaigns/``) resolve the same way (``resolve_spec``); ``where``
answers ``sma-hil path``; ``copy`` starts a bench of the user's own from a packaged one.
"""
from __future__ import annotations

import importlib.resources
import os
import shutil
import tomllib
from pathlib import Path

from drivers.errors import ConfigError
from hil.bench import toml_bounds

DEFAULT = "virtual_rig"          # the bench of ``sma-hil run`` with no argument
# a bench's timeouts widened past what a shared machine's stalls trip (>20 ms of either
# process: docs/realtime.md), as the soak, the fault matrix's drift rows and the plugin's
# own measurements run: the rig's temperature latch and the observer are unchanged
SHARED_MACHINE_SETTINGS = ("rig.command_timeout_s=0.1", "rig.ctrl_status_timeout_s=0.2",
                           "safety.rig_status_timeout_s=0.2", "runner.watchdog_s=0.05")
# keys whose value is a file relative to the bench file (hil/bench/schema.py), and the
# value that is not a file
RELATIVE_FILE_KEYS = {("hysteresis", "weights"): "gaussian"}


def packaged_dir() -> Path:
    return Path(str(importlib.resources.files("bench_configs")))


def campaigns_dir() -> Path:
    return packaged_dir() / "campaigns"


def data_dir() -> Path:
    return packaged_dir() / "data"


def dbc_path() -> Path:
    return Path(str(importlib.resources.files("drivers"))) / "sma_rig.dbc"


def names() -> list[str]:
    return sorted(p.stem for p in packaged_dir().glob("*.toml"))


def spec_names() -> list[str]:
    return sorted(p.stem for p in campaigns_dir().glob("*.toml"))


def data_names() -> list[str]:
    return sorted(p.stem for p in data_dir().iterdir() if p.is_file() and p.suffix != ".md")


def _resolve(text: str, directory: Path, listed: list[str], what: str, lister: str) -> str:
    p = Path(text).expanduser()
    if p.is_file():
        return str(p)
    stem = text[:-5] if text.endswith(".toml") else text
    if "/" not in text:
        q = directory / f"{stem}.toml"
        if q.is_file():
            return str(q)
    if p.exists():
        what_it_is = toml_bounds.file_kind(p.stat().st_mode)
        raise ConfigError(text, "(file)", f"is {what_it_is}, not a regular file")
    raise ConfigError(text, "(file)", f"no such file, and not a packaged {what}; packaged: "
                      + ", ".join(listed) + f" ({lister} lists them)")


def resolve(name_or_path: str | None) -> str:
    """The path of a bench file; ``None`` means the default bench."""
    text = DEFAULT if name_or_path is None else str(name_or_path)
    return _resolve(text, packaged_dir(), names(), "bench", "sma-hil benches")


def resolve_spec(name_or_path: str) -> str:
    """The path of a campaign spec: a file, or a packaged spec by name."""
    return _resolve(str(name_or_path), campaigns_dir(), spec_names(), "campaign spec",
                    "sma-hil path spec")


KINDS = ("dbc", "bench", "data", "spec")


def where(kind: str, name: str | None) -> Path:
    """``sma-hil path KIND [NAME]``: the installed file; a bad name is a ConfigError that
    lists the valid ones."""
    if kind == "dbc":
        if name is not None:
            raise ConfigError("sma-hil path", "dbc", f"takes no name (got {name!r}): there is "
                              "one DBC")
        return dbc_path()
    listed, directory, suffix = {
        "bench": (names(), packaged_dir(), ".toml"),
        "spec": (spec_names(), campaigns_dir(), ".toml"),
        "data": (data_names(), data_dir(), None)}[kind]
    if name is None:
        raise ConfigError("sma-hil path", kind, "needs a NAME; packaged: " + ", ".join(listed))
    stem = Path(name).stem if Path(name).suffix and "/" not in name else name
    if stem not in listed:
        raise ConfigError("sma-hil path", f"{kind} {name}", "not packaged; packaged: "
                          + ", ".join(listed))
    if suffix is not None:
        return directory / f"{stem}{suffix}"
    return next(p for p in sorted(directory.iterdir()) if p.is_file() and p.stem == stem)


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


def copied_bench(name: str, dest: str) -> Path:
    """Where ``copy(name, dest)`` puts the bench file."""
    d = Path(dest).expanduser()
    return d / f"{name}.toml" if d.is_dir() else d


def copy(name: str, dest: str) -> list[Path]:
    """Copy packaged bench ``name`` to ``dest`` (a ``.toml`` file, or a directory to put
    ``NAME.toml`` in), with the files it names relative to itself (KP weights) at the same
    relative place beside the copy, so that the copy loads as the original does.  Refuses
    to overwrite anything (a file already there with the same bytes is kept, not an
    error); checks everything before writing anything.  Returns the files written."""
    if name not in names():
        raise ConfigError("--copy", name, "not a packaged bench; packaged: " + ", ".join(names()))
    src = packaged_dir() / f"{name}.toml"
    target = copied_bench(name, dest)
    if target.suffix != ".toml":
        raise ConfigError("--copy", dest, "give a .toml file or an existing directory")
    if not target.parent.is_dir():
        raise ConfigError("--copy", dest, f"directory {str(target.parent)!r} does not exist")
    pairs = [(src, target)]
    raw = tomllib.loads(src.read_text())
    for (section, key), not_a_file in RELATIVE_FILE_KEYS.items():
        v = raw.get(section, {}).get(key)
        if isinstance(v, str) and v != not_a_file and not Path(v).is_absolute():
            pairs.append((src.parent / v, target.parent / v))
    for i, (a, b) in enumerate(pairs):
        if b.exists() and (i == 0 or not (b.is_file() and b.read_bytes() == a.read_bytes())):
            raise ConfigError("--copy", str(b), "exists; not overwritten (remove it or give "
                              "another DEST)")
    if not os.access(target.parent, os.W_OK | os.X_OK):
        raise ConfigError("--copy", dest, f"directory {str(target.parent)!r} is not writable")
    written = []
    try:
        for a, b in pairs:
            if b.exists():
                continue
            b.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(a, b)      # contents only: the package's modes (read-only) stay behind
            written.append(b)
    except OSError as err:
        raise ConfigError("--copy", dest, f"cannot write: {err}") from err
    return written
