"""The C rig firmware (rig.implementation = "c-sil") on vcan0 through the kernel's CAN
stack: the closed loop with the controller bridge, what candump sees of it, and frames
injected with cansend (a bad CRC, a repeated counter, a wrong length, an unknown ID)
counted as rejected by the C firmware and changing nothing."""
from __future__ import annotations

import json
import time
from collections import Counter

import can
import pytest

from drivers.protocol import load_protocol
from hil.runtime.rigproc import RigProcess, RunDir
from ._vcan import Candump, ClosedLoop, cansend, dbc, record, workdir, write_bench

pytestmark = pytest.mark.socketcan

PROTO = load_protocol()
RIG_IDS = {PROTO.codec(n).frame_id for n in ("EncoderReport", "RigStatus")}
CTL_IDS = {PROTO.codec(n).frame_id for n in ("HeaterCommand", "ControllerStatus")}
CMD, REPORT = PROTO.codec("HeaterCommand"), PROTO.codec("EncoderReport")
C_SIL = {"rig.implementation": "c-sil"}
ARMED, CTRL_ARMED = 1, 2


@pytest.fixture(scope="module")
def loop(vcan, tmp_path_factory) -> ClosedLoop:
    work = workdir(tmp_path_factory, "c-rig-closed-loop")
    return ClosedLoop(vcan, work, write_bench(work / "bench.toml", vcan, C_SIL)).run()


def test_the_closed_loop_against_the_c_rig_on_vcan0_reaches_the_setpoint(loop):
    record("c_rig_closed_loop_vcan0", loop.figures())
    t, c, r = loop.ctl["tracking"], loop.ctl["controller"], loop.rig
    assert r["rig_implementation"] == "c-sil"
    assert t["rise_time_s"] is not None and t["rise_time_s"] < 2.5, loop.health()
    assert t["steady_state_error_deg"] < 1.0, loop.health()
    assert c["controller_first_fault"] == "NONE" and c["frames_rejected"] == 0, c
    assert r["rig_first_fault"] == "NONE" and r["rig_state"] in ("DISARMED", "ARMED"), r
    assert r["command_timeouts"] == 0 and r["heater_on_while_not_armed"] == 0, r
    assert r["frames_rejected"] == 0 and r["commands_applied"] >= 0.8 * c["firmware_steps"], r


def test_candump_sees_the_c_rigs_frames_as_it_counted_them(loop):
    """Every frame the C firmware sent is in the capture, with valid E2E (no lost or
    repeated counter), and only the protocol's frames are on vcan0."""
    by_id = Counter(m.arbitration_id for m in loop.frames)
    assert set(by_id) == RIG_IDS | CTL_IDS
    assert sum(by_id[i] for i in RIG_IDS) == loop.rig["frames_sent"]
    assert sum(by_id[i] for i in CTL_IDS) == loop.ctl["controller"]["frames_sent"]
    rx = PROTO.dispatcher(["EncoderReport", "RigStatus"], counter_tolerance=0)
    for m in loop.frames:
        if m.arbitration_id in RIG_IDS:
            rx.dispatch(m)                 # raises on a bad CRC, length, counter or range


def _bad_crc(data: bytes) -> bytes:
    return bytes([data[0] ^ 0x5A]) + data[1:]


@pytest.fixture(scope="module")
def injected(vcan, tmp_path_factory):
    """The C rig alone on vcan0, armed and commanded with cansend; its counters after each
    frame from its control channel (``stats``), its RigStatus frames from candump."""
    work = workdir(tmp_path_factory, "c-rig-malformed")
    bench = write_bench(work / "bench.toml", vcan, {**C_SIL, "rig.command_timeout_s": 10.0,
                                                    "rig.ctrl_status_timeout_s": 10.0,
                                                    "rig.max_command_age_s": 1.0})
    steps, tx, rogue = [], PROTO.sender("HeaterCommand"), PROTO.sender("HeaterCommand", 9)
    with Candump(vcan, work / "candump.log") as dump, RunDir() as rd, \
            can.Bus(interface="socketcan", channel=vcan, ignore_config=True,
                    can_filters=[{"can_id": REPORT.frame_id, "can_mask": 0x7FF,
                                  "extended": False}]) as reports:
        rig = RigProcess(str(bench), rd, 600.0, [], silence_exit_s=600.0, control=True)
        assert rig.died is None, rig.died
        try:
            def stats():
                return json.loads(rig.command("stats", 60.0)[3:])

            def newest_seq():
                m, last = reports.recv(5.0), None
                while m is not None:
                    last, m = m, reports.recv(0.0)
                return REPORT.decode(last.data)[2]

            def inject(name, frame_id, data, extended=False):
                before = stats()["frames_received"]
                cansend(vcan, frame_id, data, extended)
                end = time.monotonic() + 60
                while (s := stats())["frames_received"] == before:
                    assert time.monotonic() < end, f"the rig never took {name!r}"
                    time.sleep(0.05)
                steps.append(dict(s, name=name))
            inject("arm", PROTO.codec("ControllerStatus").frame_id,
                   PROTO.sender("ControllerStatus").encode((CTRL_ARMED, 0)))
            full = rogue.encode((0, 1.0, 0.0))
            inject("bad CRC", CMD.frame_id, _bad_crc(full))
            inject("wrong length (7 bytes)", CMD.frame_id, full[:7])
            inject("unknown ID 0x121", 0x121, full)
            good = tx.encode((newest_seq(), 0.05, 0.0))
            inject("valid command", CMD.frame_id, good)
            inject("repeated counter (the same frame again)", CMD.frame_id, good)
            time.sleep(1.0)                           # a RigStatus while it heats
            inject("valid zero command", CMD.frame_id, tx.encode((0, 0.0, 0.0)))
            time.sleep(1.0)                           # the last RigStatus frames
        finally:
            rig.stop()
    return {"steps": {s["name"]: s for s in steps}, "order": [s["name"] for s in steps],
            "frames": dump.frames(), "good": good}


CASES = {"bad CRC": "crc", "wrong length (7 bytes)": "wrong_length",
         "unknown ID 0x121": "unknown_id", "repeated counter (the same frame again)": "repeated"}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_frame_is_counted_as_rejected_by_the_c_rig_and_changes_nothing(injected, case):
    order, steps = injected["order"], injected["steps"]
    s, before = steps[case], steps[order[order.index(case) - 1]]
    field = CASES[case]
    assert s["rx_counts"][field] == before["rx_counts"][field] + 1, (case, s["rx_counts"])
    assert s["frames_rejected"] == before["frames_rejected"] + 1
    assert s["commands_applied"] == before["commands_applied"]
    assert s["rig_state"] == ARMED and s["rig_fault"] == 0


def test_the_positive_control_and_the_heat_candump_saw(injected):
    """The valid command is applied (cansend frames do reach the C rig) and its RigStatus
    heater bits, decoded with cantools from candump's capture, show heat only between it
    and the zero command."""
    s = injected["steps"]
    assert s["valid command"]["commands_applied"] == 1
    assert s["valid zero command"]["commands_applied"] == 2
    status = dbc().get_message_by_name("RigStatus")
    frames = injected["frames"]
    i_good = next(i for i, m in enumerate(frames) if bytes(m.data) == injected["good"])
    zero = PROTO.codec("HeaterCommand").frame_id
    i_zero = max(i for i, m in enumerate(frames) if m.arbitration_id == zero)
    heat = [i for i, m in enumerate(frames) if m.arbitration_id == status.frame_id
            and (lambda v: v["heater_pos_on"] or v["heater_neg_on"])(status.decode(m.data))]
    record("c_rig_malformed_frames", {"steps": injected["order"], "rig_status_with_heat": len(heat),
                                      "rx_counts": s["valid zero command"]["rx_counts"]})
    # heat after the valid command only, and at most the one status already on its way
    # when the zero command arrived
    assert heat and all(i > i_good for i in heat), (i_good, heat)
    assert sum(i > i_zero for i in heat) <= 1, (i_zero, heat)
    assert s["valid zero command"]["heater_on_while_not_armed"] == 0
