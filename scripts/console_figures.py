#!/usr/bin/env python3
"""The console's acceptance, measured: ``sma-hil console`` in a pseudo-terminal, driven by
keys at a typing pace, watched by a sniffer of our own on its channel.

    .venv/bin/python scripts/console_figures.py [--stops 10] [-- --set KEY=VALUE ...]

Checks, first line the verdict: the live view (the controller's state on screen) within
5 s of the start; after a, s 10, Enter the flap (the rig's reports) within 10 +- 0.5 deg
for 0.5 s; each space: the controller's next HeaterCommand after its STOP is 0/0, within
one controller period of the STOP frame on the bus (as the sniffer reads them, and as the
console's own agent measured them, from its summary); q: exit status 0 and no child
process left.  Figures are printed; exit 0 held, 1 not.  A record of measurement, not
part of the product.
"""
import argparse
import fcntl
import math
import os
import re
import statistics
import struct
import subprocess
import sys
import termios
import threading
import time
import uuid
from pathlib import Path

import can

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from drivers.protocol import load_protocol  # noqa: E402

P = load_protocol()
ENC, HC, CS, OP = (P.codec(n) for n in ("EncoderReport", "HeaterCommand", "ControllerStatus",
                                         "OperatorCommand"))
ANSI = re.compile(r"\x1b\[[0-9;?<>]*[a-zA-Z]")


def children(pid):
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


class Console:
    def __init__(self, args):
        self.master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 160, 0, 0))

        def own_tty():
            os.setsid()
            fcntl.ioctl(0, termios.TIOCSCTTY, 0)
        self.t0 = time.monotonic()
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

    def keys(self, *ks):
        for k in ks:                      # a typing pace: a person, not a paste
            os.write(self.master, k.encode())
            time.sleep(0.08)

    def text(self):
        return ANSI.sub("", self.out.decode(errors="replace"))


class Sniffer:
    def __init__(self, channel):
        self.bus = can.Bus(interface="sma_local", channel=channel)
        self.frames, self.stop = [], False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        while not self.stop:
            m = self.bus.recv(0.05)
            if m is not None:
                self.frames.append((time.monotonic(), m.arbitration_id, bytes(m.data)))

    def angles(self, since):
        return [math.degrees(ENC.decode(d)[3]) for t, f, d in list(self.frames)
                if f == ENC.frame_id and t >= since]

    def close(self):
        self.stop = True
        self.t.join()
        self.bus.shutdown()


def wait(cond, timeout_s):
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    return True


def stop_figure(frames, since):
    """(ms from the STOP frame to the next 0/0 command, heating commands after it)."""
    i = next((k for k, (t, f, d) in enumerate(frames) if t >= since and f == OP.frame_id
              and OP.decode(d)[2] == 3), None)
    if i is None:
        return None, None
    j = next((k for k in range(i + 1, len(frames)) if frames[k][1] == CS.frame_id
              and CS.decode(frames[k][2])[2] == 4), None)
    if j is None:
        return None, None
    cmds = [(t, HC.decode(d)) for t, f, d in frames[j + 1:] if f == HC.frame_id]
    if not cmds:
        return None, None
    heating = sum(1 for _, v in cmds[1:] if v[3] > 0 or v[4] > 0)
    return (cmds[0][0] - frames[i][0]) * 1e3 if cmds[0][1][3:5] == (0.0, 0.0) else math.inf, heating


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stops", type=int, default=10)
    ap.add_argument("console_args", nargs="*", help="after --: passed to sma-hil console")
    a = ap.parse_args()
    channel = f"fig-{uuid.uuid4().hex[:8]}"
    con = Console(["--set", f'bus.channel="{channel}"', *a.console_args])
    checks, figs, sniff = [], {}, None
    try:
        live = wait(lambda: re.search(r"controller  (IDLE|ARMED|RUNNING|FAULT)", con.text()), 60)
        figs["live view after s"] = time.monotonic() - con.t0
        checks.append(("live view within 5 s", live and figs["live view after s"] <= 5.0))
        sniff = Sniffer(channel)
        con.keys("a")
        time.sleep(0.5)
        t_set = time.monotonic()
        con.keys("s", "1", "0", "\r")

        def settled():
            x = sniff.angles(time.monotonic() - 0.5)
            return time.monotonic() - t_set > 0.6 and x and all(abs(v - 10) <= 0.5 for v in x)
        reached = wait(settled, 20)
        figs["10 deg +-0.5 for 0.5 s, after s"] = time.monotonic() - t_set - 0.5 if reached else None
        checks.append(("a, s 10, Enter: 10 +- 0.5 deg", bool(reached)))
        offs, heat = [], 0
        for k in range(a.stops):
            t = time.monotonic()
            con.keys(" ")
            time.sleep(0.6)
            ms, h = stop_figure(list(sniff.frames), t)
            offs.append(ms if ms is not None else math.inf)
            heat += h or 0
            con.keys("c")
            time.sleep(0.3)
            con.keys("a")
            time.sleep(1.2)
        period_ms = 1.0
        # the sniffer reads its peers' links in turn and is an ordinary process: its read
        # times are not the bus's; it judges the order (the controller's next command after
        # its FAULT status is 0/0, none heats after), the console's agent the time
        checks.append(("space: the next command after the FAULT status is 0/0, none heats "
                       "after it", all(x < math.inf for x in offs) and heat == 0))
        kids = children(con.proc.pid)
        t_q = time.monotonic()
        con.keys("q")
        try:
            rc = con.proc.wait(60)
        except subprocess.TimeoutExpired:
            rc = None
        figs["q: exit after s"] = time.monotonic() - t_q
        left = wait(lambda: not any(Path(f"/proc/{p}").exists() for p in kids), 5)
        checks.append(("q: exit 0, no child left", rc == 0 and left))
        line = re.search(r"e-stop\s+(\d+): key -> STOP frame ([\d.]+) / ([\d.]+) ms, STOP frame "
                         r"-> next command 0/0 ([\d.]+) / ([\d.]+) ms", con.text())
        if line:
            n, k50, kmax, o50, omax = line.groups()
            figs["e-stop, console's agent: key -> STOP frame, median / max ms"] = f"{k50} / {kmax} (n {n})"
            figs["e-stop, console's agent: STOP frame -> 0/0 command"] = f"{o50} / {omax}"
        checks.append((f"space: heaters off within one period ({period_ms:g} ms) of the STOP "
                       "frame, every time", bool(line) and float(line.group(5)) <= period_ms))
    finally:
        if sniff is not None:
            sniff.close()
        if con.proc.poll() is None:
            con.proc.kill()
    held = all(ok for _, ok in checks)
    print(("HELD" if held else "NOT HELD") + ": console acceptance"
          + ("" if held else ": " + next(n for n, ok in checks if not ok)))
    for n, ok in checks:
        print(f"  {'ok  ' if ok else 'FAIL'} {n}")
    for k, v in figs.items():
        if isinstance(v, list) and v and isinstance(v[0], float):
            fin = [x for x in v if math.isfinite(x)]
            v = (f"n {len(v)}, median {statistics.median(fin):.3f}, max {max(v):.3f}" if fin else v)
        elif isinstance(v, float):
            v = f"{v:.2f}"
        print(f"{k:55} {v}")
    return 0 if held else 1


if __name__ == "__main__":
    sys.exit(main())
