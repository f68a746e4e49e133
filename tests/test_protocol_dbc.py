"""The packaged DBC says what the issue and docs/protocol.md promise, and bad DBCs are refused."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.errors import ConfigError
from drivers.protocol import load_protocol

P = load_protocol()
DBC = Path(P.path)


def test_messages_ids_cycle_times_and_data_ids():
    table = {n: (c.frame_id, c.length, c.cycle_time_ms, c.e2e.data_id, c.timeout_ms)
             for n, c in P.messages.items()}
    assert table == {
        "EncoderReport": (0x110, 8, 1, 0x1A, 10),
        "HeaterCommand": (0x120, 8, 1, 0x2B, 20),
        "RigStatus": (0x140, 8, 10, 0x3C, 50),
        "ControllerStatus": (0x150, 4, 10, 0x4D, 50),
        "Reference": (0x160, 8, 10, 0x5E, 100),
        "OperatorCommand": (0x170, 4, None, 0x6F, None),     # an event message: no cycle
    }
    senders = {n: c.message.senders for n, c in P.messages.items()}
    assert senders["EncoderReport"] == ["Rig"] and senders["HeaterCommand"] == ["Controller"]


def test_comments_state_the_same_data_id_as_the_attribute():
    # cantools dump shows comments, not custom attributes: they must not drift apart.
    for c in P.messages.values():
        assert f"DataID 0x{c.e2e.data_id:02X}" in c.message.comment, c.name


def test_physical_ranges_and_resolutions_meet_the_requirements():
    enc = {s.name: s for s in P.codec("EncoderReport").layouts}
    assert enc["angle"].scale <= 1 / 65536 and enc["angle"].minimum <= -0.6 <= 0.6 <= enc["angle"].maximum
    # N2 = "rig" of the benches is about 414 rad/s (docs/model.md): the report must carry it
    assert enc["rate"].minimum <= -450 and enc["rate"].maximum >= 450
    assert enc["rate"].scale <= 0.02       # below the encoder's own step, one count per 1 ms tick (0.096 rad/s)
    cmd = {s.name: s for s in P.codec("HeaterCommand").layouts}
    assert (cmd["duty_pos"].minimum, cmd["duty_pos"].maximum) == (0, 1) == \
           (cmd["duty_neg"].minimum, cmd["duty_neg"].maximum)
    assert cmd["echo"].length == 8 == enc["seq"].length  # echo can carry any seq
    rig = {s.name: s for s in P.codec("RigStatus").layouts}
    assert (rig["temp_pos"].minimum, rig["temp_pos"].maximum) == (0, 250)
    assert P.codec("ControllerStatus").layouts[2].choices == {
        0: "BOOT", 1: "IDLE", 2: "ARMED", 3: "RUNNING", 4: "FAULT"}


def test_cantools_dump_shows_every_message():
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", str(DBC)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stderr == ""
    for c in P.messages.values():
        cycle = c.cycle_time_ms or "-"          # "-": an event message
        assert re.search(rf"Name:\s+{c.name}\n\s+Id:\s+0x{c.frame_id:x}\n\s+Length:\s+"
                         rf"{c.length} bytes\n\s+Cycle time:\s+{cycle} ms", out.stdout)


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = DBC.read_text()
    assert old in text
    path = tmp_path / "variant.dbc"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old, new, key, problem", [
    ('BA_ "E2EProfile" BO_ 336 "P02";', "", "BO_ ControllerStatus", "E2E protected"),
    (' SG_ counter : 8|4@1+ (1,0) [0|15] "" Controller\n SG_ seq',
     ' SG_ counter : 8|8@1+ (1,0) [0|255] "" Controller\n SG_ seq',
     "BO_ EncoderReport", r"crc \(bits 0..7\) then counter \(bits 8..11\)"),
    ('BA_ "E2EDataID" BO_ 352 94;', 'BA_ "E2EDataID" BO_ 352 26;', "BO_ Reference",
     "already used by EncoderReport"),
    ('BA_ "GenMsgCycleTime" BO_ 320 10;', "", "BO_ RigStatus", "GenMsgCycleTime missing"),
    ('BA_ "GenMsgSendType" BO_ 368 1;', 'BA_ "GenMsgSendType" BO_ 368 1;\n'
     'BA_ "GenMsgCycleTime" BO_ 368 10;', "BO_ OperatorCommand", "on an event message"),
    ('VAL_ 352 mode 0 "ANGLE" 1 "ANGLE_RATE" ;', 'VAL_ 352 mode 0 "ANGLE" 9 "X" ;',
     "BO_ Reference.mode", r"value table entries \[9\] lie outside"),
])
def test_bad_dbc_is_a_config_error_naming_message_and_rule(tmp_path, old, new, key, problem):
    path = _variant(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load_protocol(path)
    assert info.value.path == str(path)
    assert info.value.key == key and re.search(problem, info.value.problem)


def test_missing_or_unparsable_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot load"):
        load_protocol(tmp_path / "nope.dbc")
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a dbc")
    with pytest.raises(ConfigError, match="cannot load"):
        load_protocol(bad)


def test_each_load_is_independent():
    a, b = load_protocol(), load_protocol()
    a.sender("EncoderReport").encode((0, 0.0, 0.0))
    assert a.codec("EncoderReport") is not b.codec("EncoderReport")
    with pytest.raises(KeyError, match="known: EncoderReport, HeaterCommand"):
        a.codec("Encoder")
