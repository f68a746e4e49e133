"""The main iteration above the HAL (rig_firmware/src/rig_main.c) on a scripted HAL
(rig_firmware/host/hal_script.c): over CAN and over the serial link it does what
rig_step does on the same inputs, drives the PWM and the relay as the step decides, and
frames its output as sma_serial reads it."""
from __future__ import annotations

import pytest

from drivers.transports import cobs
from drivers.errors import FramingError
from tests.helpers import rig_c, rig_oracle, rig_scripts
from tests.test_fw_core import bench


@pytest.fixture(scope="module")
def kit(tmp_path_factory):
    return rig_c.build(tmp_path_factory)


def app(ffi, lib, values, links):
    lib.hal_script_reset()
    a = ffi.new("rig_app_t *")
    lib.rig_app_init(a, rig_oracle.c_config(ffi, values), links)
    return a


def rx(ffi, t_us, fid, ext, data):
    r = ffi.new("rig_rx_t *")
    r.t_us, r.frame.id, r.frame.extended, r.frame.len = t_us, fid, ext, len(data)
    r.frame.data[0:len(data)] = data
    return r


def sent_can(ffi, lib):
    out = ffi.new("rig_frame_t[64]")
    n = lib.hal_script_pop_can(out, 64)
    return [(out[i].id, bytes(out[i].data[0:out[i].len])) for i in range(n)]


def iterate_as_the_step(ffi, lib, a, direct, st):
    """One main iteration at ``st``'s time and sensors, held to the step given its frames:
    the frames sent, the duties and the relay; the step's outcome."""
    lib.hal_script_set_time(st.now_us)
    lib.hal_script_set_sensors(st.counts, st.temp_mK[0], True, st.temp_mK[1], True)
    lib.rig_main_iteration(a)
    want = direct.step(rig_oracle.Step(st.now_us, st.frames, st.counts, st.temp_mK))
    assert sent_can(ffi, lib) == want.frames
    assert (lib.hal_script_pwm(0), lib.hal_script_pwm(1)) == want.duty
    assert lib.hal_script_relay_open() == want.relay_open
    return want


def test_over_can_the_iteration_is_the_step(kit):
    ffi, lib = kit
    cfg, values = bench()
    steps = rig_scripts.random_script(7, 600, values["period_us"], 65536, values["temp_limit_mK"])
    a = app(ffi, lib, values, lib.RIG_LINK_CAN)
    direct = rig_oracle.CRig(ffi, lib, values)
    assert not lib.hal_script_relay_open() and lib.hal_script_pwm(0) == lib.hal_script_pwm(1) == 0
    for st in steps:
        for f in st.frames:
            assert lib.hal_script_push_can(rx(ffi, *f))
        iterate_as_the_step(ffi, lib, a, direct, st)
    assert a.counts.iterations == len(steps) and a.counts.send_errors == 0


def test_over_serial_the_frames_are_sma_serials_and_a_failed_write_resyncs(kit):
    ffi, lib = kit
    cfg, values = bench()
    steps = rig_scripts.random_script(8, 400, values["period_us"], 65536, values["temp_limit_mK"])
    a = app(ffi, lib, values, lib.RIG_LINK_SERIAL)
    direct = rig_oracle.CRig(ffi, lib, values)
    deframer = cobs.Deframer()
    buf = ffi.new("uint8_t[4096]")
    for k, st in enumerate(steps):
        wire = b"".join(cobs.encode_frame(fid, data) for _, fid, ext, data in st.frames if not ext)
        assert lib.hal_script_push_serial(wire, len(wire)) == len(wire)
        lib.hal_script_set_time(st.now_us)
        lib.hal_script_set_sensors(st.counts, st.temp_mK[0], True, st.temp_mK[1], True)
        lib.hal_script_refuse_sends(False, 5 if k == 100 else 1 << 20)   # one short write
        lib.rig_main_iteration(a)
        # a serial frame's arrival is the drain's time: the step sees them all at now
        frames = tuple((st.now_us, fid, False, data) for _, fid, ext, data in st.frames if not ext)
        want = direct.step(rig_oracle.Step(st.now_us, frames, st.counts, st.temp_mK))
        out = bytes(buf[0:lib.hal_script_pop_serial(buf, 4096)])
        if k in (0, 101):
            assert out.startswith(b"\0"), k        # a sync first, and after the short write
        deframer.feed(out)
        got = []
        while True:
            try:
                f = deframer.next_frame()
            except FramingError:               # the short writes' partial frames
                assert k in (100, 101)
                continue
            if f is None:
                break
            got.append(f)
        assert got == ([] if k == 100 else want.frames), k
    assert a.counts.send_errors == 2              # step 100's report and status, 5 bytes each
    assert a.core.counts.frames_received > 300 and a.deframer.counts.frames > 300


def test_frames_handled_as_they_arrive_leave_the_rig_as_the_step_would(kit):
    """rig_main_receive between iterations (each frame handled at its arrival, the heaters
    set at once) then the iteration with nothing left to drain: after every iteration the
    same frames out, duties, relay, state and counters as the step given the frames; and
    between iterations the PWM already shows each command the moment it was handled."""
    ffi, lib = kit
    from tests.test_fw_core import random_case
    for seed in (0, 5, 11):
        cfg, values, steps = random_case(seed)
        a = app(ffi, lib, values, lib.RIG_LINK_CAN)
        direct = rig_oracle.CRig(ffi, lib, values)
        applied = 0
        for st in steps:
            for f in st.frames:
                assert lib.hal_script_push_can(rx(ffi, *f))
                lib.hal_script_set_time(f[0])
                lib.rig_main_receive(a)            # as it arrives
                pwm = (lib.hal_script_pwm(0), lib.hal_script_pwm(1))
                assert pwm == (a.core.duty[0], a.core.duty[1])
                applied += pwm != (0, 0)
            assert sent_can(ffi, lib) == []        # receiving sends nothing
            want = iterate_as_the_step(ffi, lib, a, direct, st)
            assert (a.core.state, a.core.fault, a.core.first_fault) == \
                (want.state, want.fault, want.first_fault)
            assert a.core.counts.commands_applied == want.counts["commands_applied"]
        assert applied > 0, seed                   # some command heated between iterations
