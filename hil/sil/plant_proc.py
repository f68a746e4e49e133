"""The simulated hardware of the C rig, on the pin link: the Python rig's own
``SimulatedRig`` (plant, heaters, encoder, thermistors, hardware faults), advanced to each
exchange's time stamp, with the pins as the firmware's host port drives and reads them
(``rig_firmware/port/posix/pin_link.h``, ``hil.sil.pin_link``).

Per exchange: the plant is advanced with the duties held to the instant the new ones were
set (``t_set_us``, the iteration before), switched, advanced to the sample's instant, and
the encoder and thermistors read there: the counts are the Python rig's quantised angle
(faults applied: stuck, glitch, noise) in whole counts; a temperature is the wire's in mK
above ambient, unreadable when not finite; ``sensor_dropout`` clears the encoder flag (the
port then sends no EncoderReport, as the Python rig sends none).  Scenario time starts at
the first command the firmware applied (its arrival, as the Python rig's ``start``).

The pin socket lives in a directory of its own, ``pins-<pid>-<hex>``, in sma_local's
private runtime directory (created 0700 and checked: ``drivers.transports.local_dir``), named
``<pid>-0.sock``: left behind by a killed process, it is swept like a bus member's file
(its pid gone and the connect refused).  The port's connection is taken only from this uid.
"""
from __future__ import annotations

import math
import os
import secrets
import select
import socket
import struct
from types import SimpleNamespace

from drivers.errors import SmaHilError, TransportError
from drivers.transports.local_dir import check_runtime_dir, open_private_dir
from firmware_model.dbc_facts import RigFault, RigState
from hil.measure.series import DEFAULT_CAPACITY, SeriesBuffer
from hil.measure.timing_stats import LatencyRecorder
from hil.nodes.rig import SERIES
from hil.nodes.rig_hw import SimulatedRig
from hil.sil import pin_link as pl

ACCEPT_WAIT_S = 10.0
_ITER = pl.COUNTERS.index("iterations")


class PinServer:
    """The plant's end of the pin link: a listening socket, then the port's connection."""

    def __init__(self):
        root = check_runtime_dir()
        self.dir_name = f"pins-{os.getpid()}-{secrets.token_hex(4)}"
        rfd = open_private_dir(root, f"runtime directory {root}")
        try:
            self.dfd = open_private_dir(self.dir_name, f"pin directory {root}/{self.dir_name}", rfd)
        finally:
            os.close(rfd)
        self.root, self.name = root, f"{os.getpid()}-0.sock"
        self.path = os.path.join(root, self.dir_name, self.name)
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC)
        self.listener.bind(f"/proc/self/fd/{self.dfd}/{self.name}")
        self.listener.listen(1)
        self.conn: socket.socket | None = None

    def accept(self, alive, timeout_s: float = ACCEPT_WAIT_S) -> socket.socket:
        """The port's connection; ``alive()`` is asked while waiting (the port may fail)."""
        end = _now_s() + timeout_s
        while _now_s() < end:
            ready, _, _ = select.select([self.listener], [], [], 0.05)
            if ready:
                conn, _ = self.listener.accept()
                uid = struct.unpack("3i", conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED,
                                                          12))[1]
                if uid != os.geteuid():
                    conn.close()          # another uid's (root's): not our firmware
                    continue
                self.conn = conn
                return conn
            why = alive()
            if why:
                raise SmaHilError(why)
        raise SmaHilError(f"the rig firmware did not connect to the pin link within {timeout_s:g} s")

    def close(self) -> None:
        for s in (self.conn, self.listener):
            if s is not None:
                s.close()
        try:
            os.unlink(self.name, dir_fd=self.dfd)
        except OSError:
            pass
        try:
            rfd = os.open(os.path.join(self.root), os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
            try:
                os.rmdir(self.dir_name, dir_fd=rfd)
            finally:
                os.close(rfd)
        except OSError:
            pass
        os.close(self.dfd)


def _now_s() -> float:
    import time
    return time.monotonic()


class _RxCounts:
    """``RigNode.rx.counts``' fields, from the firmware's receivers' counters."""

    def __init__(self, rig: "PinRig"):
        self.rig = rig

    def as_dict(self) -> dict:
        c = self.rig.c
        return {"ok": c["rx_ok"], "lost": c["rx_lost"], "wrong_length": c["rx_wrong_length"],
                "crc": c["rx_crc"], "repeated": c["rx_repeated"], "skipped": c["rx_skipped"],
                "range": c["rx_range"], "unknown_id": c["unknown_id"], "ignored": c["ignored"]}


class PinRig:
    """The hardware behind the firmware's pins, and what the bench reads of the rig: its
    state and counters as the last request carried them, the round trips it measured,
    the plant's series.  Attribute names follow ``hil.nodes.rig.RigNode`` where the rig
    control channel and the live figures read them (``hil.nodes.rig_control``)."""

    def __init__(self, hw: SimulatedRig, counts_per_rev: int,
                 series_capacity: int = DEFAULT_CAPACITY):
        self.period_ns = hw.period_ns
        self.hw = hw                    # the bench's, with its faults (hil.bench.assembly)
        self.q = 2.0 * math.pi / counts_per_rev
        self.duty = (0.0, 0.0)
        self.relay = False
        self.set_ns = None              # when the duties held now were set
        self.latency = LatencyRecorder()
        self.lateness = LatencyRecorder()  # the port's wake-up after each deadline
        self.series = SeriesBuffer(SERIES, series_capacity)
        self.last: pl.Request | None = None
        self.c = dict.fromkeys(pl.COUNTERS, 0)
        self.timeout_off_after_s = None
        self.counts = 0
        self.bye = False
        self.rx = SimpleNamespace(counts=_RxCounts(self))     # RigNode.rx's counts

    # what the rig control channel and the live figures read (RigNode's names)
    mcu = property(lambda self: self)
    ticks = property(lambda self: self.c["iterations"])
    state = property(lambda self: self.last.state if self.last else RigState.DISARMED)
    fault = property(lambda self: self.last.fault if self.last else RigFault.NONE)
    first_fault = property(lambda self: self.last.first_fault if self.last else RigFault.NONE)
    commands_applied = property(lambda self: self.c["commands_applied"])
    rejected_cmds = property(lambda self: self.c["rejected_cmds"])
    stale_commands = property(lambda self: self.c["stale_commands"])
    heater_on_while_not_armed = property(lambda self: self.c["heater_on_while_not_armed"])
    frames_sent = property(lambda self: self.c["frames_sent"])
    frames_received = property(lambda self: self.c["frames_received"])
    frames_rejected = property(lambda self: self.c["frames_rejected"])
    last_cmd_ns = property(lambda self: (self.last.last_cmd_us * 1000) if self.last else None)
    last_status_ns = property(lambda self: (self.last.last_status_us * 1000 or None)
                              if self.last else None)

    def exchange(self, req: pl.Request) -> bytes:
        """One exchange: the pins at ``req.t_sample_us`` (module docstring)."""
        hw = self.hw
        if req.start_us and hw.start_ns is None:
            hw.start(req.start_us * 1000)
        if req.t_set_us and (self.set_ns is None or req.t_set_us * 1000 > self.set_ns):
            set_ns = req.t_set_us * 1000
            hw.advance_to(set_ns, self.duty[0], self.duty[1], self.relay)
            self.set_ns = set_ns
            self.duty = (req.duty_pos_e4 * 1e-4, req.duty_neg_e4 * 1e-4)
            self.relay = req.relay_open
        now_ns = req.t_sample_us * 1000
        hw.advance_to(now_ns, self.duty[0], self.duty[1], self.relay)
        angle, _rate, report = hw.sample(now_ns)
        x = angle / self.q
        if math.isfinite(x):            # a diverged plant: the counter keeps its last value
            self.counts = int(round(x))
        st = hw.state
        tp, tn = st[2], st[3]
        ok_p, ok_n = math.isfinite(tp), math.isfinite(tn)
        out = pl.reply(req.number, max(-2 ** 31, min(2 ** 31 - 1, self.counts)),
                       int(round(tp * 1000.0)) if ok_p else 0,
                       int(round(tn * 1000.0)) if ok_n else 0, ok_p, ok_n, report)
        return out

    def record(self, req: pl.Request, now_ns: int | None) -> None:
        """What the request says of the rig, and the series row of its sample (after the
        reply went out: the firmware is waiting for that, not for this)."""
        timeouts = self.c["timeouts"]
        self.last = req
        self.c = pl.counters(req)
        if self.c["timeouts"] > timeouts and req.duty_pos_e4 == 0 and req.duty_neg_e4 == 0:
            # the latch's iteration set the heaters off at t_set: measured at the pins
            self.timeout_off_after_s = (req.t_set_us - req.last_cmd_us) * 1e-6
        for v in req.latency_us:
            self.latency.record(v * 1000)
        if req.kind == pl.SAMPLE and req.counters[_ITER]:
            self.lateness.record(req.lateness_us * 1000)
        if now_ns is not None:
            self.series.append(self.hw.series_row(now_ns))

    def finish(self, req: pl.Request) -> None:
        """The port's BYE: its heaters went off at ``t_set_us``; the plant runs to there."""
        if req.t_set_us and (self.set_ns is None or req.t_set_us * 1000 > self.set_ns):
            self.hw.advance_to(req.t_set_us * 1000, self.duty[0], self.duty[1], self.relay)
            self.set_ns = req.t_set_us * 1000
        self.duty, self.relay = (req.duty_pos_e4 * 1e-4, req.duty_neg_e4 * 1e-4), req.relay_open
        self.record(req, None)
        self.bye = True

    def stats(self) -> dict:
        """``hil.nodes.rig.RigNode.stats``' keys, from the firmware's counters."""
        c = self.c
        return {
            "rig_ticks": c["iterations"], "rig_state": RigState(self.state).name,
            "rig_fault": RigFault(self.fault).name,
            "rig_first_fault": RigFault(self.first_fault).name,
            "frames_sent": c["frames_sent"], "frames_received": c["frames_received"],
            "frames_rejected": c["frames_rejected"], "e2e_errors": c["e2e_errors"],
            "send_errors": c["send_errors"], "own_echoes": c["own_echoes"],
            "rx_counts": self.rx.counts.as_dict(),
            "commands_applied": c["commands_applied"], "command_timeouts": c["timeouts"],
            "rejected_commands": c["rejected_cmds"],
            "timeout_heaters_off_after_s": self.timeout_off_after_s,
            "heater_on_while_not_armed": c["heater_on_while_not_armed"],
            "stale_commands_refused": c["stale_commands"], "relay_open": self.relay,
            "latency_us": self.latency.summary(), "series_stride": self.series.stride,
            "rig_implementation": "c-sil",
            "firmware": {k: c[k] for k in (
                "iterations", "overruns", "skipped_periods", "rx_overflow", "ring_overflow",
                "link_tx_dropped", "link_rx_malformed", "link_peers", "latency_dropped",
                "reports_dropped", "unknown_id", "ignored")},
        }

    def series_dict(self) -> dict:
        return self.series.as_dict()


def serve_one(conn: socket.socket, rig: PinRig, timeout_s: float) -> str | None:
    """Answer the requests that come within ``timeout_s``: None when the wait ran out,
    "bye" after the port's BYE, "eof" when it hung up (TransportError for garbage)."""
    ready, _, _ = select.select([conn], [], [], timeout_s)
    if not ready:
        return None
    while True:
        try:
            buf = conn.recv(pl.REQUEST_SIZE + 1, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return None
        except OSError:
            return "eof"
        if not buf:
            return "eof"
        try:
            req = pl.parse_request(buf)
        except pl.BadRecord as err:
            raise TransportError(f"the pin link: {err}") from None
        if req.kind == pl.BYE:
            rig.finish(req)
            return "bye"
        conn.send(rig.exchange(req))
        rig.record(req, req.t_sample_us * 1000)
