"""The bench a test drives: one bench file, the virtual rig (or a physical one), the
controller (or the user's), and a monitor on the bus that decodes every frame.

The surface is the same in both modes (``hil.testing.realtime``: processes in real time;
``hil.testing.lockstep``: the same nodes in this process on simulated time); docs/testing.md
describes it.  A subclass provides time and the nodes:

- ``time()``: bench time, s (0 when the bench started);
- ``_advance(seconds, until)``: let ``seconds`` of bench time pass, or until ``until()``
  holds (checked as frames arrive); True if it held;
- ``_inject_live(fault) -> (key, start_s)`` / ``_clear_live(key) -> end_s``: a rig or bus
  fault in the running virtual rig; ``_kill_at(which, at_s) -> key`` / ``_cancel_kill(key)``:
  a process fault; ``_stop_controller() -> bool`` (True: it shut down in order, its
  heaters-off last), ``_rig_alive()``, ``_shutdown()`` (everything else, idempotent).
"""
from __future__ import annotations

import contextlib
import inspect
import math
import time

import can

from drivers.transports.bus import send_frame
from drivers.errors import SmaHilError
from drivers.protocol import load_protocol
from hil.bench import benches, checks, config as bench_config
from hil.nodes.faults import PROCESS_KINDS, Fault, parse
from hil.testing.signals import SignalStore, TraceFile
from hil.testing.spec import BenchSpec, InjectedFault, check_spec

SEND_TIMEOUT_S = 0.05
# what a real-time bench adds to a detection time it observes: the stalls of a shared
# machine's processes (up to 22 ms measured in an hour's soak, docs/realtime.md) twice,
# which covers the monitor's own receive delay too
REALTIME_STALL_S = 0.05


def _test_of(predicate):
    if callable(predicate):
        return predicate
    return lambda value: value == predicate


def _describe(predicate) -> str:
    """``== value``, a lambda's own text (cut from its line), or a function's name."""
    if not callable(predicate):
        return f"== {predicate!r}"
    name = getattr(predicate, "__qualname__", repr(predicate))
    try:
        src = " ".join(inspect.getsource(predicate).split())
    except (OSError, TypeError):
        return name
    if "<lambda>" not in name or "lambda" not in src:
        return name
    src, depth = src[src.index("lambda"):], 0
    for i, ch in enumerate(src):            # the lambda ends at a ',' or ')' of its caller
        depth += ch in "([{"
        depth -= ch in ")]}"
        if depth < 0 or (depth == 0 and ch == ","):
            src = src[:i]
            break
    return src if len(src) <= 120 else src[:117] + "..."


class Bench:
    mode = "?"

    def __init__(self, spec: BenchSpec):
        check_spec(spec)
        self.spec = spec
        self.bench_path = benches.resolve(spec.bench)
        cfg = bench_config.load(self.bench_path, spec.overrides)
        # both modes answer every report; only the wall clock has a round trip to fit
        checks.check_realtime(cfg, wall_clock=self.mode != "lockstep")
        checks.injectable_faults(cfg)
        self.config = cfg
        self.controller = spec.controller
        self.virtual_rig = spec.rig == "virtual"
        self.protocol = load_protocol()
        self.dbc_path = self.protocol.path         # for a controller of the user's own
        self.store = SignalStore(self.protocol, spec.history)
        self.trace_path, self.plot_path = spec.trace_path, spec.plot_path
        self.plot_made: str | None = None        # the plot of a failure report
        self.plot_error: str | None = None
        self.last_metrics: tuple[float, dict] | None = None   # (bench time, metrics())
        self.trace: TraceFile | None = None
        self.faults: list[InjectedFault] = []
        self.problems: list[str] = []            # found at teardown
        self.bus = None                          # the monitor's bus, set by the subclass
        self.bus_config: dict = {}
        self.closed = False

    def _open_trace(self, channel: str) -> None:
        if self.trace_path is not None:
            self.trace = TraceFile(self.trace_path, channel)

    # -- time -------------------------------------------------------------------------
    def time(self) -> float:
        raise NotImplementedError

    @property
    def timing_allowance_s(self) -> float:
        """What to add to a configured detection time when a test bounds the time it
        observes: two controller periods (a fault starts between ticks, a frame is
        seen a transport delay later), and in real time ``REALTIME_STALL_S``."""
        two_periods = 2.0 / self.config.controller.rate_Hz
        return two_periods + (REALTIME_STALL_S if self.mode == "realtime" else 0.0)

    def _advance(self, seconds: float, until=None) -> bool:
        raise NotImplementedError

    def run_for(self, seconds: float) -> None:
        """Let ``seconds`` of bench time pass (simulated in lock-step)."""
        if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"run_for({seconds!r}): give seconds >= 0")
        self._advance(float(seconds))

    def wait_for(self, signal: str, predicate, timeout_s: float):
        """The first value of ``signal`` (the newest already seen, then each new one) for
        which ``predicate(value)`` holds (a non-callable: ``value == predicate``); an
        AssertionError showing the signal's recent history if none within ``timeout_s``."""
        __tracebackhide__ = True
        if not (isinstance(timeout_s, (int, float)) and timeout_s >= 0):
            raise ValueError(f"wait_for(timeout_s={timeout_s!r}): give seconds >= 0")
        test = _test_of(predicate)
        pos = max(self.store.position(self.store.use(signal)) - 1, 0)
        found = []

        def check() -> bool:
            nonlocal pos
            hit, pos = self.store.scan(signal, pos, test)
            if hit is not None:
                found.append(hit)
            return hit is not None

        start = self.time()
        if check() or self._advance(float(timeout_s), check):
            return found[0][0]
        raise AssertionError(
            f"sma_bench: {signal} never satisfied {_describe(predicate)} within "
            f"{timeout_s:g} s ({self.mode} bench time {start:.4f} .. {self.time():.4f} s)\n"
            f"  {self.store.describe(signal)}\n  {self.state_line()}")

    # -- the bus ----------------------------------------------------------------------
    def signal(self, name: str, default=inspect.Parameter.empty):
        """The newest value of ``Message.signal``; ``default`` (or a LookupError) before
        the first frame of its message."""
        __tracebackhide__ = True
        value, _t = self.store.latest(self.store.use(name))
        if value is None:
            if default is not inspect.Parameter.empty:
                return default
            raise LookupError(f"sma_bench: no frame of {name.split('.')[0]} seen yet "
                              f"(bench time {self.time():.4f} s); {self.state_line()}")
        return value

    def history(self, name: str):
        """(times s, values) of the frames of ``name``'s message still held (oldest first)."""
        return self.store.history(self.store.use(name))

    def since(self, name: str, predicate) -> float | None:
        """The bench time from which ``predicate`` has held for every value of ``name``
        up to the newest (None if the newest fails it, or nothing was seen)."""
        test = _test_of(predicate)
        t, v = self.store.history(self.store.use(name))
        start = None
        for k in range(len(t) - 1, -1, -1):
            if not test(self.store.typed(name, v[k])):
                break
            start = float(t[k])
        return start

    def send(self, message: str, **signals) -> None:
        """Send ``message`` with these signals (physical units; a value-table signal also
        by name), its E2E counter continuing the last frame of it seen on the bus and its
        CRC filled in.  Another node sending the same message then repeats a counter: its
        next frame is rejected by the receiver (that is what E2E is for)."""
        codec = self.protocol.codec(message)
        named = {}
        for key, value in signals.items():
            i = codec.index.get(key)
            lay = codec.layouts[i] if i is not None else None
            if lay is not None and lay.choices and isinstance(value, str):
                by_name = {v: k for k, v in lay.choices.items()}
                if value not in by_name:
                    raise ValueError(f"{message}.{key} = {value!r}; allowed: "
                                     f"{', '.join(by_name)}")
                value = by_name[value]
            named[key] = value
            if i is not None:
                self.store.use(f"{message}.{key}")
        data = self.protocol.sender(message, self.store.next_counter(message)).encode(**named)
        self._put(codec.frame_id, data)
        self.store.observe_own(message, data, self.time())

    def send_raw(self, frame_id: int, data: bytes) -> None:
        """Any classic frame, as given (no E2E): to test a receiver's checks."""
        self._put(frame_id, bytes(data))

    def _put(self, frame_id: int, data: bytes) -> None:
        send_frame(self.bus, frame_id, data, SEND_TIMEOUT_S)
        if self.trace is not None:
            self.trace.write(can.Message(timestamp=self._stamp(), arbitration_id=frame_id,
                                         data=data, is_extended_id=False, is_rx=False))

    def _stamp(self) -> float:
        return time.time()

    # -- states -----------------------------------------------------------------------
    def _name(self, signal: str) -> str | None:
        value, _t = self.store.latest(self.store.use(signal))
        return None if value is None else str(value)

    def controller_state(self) -> str | None:
        """ControllerStatus.state's name as last seen (None before the first)."""
        return self._name("ControllerStatus.state")

    def controller_fault(self) -> str | None:
        return self._name("ControllerStatus.fault_code")

    def rig_state(self) -> str | None:
        """RigStatus.rig_state's name as last seen (None before the first)."""
        return self._name("RigStatus.rig_state")

    def rig_fault(self) -> str | None:
        return self._name("RigStatus.rig_fault")

    def state_line(self) -> str:
        s = self.store
        names = [f"{n} = {s.latest(n)[0]!s}" for n in ("ControllerStatus.state",
                 "ControllerStatus.fault_code", "RigStatus.rig_state", "RigStatus.rig_fault")]
        return f"last seen: {', '.join(names)}"

    # -- faults -----------------------------------------------------------------------
    @contextlib.contextmanager
    def inject(self, fault: str):
        """A fault in ``--fault`` syntax, ``kind@start+duration[:dir][=mag]``, starting
        ``start`` s from now (counted from the rig's scenario start if that has not
        come yet) and ending after ``duration`` s or when the block ends.  A killed
        process stays dead."""
        f = parse(fault, where="inject")
        if f.kind in PROCESS_KINDS:
            which = "controller" if f.kind == "controller_killed" else "rig"
            self._check_killable(which)
            start = self.time() + f.start_s
            handle = InjectedFault(fault, f, start, key=("kill", self._kill_at(which, start)))
        else:
            if not self.virtual_rig:
                import pytest
                pytest.skip(f"inject({fault!r}) needs the virtual rig; this bench's rig is external")
            key, start = self._inject_live(f)
            handle = InjectedFault(fault, f, start, key=("live", key))
        self.faults.append(handle)
        try:
            yield handle
        finally:
            kind, key = handle.key
            if kind == "kill":
                self._cancel_kill(key)
                handle.end_s = None
            elif not self.closed:
                handle.end_s = self._clear_live(key)

    def _check_killable(self, which: str) -> None:
        if which == "controller" and not self.controller:
            raise ValueError("controller_killed: this bench has no controller of its own "
                             "(controller=False: the controller is yours to stop)")
        if which == "rig" and not self.virtual_rig:
            import pytest
            pytest.skip("rig_killed needs the virtual rig; this bench's rig is external")

    # -- figures ----------------------------------------------------------------------
    def metrics(self) -> dict:
        """The run's figures from what the monitor observed (hil.testing.figures).  The
        signals they come from count as used, and the figures are kept (``last_metrics``):
        a failure report shows both."""
        from hil.testing.figures import FROM_SIGNALS, observed_metrics
        for name in FROM_SIGNALS:
            self.store.use(name)
        m = observed_metrics(self.store, self.config, self.mode, self._rig_latency())
        self.last_metrics = (self.time(), m)
        return m

    def _rig_latency(self) -> dict | None:
        """The virtual rig's own report -> command latency summary (None: unknown)."""
        raise NotImplementedError

    def assert_acceptance(self) -> dict:
        """The bench file's ``[acceptance]`` bounds against :meth:`metrics`; returns them."""
        __tracebackhide__ = True
        from hil.outcome.verdict import Verdict, check_acceptance
        if not self.config.acceptance:
            raise ValueError(f"{self.bench_path} has no [acceptance] table: nothing to check")
        m = self.metrics()
        v = Verdict("acceptance")
        check_acceptance(v, self.config.acceptance, m, self.config.shortened())
        if not v.held:
            raise AssertionError("sma_bench: [acceptance] not met: " + "; ".join(v.reasons)
                                 + f"\n  {self.state_line()}")
        return m

    # -- teardown ---------------------------------------------------------------------
    HEATERS_OFF_WAIT_S = 1.0

    def close(self) -> None:
        """Heaters off (the controller's shutdown, else a zero-duty HeaterCommand of the
        bench's own), confirmed by a RigStatus; then everything stopped.  What went
        wrong is in ``problems`` (the fixture reports it)."""
        if self.closed:
            return
        try:
            mark = self.time()
            if not self._stop_controller() and self._rig_alive():
                self._zero_duty()
            if self._rig_alive():
                self._confirm_heaters_off(mark)
        except SmaHilError as err:
            self.problems.append(f"teardown: {err}")
        finally:
            self.closed = True
            try:
                self._shutdown()
            finally:
                if self.trace is not None:
                    self.trace.close()

    def _zero_duty(self) -> None:
        seq, _t = self.store.latest("EncoderReport.seq")
        self.send("HeaterCommand", echo=int(seq or 0), duty_pos=0.0, duty_neg=0.0)

    def _confirm_heaters_off(self, since_s: float) -> None:
        def off() -> bool:
            t, v = self.store.latest_frame("RigStatus")
            return t is not None and t > since_s and v["heater_pos_on"] == v["heater_neg_on"] == 0

        if not self._advance(self.HEATERS_OFF_WAIT_S, off):
            self.problems.append(
                f"heaters not confirmed off: no RigStatus with both heaters off within "
                f"{self.HEATERS_OFF_WAIT_S:g} s of the stop; {self.state_line()}")

    # the subclass's part
    def _inject_live(self, fault: Fault):
        raise NotImplementedError

    def _clear_live(self, key) -> float | None:
        raise NotImplementedError

    def _kill_at(self, which: str, at_s: float):
        raise NotImplementedError

    def _cancel_kill(self, key) -> None:
        raise NotImplementedError

    def _stop_controller(self) -> bool:
        raise NotImplementedError

    def _rig_alive(self) -> bool:
        raise NotImplementedError

    def _shutdown(self) -> None:
        raise NotImplementedError

    def __repr__(self) -> str:
        return (f"<{type(self).__name__} {self.bench_path} controller={self.controller} "
                f"rig={'virtual' if self.virtual_rig else 'external'} t={self.time():.3f} s>")
