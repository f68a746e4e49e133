"""Control laws and plants by name: ``controller.law = "..."`` and ``plant.model = "..."``.

Both are found through entry points, so a user's package adds one without touching this
project (docs/api.md)::

    [project.entry-points."sma_hil.control_laws"]
    my_law = "my_package.law:make"          # make(ctx: LawContext) -> ControlLaw

    [project.entry-points."sma_hil.plants"]
    my_plant = "my_package.plant:make"      # make(ctx: PlantContext) -> Plant

This project registers its own the same way (pyproject.toml): the law ``paper`` and the
plant ``kp_pulley``.  A factory gets the validated bench and the free-form table of its
section (``[controller.params]``, ``[plant.params]``); it raises ``ValueError`` for a bad
parameter, which becomes the one-line configuration error naming that table.
"""
from __future__ import annotations

import functools

from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Callable

from drivers.errors import ConfigError

LAWS, PLANTS = "sma_hil.control_laws", "sma_hil.plants"


@dataclass(frozen=True)
class LawContext:
    cfg: Any                      # the validated BenchConfig
    dt_s: float                   # the firmware's fixed step
    p_max_W: float                # heater power at duty 1, per wire
    params: dict = field(default_factory=dict)   # [controller.params]
    bench: Any = None             # hil.bench.build.Bench when the caller already has it


@dataclass(frozen=True)
class PlantContext:
    cfg: Any
    dt_s: float                   # the plant's fixed step (sim.plant_dt_s)
    params: dict = field(default_factory=dict)   # [plant.params]


@functools.lru_cache(maxsize=None)
def _entry_points(group: str) -> tuple:
    # read once per process: entry_points() reads the metadata of every installed
    # distribution (~2 ms each call), which was most of an offline run's set-up
    return tuple(entry_points(group=group))


def available(group: str) -> dict[str, Any]:
    """Entry points of ``group`` by name (imported only when used)."""
    return {ep.name: ep for ep in _entry_points(group)}


def factory(group: str, name: str, where: str, key: str) -> Callable:
    eps = available(group)
    if name not in eps:
        raise ConfigError(where, key, f"{name!r} is not registered; registered: "
                          + (", ".join(sorted(eps)) or "none") + f" (entry point group {group})")
    try:
        return eps[name].load()
    except Exception as err:        # a user's package failing to import: say whose
        raise ConfigError(where, key, f"{name!r} ({eps[name].value}) failed to load: "
                          f"{type(err).__name__}: {err}") from err


def make(group: str, name: str, ctx, where: str, key: str):
    """The object the named factory makes; its ValueError names the params table."""
    fn = factory(group, name, where, key)
    table = key.rsplit(".", 1)[0] + ".params"
    try:
        return fn(ctx)
    except (ValueError, KeyError) as err:
        raise ConfigError(where, table, f"{name}: {err}") from err
