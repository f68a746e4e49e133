"""Fault injection: scheduled faults in the bus layer and in the virtual rig.

A fault is ``Fault(kind, start_s, duration_s, direction, magnitude)``; times count from the
scenario's start (the rig's first applied command).  From a bench file::

    [[faults]]
    kind = "burst_drop"     # see KINDS
    start_s = 0.15
    duration_s = 0.03
    direction = "to_controller"   # bus faults: frames the rig sends ("to_controller")
                                  #   or receives ("to_rig")
    # magnitude = ...             # only the kinds of MAGNITUDE take one, in its range

or on the command line: ``--fault burst_drop@0.15+0.03`` (``kind@start+duration[:dir][=mag]``).

Every value is checked when the fault is made (file, command line, a rig's control
channel alike): times finite, 0 <= start_s <= TIME_MAX_S, 0 < duration_s <= TIME_MAX_S;
a magnitude finite and in its kind's range (MAGNITUDE), and only for those kinds.  So no
accepted spec can make a rig divide, overflow or sleep on a value it cannot use.

Bus faults wrap the rig's python-can bus in :class:`FaultyBus` (itself a ``BusABC``, so
neither node can tell); rig faults are applied by :class:`RigFaults` inside the rig node.
"""
from __future__ import annotations

import heapq
import math
import random
from dataclasses import dataclass

import can

from drivers.protocol.e2e import p02_crc
from drivers.errors import ConfigError, TransportError, UnknownIdError

BUS_KINDS = {
    "drop": "drop the first frame in the window",
    "burst_drop": "drop every frame in the window",
    "delay": "hold every frame magnitude s (default 5 ms)",
    "jitter": "hold every frame a random 0..magnitude s (default 2 ms)",
    "duplicate": "send every frame twice",
    "reorder": "swap each pair of consecutive frames",
    "bitflip": "flip one random bit of every frame",
    "wrong_length": "drop the last byte of every frame",
    "replay": "send a frame recorded before the window instead of each new one",
    "frozen_counter": "freeze the E2E alive counter (CRC recomputed: only the counter is wrong)",
    "bus_down": "every send and receive fails with a transport error",
}
RIG_KINDS = {
    "encoder_stuck": "the encoder repeats the angle it had at the window's start",
    "encoder_glitch": "one sample off by magnitude deg (default 30)",
    "noise_burst": "angle noise of magnitude deg rms (default 2)",
    "sensor_dropout": "the rig sends no EncoderReport",
    "heater_stuck_on": "the positive heater runs at full power whatever is commanded",
    "over_temperature": "the positive heater's driver delivers extra power, enough to hold the "
                        "wire magnitude K hotter (default 150); the rig's relay cuts it",
}
PROCESS_KINDS = {"rig_killed": "SIGKILL the rig process", "controller_killed": "SIGKILL the controller"}
KINDS = {**BUS_KINDS, **RIG_KINDS, **PROCESS_KINDS}
DIRECTIONS = ("to_controller", "to_rig")
DEFAULT_MAGNITUDE = {"delay": 0.005, "jitter": 0.002, "encoder_glitch": 30.0, "noise_burst": 2.0,
                     "over_temperature": 150.0}
# (lo, hi, unit): the kinds that take a magnitude and its allowed range (docs/safety.md)
MAGNITUDE = {"delay": (0.0, 10.0, "s"), "jitter": (0.0, 10.0, "s"),
             "encoder_glitch": (-360.0, 360.0, "deg"), "noise_burst": (0.0, 90.0, "deg rms"),
             "over_temperature": (0.0, 1000.0, "K")}
TIME_MAX_S = 1e7             # a start or duration beyond this is no run's (rig --duration's bound)


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class Fault:
    kind: str
    start_s: float
    duration_s: float
    direction: str = "to_controller"
    magnitude: float | None = None

    def __post_init__(self):
        if not isinstance(self.kind, str) or self.kind not in KINDS:
            raise ValueError(f"fault kind {self.kind!r} unknown; allowed: {', '.join(KINDS)}")
        if not isinstance(self.direction, str) or self.direction not in DIRECTIONS:
            raise ValueError(f"fault direction {self.direction!r}; allowed: {', '.join(DIRECTIONS)}")
        if not (_finite(self.start_s) and 0 <= self.start_s <= TIME_MAX_S):
            raise ValueError(f"fault start_s {self.start_s!r}: allowed a finite number in "
                             f"[0, {TIME_MAX_S:g}] s")
        if not (_finite(self.duration_s) and 0 < self.duration_s <= TIME_MAX_S):
            raise ValueError(f"fault duration_s {self.duration_s!r}: allowed a finite number "
                             f"in (0, {TIME_MAX_S:g}] s")
        if self.magnitude is not None:
            if self.kind not in MAGNITUDE:
                raise ValueError(f"fault kind {self.kind!r} takes no magnitude (allowed for: "
                                 f"{', '.join(MAGNITUDE)})")
            lo, hi, unit = MAGNITUDE[self.kind]
            if not (_finite(self.magnitude) and lo <= self.magnitude <= hi):
                raise ValueError(f"{self.kind} magnitude {self.magnitude!r}: allowed a finite "
                                 f"number in [{lo:g}, {hi:g}] {unit}")

    @property
    def mag(self) -> float:
        return DEFAULT_MAGNITUDE.get(self.kind, 0.0) if self.magnitude is None else self.magnitude

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.duration_s


def parse(text: str, where: str = "--fault") -> Fault:
    """``kind@start+duration[:direction][=magnitude]``."""
    try:
        kind, rest = text.split("@", 1)
        mag = None
        if "=" in rest:
            rest, m = rest.split("=", 1)
            mag = float(m)
        direction = "to_controller"
        if ":" in rest:
            rest, direction = rest.split(":", 1)
        start, dur = rest.split("+", 1)
        return Fault(kind, float(start), float(dur), direction, mag)
    except ValueError as err:
        msg = str(err) if "allowed" in str(err) else f"{err}; kinds: {', '.join(KINDS)}"
        raise ConfigError(where, text, f"{msg}; form: kind@start+duration"
                          "[:to_rig|to_controller][=magnitude]") from err


def from_tables(rows, path: str) -> tuple[Fault, ...]:
    out = []
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise ConfigError(path, f"faults[{i}]", "must be a table ([[faults]])")
        extra = set(row) - {"kind", "start_s", "duration_s", "direction", "magnitude"}
        if extra:
            raise ConfigError(path, f"faults[{i}].{sorted(extra)[0]}",
                              "unknown key; allowed: kind, start_s, duration_s, direction, magnitude")
        try:             # numbers as written: a string or a boolean is not one
            out.append(Fault(row.get("kind", ""), row.get("start_s", -1.0),
                             row.get("duration_s", 0.0), row.get("direction", "to_controller"),
                             row.get("magnitude")))
        except (TypeError, ValueError) as err:
            raise ConfigError(path, f"faults[{i}]", str(err)) from err
    return tuple(out)


class FaultClock:
    """The time bus faults are scheduled on: the rig node sets it each period (the node's
    ``now_ns`` and its scenario time); a wrapper never reads a clock of its own."""
    __slots__ = ("now_ns", "t_s")

    def __init__(self):
        self.now_ns, self.t_s = 0, -1.0

    def set(self, now_ns: int, t_s: float) -> None:
        self.now_ns, self.t_s = now_ns, t_s


class FaultyBus(can.BusABC):
    """Wraps a bus; applies bus faults to frames sent (``to_controller``, seen from the rig)
    or received (``to_rig``), on the time of ``clock`` (a :class:`FaultClock`); the
    ``protocol`` (loaded once, by the owner) tells frozen_counter where each CRC goes."""

    def __init__(self, inner: can.BusABC, faults, clock: FaultClock, protocol, seed: int = 1):
        self.inner = inner
        self.faults = [f for f in faults if f.kind in BUS_KINDS]
        self.clock, self.proto = clock, protocol   # (BusABC.protocol is the CAN protocol)
        self.rng = random.Random(seed)
        self._frozen: dict = {}        # frame id -> the alive counter it is frozen at
        self._inbox: list = []
        self._held: list = []          # (release_ns, n, msg, inbound)
        self._n = 0
        self._pending: dict = {}       # for reorder: direction -> held msg
        self._last: dict = {}          # for replay: direction -> a frame from before
        self._dropped_once: set = set()
        self.injected = 0
        self.channel_info = f"faulty({inner.channel_info})"
        super().__init__(channel=None)

    def _active(self, direction):
        t = self.clock.t_s
        for f in self.faults:
            if f.direction == direction and f.active(t):
                return f
        return None

    def _mangle(self, msg, f):
        """Returns the frames to pass on (0, 1 or 2), possibly delayed."""
        k = f.kind
        self.injected += 1
        if k == "drop":
            if f in self._dropped_once:
                self.injected -= 1
                return [msg]
            self._dropped_once.add(f)
            return []
        if k == "burst_drop":
            return []
        if k == "duplicate":
            return [msg, _copy(msg)]
        if k == "bitflip":
            d = bytearray(msg.data)
            bit = self.rng.randrange(len(d) * 8)
            d[bit // 8] ^= 1 << (bit % 8)
            return [_copy(msg, bytes(d))]
        if k == "wrong_length":
            return [_copy(msg, bytes(msg.data[:-1]))]
        if k == "frozen_counter":
            return [self._freeze_counter(msg)]
        return [msg]

    def _through(self, msg, direction):
        """Apply the active fault of ``direction``; returns frames to deliver now."""
        f = self._active(direction)
        if f is None:
            self._last[(direction, msg.arbitration_id)] = msg
            return [msg]
        k = f.kind
        if k == "bus_down":
            self.injected += 1
            raise TransportError(f"injected fault: bus down ({direction})")
        if k in ("delay", "jitter"):
            self.injected += 1
            d = f.mag if k == "delay" else self.rng.uniform(0.0, f.mag)
            self._n += 1
            heapq.heappush(self._held, (self.clock.now_ns + int(d * 1e9), self._n, msg, direction))
            return []
        if k == "reorder":
            held = self._pending.pop(direction, None)
            if held is None:
                self._pending[direction] = msg
                return []
            self.injected += 1
            return [msg, held]
        if k == "replay":
            old = self._last.get((direction, msg.arbitration_id))
            self.injected += 1
            return [old] if old is not None else []
        return self._mangle(msg, f)

    def _due(self, direction):
        out = []
        while self._held and self._held[0][0] <= self.clock.now_ns:
            _, _, m, d = self._held[0]
            if d != direction:
                break
            heapq.heappop(self._held)
            out.append(m)
        return out

    # -- BusABC ---------------------------------------------------------------------
    def send(self, msg, timeout=None):
        for m in self._due("to_controller") + self._through(msg, "to_controller"):
            self.inner.send(m, timeout)

    def _recv_internal(self, timeout):
        if not self._inbox:
            self._inbox.extend(self._due("to_rig"))
        if self._inbox:
            return self._inbox.pop(0), False
        msg = self.inner.recv(timeout)
        if msg is None:
            return None, False
        self._inbox.extend(self._through(msg, "to_rig"))
        if self._inbox:
            return self._inbox.pop(0), False
        return None, False

    def _freeze_counter(self, msg):
        """Same payload, the alive counter stuck at its first value, CRC made valid again."""
        try:
            codec = self.proto.by_id(msg.arbitration_id)
        except UnknownIdError:
            return msg                 # not a protocol frame: nothing to freeze
        frozen = self._frozen.setdefault(msg.arbitration_id, msg.data[1] & 0xF)
        d = bytearray(msg.data)
        d[1] = (d[1] & 0xF0) | frozen
        d[0] = p02_crc(bytes(d), codec.e2e.data_id)
        return _copy(msg, bytes(d))

    def shutdown(self):
        super().shutdown()
        self.inner.shutdown()


def _copy(msg, data=None):
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                       is_extended_id=msg.is_extended_id,
                       data=msg.data if data is None else data, check=False)


class RigFaults:
    """The rig-side faults, consulted by the rig node each tick."""

    def __init__(self, faults, seed: int = 2):
        self.faults = [f for f in faults if f.kind in RIG_KINDS]
        self.rng = random.Random(seed)
        self._stuck = {}
        self._glitched = set()

    def active(self, kind: str, t_s: float):
        for f in self.faults:
            if f.kind == kind and f.active(t_s):
                return f
        return None

    def angle(self, angle: float, t_s: float) -> float:
        f = self.active("encoder_stuck", t_s)
        if f is not None:
            return self._stuck.setdefault(f, angle)
        f = self.active("encoder_glitch", t_s)
        if f is not None and f not in self._glitched:
            self._glitched.add(f)
            return angle + math.radians(f.mag)
        f = self.active("noise_burst", t_s)
        if f is not None:
            return angle + math.radians(f.mag) * self.rng.gauss(0.0, 1.0)
        return angle
