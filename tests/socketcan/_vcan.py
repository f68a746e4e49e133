"""Helpers for the tests on a real SocketCAN interface: the VM bench, can-utils as
subprocesses, candump captures, the figures the tests report."""
from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "drivers" / "sma_rig.dbc"
VCAN_BENCH = ROOT / "bench_configs" / "virtual_rig_vcan0.toml"
RESULTS_ENV = "SMA_HIL_VM_RESULTS"       # the VM's writable share (set by vmtest)
MARKER_ID = 0x7FF                        # candump's readiness frame; not in the protocol

# The bench the tests run inside the VM: virtual_rig_vcan0.toml changed where an emulated
# CPU needs it.  Python runs 20-60x slower in the guest (TCG, no KVM on these machines)
# than on the host: a rig tick with its frames costs several ms there, and at 100 Hz the
# rig already fell behind (its latency grew by 0.7 ms a period), so the loop runs at
# 50 Hz instead of 1 kHz, and the plant takes 1 ms steps (20 per period; offline results
# agree with 0.1 ms steps to 0.001 deg): the compiled plant costs ~35 us a step there.
# The paper-scale wire (tau = 67 ms) cannot be held at 50 Hz, so the wire is 20x slower
# (a, b / 20; k_d x 20 keeps design condition (31)): offline it reaches 14.3 deg in
# 1.14 s; in lock-step with 1-30 ms of latency in 1.10-1.14 s, with an overshoot that
# takes ~2 s to settle, hence 5 s runs (the steady-state error is the last 20 % of a run:
# 0.62 deg at 3 s, 0.03 deg at 5 s).  10x slower was enough on a quiet machine; 20x
# leaves margin for a host that other jobs share.  No SCHED_FIFO, pinning or mlockall (the guest's two vCPUs are
# host threads; locking a process's memory takes seconds under emulation); watchdogs of
# 25-50 periods.
VM_BENCH = {
    "controller.rate_Hz": 50.0,
    "rig.rate_Hz": 50.0,
    "sim.plant_dt_s": 1e-3,
    "thermal.cooling_rate_per_s": 0.75,
    "thermal.heating_gain_K_per_J": 20.0,
    "controller.kd_W_s": 2.0,
    "scenario.duration_s": 5.0,
    "rig.command_timeout_s": 1.0,
    "rig.status_period_s": 0.04,
    "runner.watchdog_s": 0.5,
    "runner.priority": 0,
    "runner.cpu": -1,
    "runner.rig_cpu": -1,
    "runner.lock_memory": False,
    "rig.max_command_age_s": 0.1,         # >= one 20 ms period plus the guest's latency
    "rig.ctrl_status_timeout_s": 2.0,     # > command timeout: after the run that one latches first
    "safety.rig_status_timeout_s": 1.0,
}


def workdir(tmp_path_factory, name: str) -> Path:
    """Where a test keeps its files: inside the VM the results share (the host keeps them
    for inspection), elsewhere pytest's temporary directory."""
    results = os.environ.get(RESULTS_ENV)
    if results:
        d = Path(results, name)
        d.mkdir(parents=True, exist_ok=True)
        return d
    return tmp_path_factory.mktemp(name)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    raise TypeError(f"no TOML for {value!r}")


def write_bench(path: Path, channel: str, changes: dict | None = None) -> Path:
    """The vcan0 bench with ``VM_BENCH`` and ``changes`` ({"section.key": value}) applied
    line by line (comments kept), on ``channel``; checked by loading it."""
    want = {**VM_BENCH, "bus.channel": channel, **(changes or {})}
    todo = dict(want)
    lines, section = [], None
    for line in VCAN_BENCH.read_text().splitlines():
        m = re.match(r"^\[([\w.]+)\]", line)
        if m:
            section = m.group(1)
        m = re.match(r"^(\w+)(\s*=\s*)([^#]*?)(\s*#.*)?$", line)
        key = m and f"{section}.{m.group(1)}"
        if key in todo:
            line = f"{m.group(1)}{m.group(2)}{_toml(todo.pop(key))}{m.group(4) or ''}"
        lines.append(line)
    for key, value in todo.items():       # keys the file does not have: into their section
        section, name = key.rsplit(".", 1)
        head = next((i for i, ln in enumerate(lines) if ln.strip() == f"[{section}]"), None)
        if head is None:
            lines += ["", f"[{section}]", f"{name} = {_toml(value)}"]
        else:
            lines.insert(head + 1, f"{name} = {_toml(value)}")
    path.write_text("\n".join(lines) + "\n")
    from hil.bench import config
    cfg = config.load(path)
    for key, value in want.items():
        section, name = key.split(".", 1)
        if section == "bus":
            continue
        assert getattr(getattr(cfg, section), name) == value, f"{path}: {key} not applied"
    return path


def tool(name: str) -> str:
    """A can-utils program; inside the VM, vmtest puts Debian's can-utils on PATH."""
    found = shutil.which(name)
    if found is None:
        pytest.fail(f"{name} (can-utils) not on PATH: inside the VM vmtest provides it; on "
                    f"your own machine: apt-get install can-utils")
    return found


def cansend(channel: str, frame_id: int, data: bytes, extended: bool = False) -> None:
    ident = f"{frame_id:08X}" if extended else f"{frame_id:03X}"
    subprocess.run([tool("cansend"), channel, f"{ident}#{data.hex().upper()}"], check=True,
                   timeout=30)


class Candump:
    """``candump -L CHANNEL > path`` for the duration of a ``with`` block.

    Ready once a marker frame (``MARKER_ID``, sent with cansend) shows up in its output:
    candump flushes each line, so nothing sent after ``__enter__`` returns is missed."""

    def __init__(self, channel: str, path: Path):
        self.channel, self.path = channel, path

    def __enter__(self) -> "Candump":
        self._out = open(self.path, "w")
        self.markers_sent = 0
        self.proc = subprocess.Popen([tool("candump"), "-L", self.channel], stdout=self._out,
                                     stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + 60
        while MARKER_ID_TEXT not in self.path.read_text():
            if self.proc.poll() is not None or time.monotonic() > end:
                self.__exit__(None, None, None)
                pytest.fail(f"candump did not start: {self.proc.stderr.read()}")
            cansend(self.channel, MARKER_ID, b"")
            self.markers_sent += 1
            time.sleep(0.2)
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._out.close()

    def frames(self) -> list[can.Message]:
        return [m for m in read_log(self.path) if m.arbitration_id != MARKER_ID]


MARKER_ID_TEXT = f" {MARKER_ID:03X}#"


class Cangen:
    """``cangen CHANNEL ARGS`` (a flood) for the duration of a ``with`` block."""

    def __init__(self, channel: str, *args: str):
        self.cmd = [tool("cangen"), channel, *args]

    def __enter__(self) -> "Cangen":
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     text=True)
        time.sleep(0.2)
        if self.proc.poll() is not None:
            pytest.fail(f"{' '.join(self.cmd)} exited: {self.proc.stderr.read()}")
        return self

    def __exit__(self, *exc) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def read_log(path: Path) -> list[can.Message]:
    with can.LogReader(str(path)) as reader:
        return list(reader)


def dbc():
    return cantools.database.load_file(str(DBC))


def capture_latency_us(frames: list[can.Message]) -> dict:
    """EncoderReport -> the HeaterCommand echoing its seq, on candump's kernel timestamps:
    the end-to-end latency as a tool outside the project sees it."""
    db = dbc()
    report = db.get_message_by_name("EncoderReport")
    command = db.get_message_by_name("HeaterCommand")
    sent, lat = {}, []
    for m in frames:
        if m.arbitration_id == report.frame_id:
            sent[report.decode(m.data)["seq"]] = m.timestamp
        elif m.arbitration_id == command.frame_id:
            t = sent.pop(command.decode(m.data)["echo"], None)
            if t is not None:
                lat.append((m.timestamp - t) * 1e6)
    if not lat:
        return {"count": 0, "p50_us": None, "p99_us": None, "max_us": None}
    v = np.array(lat)
    return {"count": int(v.size), "p50_us": float(np.percentile(v, 50)),
            "p99_us": float(np.percentile(v, 99)), "max_us": float(v.max())}


def record(name: str, figures: dict) -> None:
    """Keep a test's figures: a JSON file in the VM's results share (the host prints them),
    and on stdout (``pytest -s``)."""
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in figures.items()}
    results = os.environ.get(RESULTS_ENV)
    if results:
        d = Path(results, "figures")
        d.mkdir(exist_ok=True)
        (d / f"{name}.json").write_text(json.dumps(clean, indent=1) + "\n")
    print(f"{name}: {json.dumps(clean)}")


def wait_for_frame(channel: str, frame_id: int, proc: subprocess.Popen, timeout: float) -> float:
    """Block until ``frame_id`` is on the bus (kernel-filtered socket); fail if ``proc``
    dies or ``timeout`` passes.  Returns the seconds waited."""
    t0 = time.monotonic()
    with can.Bus(interface="socketcan", channel=channel, ignore_config=True,
                 can_filters=[{"can_id": frame_id, "can_mask": 0x7FF, "extended": False}]) as bus:
        while True:
            m = bus.recv(0.5)
            # python-can binds before it sets the filter: frames of that instant get through
            if m is not None and m.arbitration_id == frame_id and not m.is_extended_id:
                break
            if proc.poll() is not None:
                pytest.fail(f"{' '.join(map(str, proc.args))} exited ({proc.returncode}) before "
                            f"sending 0x{frame_id:03x}:\n{proc.stderr.read()}")
            if time.monotonic() - t0 > timeout:
                pytest.fail(f"no 0x{frame_id:03x} on {channel} within {timeout:g} s")
    return time.monotonic() - t0


class ClosedLoop:
    """The rig and the controller bridge as two processes, as in two terminals:
    ``sma-hil run BENCH --external-rig`` first, then, once its ControllerStatus is on the
    bus, ``sma-hil rig BENCH``; the controller's run starts at the rig's first report.
    (This is the way a physical rig is used; ``sma-hil run BENCH`` starting the rig itself
    is covered on the host.)

    A run in which the guest did not run the controller for longer than the rig's command
    timeout (its loop skipped that much time) is starved by the host, not by the product:
    it is run again (at most twice more) and the test judges the last run.  Every starved run is kept
    (``starved_runs``, ``*.starved-N.json``) and counted in ``figures()``.
    """

    RETRIES_WHEN_STARVED = 2

    def __init__(self, channel: str, work: Path, bench: Path, capture: bool = True):
        self.channel, self.work, self.bench, self.capture = channel, work, bench, capture
        from hil.bench import config
        self.command_timeout_s = config.load(bench).rig.command_timeout_s
        self.starved_runs: list[str] = []

    def starved(self) -> bool:
        loop = self.ctl["loop"]
        return loop["skipped"] * loop["period_us"] * 1e-6 >= self.command_timeout_s

    def run(self, timeout: float = 600.0) -> "ClosedLoop":
        self._run_once(timeout)
        while self.starved() and len(self.starved_runs) < self.RETRIES_WHEN_STARVED:
            self.starved_runs.append(self.health())
            n = len(self.starved_runs)
            for name in ("controller.json", "rig.json"):
                (self.work / name).rename(self.work / name.replace(".json", f".starved-{n}.json"))
            self._run_once(timeout)
        return self

    def _run_once(self, timeout: float) -> None:
        w = self.work
        py = [sys.executable, "-m", "hil"]
        self.stats_before = vcan_stats(self.channel)
        dump = Candump(self.channel, w / "candump.log") if self.capture else None
        if dump:
            dump.__enter__()
        t0 = time.monotonic()
        ctl = subprocess.Popen([*py, "run", str(self.bench), "--external-rig", "--quiet",
                                "--rig-wait-s", "600",    # the rig starts after it, slowly (TCG)
                                "--json", str(w / "controller.json"),
                                "--trace", str(w / "trace.log")],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        rig = None
        try:
            self.controller_up_s = wait_for_frame(self.channel, 0x150, ctl, timeout)
            rig = subprocess.Popen([*py, "rig", str(self.bench), "--quiet",
                                    "--json", str(w / "rig.json")],
                                   cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True)
            line = rig.stdout.readline()
            if not line.startswith("READY"):
                pytest.fail(f"the rig did not start ({line!r}):\n{rig.stderr.read()}")
            self.rig_up_s = time.monotonic() - t0
            out, err = ctl.communicate(timeout=timeout)
            self.controller_rc, self.controller_stderr = ctl.returncode, out + err
            time.sleep(0.3)   # the rig sees the controller's last frames
        finally:
            for p in (ctl, rig):
                if p is not None and p.poll() is None:
                    p.terminate()
            if rig is not None:
                _, self.rig_stderr = rig.communicate(timeout=60)
                self.rig_rc = rig.returncode
            if dump:
                dump.__exit__(None, None, None)
        self.wall_s = time.monotonic() - t0
        self.stats_after = vcan_stats(self.channel)
        # 1 is a run that did not hold by the verdict's bounds (>= 95 % of ticks stepped):
        # under emulation a slow tick merges reports, so the VM tests assert their own,
        # looser bounds on the JSON (and every fault) instead; anything else is a failure
        assert self.controller_rc in (0, 1), f"sma-hil run failed:\n{self.controller_stderr}"
        # the rig runs until told to stop: SIGTERM, then its results, exit 143 (0 if it ended
        # by itself); anything else is a failure
        assert self.rig_rc in (0, 143), f"sma-hil rig failed ({self.rig_rc}):\n{self.rig_stderr}"
        self.ctl = json.loads((w / "controller.json").read_text())
        self.rig = json.loads((w / "rig.json").read_text())
        self.frames = dump.frames() if dump else None
        self.markers_sent = dump.markers_sent if dump else 0

    @property
    def vcan_frames(self) -> int:
        """Frames the interface carried during the run (vcan's tx counter)."""
        return self.stats_after["tx_packets"] - self.stats_before["tx_packets"]

    def health(self) -> str:
        """How the run went in time, for assertion messages: a VM starved of CPU by other
        jobs on the host shows here (skipped ticks, the rig's latency)."""
        f = self.figures()
        keys = ("rise_time_s", "steady_state_error_deg", "controller_ticks",
                "controller_skipped", "controller_lateness_p99_us", "rig_skipped",
                "latency_p50_us", "latency_p99_us", "missed_reports", "controller_up_s",
                "rig_up_s")
        text = "; ".join(f"{k}={f.get(k)}" for k in keys)
        return text + "".join(f"\n  repeated after a starved run: {h}" for h in self.starved_runs)

    def figures(self) -> dict:
        t, loop, c, r = self.ctl["tracking"], self.ctl["loop"], self.ctl["controller"], self.rig
        lat = r["latency_us"]
        f = {
            "rise_time_s": t["rise_time_s"],
            "steady_state_error_deg": t["steady_state_error_deg"],
            "overshoot_pct": t["overshoot_pct"],
            "controller_ticks": loop["ticks"], "controller_overruns": loop["overruns"],
            "controller_skipped": loop["skipped"],
            "controller_lateness_p50_us": loop["lateness_us"]["p50_us"],
            "controller_lateness_p99_us": loop["lateness_us"]["p99_us"],
            "rig_ticks": r["loop"]["ticks"], "rig_overruns": r["loop"]["overruns"],
            "rig_skipped": r["loop"]["skipped"],
            "rig_lateness_p50_us": r["loop"]["lateness"]["p50_us"],
            "rig_lateness_p99_us": r["loop"]["lateness"]["p99_us"],
            "latency_p50_us": lat["p50_us"], "latency_p99_us": lat["p99_us"],
            "latency_samples": lat["count"],
            "firmware_steps": c["firmware_steps"], "missed_reports": c["missed_reports"],
            "controller_frames_sent": c["frames_sent"],
            "controller_frames_received": c["frames_received"],
            "controller_frames_rejected": c["frames_rejected"],
            "rig_frames_sent": r["frames_sent"], "rig_frames_received": r["frames_received"],
            "rig_frames_rejected": r["frames_rejected"],
            "controller_fault": c["controller_fault"], "rig_fault": r["rig_fault"],
            "vcan_frames": self.vcan_frames,
            "controller_up_s": self.controller_up_s, "rig_up_s": self.rig_up_s,
            "wall_s": self.wall_s, "starved_runs_repeated": len(self.starved_runs),
        }
        if self.frames is not None:
            cap = capture_latency_us(self.frames)
            f.update(capture_latency_p50_us=cap["p50_us"], capture_latency_p99_us=cap["p99_us"])
        return f


def vcan_stats(channel: str) -> dict:
    d = Path("/sys/class/net", channel, "statistics")
    return {k: int((d / k).read_text()) for k in ("tx_packets", "rx_packets", "rx_dropped",
                                                 "tx_dropped")}
