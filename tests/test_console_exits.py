"""``sma-hil console`` itself, in a pseudo-terminal, left by every way out: q (exit 0),
SIGTERM (143), the terminal closing (SIGHUP, 129), and SIGKILL of the console (its
children die with it).  Each time: the controller's last HeaterCommand on the bus is 0/0
and no process of the console is left.  The oracle is a sniffer on the bench's named
channel.  Generous waits: real processes on a shared machine."""
import fcntl
import os
import re
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

pytest.importorskip("textual")

from drivers.protocol import load_protocol          # noqa: E402
from firmware_model.dbc_facts import ControllerFault  # noqa: E402
from hil.measure.runqueue import RunQueueWatch      # noqa: E402
from tests.helpers.procs import children
from tests.helpers.stalls import rearm_on_stall

ROOT = Path(__file__).resolve().parent.parent
PROTO = load_protocol()
HC = PROTO.codec("HeaterCommand")
CS = PROTO.codec("ControllerStatus")


class Terminal:
    """The console on a pty of its own (its controlling terminal), output drained."""

    def __init__(self, *args):
        self.master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 48, 150, 0, 0))

        def own_tty():
            os.setsid()
            fcntl.ioctl(0, termios.TIOCSCTTY, 0)
        self.proc = subprocess.Popen([sys.executable, "-m", "hil", "console", *args], cwd=ROOT,
                                     stdin=slave, stdout=slave, stderr=slave,
                                     preexec_fn=own_tty, close_fds=True)
        os.close(slave)
        self.out = bytearray()
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self):
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:
                return
            if not data:
                return
            self.out += data
            del self.out[:-200_000]

    def type(self, keys: str):
        os.write(self.master, keys.encode())

    def hang_up(self):
        os.close(self.master)

    def text(self) -> str:
        return self.out.decode(errors="replace")


class Sniffer:
    def __init__(self, channel):
        self.channel, self.bus, self.cmds = channel, None, []
        self.fault = "NONE"             # the controller's latest fault, from its status
        self.stop = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        i, j = HC.signals.index("duty_pos"), HC.signals.index("duty_neg")
        k = CS.signals.index("fault_code")
        self.bus = can.Bus(interface="sma_local", channel=self.channel)
        while not self.stop:
            m = self.bus.recv(0.05)
            if m is not None and m.arbitration_id == HC.frame_id:
                v = HC.decode(m.data)
                self.cmds.append((time.monotonic(), v[i], v[j]))
            elif m is not None and m.arbitration_id == CS.frame_id:
                self.fault = ControllerFault(CS.decode(m.data)[k]).name

    def close(self):
        self.stop = True
        self.t.join()
        if self.bus is not None:
            self.bus.shutdown()




def wait_for(cond, timeout_s, what):
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, f"{what}: not within {timeout_s} s"
        time.sleep(0.1)


@pytest.fixture
def console():
    channel = f"con-{uuid.uuid4().hex[:10]}"
    term = Terminal("--set", f'bus.channel="{channel}"', "--set", "runner.cpu=-1",
                    "--set", "runner.rig_cpu=-1")
    sniff = None
    try:
        wait_for(lambda: len(children(term.proc.pid)) == 3, 90, "agent, controller and rig up")
        kids = children(term.proc.pid)
        sniff = Sniffer(channel)          # after the console's agent holds the channel
        wait_for(lambda: len(sniff.cmds) > 100, 90, "the controller answering")
        yield term, sniff, kids
    finally:
        if sniff is not None:
            sniff.close()
        if term.proc.poll() is None:
            term.proc.kill()
            term.proc.wait()


def heating(term, sniff):
    """Arm and send 5 deg until the controller heats a wire.  A timeout the loop latches
    on its own is cleared and the arming tried again only when the machine held a process
    of the run back that long (tests/helpers/stalls.py), at most 3 times."""
    for attempt in range(1, 4):
        with RunQueueWatch() as watch:
            term.type("a")
            time.sleep(0.5)
            if attempt == 1:
                for k in ("s", "5", "\r"):
                    term.type(k)
                    time.sleep(0.1)
            try:
                wait_for(lambda: any(p > 0 or n > 0 for _, p, n in sniff.cmds[-200:]), 10, "heating")
                return
            except AssertionError:
                pass
        if not rearm_on_stall("the console's arming", attempt, sniff.fault, watch,
                              ["runner.cpu=-1", "runner.rig_cpu=-1"]):
            raise AssertionError(f"the controller did not heat (attempt {attempt}; its "
                                 f"fault {sniff.fault})")
        term.type("c")
        time.sleep(0.5)
    raise AssertionError("the controller never heated in 3 armings")


def ended_cleanly(term, sniff, kids, rc):
    try:
        got = term.proc.wait(60)
    except subprocess.TimeoutExpired:
        got = "still running after 60 s"
    assert got == rc, re.sub(r"\x1b\[[0-9;?<>]*[a-zA-Z]", "", term.text())[-3000:]
    wait_for(lambda: not any(Path(f"/proc/{k}").exists() for k in kids), 15, "children gone")
    time.sleep(0.3)
    _, p, n = sniff.cmds[-1]
    assert (p, n) == (0.0, 0.0), sniff.cmds[-5:]


def test_q_quits_with_exit_0_heaters_off_last_and_no_child_left(console):
    term, sniff, kids = console
    heating(term, sniff)
    term.type("q")
    ended_cleanly(term, sniff, kids, 0)
    assert "HELD: bench console" in term.text()


def test_sigterm_is_143_with_the_heaters_off_last(console):
    term, sniff, kids = console
    heating(term, sniff)
    term.proc.send_signal(signal.SIGTERM)
    ended_cleanly(term, sniff, kids, 128 + signal.SIGTERM)


def test_the_terminal_closing_is_129_with_the_heaters_off_last(console):
    term, sniff, kids = console
    heating(term, sniff)
    term.hang_up()
    ended_cleanly(term, sniff, kids, 128 + signal.SIGHUP)


def test_sigkill_of_the_console_takes_its_children_and_the_heaters_go_off(console):
    term, sniff, kids = console
    heating(term, sniff)
    term.proc.send_signal(signal.SIGKILL)
    ended_cleanly(term, sniff, kids, -signal.SIGKILL)
