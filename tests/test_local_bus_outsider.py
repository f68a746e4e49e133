"""Another local user against a running sma_local channel: nothing works, nothing arrives.

As root (CI), a child process drops to uid/gid 65534 (nobody) and tries to list the runtime and
channel directories, reach every member socket (by path, via /proc/net/unix and via the
members' /proc/<pid>/fd), send well-formed and garbage records, and open the channel
with python-can.  A positive control as root first shows that the same paths do work
for the owner, so the failures are the permission check, not wrong paths.

Also here, for any uid: a bus makes only AF_UNIX sockets, none abstract.
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile

import can
import pytest

from localbus_util import drain, msg, ref_record

pytestmark = pytest.mark.usefixtures("no_leaked_buses")
NOBODY = 65534

# Runs as root only until the privilege drop: the interpreter and its standard library may
# live where uid nobody cannot read (here: /root/.pyenv under a 0700 /root), so everything
# is imported first.  The drop is checked from inside (uid, no capabilities left).
_OUTSIDER = r"""
import errno, json, os, socket, sys
import can, can.interface
can.interface._get_class_for_interface("sma_local")
args = json.loads(sys.argv[1])
os.setgroups([])
os.setgid(args["nobody"])
os.setuid(args["nobody"])
out = [["uid", str(os.getuid()) + "/" + str(os.geteuid())]]
with open("/proc/self/status") as f:
    out.append(["CapEff", [ln.split()[1] for ln in f if ln.startswith("CapEff")][0]])
def attempt(what, fn):
    try:
        fn()
        out.append([what, "ok"])
    except Exception as err:
        name = errno.errorcode.get(getattr(err, "errno", None) or 0, type(err).__name__)
        out.append([what, name])
def reach(path, kind):
    s = socket.socket(socket.AF_UNIX, kind)
    try:
        if kind == socket.SOCK_DGRAM:
            s.sendto(bytes(args["record"]), path)
        else:
            s.connect(path)
            s.send(bytes(args["record"]))
            s.send(b"\xff" * 16)
    finally:
        s.close()
attempt("list /root (control)", lambda: os.listdir("/root"))
attempt("list runtime dir", lambda: os.listdir(args["runtime"]))
attempt("list channel dir", lambda: os.listdir(args["channel_dir"]))
for p in args["sockets"]:
    attempt("stat " + p, lambda: os.stat(p))
    for kind in (socket.SOCK_SEQPACKET, socket.SOCK_DGRAM, socket.SOCK_STREAM):
        attempt(f"reach {p} type {int(kind)}", lambda: reach(p, kind))
with open("/proc/net/unix") as f:
    text = f.read()
rows = [line.split() for line in text.splitlines()[1:]]
listed = [r[7] for r in rows if len(r) > 7 and r[7].startswith("/") and r[7].endswith(".sock")]
out.append(["channel named in /proc/net/unix", str(args["channel"] in text)])
out.append(["member sockets in /proc/net/unix", str(len(listed))])
for p in listed:
    attempt("reach listed " + p, lambda: reach(p, socket.SOCK_SEQPACKET))
for pid in args["pids"]:
    attempt(f"list /proc/{pid}/fd", lambda: os.listdir(f"/proc/{pid}/fd"))
    for name in args["names"]:
        for fd in range(64):
            p = f"/proc/{pid}/fd/{fd}/{name}"
            attempt("reach " + p, lambda: reach(p, socket.SOCK_SEQPACKET))
import can
os.environ["SMA_HIL_BUS_DIR"] = args["runtime"]
attempt("open the channel in its runtime dir",
        lambda: can.Bus(interface="sma_local", channel=args["channel"]).shutdown())
del os.environ["SMA_HIL_BUS_DIR"]
def own_channel():      # the default dir of nobody: a private bus of its own
    bus = can.Bus(interface="sma_local", channel=args["channel"])
    for i in range(10):
        bus.send(can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False))
    bus.shutdown()
attempt("open the same name in its own runtime dir", own_channel)
print(json.dumps(out))
"""


@pytest.fixture
def public_parent(monkeypatch):
    """A runtime dir whose parent any uid may traverse: the 0700 dir is the only barrier."""
    parent = tempfile.mkdtemp(prefix="sma-hil-outsider-", dir="/tmp")   # not $TMPDIR
    os.chmod(parent, 0o755)
    assert os.stat("/tmp").st_mode & 0o001 and os.stat("/").st_mode & 0o001
    monkeypatch.setenv("SMA_HIL_BUS_DIR", os.path.join(parent, "rt"))
    yield parent
    shutil.rmtree(parent)


@pytest.mark.skipif(os.geteuid() != 0, reason="dropping to uid nobody needs root (CI runs "
                    "as root, where this test runs)")
def test_another_uid_can_neither_see_reach_nor_join_a_channel(public_parent):
    nobody_dir = f"/tmp/sma-hil-bus-{NOBODY}"
    existed = os.path.exists(nobody_dir)
    with can.Bus(interface="sma_local", channel="private") as a, \
            can.Bus(interface="sma_local", channel="private") as b:
        sockets = [a.socket_path, b.socket_path]
        for path in sockets:                       # positive control: the owner gets in
            with socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET) as s:
                s.connect(path)
        assert a.recv(0.1) is None and b.recv(0.1) is None   # (the probes carry nothing)
        args = {"runtime": os.path.join(public_parent, "rt"),
                "channel_dir": os.path.dirname(sockets[0]), "sockets": sockets,
                "channel": "private", "pids": [os.getpid()],
                "names": [os.path.basename(p) for p in sockets],
                "record": list(ref_record(0x110, bytes(8))), "nobody": NOBODY}
        env = {k: v for k, v in os.environ.items()
               if k not in ("SMA_HIL_BUS_DIR", "XDG_RUNTIME_DIR")}
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        run = subprocess.run([sys.executable, "-c", _OUTSIDER, json.dumps(args)],
                             env=env, capture_output=True,
                             text=True, timeout=120, cwd="/")
        assert run.returncode == 0, f"the outsider could not run as uid {NOBODY}: " \
                                    f"{run.stderr[-2000:]}"
        results = dict(json.loads(run.stdout.splitlines()[-1]))
        got_a, got_b = drain(a), drain(b)
        assert (got_a, got_b) == ([], [])
        assert a.rx_malformed == b.rx_malformed == a.peers_refused == b.peers_refused == 0
        a.send(msg(1))                             # and the channel still works
        assert len(drain(b, 1)) == 1
    if not existed and os.path.isdir(nobody_dir):
        shutil.rmtree(nobody_dir)

    assert results.pop("uid") == f"{NOBODY}/{NOBODY}"
    assert int(results.pop("CapEff"), 16) == 0          # really no privilege left
    assert results.pop("list /root (control)") == "EACCES"
    assert results.pop("channel named in /proc/net/unix") == "False"
    assert int(results.pop("member sockets in /proc/net/unix")) >= 0
    assert results.pop("open the same name in its own runtime dir") == "ok"
    opened = results.pop("open the channel in its runtime dir")
    assert opened == "RefusedDirectory"      # a can.CanInitializationError
    assert results, "no attempt was made"
    for what, result in results.items():
        if what.startswith("reach listed "):
            # bound through the owner's directory descriptor: /proc/self/fd/N/... means
            # the outsider's own descriptor N, never the member
            assert result in ("ENOENT", "ENOTDIR", "EACCES", "ECONNREFUSED"), what
        else:
            assert result == "EACCES", (what, result)


def _socket_inodes() -> set[int]:
    out = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            out.add(int(target[8:-1]))
    return out


def test_a_bus_makes_only_filesystem_unix_sockets(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_HIL_BUS_DIR", str(tmp_path / "rt"))
    before = _socket_inodes()
    with can.Bus(interface="sma_local", channel="inodes", receive_own_messages=True) as a, \
            can.Bus(interface="sma_local", channel="inodes") as b:
        a.send(msg(1))
        b.send(msg(2))
        assert drain(a, 2) and drain(b, 1)
        ours = _socket_inodes() - before
        unix = {}
        with open("/proc/net/unix") as f:
            for line in f.read().splitlines()[1:]:
                cols = line.split()
                unix[int(cols[6])] = cols[7] if len(cols) > 7 else ""
        inet = set()
        for table in ("tcp", "tcp6", "udp", "udp6", "raw", "raw6"):
            with open(f"/proc/net/{table}") as f:
                inet |= {int(line.split()[9]) for line in f.read().splitlines()[1:]}
    assert len(ours) >= 6                 # 2 listeners, 2 link ends, the own-frame pair
    assert ours <= set(unix) and not ours & inet
    assert not [p for i, p in unix.items() if i in ours and p.startswith("@")]
