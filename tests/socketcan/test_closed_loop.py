"""The closed loop on vcan0 through the kernel's CAN stack, and what can-utils see of it.

One run (module fixture): the controller bridge and the virtual rig as separate processes
on vcan0, ``candump -L`` capturing every frame, the controller's own ``--trace``.  The
tests then check the loop's result, that the capture decodes with the project's DBC
through tools the project did not write (``cantools decode``, ``can.LogReader``,
cantools' AUTOSAR CRC), and that its frame counts match the project's counters.
"""
from __future__ import annotations

import argparse
import io
import re
import sys
from collections import Counter

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc

from drivers.protocol import load_protocol
from ._vcan import DBC, MARKER_ID_TEXT, ClosedLoop, dbc, read_log, record, workdir, write_bench

pytestmark = pytest.mark.socketcan

PROTO = load_protocol()
RIG_IDS = {PROTO.codec(n).frame_id for n in ("EncoderReport", "RigStatus")}
CTL_IDS = {PROTO.codec(n).frame_id for n in ("HeaterCommand", "ControllerStatus")}


@pytest.fixture(scope="module")
def loop(vcan, tmp_path_factory) -> ClosedLoop:
    work = workdir(tmp_path_factory, "closed-loop")
    return ClosedLoop(vcan, work, write_bench(work / "bench.toml", vcan)).run()


def test_the_closed_loop_on_vcan0_reaches_the_setpoint(loop):
    record("closed_loop_vcan0", loop.figures())
    t, c, r = loop.ctl["tracking"], loop.ctl["controller"], loop.rig
    assert t["rise_time_s"] is not None and t["rise_time_s"] < 2.5, loop.health()
    assert t["steady_state_error_deg"] < 1.0, loop.health()     # 7 % of the step
    assert c["controller_first_fault"] == "NONE" and c["frames_rejected"] == 0, c
    # the controller's shutdown disarms the rig (ControllerStatus IDLE): nothing latched
    assert r["rig_first_fault"] == "NONE" and r["rig_state"] in ("DISARMED", "ARMED"), r
    assert r["command_timeouts"] == 0 and r["heater_on_while_not_armed"] == 0, r
    assert r["frames_rejected"] == 0 and r["commands_applied"] >= 0.8 * c["firmware_steps"], r
    # every firmware step answered a fresh report; most periods had one
    assert c["firmware_steps"] >= 0.8 * loop.ctl["loop"]["ticks"], (c, loop.ctl["loop"])


def cantools_decode(text: str, capsys) -> str:
    """``cantools decode --single-line DBC < text``: the command's own parser and code,
    run in this process (a second Python start-up costs ~20 s under emulation)."""
    from cantools.subparsers import decode
    parser = argparse.ArgumentParser(prog="cantools")
    decode.add_subparser(parser.add_subparsers(dest="subcommand", required=True))
    args = parser.parse_args(["decode", "--single-line", str(DBC)])
    capsys.readouterr()
    stdin, sys.stdin = sys.stdin, io.StringIO(text)
    try:
        args.func(args)
    finally:
        sys.stdin = stdin
    return capsys.readouterr().out


def test_a_candump_capture_decodes_with_the_dbc_through_cantools_decode(loop, capsys):
    out = cantools_decode((loop.work / "candump.log").read_text(), capsys)
    lines = [ln for ln in out.splitlines() if ln.strip() and MARKER_ID_TEXT not in ln]
    names = Counter()
    for ln in lines:
        m = re.search(r" :: (\w+)\(", ln)
        assert m, f"cantools could not decode: {ln}"
        names[m.group(1)] += 1
    db = dbc()
    by_id = Counter(m.arbitration_id for m in loop.frames)
    assert names == {db.get_message_by_frame_id(i).name: n for i, n in by_id.items()}
    assert set(by_id) == RIG_IDS | CTL_IDS


def test_every_captured_frame_passes_e2e_and_cantools_computes_the_same_crc(loop):
    dispatcher = PROTO.dispatcher(counter_tolerance=0)      # nothing may be missing
    for m in loop.frames:
        codec = PROTO.by_id(m.arbitration_id)
        assert compute_profile2_crc(bytes(m.data), codec.e2e.data_id) == m.data[0], m
        dispatcher.dispatch(m)                                # raises on any E2E error
    counts = dispatcher.counts
    assert counts.ok == len(loop.frames) and counts.lost == 0, counts


def test_capture_counts_match_the_project_counters(loop):
    by_id = Counter(m.arbitration_id for m in loop.frames)
    c, r = loop.ctl["controller"], loop.rig
    assert sum(by_id[i] for i in CTL_IDS) == c["frames_sent"]
    assert sum(by_id[i] for i in RIG_IDS) == r["frames_sent"]
    assert len(loop.frames) + loop.markers_sent == loop.vcan_frames     # the kernel's count


def test_the_controller_trace_matches_the_capture_frame_for_frame(loop):
    trace = read_log(loop.work / "trace.log")
    tr = loop.ctl["trace"]
    assert tr["frames_recorded"] == tr["frames_counted"] == len(trace)

    def seq(frames, ids):
        return [(m.arbitration_id, bytes(m.data)) for m in frames if m.arbitration_id in ids]
    assert seq(trace, CTL_IDS) == seq(loop.frames, CTL_IDS)      # all it sent, in order
    heard, sent_by_rig = seq(trace, RIG_IDS), seq(loop.frames, RIG_IDS)
    c = loop.ctl["controller"]
    assert len(heard) == c["frames_received"] >= c["firmware_steps"]
    # the rig started after the controller: the controller heard the rig from its first
    # frame until it stopped listening
    assert heard == sent_by_rig[:len(heard)]

