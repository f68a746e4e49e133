"""Real processes, real time, the private sma_local bus: the closed loop, both watchdogs,
and the shutdown rule.  Bounds are generous (shared, noisy machines): they check that
the mechanism works, not how fast the machine is."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from drivers.protocol import load_protocol
from tests.helpers.stalls import rerun_on_stall

ROOT = Path(__file__).resolve().parent.parent
PROTO = load_protocol()
HC = PROTO.codec("HeaterCommand")
CTRL_IDS = {HC.frame_id, PROTO.codec("ControllerStatus").frame_id}


@pytest.fixture
def bench(tmp_path):
    """virtual_rig.toml on a named sma_local channel of its own (the rig and the controller
    started as two commands share it; the sniffer joins it after the bench holds it)."""
    from drivers.transports.local_dir import unique_channel
    channel = unique_channel("e2e")
    text = (ROOT / "bench_configs" / "virtual_rig.toml").read_text()
    old = '# channel = "mybench"'
    assert old in text
    p = tmp_path / "bench.toml"
    p.write_text(text.replace(old, f'channel = "{channel}"'))
    return p, channel


def cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "hil", *map(str, args)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def ended(p, timeout: float) -> tuple[int, str]:
    """The exit status and both streams: a run that did not hold says why on stdout."""
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out + err


def held_run(*args, out, timeout: float = 60) -> tuple[int, str]:
    """``sma-hil ARGS`` writing ``--json out``, started again if it failed on timing alone
    (tests/helpers/stalls.py: this machine's stalls, not the mechanism under test)."""
    r = rerun_on_stall(lambda: subprocess.CompletedProcess(args, *ended(cli(*args), timeout)),
                       out, str(args[0]))
    return r.returncode, r.stdout


class Sniffer:
    """Records every frame on the bench's channel from the test process (joins it)."""

    def __init__(self, channel):
        self.bus = can.Bus(interface="sma_local", channel=channel)
        self.frames, self.stop = [], False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        while not self.stop:
            m = self.bus.recv(0.05)
            if m is not None:
                self.frames.append((time.monotonic(), m))

    def wait_for_heating(self, timeout=20.0):
        """Until the controller drives a heater (it is up and the loop is closed)."""
        i_p, i_n = HC.signals.index("duty_pos"), HC.signals.index("duty_neg")
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for _t, f in list(self.frames):
                if f.arbitration_id == HC.frame_id:
                    v = HC.decode(f.data)
                    if v[i_p] > 0 or v[i_n] > 0:
                        return
            time.sleep(0.05)
        raise AssertionError("the controller never drove a heater")

    def close(self):
        self.stop = True
        self.t.join()
        self.bus.shutdown()


def test_closed_loop_between_processes_reaches_the_setpoint_as_offline(bench, tmp_path):
    """The issue's agreement: response within 10 ms of the offline simulation of the same
    file, steady-state error within the 0.5 deg the set-point scenario asks of both.  The
    response of this relay-like loop moves in steps of its staircase (a few ms) with the
    machine's latency, so the median of three runs is compared (shared, noisy machines)."""
    import statistics
    from hil.bench import config
    from hil.bench import assembly as sim
    cfg, _ = bench
    runs = []
    for i in range(3):
        out = tmp_path / f"run{i}.json"
        rc, text = held_run("run", cfg, "--json", out, "--quiet", out=out)
        assert rc == 0, text
        runs.append(json.loads(out.read_text()))
    off = sim.simulate(config.load(cfg)).metrics
    resp = [r["tracking"]["rise_time_s"] for r in runs]
    assert None not in resp, resp
    assert abs(statistics.median(resp) - off["rise_time_s"]) <= 0.010, (resp, off["rise_time_s"])
    sse = statistics.median(r["tracking"]["steady_state_error_deg"] for r in runs)
    assert sse < 0.5 and off["steady_state_error_deg"] < 0.5
    m = runs[0]
    assert m["rig"]["rig_first_fault"] == "NONE" and m["controller"]["controller_first_fault"] == "NONE"
    assert m["verdict"]["held"] is True
    assert m["latency_us"]["p50_us"] < 5000
    assert m["tracking"]["max_wire_temp_K"] < 120


def start_rig(cfg, tmp_path, seconds):
    rig = cli("rig", cfg, "--duration", seconds, "--json", tmp_path / "rig.json", "--quiet")
    assert rig.stdout.readline().startswith("READY")
    return rig


def test_rig_turns_heaters_off_when_the_controller_process_dies(bench, tmp_path):
    cfg, channel = bench
    rig = start_rig(cfg, tmp_path, 30)
    sniff = Sniffer(channel)
    ctl = cli("run", cfg, "--external-rig", "--duration", "30", "--quiet")
    sniff.wait_for_heating()
    time.sleep(0.3)
    ctl.send_signal(signal.SIGKILL)       # no chance to send anything more
    ctl.wait(10)
    time.sleep(0.5)
    rig.send_signal(signal.SIGTERM)
    sniff.close()
    assert rig.wait(30) == 143, rig.stderr.read()                  # stopped by SIGTERM
    r = json.loads((tmp_path / "rig.json").read_text())
    assert r["commands_applied"] > 20                              # it was being driven
    assert r["command_timeouts"] == 1 and r["rig_state"] == "LATCHED_OFF"
    assert r["rig_first_fault"] == "CMD_TIMEOUT" and r["verdict"]["held"] is False
    assert r["heater_on_while_not_armed"] == 0
    # configured 20 ms; a generous bound for a shared machine
    assert r["timeout_heaters_off_after_s"] <= 0.020 + 0.015


def test_controller_commands_heaters_off_when_the_rig_process_dies(bench, tmp_path):
    cfg, channel = bench
    rig = start_rig(cfg, tmp_path, 30)
    sniff = Sniffer(channel)
    out = tmp_path / "ctl.json"
    ctl = cli("run", cfg, "--external-rig", "--duration", "30", "--json", out, "--quiet")
    sniff.wait_for_heating()
    time.sleep(0.3)
    rig.send_signal(signal.SIGKILL)
    t_kill = time.monotonic()
    time.sleep(0.5)
    ctl.send_signal(signal.SIGINT)
    assert ctl.wait(30) == 130, ctl.stderr.read()
    sniff.close()
    m = json.loads(out.read_text())
    c = m["controller"]
    assert c["controller_fault"] == "ENCODER_TIMEOUT" and c["controller_state"] == "FAULT"
    assert c["watchdog_tripped_after_s"] <= 0.010 + 0.015
    later = [HC.decode(f.data) for t, f in sniff.frames
             if t > t_kill + 0.05 and f.arbitration_id == HC.frame_id]
    i_p, i_n = HC.signals.index("duty_pos"), HC.signals.index("duty_neg")
    assert later and all(v[i_p] == 0 and v[i_n] == 0 for v in later)


def test_sigint_leaves_heaters_off_as_the_last_frame(bench, tmp_path):
    cfg, channel = bench
    p = cli("run", cfg, "--duration", "30", "--quiet")
    time.sleep(1.5)                       # the bench holds its channel before we join it
    sniff = Sniffer(channel)
    sniff.wait_for_heating()
    time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    rc, text = ended(p, 30)
    assert rc == 130, text
    time.sleep(0.2)
    sniff.close()
    ctl = [f for _t, f in sniff.frames if f.arbitration_id in CTRL_IDS]
    cmds = [HC.decode(f.data) for f in ctl if f.arbitration_id == HC.frame_id]
    i_p, i_n = HC.signals.index("duty_pos"), HC.signals.index("duty_neg")
    assert any(v[i_p] > 0 or v[i_n] > 0 for v in cmds)                 # it was heating
    assert ctl[-1].arbitration_id == HC.frame_id                        # last frame: a command
    last = HC.decode(ctl[-1].data)
    assert last[i_p] == 0 and last[i_n] == 0                             # ... heaters off


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_trace_is_complete_and_readable_by_can_tools(bench, tmp_path, suffix):
    cfg, _ = bench
    trace, out = tmp_path / f"run{suffix}", tmp_path / "run.json"
    rc, text = held_run("run", cfg, "--duration", "0.3", "--trace", trace, "--json", out,
                        "--plot", tmp_path / "run.png", "--quiet", out=out)
    assert rc == 0, text
    m = json.loads(out.read_text())
    frames = list(can.LogReader(str(trace)))
    assert len(frames) == m["trace"]["frames_recorded"] == m["trace"]["frames_counted"]
    ids = {f.arbitration_id for f in frames}
    assert {0x110, 0x120, 0x150} <= ids
    for f in frames:                                   # every frame decodes with the DBC
        PROTO.db.decode_message(f.arbitration_id, f.data)
    assert (tmp_path / "run.png").stat().st_size > 20_000
    if suffix == ".log":                               # cantools' own command line
        r = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                            str(ROOT / "drivers" / "sma_rig.dbc")], stdin=trace.open(),
                           capture_output=True, text=True)
        assert r.returncode == 0
        decoded = [l for l in r.stdout.splitlines() if "::" in l]
        assert len(decoded) == len(frames)
        assert any("HeaterCommand(" in l for l in decoded)


def test_faults_from_the_command_line_and_the_bench_file(bench, tmp_path):
    """--fault and [[faults]] reach the virtual rig process; the controller's watchdog trips."""
    cfg, _ = bench
    for extra, text in ((["--fault", "sensor_dropout@0.2+0.03"], None),
                        ([], '\n[[faults]]\nkind = "burst_drop"\nstart_s = 0.2\nduration_s = 0.03\n')):
        path = cfg
        if text:
            path = tmp_path / "with_faults.toml"
            path.write_text(cfg.read_text() + text)
        out = tmp_path / "f.json"
        p = cli("run", path, "--duration", "0.5", "--json", out, "--quiet", *extra)
        rc, said = ended(p, 60)
        assert rc == 1, said          # a fault latched: did not hold
        m = json.loads(out.read_text())
        assert m["controller"]["controller_first_fault"] == "ENCODER_TIMEOUT"
        assert m["verdict"]["reasons"][0].startswith("fault latched: controller ENCODER_TIMEOUT")
        assert m["controller"]["watchdog_tripped_after_s"] <= 0.010 + 0.015


def test_latency_command_reports_ratios(bench, tmp_path):
    cfg, _ = bench
    out = tmp_path / "lat.json"
    rc, text = held_run("latency", cfg, "--seconds", "0.6", "--blocks", "2", "--json", out,
                        "--plot", tmp_path / "lat.png", out=out, timeout=120)
    assert rc == 0, text
    m = json.loads(out.read_text())
    for k in ("round_trip_ratio_p50", "round_trip_ratio_p99", "lateness_ratio_p99",
              "raw_echo_round_trip_us", "bridge_round_trip_us", "loop_lateness_us"):
        assert k in m
    assert m["raw_echo_round_trip_us"]["count"] > 300 and m["bridge_round_trip_us"]["count"] > 300
    assert m["round_trip_ratio_p50"] > 0
    # floor, bridge, floor, bridge, floor: 0.2 s and 0.3 s blocks, each side pooled; the
    # send call is part of the cost
    floor, bridge = m["raw_echo_blocks_us"], m["bridge_blocks_us"]
    assert m["blocks"] == m["blocks_run"] == 2 and len(floor) == 3 and len(bridge) == 2
    assert all(b["count"] > 100 for b in floor) and all(b["count"] > 150 for b in bridge)
    assert sum(b["count"] for b in floor) == m["raw_echo_round_trip_us"]["count"]
    assert sum(b["count"] for b in bridge) == m["bridge_round_trip_us"]["count"]
    # the ratio's interval from the spread of those blocks, and what it says of the goal
    lo, hi = m["round_trip_ratio_p50_interval95"]
    assert 0 < lo <= hi and "95 % interval from the blocks" in text
    # the goals are figures unless asked: the headline says they were not judged
    assert m["verdict"]["headline"].endswith("goals not judged: --max-ratio R judges the round trip)")
    assert text.startswith(m["verdict"]["headline"] + "\n")
    send, own = m["bridge_command_send_us"], m["bridge_response_us"]
    assert send["count"] >= own["count"] - 5 and 0 < send["p50_us"] < own["p50_us"]
    if m["cyclictest_us"] is None:                 # rt-tests not installed: said, not faked
        assert m["lateness_ratio_p99"] is None and m["cyclictest_note"]
    else:
        assert m["lateness_ratio_p99"] > 0
    assert (tmp_path / "lat.png").stat().st_size > 10_000


def test_latency_judges_the_round_trip_ratio_when_asked(bench, tmp_path):
    """--max-ratio R: a bound no bridge can meet (0.01: the bridge's round trip is a raw
    echo's plus the controller) fails the run, and the headline says by how much."""
    cfg, _ = bench
    out = tmp_path / "lat.json"
    for bad in ("0", "-1", "x"):
        p = cli("latency", cfg, "--max-ratio", bad)
        rc, text = ended(p, 30)
        assert rc == 2 and "--max-ratio" in text and "Traceback" not in text, text
    p = cli("latency", cfg, "--seconds", "0.4", "--max-ratio", "0.01", "--json", out)
    rc, text = ended(p, 120)
    m = json.loads(out.read_text())
    assert rc == 1 and m["verdict"]["checks"]["round_trip_ratio_p50"]["ok"] is False, text
    if m["verdict"]["reasons"][0].startswith("the round-trip ratio"):   # no stall came first
        assert text.startswith("NOT HELD: latency measurement: the round-trip ratio p50 ")
        assert "above --max-ratio 0.01" in text.splitlines()[0]


def test_latency_names_the_rigs_fault_too(bench, tmp_path):
    """A rig that latches (here over-temperature, with a 1 K limit the wires pass at once)
    is in the verdict: before, only the controller's fault was checked."""
    cfg, _ = bench
    out = tmp_path / "lat.json"
    p = cli("latency", cfg, "--seconds", "0.5", "--json", out,
            "--set", "thermal.temp_limit_K=1.0", "--set", "safety.derate_start_K=0.5")
    rc, text = ended(p, 120)
    m = json.loads(out.read_text())
    headline = m["verdict"]["headline"]
    assert rc == 1 and headline.startswith("NOT HELD") and "rig OVERTEMP" in headline, text
    # the fault ended the run in its first block of two, and the printout says so
    assert (m["blocks"], m["blocks_run"]) == (2, 1) and "1 ran: a block latched a fault" in text
