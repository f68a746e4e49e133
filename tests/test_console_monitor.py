"""The console's bus monitor and panel, alone: frames in (made with the protocol's own
senders), figures out.  Expected values are counted here from the frames sent."""
import math

import can

from drivers.protocol import load_protocol
from firmware_model.dbc_facts import ControllerFault, ControllerState, OperatorAction, RigFault, RigState
from hil.console import view
from hil.console.monitor import ANSWER_WITHIN, BusMonitor

P = load_protocol()
MS = 1_000_000


class Frames:
    def __init__(self):
        self.tx = {n: P.sender(n) for n in P.messages}

    def __call__(self, name, *values):
        return can.Message(arbitration_id=P.codec(name).frame_id, is_extended_id=False,
                           data=self.tx[name].encode(values))


def test_unanswered_reports_are_counted_whatever_the_order_peers_are_read_in():
    m, f = BusMonitor(P, 1), Frames()
    t = 0
    m.frame(f("HeaterCommand", 0, 0.0, 0.0), t)         # the controller is answering
    skipped = {5, 77, 300}                               # reports 5, 77, 300 never answered
    for k in range(1, 1000):
        seq = k & 0xFF
        rep, cmd = f("EncoderReport", seq, 0.01, 0.0), f("HeaterCommand", seq, 0.1, 0.0)
        if k in skipped:
            m.frame(rep, t)
        elif k % 3 == 0:                                 # read the command first
            m.frame(cmd, t)
            m.frame(rep, t)
        else:
            m.frame(rep, t)
            m.frame(cmd, t)
        t += MS
    assert m.missed == len(skipped)                     # aged out long before the end
    assert m.answered == 999 - len(skipped)
    for k in range(1000, 1000 + 2 * ANSWER_WITHIN):     # the controller stops answering
        m.frame(f("EncoderReport", k & 0xFF, 0.0, 0.0), t)
    assert m.missed == len(skipped) + ANSWER_WITHIN     # the first half has aged out
    assert m.rejected["EncoderReport"] == 0


def test_reports_before_the_controller_answers_are_not_counted():
    m, f = BusMonitor(P, 14), Frames()
    for k in range(3 * ANSWER_WITHIN):
        m.frame(f("EncoderReport", k & 0xFF, 0.0, 0.0), k * MS)
    assert m.missed == 0 and m.angle_deg == 0.0


def test_states_faults_temperatures_and_rejected_frames():
    m, f = BusMonitor(P, 1), Frames()
    m.frame(f("RigStatus", 1, 0, RigState.ARMED, 1, 0, 61.5, 0.0, RigFault.NONE, 0), 0)
    m.frame(f("ControllerStatus", ControllerState.RUNNING, ControllerFault.NONE), 1)
    m.frame(f("ControllerStatus", ControllerState.FAULT, ControllerFault.OVERTEMP), 2)
    m.frame(f("RigStatus", 0, 0, RigState.LATCHED_OFF, 1, 1, 0.0, 3.0, RigFault.CTRL_FAULT, 2), 3)
    bad = f("RigStatus", 0, 0, 0, 1, 1, 0.0, 0.0, 0, 0)
    m.frame(can.Message(arbitration_id=bad.arbitration_id, is_extended_id=False,
                        data=bytes([bad.data[0] ^ 1]) + bad.data[1:]), 4)
    m.frame(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b""), 5)
    s = m.snapshot()
    assert s["controller"] == {"state": "FAULT", "fault": "OVERTEMP"}
    assert s["rig"]["state"] == "LATCHED_OFF" and s["rig"]["fault"] == "CTRL_FAULT"
    assert s["temps_K"] == [0.0, 3.0] and s["heaters_on"] == (0, 0)
    assert s["faults_seen"] == ["controller OVERTEMP", "rig CTRL_FAULT"]
    assert s["rejected"] == 1 and s["unknown"] == 1
    assert m.take("events")[:2] == ["rig ARMED", "controller RUNNING"]
    assert m.take("events") == []


def test_the_stop_is_acknowledged_by_the_fault_status_and_judged_by_the_commands_after_it():
    m, f = BusMonitor(P, 1), Frames()
    m.frame(f("HeaterCommand", 0, 0.4, 0.0), 0)
    m.stopping(1 * MS)
    m.frame(f("HeaterCommand", 0, 0.4, 0.0), 1 * MS + 100)   # in flight: before the ack
    m.frame(f("ControllerStatus", ControllerState.FAULT, ControllerFault.OPERATOR_STOP), 1 * MS + 300_000)
    m.frame(f("HeaterCommand", 0, 0.0, 0.0), 1 * MS + 320_000)
    m.frame(f("HeaterCommand", 1, 0.0, 0.2), 1 * MS + 900_000)  # must never happen: counted
    s = m.snapshot()["stop"]
    assert s["ack_ms"] == 0.3 and s["off_ms"] == 0.32
    assert s["next_command"] == (0.0, 0.0) and s["heating_after"] == 1


def test_plot_samples_come_every_20_ms_of_frames():
    m, f = BusMonitor(P, 1), Frames()
    for k in range(101):
        m.frame(f("EncoderReport", k, math.radians(k / 10), 0.0), k * MS)
    s = m.take("samples")
    assert [round(x[0], 3) for x in s] == [round(0.02 * i, 3) for i in range(6)]
    assert abs(s[-1][1] - 10.0) < 1e-5                   # deg at 100 ms (0.1 urad steps)


def test_the_panel_says_states_first_and_fits_its_width():
    m, f = BusMonitor(P, 1), Frames()
    m.frame(f("ControllerStatus", ControllerState.FAULT, ControllerFault.ENCODER_TIMEOUT), 0)
    m.frame(f("RigStatus", 0, 0, RigState.LATCHED_OFF, 1, 1, 0.0, 0.0, RigFault.CTRL_STATUS_TIMEOUT, 0), 0)
    m.stopping(0)
    m.frame(f("ControllerStatus", ControllerState.FAULT, ControllerFault.OPERATOR_STOP), 100)
    m.frame(f("HeaterCommand", 0, 0.0, 0.0), 300_000)
    snap = dict(m.snapshot(), sending={"mode": None, "setpoint_deg": None}, recording=None)
    lines = view.status_lines(snap, None, None, {"bench": "virtual_rig", "processes": "running"})
    assert lines[3].startswith("controller  FAULT") and "OPERATOR_STOP" in lines[3]
    assert all(len(x) <= 50 for x in lines), [x for x in lines if len(x) > 50]
    assert len(lines) <= 20 and lines[6].startswith("e-stop      then 0.000 / 0.000")
    assert view.status_lines(None, None, None, {})[-1].startswith("waiting")


def test_a_cleared_stop_stops_counting_and_a_rearmed_loop_heats_without_blame():
    """After c and a the loop heats again: that is the operator's doing, not the stop's
    (the panel once counted it, "8998 HEATING", and the summary "heating after")."""
    m, f = BusMonitor(P, 1), Frames()
    m.stopping(0)
    m.frame(f("ControllerStatus", ControllerState.FAULT, ControllerFault.OPERATOR_STOP), 1 * MS)
    m.frame(f("HeaterCommand", 0, 0.0, 0.0), 2 * MS)
    m.frame(f("ControllerStatus", ControllerState.IDLE, ControllerFault.NONE), 500 * MS)
    m.frame(f("ControllerStatus", ControllerState.RUNNING, ControllerFault.NONE), 900 * MS)
    for k in range(50):
        m.frame(f("HeaterCommand", k, 0.0, 0.8), (901 + k) * MS)
    s = m.snapshot()["stop"]
    assert s["heating_after"] == 0 and s["cleared_ms"] == 500.0
    text = view.estop_text(s)
    assert text == "then 0.000 / 0.000, +2.00 ms; cleared" and "HEATING" not in text
    # heating while latched stays a defect, said, and its count never widens the panel
    assert len(view.estop_text(dict(s, heating_after=123456, cleared_ms=None))) <= 38


def status(m, f, state, fault, t_ms):
    m.frame(f("ControllerStatus", state, fault), t_ms * MS)


def test_arm_while_latched_is_said_refused_with_clear_first_once_the_statuses_show_it():
    m, f = BusMonitor(P, 1), Frames()
    status(m, f, ControllerState.FAULT, ControllerFault.OPERATOR_STOP, 0)
    m.take("events")
    m.asked(OperatorAction.ARM, 5 * MS)
    for t in range(10, 100, 10):                 # not yet: a status in flight says nothing
        status(m, f, ControllerState.FAULT, ControllerFault.OPERATOR_STOP, t)
    assert m.take("events") == []
    status(m, f, ControllerState.FAULT, ControllerFault.OPERATOR_STOP, 110)
    ev = m.take("events")
    assert len(ev) == 1 and ev[0].startswith("arm refused: the controller is latched "
                                             "(OPERATOR_STOP); c (clear) first"), ev
    status(m, f, ControllerState.FAULT, ControllerFault.OPERATOR_STOP, 300)
    assert m.take("events") == []                # said once


def test_clear_then_arm_are_taken_and_a_rig_that_does_not_arm_is_said():
    m, f = BusMonitor(P, 1), Frames()
    status(m, f, ControllerState.FAULT, ControllerFault.OPERATOR_STOP, 0)
    m.asked(OperatorAction.CLEAR, 1 * MS)
    status(m, f, ControllerState.IDLE, ControllerFault.NONE, 10)
    m.asked(OperatorAction.ARM, 20 * MS)
    status(m, f, ControllerState.ARMED, ControllerFault.NONE, 30)
    rig = ("RigStatus", 0, 0, RigState.LATCHED_OFF, 1, 1, 0.0, 0.0, RigFault.OVERTEMP, 0)
    for t in range(40, 560, 10):
        m.frame(f(*rig), t * MS)
    ev = m.take("events")
    assert [e for e in ev if "refused" in e or "not taken" in e] == [], ev
    assert sum("the rig has not armed (LATCHED_OFF, OVERTEMP)" in e for e in ev) == 1, ev
    # a clear with nothing latched, and a clear that a cause still blocks
    m.asked(OperatorAction.CLEAR, 600 * MS)
    assert m.take("events") == ["clear: nothing is latched (controller ARMED)"]
    status(m, f, ControllerState.FAULT, ControllerFault.OVERTEMP, 610)
    m.take("events")
    m.asked(OperatorAction.CLEAR, 620 * MS)
    status(m, f, ControllerState.FAULT, ControllerFault.OVERTEMP, 730)
    assert [e.split(":")[0] for e in m.take("events")] == ["clear refused"]
