"""``sma-hil controller``: the bridge as a process operated from the bus, against the
virtual rig process on a named channel.  This test is the operator (OperatorCommand
frames), the outer loop (``sma-hil send-reference``) and the oracle (the rig's reports and
the bridge's commands on the bus).  Generous waits: real processes, a shared machine."""
import json
import math
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from drivers.protocol import load_protocol
from firmware_model.dbc_facts import OperatorAction

ROOT = Path(__file__).resolve().parent.parent
PROTO = load_protocol()
ENC, HC = PROTO.codec("EncoderReport"), PROTO.codec("HeaterCommand")
UNPINNED = ("--set", "runner.cpu=-1", "--set", "runner.rig_cpu=-1")


def hil(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "hil", *map(str, args)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


class Operator:
    """Joins the channel: sends OperatorCommand frames, records reports and commands."""

    def __init__(self, channel):
        self.bus = can.Bus(interface="sma_local", channel=channel)
        self.tx = PROTO.sender("OperatorCommand")
        self.angles, self.duties, self.stop = [], [], False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def command(self, action):
        self.bus.send(can.Message(arbitration_id=0x170, is_extended_id=False,
                                  data=self.tx.encode((action,))))

    def _run(self):
        while not self.stop:
            m = self.bus.recv(0.05)
            if m is None:
                continue
            if m.arbitration_id == ENC.frame_id:
                self.angles.append((time.monotonic(), math.degrees(ENC.decode(m.data)[3])))
            elif m.arbitration_id == HC.frame_id:
                v = HC.decode(m.data)
                self.duties.append((v[3], v[4]))

    def close(self):
        self.stop = True
        self.t.join()
        self.bus.shutdown()


def wait_for(cond, timeout_s, what):
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, f"{what}: not within {timeout_s} s"
        time.sleep(0.1)


def test_armed_from_the_bus_it_follows_reference_frames_then_a_stop_latches_heaters_off(tmp_path):
    channel = f"ctl-{uuid.uuid4().hex[:10]}"
    on = ("--set", f'bus.channel="{channel}"', *UNPINNED)
    ctl = hil("controller", "--set", 'reference.source="bus"', *on, "--live",
              "--json", tmp_path / "ctl.json", "--duration", "60")
    assert ctl.stdout.readline().startswith("READY controller")   # it holds the channel
    live = []
    reader = threading.Thread(target=lambda: live.extend(map(json.loads, ctl.stdout)), daemon=True)
    reader.start()
    rig = hil("rig", *on, "--join", "--duration", "60", "--quiet")
    assert rig.stdout.readline().startswith("READY")
    op = Operator(channel)
    ref = None
    try:
        wait_for(lambda: len(op.duties) > 200, 30, "the bridge answering the rig")
        assert all(d == (0.0, 0.0) for d in op.duties)            # IDLE: never heats
        op.command(OperatorAction.ARM)
        ref = hil("send-reference", "8", *on, "--duration", "30")
        wait_for(lambda: (a := [x for t, x in op.angles if t > time.monotonic() - 0.5])
                 and all(abs(x - 8) <= 0.5 for x in a), 20, f"8 deg reached ({live[-1:]})")
        op.command(OperatorAction.STOP)
        time.sleep(0.5)
        n = len(op.duties)
        time.sleep(0.5)
        assert len(op.duties) > n and all(d == (0.0, 0.0) for d in op.duties[n:])
        # the live line is written once a second: one after the stop (this run can be
        # over within a second of the first)
        wait_for(lambda: live and live[-1].get("fault") == "OPERATOR_STOP" and len(live) >= 2,
                 5, f"a live line after the stop ({live[-1:]})")
        ctl.send_signal(2)
        ctl.wait(30)
        reader.join(10)
        err = ctl.stderr.read()
    finally:
        for p in (ref, rig, ctl):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(30)
        op.close()
    assert ctl.returncode == 130, err                            # interrupted, as every command
    assert len(live) >= 2 and {"state", "lateness", "response", "reference"} <= set(live[-1])
    assert live[-1]["state"] == "FAULT" and live[-1]["fault"] == "OPERATOR_STOP"
    st = json.loads((tmp_path / "ctl.json").read_text())
    assert st["operator_commands"]["ARM"] == 1 and st["operator_commands"]["STOP"] == 1
    assert st["controller_first_fault"] == "OPERATOR_STOP" and st["reference_frames"] > 100
    assert "FAIL fault: OPERATOR_STOP" in err, err
    assert op.duties[-1] == (0.0, 0.0)                           # heaters off last


def test_without_a_rig_it_gives_up_after_its_wait_and_does_not_hold():
    p = hil("controller", "--set", f'bus.channel="lonely-{uuid.uuid4().hex[:8]}"',
            "--rig-wait-s", "0.5", "--duration", "5")
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1, err
    assert "no encoder report within 0.5 s" in out
