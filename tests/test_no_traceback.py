"""No traceback on any path: every command driven through its failure paths (the rig child
dying before its first report or during the run, an empty series, outputs that cannot be
written before the run or fail after it) says what happened on its first line (a verdict,
or for bad input one line on stderr, exit 2) and never prints a traceback."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.helpers.procs import children

pytestmark = pytest.mark.slow

VERDICT = re.compile(r"^(HELD|NOT HELD|INTERRUPTED): \S")


def hil(*args, cwd, timeout=180):
    return subprocess.run([sys.executable, "-m", "hil", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def clean(r) -> str:
    text = r.stdout + r.stderr
    assert "Traceback" not in text, text
    return text


def first_line_is_a_verdict(r) -> str:
    clean(r)
    line = r.stdout.splitlines()[0] if r.stdout else ""
    assert VERDICT.match(line), r.stdout[:500] + r.stderr[-1500:]
    return line


def kill_the_rig(args, cwd, running: bool):
    """``sma-hil ARGS`` with its rig child SIGKILLed as soon as it appears, or (``running``)
    once the loop has run a second (its progress line, so not a guessed sleep)."""
    p = subprocess.Popen([sys.executable, "-m", "hil", *map(str, args)], cwd=cwd,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    err = bytearray()

    def read():
        while chunk := p.stderr.read1(4096):
            err.extend(chunk)
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline, rig = time.monotonic() + 60, None
    while time.monotonic() < deadline and p.poll() is None:
        if rig is None:
            for c in children(p.pid):
                try:
                    argv = Path(f"/proc/{c}/cmdline").read_text().split("\0")
                except OSError:
                    continue
                if argv[1:4] == ["-m", "hil", "rig"]:
                    rig = c
        if rig is not None and (not running or b"t =    1 s" in err):
            break
        time.sleep(0.002)
    assert rig is not None, "the rig child never appeared"
    os.kill(rig, signal.SIGKILL)
    out = p.stdout.read()
    p.wait(120)
    reader.join(10)
    return subprocess.CompletedProcess(args, p.returncode, out.decode(), err.decode())


@pytest.mark.parametrize("running,when", [(False, "while starting"), (True, "")])
def test_run_whose_rig_dies_says_so_first_and_writes_every_output(tmp_path, running, when):
    """Killed at once, the controller has an empty series: the outputs are still written
    (the figure of an empty series is the plot writers' part: hil/outcome/plot.py)."""
    r = kill_the_rig(["run", "paper_setpoint", "--duration", "5", "--json", "r.json",
                      "--plot", "r.png", "--trace", "r.blf"], tmp_path, running)
    line = first_line_is_a_verdict(r)
    assert r.returncode == 1 and line.startswith("NOT HELD: closed loop in real time: the "
                                                 f"virtual rig died {when}".rstrip()), line
    assert "killed by SIGKILL" in line and r.stdout.count("killed by SIGKILL") == 1
    assert "rig: external" not in r.stdout
    m = json.loads((tmp_path / "r.json").read_text())
    assert m["verdict"]["held"] is False and m["rig_process"] == "died"
    for f in ("r.json", "r.blf", "r.png"):
        assert (tmp_path / f).stat().st_size > 0, (f, r.stderr)


def test_latency_whose_rig_dies_says_so_first(tmp_path):
    r = kill_the_rig(["latency", "--seconds", "0.8", "--json", "l.json", "--plot", "l.png"],
                     tmp_path, False)
    line = first_line_is_a_verdict(r)
    assert r.returncode == 1 and "rig" in line and "killed by SIGKILL" in line, line
    assert json.loads((tmp_path / "l.json").read_text())["verdict"]["held"] is False
    assert (tmp_path / "l.png").stat().st_size > 0, r.stderr


def test_the_shortest_run_and_sim_write_every_output(tmp_path):
    r = hil("sim", "paper_setpoint", "--duration", "1e-6", "--json", "s.json", "--csv", "s.csv",
            "--plot", "s.png", cwd=tmp_path)
    assert first_line_is_a_verdict(r).startswith("HELD") and r.returncode == 0, r.stderr
    for f in ("s.json", "s.csv", "s.png"):
        assert (tmp_path / f).stat().st_size > 0, (f, r.stderr)


# A disk that fills while the command runs: every path passed the checks made before any
# work, and the one write to full.json fails as a full disk fails it (ENOSPC, at the
# commit of the atomic writer: its fsync and rename), in the command's own process.
FULL_DISK = r"""
import errno, os, sys
from hil.outcome import outputs
commit = outputs.AtomicFile.commit
def full(self):
    if os.path.basename(self.path) == "full.json":
        self.abort()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return commit(self)
outputs.AtomicFile.commit = full
from hil.app.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("argv", [
    ["sim", "paper_setpoint", "--duration", "0.05", "--json", "full.json"],
    ["run", "paper_setpoint", "--duration", "0.2", "--json", "full.json"],
    ["identify", "$DATA", "--temp-col", "temperature_C", "--output-col", "strain",
     "--temp-unit", "C", "--ambient-C", "20", "-o", "w.csv", "--json", "full.json"],
    ["campaign", "paper_10k", "--samples", "2", "--workers", "1", "--no-progress",
     "--json", "full.json"],
])
def test_an_output_that_fails_after_the_verdict_costs_one_line(tmp_path, argv):
    """The paths pass the checks made before any work; writing then fails (the disk
    filled during the run): the verdict is out already, the other outputs written, one
    line names the one that failed, exit 1, and no half file is left."""
    from hil.bench import benches
    argv = [str(benches.where("data", "flexinol_50MPa_isobaric")) if a == "$DATA" else a
            for a in argv]
    r = subprocess.run([sys.executable, "-c", FULL_DISK, *argv], cwd=tmp_path,
                       capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
    first_line_is_a_verdict(r)
    failed = [ln for ln in r.stderr.splitlines() if "not written" in ln]
    assert r.returncode == 1 and failed == [
        "sma-hil: --json full.json: not written: OSError: [Errno 28] No space left on device"], \
        r.stderr
    assert not (tmp_path / "full.json").exists() and not list(tmp_path.glob(".*full.json*"))
    if argv[0] == "identify":
        assert (tmp_path / "w.csv").stat().st_size > 0           # the others still written
    if argv[0] == "campaign":
        assert (tmp_path / "paper_10k.parquet").stat().st_size > 0


BAD = "no/such/dir/out"


@pytest.mark.parametrize("argv", [
    ["sim", "--json", f"{BAD}.json"], ["sim", "--csv", f"{BAD}.csv"], ["sim", "--plot", f"{BAD}.png"],
    ["sim", "--plot", "out.nope"],
    ["run", "--json", f"{BAD}.json"], ["run", "--plot", f"{BAD}.png"], ["run", "--trace", f"{BAD}.blf"],
    ["run", "--trace", "."],
    ["rig", "--json", f"{BAD}.json"], ["rig", "--series", f"{BAD}.npz"],
    ["controller", "--json", f"{BAD}.json"],
    ["latency", "--json", f"{BAD}.json"], ["latency", "--plot", f"{BAD}.png"],
    ["faults", "--json", f"{BAD}.json"],
    ["compare", "paper_setpoint", "--json", f"{BAD}.json"],
    ["compare", "paper_setpoint", "--plots", "afile.txt"],
    ["bench-plant", "--json", f"{BAD}.json"],
    ["identify", "$DATA", "--temp-col", "temperature_C", "--output-col", "strain",
     "--temp-unit", "C", "--ambient-C", "20", "-o", f"{BAD}.csv"],
    ["identify", "$DATA", "--temp-col", "temperature_C", "--output-col", "strain",
     "--temp-unit", "C", "--ambient-C", "20", "--plot", f"{BAD}.png"],
    ["identify-thermal", "$DATA", "--time-col", "t", "--power-col", "p", "--temp-col", "T",
     "--temp-unit", "C", "--ambient-C", "20", "--json", f"{BAD}.json"],
    ["campaign", "paper_10k", "--parquet", f"{BAD}.parquet"],
    ["campaign", "paper_10k", "--plots", "afile.txt"],
    ["console", "--record-dir", "no/such/dir"],
    ["benches", "--copy", "paper_setpoint", f"{BAD}.toml"],
])
def test_an_output_that_cannot_be_written_is_refused_before_any_work(tmp_path, argv):
    from hil.bench import benches
    (tmp_path / "afile.txt").write_text("x")
    argv = [str(benches.where("data", "flexinol_50MPa_isobaric")) if a == "$DATA" else a
            for a in argv]
    t0 = time.monotonic()
    r = hil(*argv, cwd=tmp_path, timeout=60)
    clean(r)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and r.stdout == "" and len(lines) == 1, r.stdout + r.stderr
    assert time.monotonic() - t0 < 30            # before any work: no run, no campaign
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile.txt"]
