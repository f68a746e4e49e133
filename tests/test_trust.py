"""Runs that can be trusted, tried as a new user would: from a directory outside the
checkout, exit statuses that mean what they say, bad input refused before any work,
and no process or directory left behind whatever happens to the run."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.helpers.procs import children, running
from tests.helpers.stalls import rerun_on_stall

ROOT = Path(__file__).resolve().parent.parent


def sma(*args, cwd, **kw):
    return subprocess.run([sys.executable, "-m", "hil", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=kw.pop("timeout", 120), **kw)


def popen(*args, cwd):
    return subprocess.Popen([sys.executable, "-m", "hil", *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


class Running:
    """``sma-hil run`` as a child whose stderr is collected as it comes, so that a test
    acts once the loop runs (its first progress line), not after a guessed sleep: on a
    loaded machine start-up alone can take longer than the sleep did."""

    def __init__(self, *args, cwd):
        self.p = popen("run", *args, cwd=cwd)
        self.err = bytearray()
        fd = self.p.stderr.fileno()
        self._reader = threading.Thread(target=self._read, args=(fd,), daemon=True)
        self._reader.start()

    def _read(self, fd):
        while chunk := os.read(fd, 4096):
            self.err += chunk

    def wait_running(self, timeout_s: float = 60.0) -> None:
        end = time.monotonic() + timeout_s
        while b"t =    1 s" not in self.err:
            assert self.p.poll() is None and time.monotonic() < end, bytes(self.err)
            time.sleep(0.05)

    def finish(self, timeout_s: float = 30.0) -> tuple[str, str]:
        out = self.p.stdout.read()
        self.p.wait(timeout_s)
        self._reader.join(timeout_s)
        return out, self.err.decode()


def test_the_default_run_holds_from_an_empty_directory_and_says_so_briefly(tmp_path):
    r = rerun_on_stall(lambda: sma("run", "--duration", "0.5", "--json", "ok.json",
                                   cwd=tmp_path), tmp_path / "ok.json", "run from an empty directory")
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("HELD") and len(lines) <= 40, r.stdout
    m = json.loads((tmp_path / "ok.json").read_text())
    assert m["verdict"]["held"] is True
    assert m["controller"]["controller_state"] in ("IDLE", "RUNNING")     # names, not numbers
    assert "Traceback" not in r.stderr


def test_a_fault_fails_the_run_unless_it_is_the_one_expected(tmp_path):
    r = sma("run", "--duration", "0.6", "--fault", "burst_drop@0.2+0.03", cwd=tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert r.stdout.splitlines()[0].startswith("NOT HELD") and "ENCODER_TIMEOUT" in r.stdout
    r = sma("run", "--duration", "0.6", "--fault", "burst_drop@0.2+0.03",
            "--expect-fault", "ENCODER_TIMEOUT", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    r = sma("run", "--duration", "0.6", "--fault", "burst_drop@0.2+0.03",
            "--expect-fault", "rig:CMD_TIMEOUT", cwd=tmp_path)
    assert r.returncode == 1 and "expected rig:CMD_TIMEOUT only" in r.stdout


@pytest.mark.parametrize("args,what", [
    (("run", "--duration", "-1"), "--duration"),
    (("run", "--duration", "nan"), "--duration"),
    (("run", "--duration", "inf"), "--duration"),
    (("sim", "--duration", "1e9"), "--duration"),
    (("sim", "--set", "scenario.duration_s=1e7"), "scenario.duration_s"),
    (("run", "--json", "/nonexistent-dir/x.json"), "does not exist"),
    (("run", "--plot", "x.xyz"), "'.xyz' not allowed"),
    (("run", "--trace", "t.xyz"), "'.xyz' not allowed"),
    (("run", "--trace", "."), "is a directory"),
    (("sim", "--csv", "/nonexistent-dir/s.csv"), "does not exist"),
    (("latency", "--seconds", "0"), "--seconds"),
    (("bench-plant", "--steps", "0"), "--steps"),
    (("run", "no_such_bench"), "not a packaged bench"),
    (("run", "--expect-fault", "NOPE"), "unknown fault"),
    (("run", "--rig-wait-s", "-3"), "--rig-wait-s"),
    (("run", "--set", "controller.U=inf"), "controller.U"),
    (("run", "--set", "scenario.disturbance=[[0.1, 0.2, nan]]"), "scenario.disturbance[0]"),
    (("run", "--set", "scenario.disturbance=[[0.1, 0.2, 1e6]]"), "|force_N| <= 10 x"),
    (("run", "--set", "rig.rate_Hz=500"), "rig.rate_Hz"),
    (("run", "--frobnicate"), "sma-hil run: error: unrecognized arguments: --frobnicate (see sma-hil run --help)"),
])
def test_bad_input_is_one_line_and_exit_2_before_any_work(tmp_path, args, what):
    t0 = time.monotonic()
    r = sma(*args, cwd=tmp_path)
    assert r.returncode == 2, r.stdout + r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and what in r.stderr, r.stderr
    assert r.stdout == "" and time.monotonic() - t0 < 3.0
    assert not list(tmp_path.iterdir())           # nothing written


def test_weights_out_of_bounds_name_the_key_that_exists(tmp_path):
    import numpy as np
    from hil.bench import benches
    text = Path(benches.resolve("paper_setpoint")).read_text()
    np.savetxt(tmp_path / "w.csv", np.triu(np.full((20, 20), 1e300)), delimiter=",")
    bench = tmp_path / "b.toml"
    bench.write_text(text.replace('weights = "gaussian"', 'weights = "w.csv"'))
    r = sma("sim", bench, cwd=tmp_path)
    assert r.returncode == 2 and "hysteresis.weights:" in r.stderr and "sum" in r.stderr, r.stderr


def test_a_supervisor_fault_offline_fails_the_sim_unless_expected(tmp_path):
    # N2 far below the start-up transient: the supervisor latches OUT_OF_RANGE
    r = sma("sim", "--set", "controller.max_rate_deg_s=100", cwd=tmp_path)
    assert r.returncode == 1 and r.stdout.startswith("NOT HELD") and "OUT_OF_RANGE" in r.stdout
    r = sma("sim", "--set", "controller.max_rate_deg_s=100", "--expect-fault", "OUT_OF_RANGE",
            cwd=tmp_path)
    assert r.returncode == 0, r.stdout


def test_the_help_imports_nothing_heavy():
    code = ("import sys; from hil.app import cli; cli.build_parser(); "
            "print(sorted(m for m in ('numba', 'numpy', 'matplotlib', 'scipy') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.strip() == "[]", r.stdout + r.stderr


def test_benches_are_listed_and_found_by_name_from_anywhere(tmp_path):
    r = sma("benches", cwd=tmp_path)
    assert r.returncode == 0 and "paper_setpoint" in r.stdout and "virtual_rig" in r.stdout
    r = sma("sim", "paper_sine_10hz", "--duration", "0.05", cwd=tmp_path)
    assert r.returncode == 0, r.stderr


def test_an_external_rig_that_never_answers_is_given_up_on(tmp_path):
    t0 = time.monotonic()
    r = sma("run", "--external-rig", "--rig-wait-s", "1", "--json", "x.json",
            "--set", "bus.interface=virtual", "--set", 'bus.channel="nobody-here"',
            "--set", "bus.kwargs={}", cwd=tmp_path)
    assert r.returncode == 1 and time.monotonic() - t0 < 20
    assert "waiting up to 1 s" in r.stderr and "no encoder report within 1 s" in r.stdout
    assert json.loads((tmp_path / "x.json").read_text())["verdict"]["held"] is False


@pytest.mark.parametrize("sig,status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_says_so_writes_its_outputs_and_exits_128_plus_the_signal(
        tmp_path, sig, status):
    p = popen("run", "--duration", "30", "--json", "x.json", cwd=tmp_path)
    time.sleep(3.0)
    p.send_signal(sig)
    out, err = p.communicate(timeout=30)
    assert p.returncode == status, out + err
    assert out.startswith("INTERRUPTED") and "Traceback" not in err
    assert json.loads((tmp_path / "x.json").read_text())["verdict"]["interrupted"] == sig.name


def test_an_interrupt_before_the_first_report_is_clean(tmp_path):
    p = popen("run", "--external-rig", "--rig-wait-s", "60", "--json", "x.json",
              "--set", "bus.interface=virtual", "--set", 'bus.channel="nobody-here"',
              "--set", "bus.kwargs={}", cwd=tmp_path)
    time.sleep(2.0)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130 and "Traceback" not in err, err
    assert (tmp_path / "x.json").exists()


def test_a_killed_run_leaves_no_rig_and_no_directory(tmp_path):
    r = Running("--duration", "30", cwd=tmp_path)
    r.wait_running()
    (rig,) = children(r.p.pid)
    cmd = Path(f"/proc/{rig}/cmdline").read_text().split("\0")
    workdir = Path(cmd[cmd.index("--workdir") + 1])       # this run's own directory
    assert workdir.is_dir()
    r.p.send_signal(signal.SIGKILL)
    r.p.wait(10)
    time.sleep(2.0)
    assert not running(rig)
    assert not workdir.exists()


def test_a_killed_rig_ends_the_run_within_two_seconds_with_its_results(tmp_path):
    r = Running("--duration", "30", "--json", "x.json", cwd=tmp_path)
    r.wait_running()
    (rig,) = children(r.p.pid)
    os.kill(rig, signal.SIGKILL)
    t0 = time.monotonic()
    out, err = r.finish()
    assert time.monotonic() - t0 < 2.0 and r.p.returncode == 1, out + err
    m = json.loads((tmp_path / "x.json").read_text())
    assert "virtual rig died (killed by SIGKILL)" in m["verdict"]["reasons"][0]


def test_a_rig_killed_while_starting_still_ends_in_a_verdict(tmp_path):
    r = Running("--duration", "30", "--json", "x.json", cwd=tmp_path)
    end = time.monotonic() + 60
    while not (kids := children(r.p.pid)):
        assert time.monotonic() < end and r.p.poll() is None, bytes(r.err)
        time.sleep(0.01)
    os.kill(kids[0], signal.SIGKILL)      # before its READY: it is still importing
    out, err = r.finish()
    assert r.p.returncode == 1 and "Traceback" not in err, out + err
    assert out.startswith("NOT HELD") and "virtual rig died" in out.splitlines()[0]
    m = json.loads((tmp_path / "x.json").read_text())
    assert "virtual rig died while starting (killed by SIGKILL)" in m["verdict"]["reasons"][0]


def test_a_standalone_rig_stopped_by_sigint_exits_130_with_its_results(tmp_path):
    p = popen("rig", "--json", "r.json", "--set", "bus.interface=virtual",
              "--set", 'bus.channel="lonely"', "--set", "bus.kwargs={}", cwd=tmp_path)
    assert p.stdout.readline().startswith("READY")
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130, err
    assert json.loads((tmp_path / "r.json").read_text())["verdict"]["interrupted"] == "SIGINT"


def test_a_reader_that_goes_away_ends_the_command_without_a_traceback(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "hil", "schema"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()          # the reader gone (like `| head` done) before the output is written
    assert p.wait(60) == 141 and p.stderr.read() == b""


@pytest.mark.parametrize("command", [
    ("sim", "--duration", "0.05", "--csv", "m.csv"),
    ("bench-plant", "--steps", "2000"),
    ("latency", "--seconds", "0.3")], ids=lambda c: c[0])
def test_a_reader_gone_before_the_summary_costs_no_output_file(tmp_path, command):
    # `sma-hil sim --json m.json | head -1`: the files are written before the summary
    p = subprocess.Popen([sys.executable, "-m", "hil", *command, "--json", "m.json"],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         # unbuffered: the summary meets the closed pipe when printed; block
                         # buffering would hold it until the exit's flush, after the files,
                         # and the test would pass whatever the order
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})
    p.stdout.close()
    assert p.wait(120) == 141 and p.stderr.read() == b""
    assert "headline" in json.loads((tmp_path / "m.json").read_text())["verdict"]
    if command[0] == "sim":
        assert (tmp_path / "m.csv").read_text().count("\n") > 10
