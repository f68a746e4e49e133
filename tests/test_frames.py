"""The firmware's frames in compiled form (firmware_model/frames.py, its codec generated
into firmware_model/dbc_frames.py by drivers/tools/gen_frames.py) against the Python protocol
path, which tests/test_protocol_codec.py and tests/test_protocol_e2e.py hold against
cantools: the same bytes, values, refusals and counters.  Each generated function is run
compiled and as its Python source (``py_func``), both against the same reference."""
from __future__ import annotations

import math
import uuid
from pathlib import Path

import can
import cantools
import numba
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from drivers.tools import gen_frames
from drivers.protocol.codec import Codec
from drivers.errors import ConfigError, ProtocolError, RangeError
from drivers.protocol import load_protocol
from firmware_model import dbc_frames, frames
from firmware_model.jit import entry_point
from hil.bench import assembly
from hil.bench import build, config
from hil.runtime.lockstep import run_lockstep

ROOT = Path(__file__).resolve().parents[1]
PROTO = load_protocol()

# what the project DBC lacks, Intel only (the compiled codec's domain): offsets, a negative
# scale, fields across bytes and inside one, a 1-bit flag, an unused byte, a short message
INTEL_DBC = """VERSION ""
BS_:
BU_: A B
BO_ 200 Offsets: 8 A
 SG_ flag : 0|1@1+ (1,0) [0|1] "" B
 SG_ small : 1|5@1- (1,0) [-16|15] "" B
 SG_ across : 6|19@1+ (1e-3,-100) [-100|424.287] "" B
 SG_ neg_scale : 32|16@1- (-0.01,1.5) [-300|300] "" B
 SG_ top : 56|8@1+ (0.5,10) [10|137.5] "" B
BO_ 201 Short: 3 A
 SG_ a : 0|7@1+ (0.5,0) [0|63.5] "" B
 SG_ b : 16|8@1- (1,0) [-128|127] "" B
"""
SYNTHETIC = [Codec(m) for m in cantools.database.load_string(INTEL_DBC).messages]


def _forms(name: str, codec) -> list:
    """decode and encode of one message, compiled and as Python."""
    src = gen_frames.source(name, codec)
    out = []
    for wrap in (numba.njit, lambda f: f):
        env = {"np": np, "njit": wrap}
        exec(compile(src, f"<frames {name}>", "exec"), env)
        out.append((env[f"decode_{name}"], env[f"encode_{name}"]))
    return out


CASES = [(c.name, c, form) for c in (*PROTO.messages.values(), *SYNTHETIC)
         for form in _forms(c.name, c)]
CASE_IDS = [f"{name}-{'compiled' if i % 2 == 0 else 'python'}" for i, (name, _, _) in
            enumerate(CASES)]


def test_the_checked_in_module_is_what_the_generator_makes_of_the_dbc():
    assert gen_frames.TARGET.read_text() == gen_frames.render(PROTO), \
        "firmware_model/dbc_frames.py is out of date: run python -m drivers.tools.gen_frames"
    assert dbc_frames.FINGERPRINT == gen_frames.fingerprint(PROTO)


def test_the_module_functions_are_the_generated_source_compiled():
    for name, c in PROTO.messages.items():
        assert getattr(dbc_frames, f"{name}_ID") == c.frame_id
        assert getattr(dbc_frames, f"{name}_DATA_ID") == c.e2e.data_id
        assert getattr(dbc_frames, f"{name}_SIGNALS") == len(c.signals)
        assert [getattr(dbc_frames, f"{name}_{s}") for s in c.signals] == list(range(len(c.signals)))
        assert isinstance(getattr(dbc_frames, f"decode_{name}"), numba.core.registry.CPUDispatcher)


def test_what_the_compiled_codec_cannot_do_is_refused_by_name():
    be = cantools.database.load_string('VERSION ""\nBS_:\nBU_: A\nBO_ 1 M: 2 A\n'
                                       ' SG_ x : 7|12@0+ (1,0) [0|100] "" A\n').messages[0]
    with pytest.raises(ConfigError, match="M.x.*Intel"):
        gen_frames.source("M", Codec(be))
    wide = cantools.database.load_string('VERSION ""\nBS_:\nBU_: A\nBO_ 1 W: 8 A\n'
                                         ' SG_ w : 4|60@1+ (1,0) [0|0] "" A\n').messages[0]
    with pytest.raises(ConfigError, match="W.w.*at most 56"):
        gen_frames.source("W", Codec(wide))


def _first_refused(codec, err: RangeError) -> int:
    """The signal a RangeError names (its text: "Message.signal = value outside ...")."""
    name = str(err).split(" = ")[0].split(".", 1)[1]
    return codec.index[name]


def _value(s):
    """Values in and just outside a signal's range, on and off its grid, and NaN."""
    span = s.maximum - s.minimum
    inside = st.floats(s.minimum, s.maximum, allow_nan=False)
    grid = st.integers(0, 1 << s.length).map(lambda r: s.minimum + (r % (1 << s.length)) * abs(s.scale))
    outside = st.floats(s.maximum, s.maximum + span + 1.0) | st.floats(s.minimum - span - 1.0, s.minimum)
    return st.one_of(inside, grid.filter(lambda v: v <= s.maximum), outside, st.just(math.nan))


@pytest.mark.parametrize("name,codec,form", CASES, ids=CASE_IDS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_encode_gives_the_codecs_bytes_or_refuses_the_same_signal(name, codec, form, data):
    values = tuple(data.draw(_value(s)) for s in codec.layouts)
    out = np.full(codec.length, 0xA5, dtype=np.uint8)
    refused = form[1](out, *values)
    try:
        want = codec.encode(values)
    except RangeError as err:
        assert refused == _first_refused(codec, err)
        assert (out == 0xA5).all()                      # nothing written
        return
    assert refused == -1 and out.tobytes() == want


@pytest.mark.parametrize("name,codec,form", CASES, ids=CASE_IDS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_decode_gives_the_codecs_values_or_refuses_the_same_signal(name, codec, form, data):
    payload = data.draw(st.binary(min_size=codec.length, max_size=codec.length))
    out = np.full(len(codec.signals), -7.0)
    refused = form[0](bytearray(payload), out)
    try:
        want = codec.decode_checked(payload)
    except RangeError as err:
        assert refused == _first_refused(codec, err)
        assert (out == -7.0).all()
        return
    assert refused == -1 and tuple(out) == tuple(float(v) for v in want)


def test_the_crc_is_crc8h2f_with_the_data_id():
    assert frames.p02_crc(bytearray(b"\x00123456789"[:-1]), 9, ord("9")) == 0xDF  # check value
    snd = PROTO.sender("HeaterCommand")
    frame = bytearray(snd.encode((7, 0.25, 0.0)))
    for crc in (frames.p02_crc, frames.p02_crc.py_func):
        assert crc(frame, 8, dbc_frames.HeaterCommand_DATA_ID) == frame[0]


# "entry": the machine code called without numba's dispatch, as the controller calls it
@pytest.mark.parametrize("report_in", [
    frames.report_in, frames.report_in.py_func,
    entry_point(frames.report_in, bytearray(8), -1, frames.rx_array())],
    ids=["compiled", "python", "entry"])
def test_a_report_is_accepted_exactly_when_the_checked_path_takes_it_as_next(report_in):
    """Random counters (repeats, gaps within and past the tolerance), corrupted bytes and
    values out of range: what the compiled check accepts, the E2E receiver accepts with
    nothing lost and the same values; what it passes on, the receiver refuses or counts
    as lost frames."""
    rng = np.random.default_rng(4)
    snd, rcv = PROTO.sender("EncoderReport"), PROTO.receiver("EncoderReport", 1)
    rx = frames.rx_array()
    outcomes = set()
    for _ in range(3000):
        snd.counter = (snd.counter + int(rng.choice([0, 1, 1, 1, 1, 2, 3]))) & 0xF
        frame = bytearray(snd.encode((int(rng.integers(0, 256)), rng.uniform(-0.6, 0.6),
                                      rng.uniform(-600, 600))))
        snd.counter = (snd.counter - 1) & 0xF       # the draw above decides the next step
        if rng.random() < 0.1:
            frame[int(rng.integers(0, 8))] ^= 1 << int(rng.integers(0, 8))
        if rng.random() < 0.05:                     # an angle out of range, CRC right
            frame[5] = 0x7F
            frame[0] = frames.p02_crc(frame, 8, dbc_frames.EncoderReport_DATA_ID)
        last = rcv.last_counter
        before = rx[:frames.RX_SIZE].copy()
        lost = rcv.counts.lost
        got = report_in(frame, -1 if last is None else last, rx)
        try:
            v = rcv.check(bytes(frame))
        except ProtocolError as err:
            assert got == -1, err
            assert (rx[:frames.RX_SIZE] == before).all()
            outcomes.add(type(err).__name__)
            continue
        if got == -1:
            assert rcv.counts.lost > lost          # accepted by the receiver past a gap
            outcomes.add("lost")
            continue
        assert got == v[1] and rcv.counts.lost == lost
        assert tuple(rx[:frames.RX_SIZE]) == (v[2], v[3], v[4])
        outcomes.add("accepted")
    assert outcomes >= {"accepted", "lost", "CrcError", "CounterError", "RangeError"}


def _command_out_entry():
    fw = build.firmware(config.load(ROOT / "bench_configs" / "paper_setpoint.toml"))
    return entry_point(frames.command_out, *fw.arrays(), frames.rx_array(),
                       np.zeros(8, dtype=np.uint8), 0, False, 0, 0, math.nan, math.nan)


@pytest.mark.parametrize("command_out", [frames.command_out, frames.command_out.py_func,
                                         _command_out_entry()],
                         ids=["compiled", "python", "entry"])
def test_the_command_step_is_the_firmware_tick_and_the_checked_encode(command_out):
    """Two firmwares on the same random inputs: one stepped and encoded by the Python
    path (Firmware.step, E2ESender), one by command_out: the same frames, the same
    states, through faults and re-arms."""
    cfg = config.load(ROOT / "bench_configs" / "paper_setpoint.toml")
    ref, fw = build.firmware(cfg), build.firmware(cfg)
    snd = PROTO.sender("HeaterCommand")
    rx, tx = frames.rx_array(), np.zeros(8, dtype=np.uint8)
    rng = np.random.default_rng(8)
    counter, states = 0, set()
    for k in range(4000):
        for f in (ref, fw):
            if f.state == 4:
                f.clear_fault()
            if f.state == 1:
                f.arm()
        seq, theta = int(rng.integers(0, 256)), rng.normal(0.2, 0.05)
        omega = rng.normal(0.0, 2.0) if rng.random() > 0.002 else math.inf
        tp = rng.uniform(0.0, 70.0) if rng.random() < 0.995 else rng.uniform(100.0, 125.0)
        fresh, e2e = bool(rng.random() < 0.97), int(k // 700)
        age = 0 if fresh else int(rng.integers(1, 14))
        st_ref, dp, dn = ref.step(fresh, age, e2e, theta, omega, tp, math.nan)
        want = snd.encode((seq, dp, dn))
        rx[frames.RX_SEQ], rx[frames.RX_ANGLE], rx[frames.RX_RATE] = seq, theta, omega
        got = command_out(*fw.arrays(), rx, tx, counter, fresh, age, e2e, tp, math.nan)
        counter = (counter + 1) & 0xF
        assert got == st_ref and tx.tobytes() == want, k
        states.add(int(got))
    assert states >= {2, 3, 4}           # armed, running and faulted along the way


def _lockstep(compiled: bool, duration_s: float = 0.4):
    cfg = config.load(ROOT / "bench_configs" / "virtual_rig.toml")
    ch = uuid.uuid4().hex
    rb, cb, spy = (can.Bus(interface="virtual", channel=ch) for _ in range(3))
    try:
        rig = assembly.rig_node(cfg, PROTO, assembly.send_port(rb))
        ctl = assembly.controller_node(cfg, PROTO, assembly.send_port(cb), compiled_frames=compiled)
        run_lockstep(rig, ctl, rb, cb, duration_s)
        sent = []
        while (m := spy.recv(0)) is not None:
            sent.append((m.arbitration_id, bytes(m.data)))
    finally:
        for b in (rb, cb, spy):
            b.shutdown()
    return rig, ctl, sent


def test_the_bridge_with_compiled_frames_sends_what_the_python_path_sends():
    (rig_c, ctl_c, sent_c), (rig_p, ctl_p, sent_p) = _lockstep(True), _lockstep(False)
    assert ctl_c._fast is not None and ctl_p._fast is None
    assert len(sent_c) > 800 and sent_c == sent_p      # every frame, byte for byte
    sc, sp = ctl_c.series_dict(), ctl_p.series_dict()
    assert sc.keys() == sp.keys() and all(np.array_equal(sc[k], sp[k], equal_nan=True) for k in sc)
    assert ctl_c.stats() == ctl_p.stats()
    assert ctl_c.stats()["rx_counts"]["ok"] > 400 and ctl_c.steps > 300


def test_a_bad_report_on_the_compiled_path_is_counted_as_the_checked_path_counts_it():
    cfg = config.load(ROOT / "bench_configs" / "virtual_rig.toml")
    ch = uuid.uuid4().hex
    cb = can.Bus(interface="virtual", channel=ch)
    try:
        ctl = assembly.controller_node(cfg, PROTO, assembly.send_port(cb))
        snd = PROTO.sender("EncoderReport")

        def report(data):
            ctl.handle(can.Message(arbitration_id=0x110, data=data, is_extended_id=False), 0)

        report(snd.encode((1, 0.1, 0.0)))
        assert ctl.fresh and ctl.seq == 1 and ctl.angle == pytest.approx(0.1, abs=1e-7)
        bad = bytearray(snd.encode((2, 0.2, 0.0)))
        bad[3] ^= 0x10
        report(bad)                                          # CRC
        report(snd.encode((3, 0.3, 0.0)))      # the bad one's counter lost: tolerated
        counts = ctl.rx.counts
        assert (counts.ok, counts.crc, counts.lost) == (2, 1, 1)
        assert ctl.e2e_errors == 1 and ctl.frames_rejected == 1 and ctl.seq == 3
    finally:
        cb.shutdown()


def test_the_controller_calls_both_frames_without_the_dispatch_and_a_bytes_payload_with_it():
    """The entry points are what the node holds (numba's internals moved would make
    ``entry_point`` hand back the dispatcher: this says so); a payload that is not a
    bytearray (an entry point would read any buffer as one) takes the dispatcher and is
    decoded the same."""
    cb = can.Bus(interface="virtual", channel=uuid.uuid4().hex)
    try:
        ctl = assembly.controller_node(config.load(ROOT / "bench_configs" / "virtual_rig.toml"),
                                       PROTO, assembly.send_port(cb))
        for fn, held in ((frames.report_in, ctl._report_in), (frames.command_out, ctl._command_out)):
            assert held is not fn and type(held).__name__ == "builtin_function_or_method"
        snd = PROTO.sender("EncoderReport")
        msg = can.Message(arbitration_id=0x110, data=snd.encode((1, 0.1, 0.0)), is_extended_id=False)
        ctl.handle(msg, 0)
        msg = can.Message(arbitration_id=0x110, is_extended_id=False)
        msg.data, msg.dlc = bytes(snd.encode((2, -0.2, 3.0))), 8
        ctl.handle(msg, 1)
        assert ctl.seq == 2 and ctl.angle == pytest.approx(-0.2, abs=1e-7) and ctl.rate == 3.0
        assert ctl.rx.counts.ok == 2 and ctl.frames_rejected == 0
    finally:
        cb.shutdown()


def test_entry_point_is_the_function_itself_when_it_is_not_compiled():
    calls = []

    def f(x):
        calls.append(x)
        return x + 1
    assert entry_point(f, 1) is f and calls == [1]
