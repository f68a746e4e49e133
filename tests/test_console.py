"""The console driven headless (Textual's ``run_test`` pilot) against real processes: the
bus agent, the controller bridge and the virtual rig on a private sma_local channel.

The oracle is this test's own sniffer on the channel, decoding frames with the protocol:
the flap angle is the rig's EncoderReport, the heaters are the controller's
HeaterCommands, in bus order.  Real time on a shared machine: bounds are generous
waits; the loops run unpinned here (``runner.cpu = -1``: other benches pinned to the same
CPU at the same SCHED_FIFO priority would stall them), and a fault the loop latches on
its own under load (a timeout) is cleared and the arming retried, at most 3 times, said
in the assertion message."""
import argparse
import asyncio
import math
import os
import threading
import time
from pathlib import Path

import can
import pytest

pytest.importorskip("textual")
pytest.importorskip("textual_plotext")

from drivers.protocol import load_protocol          # noqa: E402
from hil.bench import benches, config               # noqa: E402
from hil.console import command                     # noqa: E402
from tests.helpers.procs import children               # noqa: E402
from tests.helpers.stalls import rearm_on_stall        # noqa: E402
from hil.measure.runqueue import RunQueueWatch        # noqa: E402

PROTO = load_protocol()
ENC = PROTO.codec("EncoderReport")
SETS = ["runner.cpu=-1", "runner.rig_cpu=-1"]
RUNNING, FAULT = 3, 4                                # ControllerStatus.state


class Sniffer:
    """Every frame on the channel, decoded, in bus order (joins it: not exclusive)."""

    def __init__(self, channel):
        self.bus = can.Bus(interface="sma_local", channel=channel)
        self.frames = []                             # (monotonic s, name, values)
        self.stop = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        names = {c.frame_id: (n, c) for n, c in PROTO.messages.items()}
        while not self.stop:
            m = self.bus.recv(0.05)
            if m is not None and m.arbitration_id in names:
                n, c = names[m.arbitration_id]
                self.frames.append((time.monotonic(), n, c.decode(m.data)))

    def angles_since(self, t0):
        i = ENC.signals.index("angle")
        return [math.degrees(v[i]) for t, n, v in list(self.frames) if n == "EncoderReport" and t >= t0]

    def close(self):
        self.stop = True
        self.t.join()
        self.bus.shutdown()


def children_of_this_process():
    """This process's "hil" children (zombies too: they were not waited for)."""
    out = []
    for pid in children(os.getpid()):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if "hil" in cmd:
            out.append((pid, cmd))
    return out


async def until(pilot, cond, timeout_s, what):
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, f"{what}: not within {timeout_s} s"
        await pilot.pause(0.1)


def test_arm_set_10_reach_it_estop_cuts_the_heaters_rearm_quit_leaves_no_process(tmp_path):
    """a, s 10, space, a (refused: said), c, a, q."""
    bench = benches.resolve("virtual_rig")
    args = argparse.Namespace(set=SETS, external_rig=False, record_dir=str(tmp_path))
    session, app = command.build(args, config.load(bench, SETS), bench)
    assert children_of_this_process() == []
    sniff, seen = None, {}

    async def drive():
        nonlocal sniff
        async with app.run_test(size=(150, 48)) as pilot:
            t0 = time.monotonic()
            await until(pilot, lambda: app.ready or app.start_error, 90, "started")
            assert app.start_error is None, app.start_error
            seen["ready_s"] = time.monotonic() - t0
            sniff = Sniffer(session.channel)
            attempts = 0
            while True:
                attempts += 1
                with RunQueueWatch() as watch:
                    await pilot.press("a")
                    if attempts == 1:
                        await pilot.pause(0.6)         # at rest: the rig's kick, 0.05-0.15 s
                        seen["before_setpoint"] = list(sniff.frames)
                        await pilot.press("s", "1", "0", "enter")
                    t_set = time.monotonic()
                    end = t_set + 20
                    while time.monotonic() < end:
                        a = sniff.angles_since(time.monotonic() - 0.5)
                        if time.monotonic() - t_set > 1 and a and all(abs(x - 10) <= 0.5 for x in a):
                            break
                        if app.snap and app.snap["controller"]["state"] == "FAULT":
                            break
                        await pilot.pause(0.1)
                st = app.snap["controller"]
                if st["state"] == "RUNNING":
                    break
                # armed again only when the machine held the loop back as long as the
                # timeout that latched (tests/helpers/stalls.py); else this is the failure
                assert rearm_on_stall("the console's arming", attempts, st["fault"], watch,
                                      SETS), (attempts, st)
                await pilot.press("c")
                await pilot.pause(0.5)
            seen["attempts"] = attempts
            a = sniff.angles_since(time.monotonic() - 0.5)
            assert a and all(abs(x - 10) <= 0.5 for x in a), (min(a), max(a))
            assert "RUNNING" in str(app.query_one("#status").render())
            n = len(sniff.frames)
            await pilot.press("space")
            await until(pilot, lambda: any(nm == "ControllerStatus" and v[2] == FAULT
                                           for _, nm, v in sniff.frames[n:]), 5, "FAULT seen")
            await pilot.pause(0.3)
            seen["after_stop"] = sniff.frames[n:]
            seen["stop"] = app.snap["stop"]
            # a while latched: the controller refuses it, and the log says so, and what to do
            await pilot.press("a")
            await until(pilot, lambda: any("arm refused" in e for e in app.events), 5,
                        "the refusal said")
            seen["refusal"] = [e for e in app.events if "arm refused" in e]
            # c, a: the loop runs again on the set-point still sent, and heats: not the stop's
            await pilot.press("c")
            await until(pilot, lambda: app.snap["controller"]["state"] == "IDLE", 5, "cleared")
            for attempt in range(1, 4):
                m = len(sniff.frames)
                with RunQueueWatch() as watch:
                    await pilot.press("a")
                    await until(pilot, lambda: app.snap["controller"]["state"] in ("RUNNING", "FAULT")
                                and any(nm == "HeaterCommand" and max(v[3], v[4]) > 0
                                        for _, nm, v in sniff.frames[m:]), 10, "re-armed, heating")
                st = app.snap["controller"]
                if st["state"] == "RUNNING":
                    break
                assert rearm_on_stall("the console's re-arming", attempt, st["fault"], watch,
                                      SETS), (attempt, st)
                await pilot.press("c")
                await pilot.pause(0.5)
            await pilot.pause(1.0)                              # a second of heating commands
            seen["rearmed"] = app.snap["controller"]["state"]
            seen["stop_after_rearm"] = app.snap["stop"]
            seen["panel"] = str(app.query_one("#status").render())
            await pilot.press("q")
        seen["result"] = app.return_value

    try:
        asyncio.run(drive())
    finally:
        end = session.stop()
        if sniff is not None:
            sniff.close()
    status, lines = command.conclude(session, app, end, seen.get("result"), None, 0.0)
    # the e-stop: the first command after the controller's FAULT status is 0/0, and so is
    # every later one (the bus order, seen by the sniffer)
    # armed with no set-point: at rest, the loop RUNNING, the rig's +-3 N kick played, and
    # no heat (docs/model.md, "At rest"): every command 0/0 until the set-point is typed
    rest = seen["before_setpoint"]
    assert not any(nm == "Reference" for _, nm, _v in rest)
    assert any(nm == "ControllerStatus" and v[2] == RUNNING for _, nm, v in rest), rest[-5:]
    rest_duties = [(v[3], v[4]) for _, nm, v in rest if nm == "HeaterCommand"]
    assert len(rest_duties) > 100 and set(rest_duties) == {(0.0, 0.0)}, set(rest_duties)
    i = ENC.signals.index("angle")
    kick = [(t, math.degrees(v[i])) for t, nm, v in rest if nm == "EncoderReport"]
    count = 360 / 65536
    assert max(abs(a) for _, a in kick) > 1.0                  # the kick was played ...
    assert all(abs(a) <= 3 * count for t, a in kick if t > kick[-1][0] - 0.1)   # ... and undone
    frames = seen["after_stop"]
    first = next(i for i, (_, nm, v) in enumerate(frames) if nm == "ControllerStatus" and v[2] == FAULT)
    duties = [(v[3], v[4]) for _, nm, v in frames[first:] if nm == "HeaterCommand"]
    assert duties and all(d == (0.0, 0.0) for d in duties), duties[:5]
    assert frames[first][2][3] == 11, frames[first]           # fault_code OPERATOR_STOP
    assert seen["stop"]["next_command"] == [0.0, 0.0] and seen["stop"]["heating_after"] == 0
    # the refusal, said once with what to do; after c and a no HEATING count anywhere
    assert len(seen["refusal"]) == 1 and "c (clear) first" in seen["refusal"][0], seen["refusal"]
    assert seen["rearmed"] == "RUNNING"
    assert seen["stop_after_rearm"]["heating_after"] == 0, seen["stop_after_rearm"]
    assert seen["stop_after_rearm"]["cleared_ms"] is not None
    assert "HEATING" not in seen["panel"] and "cleared" in seen["panel"], seen["panel"]
    assert any(ln.startswith("e-stop") and ln.endswith("heating while latched: 0") for ln in lines), lines
    # quit: held, exit 0, heaters off last, no process left
    assert seen["result"] == "quit"
    assert status == 0, lines
    assert lines[0].startswith("HELD"), lines
    assert end["final"]["duties"] == [0.0, 0.0]
    assert end["left"] == [] and children_of_this_process() == []
    assert all(not Path(f"/proc/{p}").exists() for p in session.pids())


class FakeSession:
    """What the app needs of a session, recording what it would send the bus agent."""
    died, unplayable, channel = [], None, "fake"

    def __init__(self):
        self.bench = str(benches.resolve("virtual_rig"))
        self.cfg = config.load(self.bench)
        self.sent = []

    def launch(self, status, on_ready, on_error):
        threading.Thread(target=on_ready).start()

    def send(self, op, **kw):
        self.sent.append((op, kw))
        return True

    def poll(self):
        return [], None, None


def test_every_key_acts_while_a_setpoint_is_typed_and_bad_setpoints_are_not_sent():
    """The set-point line is the app's own: space stops the heaters in the middle of
    typing (a focused Textual Input would have taken it as a blank)."""
    from hil.console.app import ConsoleApp
    s = FakeSession()
    app = ConsoleApp(s)

    async def drive():
        async with app.run_test() as pilot:
            await until(pilot, lambda: app.ready, 10, "ready")
            await pilot.press("s", "1", "space", "0", "5", "backspace", "enter")   # 10
            await pilot.press("s", "2", "0", "enter")                             # > 15: refused
            await pilot.press("s", "-", "3", ".", "5", "enter", "s", "enter")    # -3.5, then stop
            await pilot.press("s", "7", "escape", "a", "d", "c", "p", "q")
    asyncio.run(drive())
    stop = s.sent.pop(0)
    assert stop[0] == "stop" and abs(stop[1]["t_ns"] - time.monotonic_ns()) < 60e9
    assert s.sent == [("setpoint", {"deg": 10.0}), ("setpoint", {"deg": -3.5}),
                      ("setpoint", {"deg": None}), ("arm", {}), ("disarm", {}), ("clear", {}),
                      ("scenario", {})]
    assert app.return_value == "quit"


def test_an_exception_in_the_ui_ends_it_and_the_session_does_not_hold():
    from hil.console.app import ConsoleApp

    class Broken(FakeSession):
        controller = None
        calls = 0

        def poll(self):
            self.calls += 1
            if self.calls > 3:
                raise RuntimeError("a bug in the view")
            return [], None, None
    s = Broken()
    app = ConsoleApp(s)

    async def drive():
        async with app.run_test() as pilot:
            await pilot.pause(2)
    try:
        asyncio.run(drive())
    except RuntimeError:
        pass                                  # run_test re-raises the app's exception
    status, lines = command.conclude(s, app, {"left": []}, app.return_value, None, 0.0)
    assert status == 1 and lines[0].startswith("NOT HELD") and "UI failed" in lines[0], lines
