"""``sma-hil latency``'s own parts, on a simulated clock (the command itself runs in
tests/test_realtime_e2e.py)."""
import pytest

from drivers.errors import ConfigError
from firmware_model import dbc_frames
from hil.benchmarks.latency import blocks_for


def test_the_latency_command_times_only_the_commands_send():
    from hil.benchmarks.latency import _time_the_command_send
    from hil.measure.timing_stats import LatencyRecorder
    from hil.runtime.clock import SimClock

    clock, calls = SimClock(), []

    class Node:
        def transmit(self, fid, data):
            calls.append(fid)
            clock.advance(30_000 if fid == dbc_frames.HeaterCommand_ID else 5_000)
            return fid != 0x150

        def finish(self, now_ns):
            calls.append("finish")

    node = Node()
    rec = LatencyRecorder()
    _time_the_command_send(node, clock, rec)
    assert node.transmit(dbc_frames.HeaterCommand_ID, b"x") is True
    assert node.transmit(0x150, b"y") is False                 # results pass through
    assert rec.count == 0                       # recorded by the tick's finish, not on the way
    node.finish(0)
    node.finish(0)                              # a tick without a command records nothing
    assert calls == [dbc_frames.HeaterCommand_ID, 0x150, "finish", "finish"]
    assert rec.count == 1 and rec.summary()["max_us"] == 30.0


@pytest.mark.parametrize("seconds, blocks", [(5.0, 20), (0.5, 2), (0.3, 1), (2.6, 10),
                                             (0.37, 1), (0.375, 2), (60.0, 240)])
def test_the_default_is_four_blocks_of_the_bridge_per_second(seconds, blocks):
    assert blocks_for(seconds, None) == blocks


def test_blocks_asked_for_are_kept_unless_shorter_than_the_minimum():
    assert blocks_for(0.6, 2) == 2 and blocks_for(1.0, 10) == 10
    with pytest.raises(ConfigError, match="at most 10 for --seconds 1"):
        blocks_for(1.0, 11)


@pytest.mark.parametrize("interval, said", [([1.1, 1.25], "below the goal"),
                                            ([1.1, 1.3], "below the goal"),
                                            ([1.2, 1.4], "across the goal: undecided"),
                                            ([1.31, 1.5], "above the goal"),
                                            (None, "one block a side: no interval")])
def test_the_printout_says_what_the_interval_decides(interval, said):
    from hil.benchmarks.latency import GOAL_RATIO_P50, _against_goal
    assert GOAL_RATIO_P50 == 1.3
    assert _against_goal(interval) == said


def test_many_blocks_are_printed_as_their_range_and_quartiles():
    from hil.benchmarks.latency import _by_block
    few = [{"p50_us": v} for v in (100.0, 200.0, 150.0)]
    assert _by_block(few) == "p50 by block 100 / 200 / 150"
    many = [{"p50_us": float(v)} for v in range(100, 121)]          # 21 blocks
    assert _by_block(many) == "p50 of its 21 blocks 100 to 120, quartiles 105 / 110 / 115"
