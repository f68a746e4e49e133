"""One TOML file per bench, validated at load into frozen dataclasses.

Every key carries its unit in its name.  Unknown keys, wrong types, values out of
range and missing files raise ``ConfigError(file, key, what is allowed)``; the CLI
prints that one line and exits 2.  Section schemas are the dataclasses of
``hil.bench.schema``; a field's metadata gives its range or choices, so the checks live
next to the keys.  Values fine alone but wrong together are checked by the one pass
that follows every load (``hil.bench.checks``).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.errors import ConfigError
from hil.bench import checks, schema, toml_bounds
from hil.bench.schema import (ControllerSection, HeaterSection, HysteresisSection,  # noqa: F401
                              PlantSection, ReferenceSection, RigSection, RunnerSection,
                              SafetySection, ScenarioSection, SensorSection, SimSection,
                              ThermalSection)

SECTIONS = schema.SECTIONS


@dataclass(frozen=True, kw_only=True)
class BenchConfig:
    path: str                       # where, for messages: the file and any --set overrides
    plant: PlantSection
    thermal: ThermalSection
    hysteresis: HysteresisSection
    heater: HeaterSection
    sensor: SensorSection
    controller: ControllerSection
    scenario: ScenarioSection
    sim: SimSection
    rig: RigSection
    runner: RunnerSection
    safety: SafetySection
    reference: ReferenceSection = field(default_factory=ReferenceSection)
    bus: Any = None                 # drivers.transports.bus.BusConfig
    faults: tuple = ()              # hil.nodes.faults.Fault, from [[faults]]
    acceptance: dict = field(default_factory=dict)   # [acceptance]: bounds on the figures
    description: str = ""
    file: str = ""                  # the bench file itself (relative paths start from it)
    file_duration_s: float | None = None    # the file's own scenario length (before --set)

    def shortened(self) -> tuple[float, float] | None:
        """(this run's scenario length, the bench file's own) when an override made the run
        shorter than the scenario its [acceptance] bounds were written for; else None."""
        own, now = self.file_duration_s, self.scenario.duration_s
        return None if own is None or not now < own else (now, own)


# the default bus: this project's private embedded bus (drivers/transports/local_bus.py), on a
# channel of the bench's own (docs/bus.md)
DEFAULT_BUS = {"interface": "sma_local"}
TYPE_NAMES = {float: "float", int: "int", str: "str", bool: "bool", list: "list", dict: "table",
              type(None): "absent"}


def _reject_unknown(path: str, section: str, cls, table: dict) -> None:
    known = {f.name for f in dataclasses.fields(cls)}
    for key in table:
        if key not in known:
            raise ConfigError(path, f"{section}.{key}",
                              f"unknown key; allowed: {', '.join(sorted(known))}")


def _accepts(kinds, v) -> bool:
    for k in kinds:
        if k is float and isinstance(v, (int, float)) and not isinstance(v, bool):
            return True
        if k is int and isinstance(v, int) and not isinstance(v, bool):
            return True
        if k not in (float, int) and isinstance(v, k):
            return True
    return False


def _in_range(v, md) -> bool:
    lo, hi = md.get("lo"), md.get("hi")
    return math.isfinite(v) and not (lo is not None and (v < lo or (md["lo_open"] and v == lo))) \
        and not (hi is not None and v > hi)


def _range_text(md) -> str:
    lo, hi = md.get("lo"), md.get("hi")
    if hi is None:
        return f"{'>' if md.get('lo_open') else '>='} {lo:g}"
    return f"in {'(' if md.get('lo_open') else '['}{lo:g}, {hi:g}]"


def _check(path: str, section: str, cls, table: dict):
    if not isinstance(table, dict):
        raise ConfigError(path, section, "must be a table ([%s])" % section)
    _reject_unknown(path, section, cls, table)
    kinds = schema.kinds(cls)
    values = {}
    for f in dataclasses.fields(cls):
        name, key, md = f.name, f"{section}.{f.name}", f.metadata
        if name not in table:
            if f.default is schema.MISSING and f.default_factory is schema.MISSING:
                raise ConfigError(path, key, "missing; this key has no default")
            continue
        v = table[name]
        if md.get("word"):                 # a number in range, or the one word allowed
            word, meaning = md["word"]
            if not (v == word or (_accepts((float,), v) and _in_range(v, md))):
                raise ConfigError(path, key, f"must be \"{word}\" ({meaning}) or a finite "
                                  f"number {_range_text(md)}, got {v!r}")
        elif not _accepts(kinds[name], v):
            allowed = " or ".join(TYPE_NAMES[k] for k in kinds[name] if k is not type(None))
            raise ConfigError(path, key, f"must be of type {allowed}, got {type(v).__name__} {v!r}")
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            if not _in_range(v, md):
                lo_s = "(" if md.get("lo_open") else "["
                raise ConfigError(path, key, f"{v!r} out of range; allowed "
                                  f"{lo_s}{md.get('lo')}, {md.get('hi')}]")
            if float in kinds[name]:
                v = float(v)
        elif md.get("choices") and v not in md["choices"]:
            raise ConfigError(path, key, f"{v!r} not allowed; allowed: {', '.join(md['choices'])}")
        values[name] = v
    return cls(**values)


DISTURBANCE_MAX_X_KC = 10.0  # |f_a| <= 10 k_c: beyond, no pair of wires could ever resist it


def _check_disturbance(path: str, rows, kc_N: float) -> list:
    """Rows [start_s, end_s, force_N]: finite, ordered, and a force a rig could meet."""
    out = []
    f_max = DISTURBANCE_MAX_X_KC * kc_N
    if not isinstance(rows, (list, tuple)):
        raise ConfigError(path, "scenario.disturbance", "must be a list of [start_s, end_s, force_N]")
    for i, row in enumerate(rows):
        if not (isinstance(row, (list, tuple)) and len(row) == 3
                and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                        and math.isfinite(x) for x in row)
                and 0 <= row[0] < row[1]):
            raise ConfigError(path, f"scenario.disturbance[{i}]",
                              "must be [start_s, end_s, force_N], finite numbers with "
                              f"0 <= start_s < end_s, got {row!r}")
        if abs(row[2]) > f_max:
            raise ConfigError(path, f"scenario.disturbance[{i}]", f"force {row[2]!r} N: allowed "
                              f"|force_N| <= {DISTURBANCE_MAX_X_KC:g} x plant.contraction_force_N "
                              f"= {f_max:g} N")
        out.append((float(row[0]), float(row[1]), float(row[2])))
    return out


def _check_acceptance(path: str, table) -> dict:
    """``[acceptance]``: bounds on the run's figures, ``<figure>_max`` or ``<figure>_min``."""
    from hil.measure.metrics import SCALARS          # (numpy: not for every import)
    if not isinstance(table, dict):
        raise ConfigError(path, "acceptance", "must be a table ([acceptance])")
    allowed = [f"{n}_{s}" for n in SCALARS for s in ("max", "min")]
    out = {}
    for key, v in table.items():
        if key not in allowed:
            raise ConfigError(path, f"acceptance.{key}", "unknown bound; allowed: a figure "
                              f"with _max or _min: {', '.join(SCALARS)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(path, f"acceptance.{key}", f"must be a finite number, got {v!r}")
        out[key] = float(v)
    return out


def read_toml(path: str | Path) -> dict:
    """A TOML file's tables; a missing, unreadable or invalid file, one that is not a
    regular file, too large or nested too deep (``hil.bench.toml_bounds``) is a
    ConfigError."""
    return toml_bounds.load_file(Path(path))


def load(path: str | Path, overrides: Iterable[str] = ()) -> BenchConfig:
    """The bench file, with ``overrides`` ("section.key=value", value in TOML syntax,
    e.g. from ``--set``) applied before validation: one check for file and command line."""
    p = Path(path)
    return from_raw(read_toml(p), str(p), overrides)


def from_raw(raw: dict, path: str, overrides: Iterable[str] = ()) -> BenchConfig:
    """``load`` from the file's tables already parsed (``raw``, changed in place: a
    campaign passes a copy per sample); ``path`` locates a weights file and, with the
    overrides, names the bench in errors."""
    scen = raw.get("scenario")
    own = scen.get("duration_s") if isinstance(scen, dict) else None
    overrides = list(overrides)
    for text in overrides:
        apply_override(raw, path, text)
    cfg = from_dict(raw, path + "".join(f" --set {o}" for o in overrides), path)
    if not (isinstance(own, (int, float)) and not isinstance(own, bool)):
        # the file has none (the schema's default applies), or the overrides' check above
        # already refused what it has
        own = next(f.default for f in dataclasses.fields(ScenarioSection) if f.name == "duration_s")
    return dataclasses.replace(cfg, file_duration_s=float(own))


def apply_override(raw: dict, path: str, text: str) -> None:
    """One ``--set SECTION.KEY=VALUE`` into the parsed tables ``raw`` (VALUE in TOML, a bare
    word a string), within the same bounds as a file; ``path`` names it in errors."""
    limit = toml_bounds.MAX_VALUE_BYTES
    if len(text) > limit:
        raise ConfigError(path, f"--set {text[:40]}...", f"{len(text)} characters; at most "
                          f"{limit} allowed")
    key, eq, value = text.partition("=")
    names = key.strip().split(".")
    if not eq or not all(names):
        raise ConfigError(path, f"--set {text}", "expected SECTION.KEY=VALUE, e.g. "
                          "rig.command_timeout_s=0.1 (VALUE in TOML: 0.1, true, \"text\")")
    try:
        v = toml_bounds.loads(f"v = {value.strip()}", path, f"--set {key.strip()}")["v"]
    except toml_bounds.TooDeep:
        raise
    except ConfigError:
        v = value.strip()                  # a bare word: a string (bus.interface=socketcan)
    if len(names) + toml_bounds.depth_of(v) > toml_bounds.MAX_DEPTH:
        raise ConfigError(path, f"--set {key.strip()[:60]}", "keys and values nested more "
                          f"than {toml_bounds.MAX_DEPTH} deep")
    table = raw
    for name in names[:-1]:
        table = table.setdefault(name, {})
        if not isinstance(table, dict):
            raise ConfigError(path, f"--set {text}", f"{name!r} is not a table")
    table[names[-1]] = v


def from_dict(raw: dict, path: str = "<config>", file: str | None = None) -> BenchConfig:
    allowed = set(SECTIONS) | {"description", "bus", "faults", "acceptance"}
    for key in raw:
        if key not in allowed:
            raise ConfigError(path, key, f"unknown section; allowed: {', '.join(sorted(allowed))}")
    # unknown keys first: a misspelt key otherwise shows up as a missing one
    for name, cls in SECTIONS.items():
        table = raw.get(name, {})
        if isinstance(table, dict):
            _reject_unknown(path, name, cls, table)
    sections = {name: _check(path, name, cls, raw.get(name, {})) for name, cls in SECTIONS.items()}
    scen = sections["scenario"]
    sections["scenario"] = dataclasses.replace(
        scen, disturbance=_check_disturbance(path, scen.disturbance,
                                             sections["plant"].contraction_force_N))
    from drivers.transports.bus import BusConfig     # (python-can: likewise)
    # merged: a bench without [bus] that gets --set bus.channel=... (as the rig child of
    # sma-hil run does) stays on the default bus
    bus = BusConfig.from_table(raw.get("bus", {}), path, default=DEFAULT_BUS)
    desc = raw.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError(path, "description", "must be a string")
    from hil.nodes.faults import from_tables
    faults = raw.get("faults", [])
    if not isinstance(faults, list):
        raise ConfigError(path, "faults", "must be an array of tables ([[faults]])")
    cfg = BenchConfig(path=path, file=file or path, description=desc, bus=bus,
                      faults=from_tables(faults, path),
                      acceptance=_check_acceptance(path, raw.get("acceptance", {})), **sections)
    checks.check(cfg)                      # what ties the keys together: the one pass
    return cfg
