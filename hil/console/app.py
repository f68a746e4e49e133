"""The console's terminal UI (Textual): a thin shell over ``hil.console.session`` (the
processes) and ``hil.console.view`` (what to show).  It only ever reads queues the
session's reader threads fill and writes one line per key to the agent: the real-time
loop runs in the controller process and never waits for anything here.

Keys: a arm, d disarm, space emergency stop (a priority binding: it works while a
set-point is being typed), c clear, s set-point (Enter sends, empty stops sending, Esc
cancels), p scenario, r record, q quit; Ctrl-C quits as an interrupt (exit 130).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.widgets import Footer, Header, Input, RichLog, Static
from textual_plotext import PlotextPlot

from hil.console import view

REFRESH_S = 0.1
PLOT_EVERY = 2                  # plots redrawn every other refresh (5 Hz): plotext is not free


class ConsoleApp(App):
    AUTO_FOCUS = None            # keys go to the bindings until s opens the set-point box
    CSS = """
    #plots { width: 2fr; }
    #status { width: 1fr; min-width: 52; padding: 0 1; border: round $accent; }
    #setpoint { display: none; }
    #setpoint.shown { display: block; }
    #events { height: 6; border: round $panel; }
    """
    BINDINGS = [
        Binding("a", "op('arm')", "arm"), Binding("d", "op('disarm')", "disarm"),
        Binding("space", "estop", "E-STOP", priority=True),
        Binding("c", "op('clear')", "clear"), Binding("s", "setpoint", "set-point"),
        Binding("p", "scenario", "scenario"), Binding("r", "record", "record"),
        Binding("q", "quit_console", "quit"),
        Binding("ctrl+c", "interrupt", "interrupt", show=False, priority=True),
    ]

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
        self._status_text = "starting ..."

    def compose(self) -> ComposeResult:
        yield Header(show_clock=True)
        with Horizontal():
            with Vertical(id="plots"):
                yield PlotextPlot(id="angle")
                yield PlotextPlot(id="temps")
            yield Static(id="status")
        yield Input(placeholder="set-point in degrees: Enter sends, empty stops sending, "
                                "Esc cancels", id="setpoint")
        yield RichLog(id="events", max_lines=200)
        yield Footer()

    def on_mount(self) -> None:
        s = self.session
        self.title = f"sma-hil console: {s.bench}"
        self.sub_title = f"channel {s.channel}"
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
        if self._send("stop"):
            self.log_event("E-STOP sent: heaters off, latched until c (clear), then a (arm)")

    def action_setpoint(self) -> None:
        box = self.query_one("#setpoint", Input)
        box.add_class("shown")
        box.value = ""
        box.focus()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        text = event.value.strip()
        self._hide_input()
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

    def on_key(self, event) -> None:
        if event.key == "escape":
            self._hide_input()

    def _hide_input(self) -> None:
        box = self.query_one("#setpoint", Input)
        box.remove_class("shown")
        self.set_focus(None)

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
        info = {"bench": s.bench, "channel": s.channel, "processes": procs}
        self.query_one("#status", Static).update("\n".join(view.status_lines(self.snap, self.live, self.rig_live, info)))
        self._ticks += 1
        if self._ticks % PLOT_EVERY == 0:
            self._plot()

    def _plot(self) -> None:
        w = self.query_one("#angle", PlotextPlot)
        p = w.plt
        p.clear_data()
        t, a = self.series.window(self.series.angle)
        tr, r = self.series.window(self.series.ref)
        if t:
            p.plot(t, a, label="angle")
        if tr:
            p.plot(tr, r, label="reference")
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
