"""What a bench's monitor saw on the bus: every frame decoded with the DBC, a bounded
history per message, the run-wide series its figures need, and the text a failure shows.

Names are the DBC's, ``Message.signal`` (``EncoderReport.angle``), values in physical
units (the DBC's: rad, rad/s, K, duty 0..1).  A signal with a value table
(``RigStatus.rig_state``, ``ControllerStatus.fault_code``, ...) reads as a
:class:`NamedValue`: an ``int`` that also equals its name, so ``v == "ARMED"`` and
``v == 1`` both hold; its history is numeric.

Frames are checked as a receiver would (length, CRC, range): a frame that fails is
counted in ``rejected`` and never becomes a value.  The alive counter is watched, not
enforced: a monitor shows what is on the bus, so a repeated counter or a jump beyond
what E2E tolerates (a frame replayed, a long dropout) is counted in ``counter_anomalies``
and the frame recorded.  The bench's own frames (``Bench.send``) are recorded as sent.

Memory is fixed: each message keeps its last ``capacity`` frames (a ring of numpy rows:
``HISTORY_FRAMES`` by default, 10 s of 1 kHz EncoderReports, 100 s of the 10 ms statuses);
the angle series for the figures spans the whole run at a uniform stride
(``hil.measure.series.SeriesBuffer``).  Thread-safe: a realtime bench's monitor thread
records while the test reads.
"""
from __future__ import annotations

import threading

import can
import numpy as np

from drivers.errors import CounterError, ProtocolError, UnknownIdError
from firmware_model.dbc_facts import ControllerState
from hil.measure.series import SeriesBuffer

HISTORY_FRAMES = 10_000
MONITOR_COUNTER_TOLERANCE = 14       # E2E's widest: frames lost by a drop are no anomaly
SHOWN_VALUES, SHOWN_CHANGES = 10, 8  # how much of a signal's history a failure shows


class NamedValue(int):
    """A value-table signal's value: equal to its number and to its name."""

    def __new__(cls, value: int, name: str):
        obj = super().__new__(cls, value)
        obj.name = name
        return obj

    def __eq__(self, other):
        return other == self.name if isinstance(other, str) else super().__eq__(other)

    def __ne__(self, other):
        return not self == other

    __hash__ = int.__hash__

    def __repr__(self) -> str:
        return f"{self.name}({int(self)})"

    def __str__(self) -> str:
        return self.name


class _Ring:
    """The last ``capacity`` frames of one message: times and decoded rows."""
    __slots__ = ("codec", "cap", "t", "v", "count")

    def __init__(self, codec, capacity: int):
        self.codec, self.cap = codec, capacity
        self.t = np.zeros(capacity)
        self.v = np.zeros((capacity, len(codec.signals)))
        self.count = 0                        # frames ever recorded

    def append(self, t: float, values) -> None:
        i = self.count % self.cap
        self.t[i] = t
        self.v[i] = values
        self.count += 1

    def since(self, n: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Rows recorded as the ``n``-th frame or later (those still held), in order."""
        lo = max(n, self.count - self.cap, 0)
        idx = np.arange(lo, self.count) % self.cap
        return self.t[idx], self.v[idx], lo


class SignalStore:
    def __init__(self, protocol, capacity: int = HISTORY_FRAMES):
        if capacity < 2:
            raise ValueError(f"history of {capacity} frames: at least 2 are needed")
        self.protocol = protocol
        self.rx = protocol.dispatcher(counter_tolerance=MONITOR_COUNTER_TOLERANCE)
        self.rings = {n: _Ring(c, capacity) for n, c in protocol.messages.items()}
        self._name_of = {c.frame_id: n for n, c in protocol.messages.items()}
        self.lock = threading.Lock()
        self.rejected = dict.fromkeys(protocol.messages, 0)
        self.counter_anomalies = dict.fromkeys(protocol.messages, 0)
        self.unknown = 0
        self.sent = dict.fromkeys(protocol.messages, 0)
        self.used: dict[str, None] = {}       # the signals a test touched, in order
        self.angle = SeriesBuffer(("t_s", "angle_rad"))
        self.armed_seen = False
        self.scenario_t0: float | None = None
        self.max_temp_K: float | None = None
        c = {n: protocol.codec(n).index for n in ("EncoderReport", "ControllerStatus",
                                                  "RigStatus")}
        self._i_angle = c["EncoderReport"]["angle"]
        self._i_state = c["ControllerStatus"]["state"]
        rs = c["RigStatus"]
        self._i_temps = ((rs["temp_pos_valid"], rs["temp_pos"]), (rs["temp_neg_valid"], rs["temp_neg"]))

    # -- recording --------------------------------------------------------------------
    def observe(self, msg, t_s: float) -> None:
        """A frame another node sent, received at bench time ``t_s``."""
        try:
            r = self.rx.dispatch(msg)
        except UnknownIdError:
            with self.lock:
                self.unknown += 1
            return
        except CounterError:                  # length and CRC held: the values are real
            name = self._name_of[msg.arbitration_id]
            with self.lock:
                self.counter_anomalies[name] += 1
            try:
                r = name, self.protocol.codec(name).decode_checked(msg.data)
            except ProtocolError:
                with self.lock:
                    self.rejected[name] += 1
                return
        except ProtocolError:
            with self.lock:
                self.rejected[self._name_of[msg.arbitration_id]] += 1
            return
        if r is not None:
            self._record(r[0], r[1], t_s)

    def observe_own(self, name: str, data: bytes, t_s: float) -> None:
        """A frame this bench sent (it is not received back)."""
        with self.lock:
            self.sent[name] += 1
        self._record(name, self.protocol.codec(name).decode(data), t_s)

    def _record(self, name: str, values, t: float) -> None:
        with self.lock:
            self.rings[name].append(t, values)
            if name == "EncoderReport":
                self.angle.append((t, values[self._i_angle]))
            elif name == "HeaterCommand":
                # the rig's scenario time starts at the first command it applies: the
                # first one after a ControllerStatus ARMED (hil/nodes/rig_mcu.py)
                if self.armed_seen and self.scenario_t0 is None:
                    self.scenario_t0 = t
            elif name == "ControllerStatus":
                if values[self._i_state] == ControllerState.ARMED:
                    self.armed_seen = True
            elif name == "RigStatus":
                for i_ok, i_t in self._i_temps:
                    if values[i_ok] and (self.max_temp_K is None or values[i_t] > self.max_temp_K):
                        self.max_temp_K = float(values[i_t])

    # -- reading ----------------------------------------------------------------------
    def resolve(self, signal: str) -> tuple[_Ring, int]:
        """The ring and column of ``Message.signal``; ValueError naming what exists."""
        msg, _, sig = str(signal).partition(".")
        ring = self.rings.get(msg)
        if ring is None or sig not in ring.codec.index:
            known = ", ".join(f"{n}.{s}" for n, r in self.rings.items() for s in r.codec.signals)
            raise ValueError(f"no signal {signal!r} in the DBC; signals: {known}")
        return ring, ring.codec.index[sig]

    def use(self, signal: str) -> str:
        """Note that the test reads ``signal`` (its failure report shows it)."""
        self.resolve(signal)
        self.used.setdefault(signal)
        return signal

    def typed(self, signal: str, raw: float):
        """A stored number as the signal's value: NamedValue, int or float."""
        ring, i = self.resolve(signal)
        lay = ring.codec.layouts[i]
        if lay.choices:
            k = int(round(raw))
            return NamedValue(k, lay.choices.get(k, str(k)))
        if lay.scale == 1 and lay.offset == 0:
            return int(round(raw))
        return float(raw)

    def position(self, signal: str) -> int:
        ring, _ = self.resolve(signal)
        with self.lock:
            return ring.count

    def latest(self, signal: str):
        """(value, t) of the newest frame, or (None, None) before the first."""
        ring, i = self.resolve(signal)
        with self.lock:
            if not ring.count:
                return None, None
            j = (ring.count - 1) % ring.cap
            raw, t = ring.v[j, i], ring.t[j]
        return self.typed(signal, raw), float(t)

    def latest_frame(self, message: str) -> tuple[float | None, dict]:
        """(t, {signal: value}) of the newest frame of ``message`` ((None, {}) before one)."""
        ring = self.rings[message]
        with self.lock:
            if not ring.count:
                return None, {}
            j = (ring.count - 1) % ring.cap
            t, row = float(ring.t[j]), ring.v[j].copy()
        return t, {s: self.typed(f"{message}.{s}", x) for s, x in zip(ring.codec.signals, row)}

    def history(self, signal: str) -> tuple[np.ndarray, np.ndarray]:
        ring, i = self.resolve(signal)
        with self.lock:
            t, v, _ = ring.since(0)
        return t, v[:, i].copy()

    def scan(self, signal: str, n: int, test) -> tuple[tuple | None, int]:
        """The first (value, t) from the ``n``-th frame on for which ``test(value)``
        holds, and where to scan next time."""
        ring, i = self.resolve(signal)
        with self.lock:
            t, v, lo = ring.since(n)
        for k in range(len(t)):
            value = self.typed(signal, v[k, i])
            if test(value):
                return (value, float(t[k])), lo + k + 1
        return None, lo + len(t)

    def next_counter(self, name: str) -> int:
        """The alive counter that follows the last frame of ``name`` on the bus."""
        ring = self.rings[name]
        with self.lock:
            if not ring.count:
                return 0
            return (int(ring.v[(ring.count - 1) % ring.cap, 1]) + 1) & 0xF

    def angle_series(self) -> tuple[np.ndarray, np.ndarray, int]:
        with self.lock:
            d = self.angle.as_dict()
            return d["t_s"], d["angle_rad"], self.angle.stride

    def frame_counts(self) -> dict:
        with self.lock:
            return {"received": {n: r.count - self.sent[n] for n, r in self.rings.items()},
                    "sent_by_bench": dict(self.sent), "rejected": dict(self.rejected),
                    "counter_anomalies": dict(self.counter_anomalies),
                    "unknown_id": self.unknown}

    # -- failure text -----------------------------------------------------------------
    def describe(self, signal: str) -> str:
        """A signal's recent history in a few lines (values, or changes of a state)."""
        ring, i = self.resolve(signal)
        with self.lock:
            t, v, lo = ring.since(0)
            total = ring.count
        col = v[:, i]
        lay = ring.codec.layouts[i]
        unit = f" [{lay.unit}]" if lay.unit else ""
        if not len(t):
            return f"{signal}{unit}: no frame of {ring.codec.name} seen"
        held = f"{len(t)} of {total} values held, t = {t[0]:.4f} .. {t[-1]:.4f} s"
        if lay.choices:
            return f"{signal}: {held}; changes: {self._changes(signal, t, col)}"
        last = " | ".join(f"{tt:.4f} s: {self.typed(signal, x):.6g}"
                          for tt, x in zip(t[-SHOWN_VALUES:], col[-SHOWN_VALUES:]))
        return (f"{signal}{unit}: {held}, min {col.min():.6g}, max {col.max():.6g}; "
                f"last {min(len(t), SHOWN_VALUES)}: {last}")

    def _changes(self, signal: str, t, col) -> str:
        edges = [0, *(np.flatnonzero(np.diff(col)) + 1)]
        runs = [(self.typed(signal, col[a]), t[a], t[b - 1])
                for a, b in zip(edges, [*edges[1:], len(col)])]
        shown = " -> ".join(f"{name} {a:.4f}..{b:.4f} s" for name, a, b in runs[-SHOWN_CHANGES:])
        return ("... -> " if len(runs) > SHOWN_CHANGES else "") + shown


class TraceFile:
    """Every frame the monitor saw or sent, candump/asc/... by suffix (``can.Logger``)."""

    def __init__(self, path: str, channel: str):
        self.path, self.channel = path, channel
        self._writer = can.Logger(path)
        self._lock = threading.Lock()

    def write(self, msg: can.Message) -> None:
        if msg.channel is None:
            msg.channel = self.channel
        with self._lock:
            self._writer.on_message_received(msg)

    def close(self) -> None:
        with self._lock:
            self._writer.stop()
