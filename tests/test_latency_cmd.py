"""``sma-hil latency``'s own parts, on a simulated clock (the command itself runs in
tests/test_realtime_e2e.py)."""
from firmware_model import dbc_frames


def test_the_latency_command_times_only_the_commands_send():
    from hil.app.latency import _time_the_command_send
    from hil.runtime.clock import SimClock

    clock, calls = SimClock(), []

    class Node:
        def transmit(self, fid, data):
            calls.append(fid)
            clock.advance(30_000 if fid == dbc_frames.HeaterCommand_ID else 5_000)
            return fid != 0x150

    node = Node()
    rec = _time_the_command_send(node, clock)
    assert node.transmit(dbc_frames.HeaterCommand_ID, b"x") is True
    assert node.transmit(0x150, b"y") is False                 # results pass through
    assert calls == [dbc_frames.HeaterCommand_ID, 0x150]
    assert rec.count == 1 and rec.summary()["max_us"] == 30.0
