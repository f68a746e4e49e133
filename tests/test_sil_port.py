"""The C rig firmware's host port (rig_firmware/port/posix) and its pin link: the layout
against the header, what the pins carry against what the firmware was sent on the bus,
the closed loop with the C rig started by hand, its lifecycle, its private build cache."""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from drivers.transports.bus import BusConfig
from drivers.errors import ConfigError
from drivers.transports.local_dir import unique_channel
from drivers.protocol import load_protocol
from firmware_model.dbc_facts import RigFault, RigState
from hil.app import fault_process
from hil.bench import config
from hil.sil import firmware, pin_link as pl
from hil.testing.bench import REALTIME_STALL_S
from tests.helpers import procs
from tests.helpers.sil import FakePlant, start_port

ROOT = Path(__file__).resolve().parent.parent
BENCH = str(ROOT / "bench_configs" / "virtual_rig.toml")
CFG = config.load(BENCH)
PROTO = load_protocol()
HEADER = ROOT / "rig_firmware" / "port" / "posix" / "pin_link.h"
PERIOD_US = 1_000_000 / CFG.rig.rate_Hz
TIMEOUT_US = CFG.rig.command_timeout_s * 1e6
HC, CS, ER, RS = (PROTO.codec(n) for n in ("HeaterCommand", "ControllerStatus",
                                           "EncoderReport", "RigStatus"))


def _cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "hil", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def test_the_pin_link_layout_is_the_headers(tmp_path):
    text = HEADER.read_text()
    macro = re.search(r"#define PIN_COUNTERS\(X\)(.*?)\n\n", text, re.S).group(1)
    assert tuple(re.findall(r"X\((\w+)\)", macro)) == pl.COUNTERS
    names = ("PIN_REQUEST_SIZE", "PIN_REPLY_SIZE", "PIN_LATENCY_MAX", "PIN_COUNTER_COUNT",
             "PIN_MAGIC", "PIN_VERSION", "PIN_SAMPLE", "PIN_BYE", "PIN_READING",
             "PIN_FLAG_RELAY_OPEN", "PIN_FLAG_POS_VALID", "PIN_FLAG_NEG_VALID", "PIN_FLAG_ENCODER")
    src = tmp_path / "sizes.c"
    src.write_text('#include <stdio.h>\n#include "pin_link.h"\nint main(void) {\n'
                   + "".join(f'    printf("%u ", (unsigned)({n}));\n' for n in names)
                   + "    return 0;\n}\n")
    subprocess.run(["cc", "-I", str(HEADER.parent), str(src), "-o", str(tmp_path / "sizes")],
                   check=True)
    got = subprocess.run([str(tmp_path / "sizes")], capture_output=True, text=True).stdout.split()
    assert [int(x) for x in got] == [
        pl.REQUEST_SIZE, pl.REPLY_SIZE, pl.LATENCY_MAX, len(pl.COUNTERS), pl.MAGIC, pl.VERSION,
        pl.SAMPLE, pl.BYE, pl.READING, pl.FLAG_RELAY_OPEN, pl.FLAG_POS_VALID, pl.FLAG_NEG_VALID,
        pl.FLAG_ENCODER]


class Controller:
    """A scripted controller on the port's channel: arms it and answers each report."""

    def __init__(self, channel):
        self.bus = can.Bus(interface="sma_local", channel=channel)
        self.status, self.command = PROTO.sender("ControllerStatus"), PROTO.sender("HeaterCommand")
        self.duty = 0.0
        self.answering = True
        self.reports, self.statuses = [], []
        self.last_command_ns = None
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        self._thread.start()

    def _run(self):
        next_status = 0.0
        while not self._stop:
            now = time.monotonic()
            if self.answering and now >= next_status:
                self.bus.send(can.Message(arbitration_id=CS.frame_id, is_extended_id=False,
                                          data=self.status.encode((2, 0))))      # ARMED
                next_status = now + 0.01
            m = self.bus.recv(0.005)
            if m is None:
                continue
            if m.arbitration_id == ER.frame_id:
                seq = ER.decode(m.data)[2]
                self.reports.append((time.monotonic(), ER.decode(m.data)))
                if self.answering:
                    self.bus.send(can.Message(arbitration_id=HC.frame_id, is_extended_id=False,
                                              data=self.command.encode((seq, self.duty, 0.0))))
                    self.last_command_ns = time.monotonic_ns()
            elif m.arbitration_id == RS.frame_id:
                self.statuses.append(RS.decode(m.data))

    def close(self):
        self._stop = True
        self._thread.join(2)
        self.bus.shutdown()


def test_the_pins_carry_what_the_firmware_was_sent(tmp_path):
    """The port on sma_local with a fake plant: the angle it reports is the counts the pins
    read; a command's duty appears at the pins as it arrives; the controller's
    silence turns it off there after the command timeout, not before; SIGTERM ends with
    the heaters off (BYE) and exit status 143."""
    ch = unique_channel("siltest")
    plant = FakePlant(counts=1000, temp_mK=(20_000, 31_000))
    ctl = Controller(ch)
    port = start_port(["--bus", "sma_local", "--channel", ch], plant.path,
                      firmware.config_args(CFG))
    try:
        ctl.start()
        assert plant.wait_for(lambda r: r.state == RigState.ARMED), "never armed"
        ctl.duty = 0.25
        on = plant.wait_for(lambda r: r.duty_pos_e4 == 2500)
        assert on is not None, "the commanded duty never reached the pins"
        # applied as it arrives (rig_main_receive, between the firmware's ticks), not at the
        # next tick (which set it up to a period later): the first request with the duty
        # carries that command's arrival as last_cmd_us, and the pins changed then (the
        # stamp is taken as the frame is read, the handling follows at once: a quarter of
        # a period covers a busy machine, and is far from the period the tick would add)
        first_on = next(r for r in plant.requests if r.duty_pos_e4 == 2500)
        assert 0 <= first_on.t_set_us - first_on.last_cmd_us < PERIOD_US / 4, first_on
        angle = ctl.reports[-1][1][3]
        assert angle == pytest.approx(1000 * 2 * 3.141592653589793 / CFG.sensor.counts_per_rev,
                                      abs=1e-7)
        end = time.monotonic() + 0.5                       # the next RigStatus reads it back
        while not ctl.statuses[-1][2] and time.monotonic() < end:
            time.sleep(0.005)
        st = ctl.statuses[-1]                              # ... and the thermistors
        assert (st[7], st[8]) == (pytest.approx(20.0, abs=0.05), pytest.approx(31.0, abs=0.05))
        assert st[5] and st[6] and st[4] == RigState.ARMED and st[2] == 1   # heater_pos_on
        ctl.answering = False                              # the controller falls silent
        off = plant.wait_for(lambda r: r.fault == RigFault.CMD_TIMEOUT and r.duty_pos_e4 == 0)
        assert off is not None, "no CMD_TIMEOUT at the pins"
        first_off = next(r for r in plant.requests if r.number >= on.number and r.duty_pos_e4 == 0)
        waited = first_off.t_set_us - first_off.last_cmd_us
        assert TIMEOUT_US < waited <= TIMEOUT_US + PERIOD_US + REALTIME_STALL_S * 1e6, waited
        assert pl.counters(off)["heater_on_while_not_armed"] == 0
        port.send_signal(signal.SIGTERM)
        assert port.wait(5) == 128 + signal.SIGTERM
        time.sleep(0.1)
        last = plant.requests[-1]
        assert last.kind == pl.BYE and last.duty_pos_e4 == last.duty_neg_e4 == 0
        c = pl.counters(last)
        assert c["frames_received"] > 0 and c["frames_rejected"] == 0 and c["link_peers"] == 1
        assert c["commands_applied"] > 0 and c["frames_sent"] > 0
        t = [r.t_sample_us for r in plant.requests if r.kind == pl.SAMPLE]
        steps = {b - a for a, b in zip(t, t[1:])}
        assert PERIOD_US in steps                         # the deadlines' instants, 1 ms apart
    finally:
        if port.poll() is None:
            port.kill()
            port.wait()
        ctl.close()
        plant.close()


def test_the_c_rig_by_hand_and_the_bridge_killed(tmp_path):
    """`sma-hil rig` with the C rig, `sma-hil run --external-rig` against it; once the loop
    holds, SIGKILL the bridge: the rig latches CMD_TIMEOUT with the heaters off at the pins
    within the command timeout plus one tick."""
    ch = unique_channel("silhand")
    sets = ["--set", f'bus.channel="{ch}"', "--set", "bus.kwargs.exclusive=false"]
    rig = _cli("rig", BENCH, "--set", "rig.implementation=c-sil", "--json", tmp_path / "rig.json",
               "--duration", "60", "--quiet", *sets)
    ctl = None
    try:
        assert rig.stdout.readline().startswith("READY"), rig.stderr.read()
        ctl = _cli("run", BENCH, "--external-rig", "--duration", "30", "--quiet", *sets)
        watch = BusConfig.from_table({"interface": "sma_local", "channel": ch}, "test")
        assert fault_process._settled(watch.replaced(exclusive=False)), "the loop latched a fault"
        ctl.send_signal(signal.SIGKILL)
        ctl.wait(10)
        time.sleep(0.3)
        rig.send_signal(signal.SIGTERM)
        assert rig.wait(30) == 128 + signal.SIGTERM
    finally:
        for p in (ctl, rig):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    r = json.loads((tmp_path / "rig.json").read_text())
    assert r["rig_implementation"] == "c-sil"
    assert r["rig_first_fault"] == "CMD_TIMEOUT" and r["command_timeouts"] == 1
    assert r["commands_applied"] > 100 and r["heater_on_while_not_armed"] == 0
    off_s = r["timeout_heaters_off_after_s"]
    period_s = 1.0 / CFG.rig.rate_Hz
    assert CFG.rig.command_timeout_s < off_s <= CFG.rig.command_timeout_s + period_s \
        + REALTIME_STALL_S, off_s
    print(f"C rig: heaters off at the pins {off_s * 1e3:.2f} ms after the last command "
          f"(timeout {CFG.rig.command_timeout_s * 1e3:g} ms, one tick {period_s * 1e3:g} ms)")


def _descendant(pid: int, part: bytes, timeout_s: float = 30.0) -> int:
    """The process under ``pid`` whose command line (NUL-separated) holds ``part``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for p in procs.tree(pid):
            try:
                if part in Path(f"/proc/{p}/cmdline").read_bytes():
                    return p
            except OSError:
                pass
        time.sleep(0.05)
    raise AssertionError(f"no {part!r} under {pid}")


@pytest.mark.parametrize("victim", ["port", "plant"])
def test_a_dead_c_rig_ends_the_run(tmp_path, victim):
    """Kill the firmware's process, or the plant's (`sma-hil rig`): the run ends at once
    with exit status 1 and its JSON written; a killed plant takes the port with it."""
    out = tmp_path / "run.json"
    run = _cli("run", BENCH, "--set", "rig.implementation=c-sil", "--duration", "30",
               "--quiet", "--json", out)
    try:
        port = _descendant(run.pid, b"rig_posix")
        plant = _descendant(run.pid, b"hil\0rig\0")
        time.sleep(0.5)
        t0 = time.monotonic()
        os.kill(port if victim == "port" else plant, signal.SIGKILL)
        if victim == "plant":
            end = time.monotonic() + 1.0
            while procs.running(port) and time.monotonic() < end:
                time.sleep(0.01)
            assert not procs.running(port), "the port outlived its plant by a second"
        rc = run.wait(30)
        took = time.monotonic() - t0
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert rc == 1
    d = json.loads(out.read_text())
    assert d["rig_process"] == "died" and not d["verdict"]["held"]
    # the loop ended within a second: it ticks at 1 kHz without a report once the rig is gone
    without = d["loop"]["skipped"]
    assert without <= CFG.controller.rate_Hz, without
    print(f"{victim} killed: the loop ended after {without} ticks without a report, the run "
          f"exited {took:.2f} s after the kill")


def test_the_firmware_is_built_once_into_a_private_cache(tmp_path, monkeypatch):
    tree = tmp_path / "fw"
    shutil.copytree(firmware.KIT, tree, ignore=shutil.ignore_patterns("build"))
    monkeypatch.setenv(firmware.ENV_TREE, str(tree))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv(firmware.ENV_CACHE, raising=False)
    first = firmware.binary(quiet=True)
    assert first.startswith(str(tmp_path / "cache" / "sma-hil" / "rig-posix-"))
    assert os.stat(tmp_path / "cache" / "sma-hil").st_mode & 0o777 == 0o700
    t = time.monotonic()
    assert firmware.binary(quiet=True) == first and time.monotonic() - t < 1.0   # found again
    with open(tree / "src" / "rig_main.c", "a") as f:
        f.write("/* a bench builder's change */\n")
    second = firmware.binary(quiet=True)
    assert second != first and os.path.exists(second) and not os.path.exists(first)
    # a cache directory others can enter is refused: the next place is taken
    os.chmod(tmp_path / "cache" / "sma-hil", 0o755)
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    (tmp_path / "tmp").mkdir(mode=0o700)
    assert firmware.cache_dir() == str(tmp_path / "tmp" / f"sma-hil-build-{os.geteuid()}")
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(ConfigError, match="found no C compiler"):
        firmware.binary(quiet=True)


def test_a_missing_compiler_is_exit_2_with_one_line(tmp_path):
    env = dict(os.environ, CC="/nonexistent/cc", XDG_CACHE_HOME=str(tmp_path))
    r = subprocess.run([sys.executable, "-m", "hil", "run", BENCH, "--set",
                        "rig.implementation=c-sil"], capture_output=True, text=True, env=env,
                       timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "C compiler" in lines[0] and "Traceback" not in r.stderr
