"""The Python rig and the C core side by side, one step at a time, on a simulated clock.

The oracle is the real Python rig: ``hil.nodes.rig.RigNode`` with its ``RigMcu``, driven
by ``handle`` per received frame, then ``measure`` and ``publish`` per tick, as
``hil.runtime.loops.run_rig`` drives it.  Only the simulated hardware behind it is
replaced (``ScriptedHardware``: the encoder counts and the wire temperatures come from the
script instead of the plant); the encoder's rate still goes through the real
``hil.physics.sensor.Encoder``.  ``CRig`` runs the same steps through ``rig_step``.

A step: ``Step(now_us, frames, counts, temp_mK, judge_us)`` with ``frames`` a list of
``(t_us, frame_id, extended, data)``.  Both return an ``Outcome`` per step.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import can

from drivers.protocol import load_protocol
from hil.bench import assembly
from hil.bench import build
from hil.nodes.rig import RigNode
from hil.nodes.faults import RigFaults
from hil.nodes.rig_hw import SimulatedRig

PROTO = load_protocol()
DUTY_SCALE = PROTO.codec("HeaterCommand").layouts[3].scale
RATE_SCALE = PROTO.codec("EncoderReport").layouts[4].scale
ANGLE_SCALE = PROTO.codec("EncoderReport").layouts[3].scale


@dataclass(frozen=True)
class Step:
    now_us: int
    frames: tuple = ()                 # (t_us, frame_id, extended, data bytes)
    counts: int = 0
    temp_mK: tuple = (0, 0)            # None: that wire's thermistor cannot be read
    judge_us: int = 0                  # 0: judged at now


@dataclass
class Outcome:
    frames: list                       # (frame_id, data bytes) in the order sent
    duty: tuple                        # raw, 1e-4
    relay_open: bool
    state: int
    fault: int
    first_fault: int
    counts: dict = field(default_factory=dict)
    rate: float = 0.0                  # the encoder's rate before clamping and rounding


class _Held:
    """The plant's state vector, held at what the script says."""

    def __init__(self):
        self.state = [0.0] * 6         # theta, omega, T_pos, T_neg, h_pos, h_neg


class ScriptedHardware(SimulatedRig):
    """SimulatedRig without the plant: the angle and temperatures are the script's.  The
    heater bits of RigStatus read back the outputs as they are when it is sent."""

    def __init__(self, cfg, period_ns, faults=()):   # noqa: D107 (SimulatedRig's signature)
        self.period_ns = period_ns
        self.enc = build.encoder(cfg, period_ns * 1e-9)
        self.q = 2.0 * math.pi / cfg.sensor.counts_per_rev
        self.plant = _Held()
        self.faults = RigFaults(())
        self.plant_ns = self.start_ns = self.last_sample_ns = None
        self.f_a = 0.0
        self.mcu = None

    def advance_to(self, now_ns, duty_pos, duty_neg, relay_open):
        pass

    p_pos = property(lambda self: 0.0 if self.mcu.relay_open else self.mcu.duty_pos)
    p_neg = property(lambda self: 0.0 if self.mcu.relay_open else self.mcu.duty_neg)


class _RecordingBus:
    def __init__(self):
        self.sent = []

    def send_data(self, frame_id, data):
        self.sent.append((frame_id, bytes(data)))


class PyRig:
    def __init__(self, cfg):
        self.bus = _RecordingBus()
        # the bench's own parts, the hardware replaced by the script's
        parts = assembly.rig_parts(cfg)
        hw = ScriptedHardware(cfg, parts.hardware.period_ns)
        self.node = RigNode(dataclasses.replace(parts, hardware=hw), load_protocol(),
                            assembly.send_port(self.bus))
        self.node.hw.mcu = self.node.mcu

    def step(self, st: Step) -> Outcome:
        node, hw = self.node, self.node.hw
        for t_us, fid, ext, data in st.frames:
            node.handle(can.Message(arbitration_id=fid, is_extended_id=ext, data=data,
                                    check=False), t_us * 1000)
        s = hw.plant.state
        s[0] = st.counts * hw.q
        s[2], s[3] = (math.nan if t is None else t / 1000.0 for t in st.temp_mK)
        node.measure(st.now_us * 1000, st.judge_us * 1000 if st.judge_us else None)
        node.publish(st.now_us * 1000)
        sent, self.bus.sent = self.bus.sent, []
        m = node.mcu
        duty = tuple(round(d / DUTY_SCALE) for d in (m.duty_pos, m.duty_neg))
        assert all(r * DUTY_SCALE == d for r, d in zip(duty, (m.duty_pos, m.duty_neg)))
        rx = node.rx
        counts = {"frames_received": node.frames_received, "frames_rejected": node.frames_rejected,
                  "e2e_errors": node.e2e_errors, "own_echoes": node.own_echoes,
                  "unknown_id": rx._own.unknown_id, "ignored": rx._own.ignored,
                  "commands_applied": m.commands_applied, "timeouts": m.timeouts,
                  "rejected_cmds": m.rejected_cmds, "stale_commands": m.stale_commands,
                  "heater_on_while_not_armed": m.heater_on_while_not_armed}
        for name, key in (("HeaterCommand", "cmd"), ("ControllerStatus", "status")):
            for f, v in rx.receivers[name].counts.as_dict().items():
                if f not in ("unknown_id", "ignored"):
                    counts[f"{key}.{f}"] = v
        return Outcome(sent, duty, m.relay_open, int(m.state), int(m.fault), int(m.first_fault),
                       counts, hw.enc.rate)


E2E_FIELDS = ("ok", "lost", "wrong_length", "crc", "repeated", "skipped", "range")
CORE_COUNTS = ("frames_received", "frames_rejected", "e2e_errors", "own_echoes", "unknown_id",
               "ignored", "commands_applied", "timeouts", "rejected_cmds", "stale_commands",
               "heater_on_while_not_armed")


def c_config(ffi, values: dict):
    """A ``rig_config_t`` from rig_firmware/gen.py's ``config_values``."""
    cfg = ffi.new("rig_config_t *")
    for k, v in values.items():
        setattr(cfg, k, v)
    return cfg


class CRig:
    def __init__(self, ffi, lib, values: dict):
        self.ffi, self.lib = ffi, lib
        self.cfg = c_config(ffi, values)
        self.s = ffi.new("rig_state_t *")
        lib.rig_init(self.s, self.cfg)
        self.out = ffi.new("rig_outputs_t *")
        self.inp = ffi.new("rig_inputs_t *")

    def step(self, st: Step) -> Outcome:
        ffi, inp, out, s = self.ffi, self.inp, self.out, self.s
        rx = ffi.new("rig_rx_t[]", max(1, len(st.frames)))
        for i, (t_us, fid, ext, data) in enumerate(st.frames):
            rx[i].t_us = t_us
            rx[i].frame.id = fid
            rx[i].frame.extended = ext
            rx[i].frame.len = len(data)
            rx[i].frame.data[0:len(data)] = data
        inp.frames, inp.n_frames = rx, len(st.frames)
        inp.encoder_counts = st.counts
        inp.temp_mK = [0 if t is None else t for t in st.temp_mK]
        inp.temp_valid = [t is not None for t in st.temp_mK]
        inp.judge_us = st.judge_us
        self.lib.rig_step(s, st.now_us, inp, out)
        frames = [(out.frames[i].id, bytes(ffi.buffer(out.frames[i].data, out.frames[i].len)))
                  for i in range(out.n_frames)]
        c = s.counts
        counts = {k: getattr(c, k) for k in CORE_COUNTS}
        for key, r in (("cmd", s.rx_command), ("status", s.rx_ctrl_status)):
            for f in E2E_FIELDS:
                counts[f"{key}.{f}"] = getattr(r.counts, f)
        return Outcome(frames, (out.duty[0], out.duty[1]), bool(out.relay_open), s.state,
                       s.fault, s.first_fault, counts, s.rate)


# -- comparison -----------------------------------------------------------------------------
# Signals the C core computes in another arithmetic than the Python rig's double: they may
# differ by one least significant bit, and only where the exact value lies next to a
# rounding boundary (checked below for each difference):
#   EncoderReport.angle  fixed point (counts x Q32 constant) against double counts*q/1e-7
#   EncoderReport.rate   the rate filter in single precision against double
#   RigStatus.temp_pos/neg  integer mK rounded half up against round(mK/1000/0.1) in double,
#                        which at an exact tie (x.x5 K) rounds either way
LSB_SIGNALS = {("EncoderReport", "angle"), ("EncoderReport", "rate"),
               ("RigStatus", "temp_pos"), ("RigStatus", "temp_neg")}
ANGLE_EPS_LSB = 1e-5      # the Q32 constant's error: 6e6 LSB x 2^-33 relative = 7e-7 LSB
RATE_EPS_LSB = 0.02       # single precision: 2^-24 relative of rates up to 600 rad/s = 1.8e-3
                          # LSB per operation, a few operations deep (measured: docs/firmware.md)


def _decode(fid, data):
    msg = PROTO.db.get_message_by_frame_id(fid)
    return msg.name, msg.decode(data, decode_choices=False, scaling=False)


def compare(k: int, st: Step, py: Outcome, c: Outcome, cpr: int, lsb: dict) -> None:
    """Assert the two outcomes of step ``k`` equal; count the allowed LSB differences."""
    where = f"step {k} (t = {st.now_us} us)"
    for name in ("state", "fault", "first_fault", "duty", "relay_open", "counts"):
        a, b = getattr(py, name), getattr(c, name)
        if a != b:
            diff = {x: (a[x], b[x]) for x in a if a[x] != b[x]} if name == "counts" else (a, b)
            raise AssertionError(f"{where}: {name} Python != C: {diff}")
    assert [f for f, _ in py.frames] == [f for f, _ in c.frames], f"{where}: frame IDs"
    err = abs(py.rate - c.rate) / RATE_SCALE         # the filters' difference, in LSB
    if not err < RATE_EPS_LSB:
        raise AssertionError(f"{where}: rate Python {py.rate!r} != C {c.rate!r} rad/s "
                             f"({err:.3g} LSB apart, allowed {RATE_EPS_LSB})")
    lsb["rate_error_max_lsb"] = max(lsb.get("rate_error_max_lsb", 0.0), err)
    for (fid, a), (_, b) in zip(py.frames, c.frames):
        if a == b:
            continue
        name, va = _decode(fid, a)
        _, vb = _decode(fid, b)
        for sig in va:
            if va[sig] == vb[sig] or sig == "crc":
                continue
            if (name, sig) not in LSB_SIGNALS or abs(va[sig] - vb[sig]) != 1:
                raise AssertionError(f"{where}: {name}.{sig} Python {va[sig]} != C {vb[sig]}"
                                     f"\n  Python {a.hex(' ')}\n  C      {b.hex(' ')}")
            _near_boundary(where, name, sig, st, py, c, cpr)
            lsb[(name, sig)] = lsb.get((name, sig), 0) + 1
        from drivers.protocol.e2e import p02_crc
        assert b[0] == p02_crc(b, PROTO.by_id(fid).e2e.data_id), f"{where}: C frame's CRC"


def _near_boundary(where, name, sig, st, py, c, cpr):
    if sig == "angle":
        x = max(-0.6, min(0.6, st.counts * (2 * math.pi / cpr))) / ANGLE_SCALE
        ok = abs(x - math.floor(x) - 0.5) < ANGLE_EPS_LSB
        what = f"exact {x!r}"
    elif sig == "rate":
        xp, xc = (max(-600.0, min(600.0, r)) / RATE_SCALE for r in (py.rate, c.rate))
        ok = abs(xp - xc) < RATE_EPS_LSB
        what = f"Python {xp!r}, C {xc!r}"
    else:
        mK = st.temp_mK[0 if sig == "temp_pos" else 1]
        ok = mK % 100 == 50
        what = f"{mK} mK"
    if not ok:
        raise AssertionError(f"{where}: {name}.{sig} differs by one LSB away from a rounding "
                             f"boundary ({what})")


def run_both(cfg, values, ffi, lib, steps, expected=None):
    """Run a script on both (or on C against ``expected`` outcomes); the Python outcomes
    and the LSB differences counted.  Raises AssertionError at the first difference."""
    py = None if expected is not None else PyRig(cfg)
    c = CRig(ffi, lib, values)
    lsb: dict = {}
    outs = []
    cpr = cfg.sensor.counts_per_rev
    for k, st in enumerate(steps):
        want = expected[k] if expected is not None else py.step(st)
        compare(k, st, want, c.step(st), cpr, lsb)
        outs.append(want)
    return outs, lsb
