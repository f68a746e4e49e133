"""The bench's monitor store (hil.testing.signals), checked against frames made by
cantools (an encoder independent of this project's codec) with its own P02 CRC."""
import math

import can
import cantools
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc

from drivers.protocol import load_protocol
from hil.testing.signals import NamedValue, SignalStore

PROTO = load_protocol()
DB = cantools.database.load_file(PROTO.path)


def frame(name, counter, **signals):
    m = DB.get_message_by_name(name)
    data = bytearray(m.encode({"crc": 0, "counter": counter % 16, **signals}))
    data[0] = compute_profile2_crc(bytes(data), m.dbc.attributes["E2EDataID"].value)
    return can.Message(arbitration_id=m.frame_id, data=bytes(data), is_extended_id=False)


def report(k, angle):
    return frame("EncoderReport", k, seq=k % 256, angle=angle, rate=0.0)


def test_values_are_the_dbc_values_in_physical_units():
    s = SignalStore(PROTO)
    s.observe(report(0, 0.1234567), 0.5)
    s.observe(frame("RigStatus", 0, heater_pos_on=1, heater_neg_on=0, rig_state="LATCHED_OFF",
                    temp_pos_valid=1, temp_neg_valid=1, temp_pos=81.3, temp_neg=12.0,
                    rig_fault="CMD_TIMEOUT", rejected_cmds=3), 0.6)
    angle, t = s.latest("EncoderReport.angle")
    assert angle == pytest.approx(0.1234567, abs=1e-7) and t == 0.5     # 1e-7 rad/bit
    state, _ = s.latest("RigStatus.rig_state")
    assert isinstance(state, NamedValue) and state == "LATCHED_OFF" and state == 2
    assert state != "ARMED" and str(state) == "LATCHED_OFF"
    assert s.latest("RigStatus.rejected_cmds")[0] == 3
    assert type(s.latest("RigStatus.rejected_cmds")[0]) is int
    assert s.latest("RigStatus.temp_pos")[0] == pytest.approx(81.3)
    assert s.max_temp_K == pytest.approx(81.3)


def test_a_frame_failing_its_checks_is_counted_never_a_value():
    s = SignalStore(PROTO)
    good = report(0, 0.2)
    bad = can.Message(arbitration_id=good.arbitration_id, is_extended_id=False,
                      data=bytes([good.data[0] ^ 0xFF]) + bytes(good.data[1:]))
    s.observe(bad, 0.1)
    s.observe(can.Message(arbitration_id=0x7AB, data=b"\0", is_extended_id=False), 0.1)
    assert s.latest("EncoderReport.angle") == (None, None)
    assert s.frame_counts()["rejected"]["EncoderReport"] == 1
    assert s.frame_counts()["unknown_id"] == 1
    s.observe(good, 0.2)
    for k in (5, 11):                 # frames lost between (a drop fault): no anomaly
        s.observe(report(k, 0.01 * k), 0.2 + k * 1e-3)
    s.observe(report(11, 0.3), 0.3)   # a repeated counter (a replay): on the bus, so kept
    assert s.frame_counts()["received"]["EncoderReport"] == 4
    assert s.frame_counts()["counter_anomalies"]["EncoderReport"] == 1
    assert s.latest("EncoderReport.angle")[0] == pytest.approx(0.3)


def test_the_history_keeps_the_last_frames_in_order():
    s = SignalStore(PROTO, capacity=8)
    for k in range(20):
        s.observe(report(k, 0.001 * k), k * 1e-3)
    t, v = s.history("EncoderReport.angle")
    assert t.tolist() == pytest.approx([k * 1e-3 for k in range(12, 20)])
    assert v.tolist() == pytest.approx([0.001 * k for k in range(12, 20)], abs=1e-7)
    assert s.position("EncoderReport.angle") == 20
    hit, nxt = s.scan("EncoderReport.angle", 0, lambda a: a > 0.0155)
    assert hit[0] == pytest.approx(0.016, abs=1e-7) and hit[1] == pytest.approx(0.016) and nxt == 17
    assert s.scan("EncoderReport.angle", nxt, lambda a: a > 1.0) == (None, 20)
    t_all, a_all, stride = s.angle_series()           # the figures' series: the whole run
    assert len(t_all) == 20 and stride == 1


def test_the_scenario_starts_at_the_first_command_after_armed():
    s = SignalStore(PROTO)
    s.observe(frame("HeaterCommand", 0, echo=0, duty_pos=0.0, duty_neg=0.0), 0.010)
    assert s.scenario_t0 is None                       # the rig ignores it: not armed yet
    s.observe(frame("ControllerStatus", 0, state="ARMED", fault_code="NONE"), 0.011)
    s.observe(frame("HeaterCommand", 1, echo=1, duty_pos=0.0, duty_neg=0.0), 0.012)
    s.observe(frame("HeaterCommand", 2, echo=2, duty_pos=0.5, duty_neg=0.0), 0.013)
    assert s.scenario_t0 == 0.012


def test_a_sent_frame_is_recorded_and_the_counter_continues_the_bus():
    s = SignalStore(PROTO)
    assert s.next_counter("HeaterCommand") == 0
    s.observe(frame("HeaterCommand", 14, echo=3, duty_pos=0.1, duty_neg=0.0), 0.1)
    assert s.next_counter("HeaterCommand") == 15
    data = PROTO.sender("HeaterCommand", 15).encode((4, 0.0, 0.0))
    s.observe_own("HeaterCommand", data, 0.2)
    assert s.next_counter("HeaterCommand") == 0        # 15 wraps
    assert s.frame_counts()["sent_by_bench"]["HeaterCommand"] == 1
    assert s.latest("HeaterCommand.echo") == (4, 0.2)


def test_names_are_checked_and_the_failure_text_shows_the_history():
    s = SignalStore(PROTO)
    with pytest.raises(ValueError, match=r"no signal 'EncoderReport.angel'.*EncoderReport.angle"):
        s.latest("EncoderReport.angel")
    assert "no frame of RigStatus seen" in s.describe("RigStatus.rig_state")
    for k, state in enumerate(["DISARMED"] * 3 + ["ARMED"] * 4 + ["LATCHED_OFF"] * 2):
        s.observe(frame("RigStatus", k, heater_pos_on=0, heater_neg_on=0, rig_state=state,
                        temp_pos_valid=0, temp_neg_valid=0, temp_pos=0, temp_neg=0,
                        rig_fault="NONE", rejected_cmds=0), k * 0.01)
    text = s.describe("RigStatus.rig_state")
    assert "DISARMED 0.0000..0.0200 s -> ARMED 0.0300..0.0600 s -> LATCHED_OFF 0.0700..0.0800 s" in text
    for k in range(30):
        s.observe(report(k, math.sin(k / 5) * 0.1), k * 1e-3)
    text = s.describe("EncoderReport.angle")
    assert "30 of 30 values held" in text and "[rad]" in text and "0.0290 s:" in text
    assert "0.0190 s:" not in text                     # the last 10 only
