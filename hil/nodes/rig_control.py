"""Faults injected into a running virtual rig, and the rig child's control channel.

:class:`LiveFaults` adds a fault to a rig node that is already running and ends it
early: the fault goes into the lists the node consults anyway (its ``SimulatedRig``'s
``RigFaults`` for sensor/heater/heat faults, its ``FaultyBus`` for bus faults), so the
node's per-tick cost does not change.  Times: a live fault ``kind@start+duration``
starts ``start`` seconds after it is added and lasts ``duration`` seconds (or until it
is ended), on the rig's scenario time; added before the scenario started (no command
applied yet), it is counted from the scenario's start.

:class:`StdinControl` is the channel of ``sma-hil rig --control-stdin`` (the pytest
plugin's realtime bench, ``hil.testing``): one command per line on stdin, one answer
per line on stdout.  The rig's loop calls :meth:`StdinControl.poll` at most once per
``hil.runtime.loops.CONTROL_PERIOD_S`` (10 ms); it costs one non-blocking ``read``
when nothing was sent.

    fault KIND@START+DURATION[:DIR][=MAG]   ->  OK <id> <start_ns>   (start_ns -1: pending,
                                                the scenario has not started)
    clear <id>                              ->  OK <id> <end_ns>
    stats                                   ->  OK {"latency_us": {...}, ...} (one line of
                                                JSON: the rig's own report -> command latency,
                                                from its histogram, and its counters)
    anything else, or a bad fault            ->  ERR <one line>

``start_ns``/``end_ns`` are on the rig's loop clock (``CLOCK_MONOTONIC`` unless
``rig.clock_skew_ppm`` skews it), the same clock as the parent's ``time.monotonic_ns``.
End of file on stdin (the parent closed it or died) ends the rig's loop.
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys

from drivers.errors import ConfigError
from hil.nodes.faults import BUS_KINDS, PROCESS_KINDS, Fault, parse

_TINY_S = 1e-9


class LiveFaults:
    """Add faults to a running rig node and end them early (module docstring)."""

    def __init__(self, node, faulty_bus):
        if faulty_bus is None:
            raise ValueError("live faults need the rig's bus wrapped in a FaultyBus")
        self.node, self.bus = node, faulty_bus
        self.live: dict[int, Fault] = {}
        self._next = 1

    def _list(self, kind: str) -> list:
        return self.bus.faults if kind in BUS_KINDS else self.node.hw.faults.faults

    def add(self, fault: Fault, now_ns: int) -> tuple[int, int | None]:
        """Schedule ``fault`` from now; returns (id, start_ns), start_ns None while the
        scenario has not started."""
        if fault.kind in PROCESS_KINDS:
            raise ConfigError("fault", fault.kind, "process faults are not injected into "
                              "a rig: they stop a process")
        t = self.node.hw.t_s(now_ns)
        at = dataclasses.replace(fault, start_s=max(t, 0.0) + fault.start_s)
        self._list(at.kind).append(at)
        n, self._next = self._next, self._next + 1
        self.live[n] = at
        return n, (now_ns + int(round(fault.start_s * 1e9)) if t >= 0.0 else None)

    def end(self, n: int, now_ns: int) -> int:
        """End live fault ``n`` now (a fault not started yet never starts)."""
        f = self.live.pop(n, None)
        if f is None:
            raise ConfigError("clear", str(n), f"no live fault {n}; live: "
                              f"{', '.join(map(str, self.live)) or 'none'}")
        faults = self._list(f.kind)
        i = faults.index(f)
        t = self.node.hw.t_s(now_ns)
        if t <= f.start_s:
            del faults[i]
        elif t < f.start_s + f.duration_s:
            faults[i] = dataclasses.replace(f, duration_s=max(t - f.start_s, _TINY_S))
        return now_ns


class StdinControl:
    """The rig child's control channel: lines on ``fd``, answers on ``out``."""

    def __init__(self, live: LiveFaults, fd: int = 0, out=None):
        self.live, self.fd = live, fd
        self.out = sys.stdout if out is None else out
        self._buf = b""
        os.set_blocking(fd, False)

    def poll(self, now_ns: int) -> str | None:
        """Run the commands that arrived; a reason to stop the loop on end of file."""
        try:
            chunk = os.read(self.fd, 4096)
        except BlockingIOError:
            return None
        if not chunk:
            return "the control channel was closed"
        self._buf += chunk
        *lines, self._buf = self._buf.split(b"\n")
        for line in lines:
            print(self.answer(line.decode("utf-8", "replace").strip(), now_ns),
                  file=self.out, flush=True)
        return None

    def answer(self, line: str, now_ns: int) -> str:
        cmd, _, arg = line.partition(" ")
        try:
            if cmd == "fault":
                n, start = self.live.add(parse(arg.strip()), now_ns)
                return f"OK {n} {-1 if start is None else start}"
            if cmd == "clear":
                try:
                    n = int(arg)
                except ValueError:
                    raise ConfigError("clear", arg, "expected a fault id") from None
                return f"OK {n} {self.live.end(n, now_ns)}"
            if cmd == "stats":
                return "OK " + json.dumps(self.stats())
        except ConfigError as err:
            return f"ERR {err}"
        return f"ERR unknown command {cmd!r}; allowed: fault SPEC, clear ID, stats"

    def stats(self) -> dict:
        """What the rig measured so far; cheap (no sort: the loop is running)."""
        node = self.live.node
        m = node.mcu
        return {"latency_us": node.latency.histogram_summary(), "rig_ticks": node.ticks,
                "commands_applied": m.commands_applied, "rejected_commands": m.rejected_cmds,
                "stale_commands_refused": m.stale_commands,
                "heater_on_while_not_armed": m.heater_on_while_not_armed,
                "frames_sent": node.frames_sent, "frames_received": node.frames_received,
                "frames_rejected": node.frames_rejected, "rx_counts": node.rx.counts.as_dict(),
                "rig_state": int(m.state), "rig_fault": int(m.fault)}
