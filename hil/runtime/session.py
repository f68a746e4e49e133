"""The session runner: one bench's run on its bus, in the order that loses nothing and
leaves nothing behind.

1. claim the channel (``drivers.transports.bus.claim``: on ``sma_local`` a private one,
   opened exclusively, which the bench's child processes join);
2. open the bus; the session owns it: its loop receives, a node sends only through the
   session's ``send`` port, and nobody else shuts it;
3. the rig process, when the run has one (:meth:`Session.start_rig`: any launcher with
   the small interface of ``hil.runtime.rigproc.RigProcess``);
4. the real-time settings around the loop (:meth:`Session.realtime`);
5. the loop (the caller's: ``hil.runtime.loops``);
6. whatever happened: the settings restored, the bus shut, the rig process stopped and
   its results read (:meth:`Session.close`, the context manager's exit), its run
   directory removed;
7. the outcome: :attr:`Session.rig_died`, :attr:`Session.rig_stats`,
   :attr:`Session.rig_series`, :attr:`Session.realtime_report`.

``sma-hil run``, ``rig``, ``controller`` and ``latency`` run their loop in a session; the
console and the pytest plugin's real-time bench claim, open and start the rig process
through one too (their controller is ``sma-hil controller`` / ``sma-hil run``, a session
of its own).  The lock-step bench is ``hil.runtime.lockstep.LockstepSession``.
"""
from __future__ import annotations

import contextlib
from typing import Callable, Iterator, Protocol

from drivers.errors import SmaHilError
from drivers.transports.bus import claim as claim_channel, frame_sender, open_bus
from hil.nodes.base import SEND_TIMEOUT_S
from hil.runtime.rigproc import RunDir
from hil.runtime.rtsetup import RealtimeRequest, RtReport, restore


class RigLauncher(Protocol):
    """What a session needs of the rig process (``RigProcess``; the C rig's launcher)."""
    died: str | None                        # why it ended before it was stopped, once seen

    def exit_reason(self) -> str | None: ...
    def stop(self, timeout_s: float = 10.0) -> None: ...
    def results(self) -> tuple[dict, dict]: ...     # its figures and series, once stopped


class Session:
    """``with Session(bus_cfg, join=...) as s:`` then ``s.open()``, the node on ``s.send``,
    ``s.start_rig(...)``, ``with s.realtime(request):`` the loop (module docstring)."""

    def __init__(self, bus_cfg, *, join: bool = False, claim: bool = True):
        # a bus already claimed (the blocks of one benchmark share one channel): as it is
        self.bus_cfg, self.child_sets = (claim_channel(bus_cfg, join=join) if claim
                                         else (bus_cfg, []))
        self.bus = None
        self.rig: RigLauncher | None = None
        self.workdir: str | None = None
        self._rundir: RunDir | None = None
        self.realtime_report: RtReport | None = None
        self.rig_died: str | None = None
        self.rig_stats: dict = {}
        self.rig_series: dict | None = None
        self._send = None
        self._closed = False

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the bus --------------------------------------------------------------------------
    def open(self):
        """The bench's bus (a python-can ``BusABC``); ``TransportError`` if it cannot open."""
        self.bus = open_bus(self.bus_cfg)
        return self.bus

    def release_bus(self) -> None:
        """Shut the bus now (a launcher that held its channel while its children joined);
        the rest of the session stays."""
        if self.bus is not None:
            bus, self.bus = self.bus, None
            bus.shutdown()

    def wrap(self, wrapper: Callable):
        """Put ``wrapper(bus)`` (a ``BusABC`` that shuts its inner bus, e.g. the rig's
        ``FaultyBus``) between the bus and the loop; returns it."""
        self.bus = wrapper(self.bus)
        self._send = None
        return self.bus

    @property
    def send(self):
        """A node's port onto the bus: ``send(frame_id, data)``, raising TransportError."""
        if self._send is None:
            self._send = frame_sender(self.bus, SEND_TIMEOUT_S)
        return self._send

    def monitor_hint(self) -> str:
        """Where the session runs, and how to watch it."""
        bus = self.bus_cfg
        if bus.interface != "sma_local":
            return f"on {bus.describe()}"
        return (f"on sma_local channel {bus.channel!r}; attach a monitor with: python -m "
                f"can.logger -i sma_local -c {bus.channel} -f run.log (docs/bus.md)")

    # -- the rig process ------------------------------------------------------------------
    def work(self) -> str:
        """This session's run directory (made now, removed at the end): the rig process's
        results, a child's log."""
        if self._rundir is None:
            self._rundir = RunDir()
            self.workdir = self._rundir.path
        return self.workdir

    def start_rig(self, launch: Callable[[str], RigLauncher]) -> RigLauncher:
        """``launch(workdir)`` the rig process, its results in this session's run directory."""
        self.rig = launch(self.work())
        return self.rig

    def rig_exit_reason(self) -> str | None:
        """Why the rig process ended early, or None (a loop's ``watch``)."""
        return None if self.rig is None else self.rig.exit_reason()

    # -- real time ------------------------------------------------------------------------
    @contextlib.contextmanager
    def realtime(self, request: RealtimeRequest | None) -> Iterator[RtReport | None]:
        """The loop's real-time settings (None: none asked), undone on the way out."""
        if request is None:
            yield None
            return
        self.realtime_report = rep = request.apply()
        try:
            yield rep
        finally:
            restore(rep)

    def realtime_text(self) -> str:
        return "off" if self.realtime_report is None else self.realtime_report.describe()

    # -- the end --------------------------------------------------------------------------
    def close(self, read_results: bool = True) -> None:
        """The bus shut, the rig process stopped and (``read_results``) its results read;
        idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.bus is not None:
                self.bus.shutdown()
        finally:
            try:
                if self.rig is not None:
                    self.rig.stop()
                    self.rig_died = self.rig.died
                    if read_results and not self.rig_died:
                        try:
                            self.rig_stats, self.rig_series = self.rig.results()
                        except SmaHilError as err:     # the outcome says so, not a traceback
                            self.rig_died = str(err)
            finally:
                if self._rundir is not None:
                    self._rundir.__exit__(None, None, None)
