"""What the fixtures ask of a bench (:class:`BenchSpec`, checked by :func:`check_spec`),
what ``Bench.inject`` hands back (:class:`InjectedFault`), and the bench's own error."""
from __future__ import annotations

from dataclasses import dataclass, field

from drivers.errors import ConfigError, SmaHilError
from hil.nodes.faults import Fault
from hil.testing.signals import HISTORY_FRAMES

MODES = ("realtime", "lockstep")
RIGS = ("virtual", "external")


class BenchError(SmaHilError):
    """The bench itself failed: a process died, the bus failed, heaters not confirmed off."""


@dataclass(frozen=True)
class BenchSpec:
    """What the fixtures ask for (validated by :func:`check_spec`)."""
    bench: str | None = None
    controller: bool = True
    mode: str = "realtime"
    rig: str = "virtual"
    overrides: tuple[str, ...] = ()
    trace_path: str | None = None
    plot_path: str | None = None          # written when a test using the bench fails
    history: int = HISTORY_FRAMES


def check_spec(spec: BenchSpec) -> None:
    if spec.mode not in MODES:
        raise ConfigError("sma_bench", "mode", f"{spec.mode!r}; allowed: {', '.join(MODES)}")
    if spec.rig not in RIGS:
        raise ConfigError("sma_bench", "rig", f"{spec.rig!r}; allowed: {', '.join(RIGS)}")
    if not isinstance(spec.controller, bool):
        raise ConfigError("sma_bench", "controller", f"{spec.controller!r}: True or False")
    if isinstance(spec.history, bool) or not isinstance(spec.history, int) or spec.history < 2:
        raise ConfigError("sma_bench", "history", f"{spec.history!r}: frames kept per "
                          "message, an integer >= 2")
    if spec.mode == "lockstep" and spec.rig == "external":
        raise ConfigError("sma_bench", "rig", "lock-step runs the virtual rig in this process: "
                          "an external rig needs mode=\"realtime\"")


@dataclass
class InjectedFault:
    """What ``Bench.inject`` yields, times in bench seconds: ``start_s`` when the fault
    starts (None while it waits for the rig's scenario to start), ``end_s`` when the
    ``with`` block ended it (None for a process fault: a killed process stays dead).  A
    fault whose duration ran out first ended at ``start_s + fault.duration_s``."""
    spec: str
    fault: Fault
    start_s: float | None
    end_s: float | None = None
    key: object = field(default=None, repr=False)
