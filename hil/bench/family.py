"""A scenario family: one rig, many scenarios, as one TOML file.

A control law tuned on one case is tuned for that case.  A family names a bench (the
rig: every section but ``[scenario]``) and a list of scenarios, each a partial
``[scenario]`` table laid over the bench's; ``sma-hil compare`` runs every law on every
member, and ``scripts/tune_family.py`` scores gains over all of them::

    description = "paper-scale rig: set-points, settled disturbances, sines"
    bench = "paper_setpoint"          # packaged name or a path (next to this file first)
    set = ["sim.plant_dt_s=5e-5"]     # optional: applied to every member, like --set
    scenarios_from = "paper_rig.toml" # optional, instead of [[scenario]]: another family's

    [[scenario]]
    name = "step +5"                  # unique; what tables and plots call it
    kind = "setpoint"                 # any [scenario] key; the rest come from the bench
    setpoint_deg = 5.0
    disturbance = []
    duration_s = 0.4
    set = []                          # optional: more overrides for this member only

Each member is loaded like ``sma-hil sim BENCH --set scenario.KEY=VALUE ...``, so its
values are validated by the bench's own rules and every error names the family file,
the member and the bench's key.  :func:`load` does that for every member before any
work, and :meth:`Member.command` is the command that runs one member alone.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import ConfigError
from hil.bench import benches, config, toml_bounds

TOP_KEYS = ("description", "bench", "set", "scenario", "scenarios_from")


@dataclass(frozen=True)
class Member:
    name: str
    bench: str                      # the resolved bench file
    overrides: tuple[str, ...]      # --set texts, the family's first

    def load(self, extra=()) -> config.BenchConfig:
        return config.load(self.bench, list(self.overrides) + list(extra))

    def command(self, extra=()) -> str:
        sets = " ".join(f"--set '{o}'" for o in list(self.overrides) + list(extra))
        return f"sma-hil sim {self.bench} {sets}".strip()


@dataclass(frozen=True)
class Family:
    path: str
    description: str
    bench: str
    members: tuple[Member, ...]

    def names(self) -> list[str]:
        return [m.name for m in self.members]


def packaged_dir() -> Path:
    return benches.packaged_dir() / "families"


def resolve(name_or_path: str) -> str | None:
    """The family file a name (``families/paper_rig``, ``paper_rig``) or path means, or
    None when it is not a family (then it may be a bench)."""
    p = Path(name_or_path).expanduser()
    if is_family(str(p)):
        return str(p)
    stem = Path(name_or_path).name.removesuffix(".toml")
    q = packaged_dir() / f"{stem}.toml"
    if name_or_path.removesuffix(".toml") in (stem, f"families/{stem}") and is_family(str(q)):
        return str(q)
    return None


def is_family(path: str) -> bool:
    """A TOML file with a top-level ``[[scenario]]`` array (a bench has one [scenario])
    or ``scenarios_from``."""
    p = Path(path)
    if p.suffix != ".toml" or not p.is_file():
        return False
    try:
        raw = toml_bounds.load_file(p)
    except ConfigError:
        return False
    return isinstance(raw.get("scenario"), list) or "scenarios_from" in raw


def _strings(path: str, key: str, v) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ConfigError(path, key, "must be a list of \"SECTION.KEY=VALUE\" strings")
    return tuple(v)


def _value(v) -> str:
    """A TOML literal for a [scenario] value (numbers, strings, booleans, arrays)."""
    return json.dumps(v)       # JSON's numbers, strings, true/false and arrays are TOML too


def load(path: str | Path) -> Family:
    """The family, every member loaded once (so a bad value fails here, before any work)."""
    p = Path(path)
    where = str(p)
    raw = config.read_toml(p)
    for key in raw:
        if key not in TOP_KEYS:
            raise ConfigError(where, key, f"unknown key; allowed: {', '.join(TOP_KEYS)}")
    if not isinstance(raw.get("bench"), str):
        raise ConfigError(where, "bench", "missing or not a string: the rig's bench file or name")
    desc = raw.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError(where, "description", "must be a string")
    beside = p.parent / raw["bench"]
    bench = os.path.normpath(beside) if beside.is_file() else benches.resolve(raw["bench"])
    common = _strings(where, "set", raw.get("set", []))
    rows = raw.get("scenario")
    if "scenarios_from" in raw:                # the same scenarios on another rig or gains
        if rows is not None or not isinstance(raw["scenarios_from"], str):
            raise ConfigError(where, "scenarios_from", "a family file next to this one, "
                              "instead of [[scenario]] tables")
        other = p.parent / raw["scenarios_from"]
        try:
            rows = toml_bounds.load_file(other).get("scenario")
        except ConfigError as err:
            raise ConfigError(where, "scenarios_from", f"{other}: {err.problem}") from None
    if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
        raise ConfigError(where, "scenario", "must be a non-empty array of tables ([[scenario]])")
    members, seen = [], set()
    for i, row in enumerate(rows):
        key = f"scenario[{i}]"
        name = row.get("name")
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(where, f"{key}.name", "missing or empty: every member has a name")
        if name in seen:
            raise ConfigError(where, f"{key}.name", f"{name!r} is used twice")
        seen.add(name)
        own = _strings(where, f"{key}.set", row.get("set", []))
        sets = common + tuple(f"scenario.{k}={_value(v)}" for k, v in row.items()
                              if k not in ("name", "set")) + own
        m = Member(name, bench, sets)
        try:
            m.load()
        except ConfigError as err:
            raise ConfigError(where, f"{key} ({name})", f"{err.key}: {err.problem}") from err
        members.append(m)
    return Family(where, desc, bench, tuple(members))
