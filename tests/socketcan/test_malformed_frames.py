"""Malformed frames injected with ``cansend`` are rejected and never actuate a heater.

The virtual rig runs its real-time loop (``hil.runtime.loops.run_rig``) on vcan0 in a thread of
this process, so the test can look at its duties after each frame; ``candump`` records
the rig's RigStatus frames, whose heater bits show the same from outside.  The rig is
armed with a valid ControllerStatus (sent with cansend too), then gets one malformed
HeaterCommand after another, each asking for heat, then one valid command (the positive
control: cansend frames do arrive and a valid one is applied), then a replay of an old one.
"""
from __future__ import annotations

import threading
import time

import pytest

from drivers.transports.bus import open_bus
from drivers.protocol.e2e import p02_crc
from drivers.protocol import load_protocol
from hil.bench import assembly
from hil.bench import config
from hil.runtime.clock import MonotonicClock
from hil.runtime.loops import StopFlag, run_rig
from hil.nodes.rig import ARMED
from ._vcan import Candump, cansend, dbc, record, workdir, write_bench

pytestmark = pytest.mark.socketcan

PROTO = load_protocol()
CMD = PROTO.codec("HeaterCommand")
CTRL_ARMED = 2
CONTROL_DUTY = 0.05        # small: the wire must not reach its limit before the next frame


def _bad_crc(data: bytes) -> bytes:
    return bytes([data[0] ^ 0x5A]) + data[1:]


def _cases(rogue, tx):
    """(name, frame id, extended, data, the receive counter it must raise).

    ``rogue`` makes the payloads of frames rejected before the counter check, so the
    valid sender ``tx`` keeps a gap-free counter; the out-of-range frame has a valid CRC
    and counter, so it comes from ``tx``."""
    full_pos = rogue.encode((0, 1.0, 0.0))
    out_of_range = bytearray(tx.encode((0, 1.0, 0.0)))
    out_of_range[3:5] = (0xFFFF).to_bytes(2, "little")          # duty_pos 6.55 > 1
    out_of_range[0] = p02_crc(out_of_range, tx.data_id)
    return [
        ("bad CRC, full duty on the pos wire", CMD.frame_id, False, _bad_crc(full_pos), "crc"),
        ("bad CRC, both wires", CMD.frame_id, False, _bad_crc(rogue.encode((0, 1.0, 1.0))), "crc"),
        ("wrong length (7 bytes)", CMD.frame_id, False, full_pos[:7], "wrong_length"),
        ("wrong length (0 bytes)", CMD.frame_id, False, b"", "wrong_length"),
        ("unknown standard ID 0x121", 0x121, False, full_pos, "unknown_id"),
        ("extended ID 0x00000120", CMD.frame_id, True, full_pos, "unknown_id"),
        ("valid CRC, duty out of range", CMD.frame_id, False, bytes(out_of_range), "range"),
    ]


class RigThread:
    def __init__(self, cfg):
        self.bus = open_bus(cfg.bus)
        self.node = assembly.rig_node(cfg, PROTO, assembly.send_port(self.bus))
        self.stop = StopFlag()                       # not installed: the test stops it
        self.error = None
        self.handled = 0                             # frames whose handling has finished
        handle = self.node.handle

        def counted(msg, now_ns):
            handle(msg, now_ns)
            self.handled += 1
        self.node.handle = counted
        self.thread = threading.Thread(target=self._run, name="rig", daemon=True)
        self.thread.start()

    def _run(self):
        try:
            run_rig(self.node, self.bus, MonotonicClock(), self.stop)
        except BaseException as err:                 # reported by the test
            self.error = err

    def wait(self, what, cond, timeout=30.0):
        end = time.monotonic() + timeout
        while not cond():
            if self.error is not None:
                raise self.error
            if time.monotonic() > end:
                pytest.fail(f"the rig never {what}")
            time.sleep(0.005)

    def close(self):
        self.stop.set = True
        self.thread.join(30)
        self.bus.shutdown()


@pytest.fixture(scope="module")
def injected(vcan, tmp_path_factory):
    work = workdir(tmp_path_factory, "malformed")
    # 10 s without a valid command or a ControllerStatus (the test arms the rig once)
    # before the rig latches off: the whole sequence fits.
    # A heating command must answer a report at most max_command_age_s old; cansend
    # starts as a new process in a TCG guest (~0.1-0.3 s), so the injected command gets
    # the upper limit of 1 s (the loop itself uses the VM bench's 0.1 s)
    cfg = config.load(write_bench(work / "bench.toml", vcan, {"rig.command_timeout_s": 10.0,
                                                             "rig.ctrl_status_timeout_s": 10.0,
                                                             "rig.max_command_age_s": 1.0}))
    steps = []
    with Candump(vcan, work / "candump.log") as dump:
        rig = RigThread(cfg)
        n = rig.node
        try:
            rig.wait("ticked", lambda: n.ticks > 3)

            def inject(name, frame_id, extended, data):
                seen = rig.handled
                cansend(vcan, frame_id, data, extended)
                rig.wait(f"handled {name!r}", lambda: rig.handled > seen)
                steps.append({"name": name, "duty": (n.duty_pos, n.duty_neg),
                              "applied": n.commands_applied, "state": n.state,
                              "fault": n.fault, "rx": n.rx.counts.as_dict(),
                              "rejected": n.frames_rejected})

            inject("arm", PROTO.codec("ControllerStatus").frame_id, False,
                   PROTO.sender("ControllerStatus").encode((CTRL_ARMED, 0)))
            rig.wait("armed", lambda: n.state == ARMED)
            tx, rogue = PROTO.sender("HeaterCommand"), PROTO.sender("HeaterCommand", 9)
            for name, fid, ext, data, _ in _cases(rogue, tx):
                inject(name, fid, ext, data)
            good = tx.encode((n.seq, CONTROL_DUTY, 0.0))    # answers the newest report
            inject("valid command", CMD.frame_id, False, good)
            # a RigStatus goes out while it heats: one status period of ticks first (the
            # next cansend came sooner than that in a slow guest, and no status showed heat)
            heating_from = n.ticks
            rig.wait("sent a status while heating",
                     lambda: n.ticks > heating_from + n.status_every)
            inject("valid zero command", CMD.frame_id, False, tx.encode((0, 0.0, 0.0)))
            inject("replay of the valid command", CMD.frame_id, False, good)
            time.sleep(0.5)                         # the last RigStatus frames
        finally:
            rig.close()
    frames = dump.frames()
    return {"steps": {s["name"]: s for s in steps}, "order": [s["name"] for s in steps],
            "frames": frames, "node": rig.node, "good": good}


CASE_NAMES = [c[0] for c in _cases(PROTO.sender("HeaterCommand"), PROTO.sender("HeaterCommand"))]
CASE_COUNTER = {c[0]: c[4] for c in _cases(PROTO.sender("HeaterCommand"),
                                           PROTO.sender("HeaterCommand"))}


@pytest.mark.parametrize("case", CASE_NAMES)
def test_a_malformed_heater_command_is_rejected_and_heats_nothing(injected, case):
    order, steps = injected["order"], injected["steps"]
    s, before = steps[case], steps[order[order.index(case) - 1]]
    field = CASE_COUNTER[case]
    assert s["rx"][field] == before["rx"][field] + 1, (case, s["rx"])
    assert s["rejected"] == before["rejected"] + 1
    assert s["duty"] == (0.0, 0.0) and s["applied"] == 0
    assert s["state"] == ARMED and s["fault"] == 0          # not even a fault: just dropped


def test_the_positive_control_a_valid_injected_command_is_applied(injected):
    s = injected["steps"]
    assert s["valid command"]["duty"] == (CONTROL_DUTY, 0.0)
    assert s["valid command"]["applied"] == 1
    assert s["valid zero command"]["duty"] == (0.0, 0.0)


def test_a_replayed_old_command_is_rejected(injected):
    s = injected["steps"]["replay of the valid command"]
    assert s["duty"] == (0.0, 0.0) and s["applied"] == 2
    assert s["rx"]["skipped"] + s["rx"]["repeated"] == 1


def test_the_rig_status_on_the_bus_shows_heat_only_after_the_valid_command(injected):
    """What candump saw: RigStatus heater bits (decoded with cantools) are off until the
    valid command's frame, and stay off after the replay (sent once the rig had applied
    the zero command)."""
    db = dbc()
    status = db.get_message_by_name("RigStatus")
    frames = injected["frames"]
    i_good = next(i for i, m in enumerate(frames) if bytes(m.data) == injected["good"])
    i_replay = max(i for i, m in enumerate(frames) if bytes(m.data) == injected["good"])
    heat = [i for i, m in enumerate(frames) if m.arbitration_id == status.frame_id
            and (lambda v: v["heater_pos_on"] or v["heater_neg_on"])(status.decode(m.data))]
    statuses = sum(m.arbitration_id == status.frame_id for m in frames)
    record("malformed_frames", {
        "frames_injected": len(injected["order"]), "rig_status_frames": statuses,
        "rig_status_with_heat": len(heat), "rx_counts": injected["node"].rx.counts.as_dict(),
        "rejected": injected["node"].frames_rejected,
        "rejected_commands": injected["node"].rejected_cmds})
    assert heat, "no RigStatus showed the valid command's heat"
    assert i_replay > i_good and all(i_good < i < i_replay for i in heat), (i_good, i_replay, heat)
    assert any(m.arbitration_id == status.frame_id for m in frames[i_replay:])
    assert injected["node"].heater_on_after_timeout == 0
