"""Control laws and plants by name: ``controller.law = "..."`` and ``plant.model = "..."``.

One registry for this project's own and a user's.  This project's (the laws ``paper``,
``pid`` and ``relay``, the plant ``kp_pulley``) are registered here, in code, as
``module:attribute`` entry points imported only when used, so they are there whether or
not the package's metadata is installed; a user's package adds its own through entry
points without touching this project (docs/api.md)::

    [project.entry-points."sma_hil.control_laws"]
    my_law = "my_package.law:make"          # make(ctx: LawContext) -> ControlLaw

    [project.entry-points."sma_hil.plants"]
    my_plant = "my_package.plant:make"      # make(ctx: PlantContext) -> Plant

Both kinds are the same objects (``importlib.metadata.EntryPoint``), found and loaded the
same way; a name this project registers cannot be taken by another package.  A factory
gets the validated bench and the free-form table of its section (``[controller.params]``,
``[plant.params]``); it raises ``ValueError`` for a bad parameter, which becomes the
one-line configuration error naming that table.

What a law may declare besides being a factory, as attributes of the factory (each
optional, like python-can's optional hooks):

- ``design(cfg)``: the law's design from the bench (``hil.bench.build.LawDesign``: its
  figures, the gains its factory uses), raising ``ConfigError`` where the bench cannot be
  designed; ``sma-hil sim`` prints it, the factory gets it as ``ctx.design``.

A compiled form is declared by the law itself (``firmware_model/law.py``).
"""
from __future__ import annotations

import functools

from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Callable

from drivers.errors import ConfigError

LAWS, PLANTS = "sma_hil.control_laws", "sma_hil.plants"

BUILT_IN = {
    LAWS: {"paper": "hil.bench.builtin:paper_law",
           "pid": "hil.bench.builtin:pid_law",
           "relay": "hil.bench.builtin:relay_law"},
    PLANTS: {"kp_pulley": "hil.bench.builtin:kp_pulley_plant"},
}


@dataclass(frozen=True)
class LawContext:
    cfg: Any                      # the validated BenchConfig
    dt_s: float                   # the firmware's fixed step
    p_max_W: float                # heater power at duty 1, per wire
    params: dict = field(default_factory=dict)   # [controller.params]
    design: Any = None            # the law's own design (``design(cfg)``) when the caller has it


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


def available(group: str) -> dict[str, EntryPoint]:
    """Every registered name of ``group``: this project's, then the installed packages'
    (imported only when used)."""
    own = {name: EntryPoint(name, value, group) for name, value in BUILT_IN[group].items()}
    return {**{ep.name: ep for ep in _entry_points(group)}, **own}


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
