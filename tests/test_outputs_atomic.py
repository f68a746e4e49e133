"""Outputs appear whole or not at all (hil.outcome.outputs): a writer killed in the middle
leaves the old file, a trace whose run was killed is still completed and renamed, a
replaced file keeps its mode and is never written through a hard link."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can

ROOT = Path(__file__).resolve().parent.parent


def _child(code: str) -> int:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT,
                          timeout=60).returncode


def test_a_writer_killed_in_the_middle_leaves_the_old_file(tmp_path):
    out = tmp_path / "out.json"
    out.write_text('{"old": true}\n')
    rc = _child(f"""
        import os
        from hil.outcome.outputs import replacing
        with replacing({str(out)!r}) as f:
            f.write('{{"new": ' + "1" * 100000)
            f.flush()
            os.kill(os.getpid(), 9)
        """)
    assert rc == -9
    assert out.read_text() == '{"old": true}\n'
    left = [p.name for p in tmp_path.iterdir() if p.name != "out.json"]
    assert all(n.startswith(".sma-hil-") and n.endswith(".tmp") for n in left)


def test_the_trace_of_a_killed_run_is_completed_and_renamed(tmp_path):
    path = tmp_path / "t.blf"
    rc = _child(f"""
        import os, time, can
        from hil.outcome.trace import Trace
        t = Trace({str(path)!r}, channel="bench-1-abcdef12")
        for k in range(100):
            t(can.Message(arbitration_id=0x110, data=bytes([k % 256]), is_extended_id=False))
        time.sleep(0.2)
        os.kill(os.getpid(), 9)          # the run dies: its writer sees the pipe close
        """)
    assert rc == -9
    end = time.monotonic() + 20
    while not path.exists() and time.monotonic() < end:
        time.sleep(0.05)
    assert len(list(can.LogReader(str(path)))) == 100
    assert [p.name for p in tmp_path.iterdir()] == ["t.blf"]


def test_a_replaced_file_keeps_its_mode_and_its_other_links_keep_the_old_data(tmp_path):
    from hil.outcome.outputs import replacing
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text("old\n")
    os.chmod(a, 0o640)
    os.link(a, b)
    with replacing(str(a)) as f:
        f.write("new\n")
    assert a.read_text() == "new\n" and b.read_text() == "old\n"
    assert (a.stat().st_mode & 0o777) == 0o640


def test_a_link_of_ones_own_in_ones_own_directory_is_followed(tmp_path):
    from hil.outcome.outputs import check, replacing
    (tmp_path / "results").mkdir()
    link = tmp_path / "latest.json"
    link.symlink_to("results/run1.json")
    assert check("--json", str(link), "json")
    with replacing(str(link)) as f:
        f.write("{}\n")
    assert link.is_symlink() and (tmp_path / "results" / "run1.json").read_text() == "{}\n"
