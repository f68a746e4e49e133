"""The console's terminal UI (Textual): a thin shell over ``hil.console.session`` (the
processes) and ``hil.console.view`` (what to show).  It only ever reads queues the
session's reader threads fill and writes one line per key to the agent: the real-time
loop runs in the controller process and never waits for anything here.

Keys: a arm, d disarm, space emergency stop, c clear, s set-point (Enter sends, empty
stops sending, Esc cancels), p scenario, r record, q quit; Ctrl-C quits as an interrupt
(exit 130).  All are priority bindings: they act even while a set-point is typed.
"""
from __future__ import annotations

import math
import time
from collections import deque
from pathlib import Path

from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.widgets import Footer, Header, RichLog, Static
from textual_plotext import PlotextPlot

from hil.console import view

# the UI shares the machine with the loops: 5 Hz panel, 2.5 Hz plots (a quarter of a CPU
# at 10 and 5 Hz, measured; the loops' processes never wait for it either way)
REFRESH_S = 0.2
ENTRY_CHARS = "0123456789.-+"
ENTRY_HINT = "s: type a set-point in degrees"
PLOT_EVERY = 2                  # plots redrawn every other refresh: plotext is not free


class ConsoleApp(App):
    AUTO_FOCUS = None            # nothing takes keys from the bindings
    CSS = """
    #plots { width: 2fr; }
    #status { width: 54; padding: 0 1; border: round $accent; }
    #events { height: 6; border: round $panel; }
    #setpoint { height: 1; padding: 0 1; }
    """
    # priority bindings: every key of the console acts even while a set-point is typed
    # (the set-point line takes digits, sign and point; nothing else belongs in it)
    BINDINGS = [Binding(k, a, d, priority=True, show=s) for k, a, d, s in (
        ("a", "op('arm')", "arm", True), ("d", "op('disarm')", "disarm", True),
        ("space", "estop", "E-STOP", True), ("c", "op('clear')", "clear", True),
        ("s", "setpoint", "set-point", True), ("p", "scenario", "scenario", True),
        ("r", "record", "record", True), ("q", "quit_console", "quit", True),
        ("ctrl+c", "interrupt", "interrupt", False))]

    def __init__(self, session, record_dir: str = "."):
        super().__init__()
        self.session, self.record_dir = session, record_dir
        self.series = view.Series()
        self.snap = self.live = self.rig_live = None
        self.ready = False
        self.start_error: str | None = None
        self.recording: str | None = None
        self._ticks = 0
        self._died_seen = 0
        self.entry: str | None = None       # the set-point being typed
        self._status_text = "starting ..."
        self.events: deque[str] = deque(maxlen=200)   # the log's lines, as text (tests read it)
        self._panel = ""

    def compose(self) -> ComposeResult:
        yield Header(show_clock=True)
        with Horizontal():
            with Vertical(id="plots"):
                yield PlotextPlot(id="angle")
                yield PlotextPlot(id="temps")
            yield Static(id="status")
        yield Static(ENTRY_HINT, id="setpoint")
        yield RichLog(id="events", max_lines=200)
        yield Footer()

    def on_mount(self) -> None:
        s = self.session
        self.title = f"sma-hil console: {Path(s.bench).stem}"
        self.sub_title = f"sma_local channel {s.channel}" if s.cfg.bus.interface == "sma_local" \
            else s.cfg.bus.describe()
        # the processes start in the session's launcher thread: the UI shows at once
        s.launch(status=lambda t: setattr(self, "_status_text", t),
                 on_ready=lambda: self.call_from_thread(self._started),
                 on_error=lambda text: self.call_from_thread(self._failed, text))
        self.set_interval(REFRESH_S, self._refresh)
        self._refresh()

    def _started(self) -> None:
        self.ready = True
        self.log_event("running: a arm, s set-point, space E-STOP, q quit")
        if self.session.unplayable:
            self.log_event(f"p: {self.session.unplayable}")

    def _failed(self, text: str) -> None:
        self.start_error = text
        self.exit("start_failed")

    def log_event(self, text: str) -> None:
        self.events.append(text)
        self.query_one("#events", RichLog).write(f"{time.strftime('%H:%M:%S')}  {text}")

    # -- keys --------------------------------------------------------------------------
    def _send(self, op: str, **kw) -> bool:
        if not self.ready:
            self.log_event(f"{op}: the bench is not running yet")
            return False
        if not self.session.send(op, **kw):
            self.log_event(f"{op}: the bus agent is gone")
            return False
        return True

    def action_op(self, op: str) -> None:
        if self._send(op):
            self.log_event(f"{op} sent")

    def action_estop(self) -> None:
        # when the key was taken, on the system-wide monotonic clock: the agent measures
        # from here to its STOP frame on the bus
        if self._send("stop", t_ns=time.monotonic_ns()):
            self.log_event("E-STOP sent: heaters off, latched until c (clear), then a (arm)")

    # -- the set-point line: the app's own, not a Textual Input, because a focused Input
    # takes every printable key, priority bindings or not (Textual 8, checked): space
    # would type a blank instead of stopping the heaters
    def action_setpoint(self) -> None:
        self.entry = ""
        self._show_entry()

    def on_key(self, event) -> None:
        if self.entry is None:
            return
        if event.character is not None and event.character in ENTRY_CHARS:
            self.entry += event.character
        elif event.key == "backspace":
            self.entry = self.entry[:-1]
        elif event.key == "enter":
            text, self.entry = self.entry, None
            self._submit(text.strip())
        elif event.key == "escape":
            self.entry = None
        else:
            return
        event.stop()
        self._show_entry()

    def _show_entry(self) -> None:
        self.query_one("#setpoint", Static).update(
            ENTRY_HINT if self.entry is None else f"set-point, degrees: {self.entry}_   "
            "(Enter sends, empty Enter stops sending, Esc cancels)")

    def _submit(self, text: str) -> None:
        lim = self.session.cfg.reference.max_angle_deg
        if not text:
            if self._send("setpoint", deg=None):
                self.log_event("set-point: not sending (the controller's reference goes stale)")
            return
        try:
            deg = float(text)
        except ValueError:
            deg = math.nan
        if not (math.isfinite(deg) and abs(deg) <= lim):
            self.log_event(f"set-point {text!r}: a number of degrees within +-{lim:g} "
                           "(reference.max_angle_deg) is allowed")
            return
        if self._send("setpoint", deg=deg):
            self.log_event(f"set-point {deg:g} deg: Reference frames every 10 ms")

    def action_scenario(self) -> None:
        self._send("scenario")

    def action_record(self) -> None:
        if self.recording is None:
            path = str(Path(self.record_dir, time.strftime("sma-hil-console-%Y%m%d-%H%M%S.log")))
            if self._send("record", path=path):
                self.recording = path
        elif self._send("record", path=None):
            self.recording = None

    def action_quit_console(self) -> None:
        self.exit("quit")

    def action_interrupt(self) -> None:
        self.exit("interrupted")

    # -- refresh -----------------------------------------------------------------------
    def _refresh(self) -> None:
        s = self.session
        msgs, live, rig = s.poll()
        if live is not None:
            self.live = live
        if rig is not None:
            self.rig_live = rig
        for m in msgs:
            kind = m.get("type")
            if kind == "snap":
                self.snap = m
                self.series.extend(m["samples"])
                for e in m["events"]:
                    self.log_event(e)
            elif kind == "stop_unacknowledged":
                self.log_event("E-STOP not acknowledged: stopping the controller process")
                s.stop_controller()
        for reason in s.died[self._died_seen:]:
            self.log_event(f"PROCESS ENDED: {reason}")
        self._died_seen = len(s.died)
        procs = self._status_text if not self.ready else (
            "running" if not s.died else "; ".join(s.died))
        info = {"bench": Path(s.bench).stem, "processes": procs}
        text = "\n".join(view.status_lines(self.snap, self.live, self.rig_live, info))
        if text != self._panel:                      # an update costs a layout: only on change
            self._panel = text
            self.query_one("#status", Static).update(text)
        self._ticks += 1
        if self._ticks % PLOT_EVERY == 0 and self.series.t:
            self._plot()

    def _plot(self) -> None:
        w = self.query_one("#angle", PlotextPlot)
        p = w.plt
        p.clear_data()
        tr, r = self.series.window(self.series.ref)
        t, a = self.series.window(self.series.angle)
        if tr:
            p.plot(tr, r, label="reference")
        if t:                                  # drawn last: on top of the reference
            p.plot(t, a, label="angle")
        p.title("flap angle, deg")
        w.refresh()
        w = self.query_one("#temps", PlotextPlot)
        p = w.plt
        p.clear_data()
        for values, label in ((self.series.tp, "pos wire"), (self.series.tn, "neg wire")):
            t, v = self.series.window(values)
            if t:
                p.plot(t, v, label=label)
        p.title("wire temperature above ambient, K")
        w.refresh()
