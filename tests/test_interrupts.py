"""Every command that runs a bench stops in order on SIGHUP as on SIGTERM: the verdict
``INTERRUPTED: ...`` first, exit status 128 + the signal, its outputs written, its run
directories removed, no process left.  And the end of a run: a rig that dies while it
is being stopped is said so in the verdict, with ``--json`` written all the same.

A terminal that closes sends SIGHUP to its whole foreground process group, so the
``run`` and plugin cases signal the group (each command here runs in a session of its
own); the others signal the command alone, as ``kill -HUP`` does.  The console's own
case is tests/test_console_exits.py (``test_the_terminal_closing_is_129_...``).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from tests.helpers.procs import children, live_in_group

ROOT = Path(__file__).resolve().parent.parent


class Command:
    """``sma-hil ARGS`` in a session of its own, its stdout and stderr collected as they
    come (so that a test acts on what it printed, not after a guessed sleep)."""

    def __init__(self, *args, cwd, env=None):
        self.p = subprocess.Popen([sys.executable, "-m", "hil", *map(str, args)], cwd=cwd,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  start_new_session=True, env=env)
        self.out, self.err = bytearray(), bytearray()
        self._threads = [threading.Thread(target=self._read, args=(f, buf), daemon=True)
                         for f, buf in ((self.p.stdout, self.out), (self.p.stderr, self.err))]
        for t in self._threads:
            t.start()

    @staticmethod
    def _read(f, buf):
        while chunk := os.read(f.fileno(), 4096):
            buf += chunk

    def wait_for(self, what, timeout_s: float = 90.0):
        """Until ``what()`` is true (the command still running)."""
        end = time.monotonic() + timeout_s
        while not what():
            assert self.p.poll() is None, (self.out + self.err).decode()[-2000:]
            assert time.monotonic() < end, (self.out + self.err).decode()[-2000:]
            time.sleep(0.05)

    def printed(self, text: str, stream: str = "err") -> bool:
        return text.encode() in (self.err if stream == "err" else self.out)

    def finish(self, timeout_s: float = 90.0) -> tuple[int, str, str]:
        try:
            rc = self.p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(self.p.pid, signal.SIGKILL)
            self.p.wait()
            pytest.fail(f"not ended within {timeout_s:g} s of the signal: "
                        + (self.out + self.err).decode()[-2000:])
        for t in self._threads:
            t.join(10)
        return rc, self.out.decode(), self.err.decode()


def none_left(pgid: int, within_s: float = 15.0) -> None:
    end = time.monotonic() + within_s
    while live_in_group(pgid) and time.monotonic() < end:
        time.sleep(0.1)
    assert not live_in_group(pgid), "processes left behind"


def cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_text().split("\0")
    except OSError:
        return []


def rig_child(pid: int) -> tuple[int, Path] | None:
    """A ``sma-hil rig`` child of ``pid`` and its run directory (--workdir)."""
    for c in children(pid):
        cmd = cmdline(c)
        if "rig" in cmd and "--workdir" in cmd:
            return c, Path(cmd[cmd.index("--workdir") + 1])
    return None


def interrupted(rc: int, out: str, err: str, sig, first: int = 0) -> None:
    assert rc == 128 + sig, (rc, out[-1500:], err[-1500:])
    assert out.splitlines()[first].startswith("INTERRUPTED: "), out[:1500]
    assert f"interrupted by {sig.name}" in out.splitlines()[first]
    assert "Traceback" not in err, err[-2000:]


def test_run_on_sighup_to_its_group_writes_everything_and_leaves_nothing(tmp_path):
    c = Command("run", "--duration", "30", "--json", "x.json", "--trace", "x.log", cwd=tmp_path)
    c.wait_for(lambda: c.printed("t =    1 s"))
    _, workdir = rig_child(c.p.pid)
    os.killpg(c.p.pid, signal.SIGHUP)                 # the terminal closing
    rc, out, err = c.finish()
    interrupted(rc, out, err, signal.SIGHUP)
    m = json.loads((tmp_path / "x.json").read_text())
    assert m["verdict"]["interrupted"] == "SIGHUP"
    assert "rig_first_fault" in m["rig"]              # the rig's own figures came back
    assert m["trace"]["frames_recorded"] == m["trace"]["frames_counted"] > 0
    assert not workdir.exists()
    none_left(c.p.pid)


@pytest.mark.parametrize("command", ["rig", "controller"])
def test_rig_and_controller_on_sighup(command, tmp_path):
    c = Command(command, "--json", "x.json", cwd=tmp_path)
    c.wait_for(lambda: c.printed("READY", "out"))
    time.sleep(0.5)
    os.kill(c.p.pid, signal.SIGHUP)
    rc, out, err = c.finish()
    interrupted(rc, out, err, signal.SIGHUP, first=1)  # the line after READY
    assert json.loads((tmp_path / "x.json").read_text())["verdict"]["interrupted"] == "SIGHUP"
    none_left(c.p.pid)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_latency_on_a_signal_says_so_writes_its_json_and_removes_its_run_directory(sig, tmp_path):
    c = Command("latency", "--seconds", "4", "--blocks", "4", "--json", "x.json", cwd=tmp_path)
    found = []
    c.wait_for(lambda: found.append(rig_child(c.p.pid)) or found[-1] is not None, 120)
    time.sleep(0.3)                                   # inside a block of the bridge
    os.kill(c.p.pid, sig)
    rc, out, err = c.finish()
    interrupted(rc, out, err, sig)
    m = json.loads((tmp_path / "x.json").read_text())
    assert m["verdict"]["interrupted"] == sig.name and m["blocks_run"] >= 1
    assert not found[-1][1].exists()
    none_left(c.p.pid)


def test_faults_on_sighup_prints_and_writes_the_rows_it_ran(tmp_path):
    c = Command("faults", "--json", "x.json", cwd=tmp_path)
    c.wait_for(lambda: any("rig" in cmdline(k) for k in children(c.p.pid)), 120)
    os.kill(c.p.pid, signal.SIGHUP)                   # during the first process row
    rc, out, err = c.finish(120)
    interrupted(rc, out, err, signal.SIGHUP)
    m = json.loads((tmp_path / "x.json").read_text())
    assert m["verdict"]["interrupted"] == "SIGHUP" and 19 <= len(m["rows"]) < 24
    none_left(c.p.pid, 30)


def test_campaign_on_sighup_writes_what_finished(tmp_path):
    pytest.importorskip("distributed", reason="the campaign extra (dask) is not installed")
    spec = tmp_path / "long.toml"
    spec.write_text(textwrap.dedent("""
        bench = "paper_setpoint"
        samples = 5000
        seed = 3
        set = ["scenario.duration_s=0.2"]
        [vary."thermal.cooling_rate_per_s"]
        dist = "normal"
        mean = 15.0
        sd = 1.5
        """))
    c = Command("campaign", spec, "--workers", "2", "--batch-size", "20", "--progress",
                "--parquet", "r.parquet", "--json", "r.json", cwd=tmp_path)
    import re
    c.wait_for(lambda: re.search(rb"[1-9]\d*/5000", bytes(c.err)), 120)
    os.kill(c.p.pid, signal.SIGHUP)
    rc, out, err = c.finish()
    assert rc == 129 and out.startswith("INTERRUPTED: campaign: interrupted by SIGHUP"), out
    from hil.campaign import results
    assert 0 < len(results.read(str(tmp_path / "r.parquet"))["index"]) < 5000
    assert json.loads((tmp_path / "r.json").read_text())["verdict"]["interrupted"] == "SIGHUP"
    none_left(c.p.pid)


def test_the_plugins_bench_ends_in_order_when_the_terminal_closes(tmp_path):
    (tmp_path / "test_user.py").write_text(textwrap.dedent("""
        import pathlib, time

        def test_long(sma_bench):
            sma_bench.wait_for("ControllerStatus.state", "RUNNING", timeout_s=30)
            pathlib.Path("running").write_text("")
            time.sleep(60)
        """))
    env = {**os.environ, "PYTHONPATH": ""}
    p = subprocess.Popen([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          "test_user.py"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True, env=env)
    try:
        end = time.monotonic() + 120
        while not (tmp_path / "running").exists():
            assert p.poll() is None and time.monotonic() < end
            time.sleep(0.1)
        _, workdir = rig_child(p.pid)                 # the bench's run directory
        assert len(live_in_group(p.pid)) >= 3         # pytest, its controller and its rig
        os.killpg(p.pid, signal.SIGHUP)
        p.wait(30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    none_left(p.pid)                                  # the bench's processes followed pytest
    assert not workdir.exists()


def test_a_rig_killed_while_it_is_being_stopped_is_the_verdict_and_json_is_written(tmp_path):
    """The end-of-run race, made certain: the rig is stopped (SIGSTOP) during the run,
    and killed once the run has asked it to stop (a SIGTERM pending on it), i.e. while it
    would be writing its results."""
    c = Command("run", "--duration", "4", "--json", "x.json", cwd=tmp_path)
    c.wait_for(lambda: c.printed("t =    1 s"))
    rig, workdir = rig_child(c.p.pid)
    os.kill(rig, signal.SIGSTOP)

    def term_pending():
        status = Path(f"/proc/{rig}/status").read_text()
        pending = [int(ln.split()[1], 16) for ln in status.splitlines()
                   if ln.startswith(("ShdPnd:", "SigPnd:"))]
        return any(m & (1 << (signal.SIGTERM - 1)) for m in pending)
    c.wait_for(term_pending, 60)
    os.kill(rig, signal.SIGKILL)
    rc, out, err = c.finish()
    assert rc == 1 and out.startswith("NOT HELD: closed loop in real time: the virtual rig "
                                      "died while stopping (killed by SIGKILL)"), out + err
    m = json.loads((tmp_path / "x.json").read_text())
    assert "killed by SIGKILL" in m["verdict"]["reasons"][0] and "Traceback" not in err
    assert not workdir.exists()
    none_left(c.p.pid)


def test_sigterm_while_the_trace_writer_starts_orphans_no_writer(tmp_path):
    c = Command("run", "--duration", "30", "--json", "x.json", "--trace", "x.blf", cwd=tmp_path)

    def writer():
        return next((k for k in children(c.p.pid) if "hil.outcome.trace" in cmdline(k)), None)
    c.wait_for(lambda: writer() is not None)
    os.kill(c.p.pid, signal.SIGTERM)                  # before the loop, maybe before READY
    rc, out, err = c.finish()
    interrupted(rc, out, err, signal.SIGTERM)
    none_left(c.p.pid)
    assert (tmp_path / "x.blf").exists() and json.loads((tmp_path / "x.json").read_text())
