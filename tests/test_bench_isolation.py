"""A default bench on a shared machine (docs/bus.md's guarantees, at the level of `sma-hil run`):
it holds no network socket at all (so nothing of it can leave the host), another local
user who tries every endpoint its processes hold changes nothing, and three benches at
once do not disturb each other."""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drivers.protocol import load_protocol
from tests.helpers.procs import tree
from hil.measure.runqueue import RunQueueWatch
from tests.helpers.stalls import ATTEMPTS, Stall, again, rerun_on_stall, stall_reason

NOBODY = 65534


def run(*args, cwd):
    return subprocess.Popen([sys.executable, "-m", "hil", "run", *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)




def started(p) -> list[int]:
    """The run's processes once its rig child runs (and a second more: both on the bus).
    Not a fixed wait: on a clean clone the parent first compiles the firmware into
    numba's empty cache, which takes longer than a run's usual start."""
    deadline = time.monotonic() + 120
    while len(tree(p.pid)) < 2 and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    return tree(p.pid)


def socket_inodes(pid: int) -> set[int]:
    out = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            out.add(int(target[8:-1]))
    return out


def inet_inodes() -> set[int]:
    """Inodes of every IPv4/IPv6 socket on this machine (TCP, UDP, raw)."""
    out = set()
    for table in ("tcp", "tcp6", "udp", "udp6", "raw", "raw6", "udplite", "udplite6"):
        try:
            lines = Path(f"/proc/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        out |= {int(line.split()[9]) for line in lines if len(line.split()) > 9}
    return out


def test_a_default_run_holds_no_network_socket(tmp_path):
    def once():                       # the sockets are checked on every attempt
        p = run("--duration", "4", "--quiet", "--json", tmp_path / "s.json", cwd=tmp_path)
        try:
            pids = started(p)
            assert len(pids) >= 2, "the rig child was not running"
            held = set().union(*(socket_inodes(q) for q in pids))
            assert held, "no socket at all: the bench is not on its bus"
            assert not held & inet_inodes(), "a bench process holds an IPv4/IPv6 socket"
        finally:
            out, err = p.communicate(timeout=60)
        return subprocess.CompletedProcess(p.args, p.returncode, out + err)
    r = rerun_on_stall(once, tmp_path / "s.json", "a default run's sockets")
    assert r.returncode == 0, r.stdout


# Everything the outsider needs is imported before it drops to uid nobody (the interpreter
# may live where nobody cannot read); then it tries every endpoint the bench holds.
OUTSIDER = r"""
import errno, glob, json, os, socket, sys
import can, can.interface
can.interface._get_class_for_interface("sma_local")
a = json.loads(sys.argv[1])
os.setgroups([]); os.setgid(a["uid"]); os.setuid(a["uid"])
tried = []
def attempt(what, fn):
    try:
        fn(); tried.append([what, "ok"])
    except Exception as err:
        tried.append([what, errno.errorcode.get(getattr(err, "errno", 0) or 0, type(err).__name__)])
frames = [bytes(r) for r in a["frames"]]
def flood(path):
    for kind in (socket.SOCK_SEQPACKET, socket.SOCK_DGRAM, socket.SOCK_STREAM):
        s = socket.socket(socket.AF_UNIX, kind)
        try:
            s.connect(path)
            for f in frames:
                s.send(f)
        finally:
            s.close()
for pid in a["pids"]:
    attempt(f"list fds of {pid}", lambda: os.listdir(f"/proc/{pid}/fd"))
    for fd in range(64):
        attempt(f"open socket {pid}/{fd}", lambda: flood(f"/proc/{pid}/fd/{fd}"))
for d in a["dirs"]:
    attempt(f"list {d}", lambda: os.listdir(d))
    for p in glob.glob(d + "/*/*.sock"):
        attempt(f"reach {p}", lambda: flood(p))
def join():
    # the same channel name, as this user: a namespace of its own (its own runtime
    # directory); reaching the bench would mean hearing its frames
    with can.Bus(interface="sma_local", channel=a["channel"]) as bus:
        heard = sum(bus.recv(0.05) is not None for _ in range(10))
    if heard:
        raise RuntimeError(f"heard {heard} frames of the bench")
attempt("join the channel", join)
for port in (43113, 5000, 2024):
    def udp():
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for f in frames:
            s.sendto(f, ("127.0.0.1", port))
        s.close()
    attempt(f"udp {port}", udp)
print(json.dumps(tried))
"""


def forged_frames() -> list[list[int]]:
    """E2E-valid frames that would matter (both duties: the rig latches; a FAULT status)
    and garbage of every length."""
    proto = load_protocol()
    hc = proto.sender("HeaterCommand")
    cs = proto.sender("ControllerStatus")
    good = [hc.encode((k, 1.0, 1.0)) for k in range(4)] + [cs.encode((4, 3)) for _ in range(4)]
    return [list(f) for f in good] + [list(os.urandom(n)) for n in range(0, 40, 3)]


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to become another user (CI runs as root)")
def test_another_user_trying_every_endpoint_changes_nothing(tmp_path):
    from drivers.transports.local_dir import runtime_dir

    def once():                       # the outsider tries again on every attempt
        p = run("--duration", "5", "--json", tmp_path / "x.json", cwd=tmp_path)
        pids = started(p)
        assert len(pids) >= 2, "the rig child was not running"
        channel = None
        for line in iter(p.stderr.readline, ""):
            if "sma_local channel" in line:
                channel = line.split("'")[1]
                break
        arg = json.dumps({"uid": NOBODY, "pids": pids, "channel": channel,
                          "dirs": [runtime_dir()[0]], "frames": forged_frames()})
        r = subprocess.run([sys.executable, "-c", OUTSIDER, arg], capture_output=True,
                           text=True, timeout=60)
        out, err = p.communicate(timeout=60)
        assert r.returncode == 0, r.stderr
        tried = json.loads(r.stdout)
        reached = [t for t in tried if t[1] == "ok" and not t[0].startswith(("udp", "join"))]
        assert ["join the channel", "ok"] in tried    # it joined a channel of its own
        assert not reached, reached                   # nothing of the bench let it in
        return subprocess.CompletedProcess(p.args, p.returncode, out, err)
    done = rerun_on_stall(once, tmp_path / "x.json", "the outsider's run")
    out, err = done.stdout, done.stderr
    assert done.returncode == 0 and "Traceback" not in err, out + err
    m = json.loads((tmp_path / "x.json").read_text())
    assert m["verdict"]["held"] and m["controller"]["frames_rejected"] == 0
    assert m["rig"]["frames_rejected"] == 0 and m["rig"]["rig_first_fault"] == "NONE"


def test_three_benches_at_once_all_hold(tmp_path):
    for attempt in range(1, ATTEMPTS + 1):       # the three again if one failed on timing
        for f in tmp_path.glob("*.json"):         # alone (tests/helpers/stalls.py)
            f.unlink()
        with RunQueueWatch() as watch:
            ps = [run("--duration", "3", "--json", tmp_path / f"{i}.json", cwd=tmp_path)
                  for i in range(3)]
            results = [p.communicate(timeout=120) for p in ps]
        whys = [stall_reason(p.returncode, tmp_path / f"{i}.json") for i, p in enumerate(ps)]
        stalled = [w for w in whys if w is not None]
        others = [p for p, w in zip(ps, whys) if p.returncode != 0 and w is None]
        if others or not stalled or not again("three benches at once", attempt,
                                              Stall.all_of(stalled), watch):
            break
    for i, (p, (out, err)) in enumerate(zip(ps, results)):
        assert p.returncode == 0, out + err
        m = json.loads((tmp_path / f"{i}.json").read_text())
        assert m["controller"]["frames_rejected"] == 0 and m["rig"]["frames_rejected"] == 0
    channels = {json.loads((tmp_path / f"{i}.json").read_text())["bus"] for i in range(3)}
    assert len(channels) == 3                     # each on a channel of its own

