"""Where the bridge's own cost goes (docs/realtime.md, "The bridge's own cost").

    python -m hil.benchmarks.bridge_cost stages [--seconds 5]   # per-stage probes in the real loop
    python -m hil.benchmarks.bridge_cost pairs [--rounds 5]     # compiled frames off / on, alternating
    python -m hil.benchmarks.bridge_cost cold-start             # a ControllerNode on an empty numba cache
    python -m hil.benchmarks.bridge_cost dispatch [--calls 3000] # a compiled call, dispatched or not
    python -m hil.benchmarks.bridge_cost hot                    # the report -> command path, hot and cold
    python -m hil.benchmarks.bridge_cost floor                  # a responder that does no work at all
    python -m hil.benchmarks.bridge_cost blocks [--count 3]     # each bridge block's first round trips

``stages`` runs the bridge phase of ``sma-hil latency`` with clock probes around the
report's handling, the tick, the compiled call and sma_local's socket call (a proxy of
each link's socket, in this process), and prints
each stage's p50 / p90.  The probes cost ~1 µs each on a cold cache, so the stages sum
to more than a plain run's own cost.  ``pairs`` runs that bridge phase with
``ControllerNode(compiled_frames=False)`` and ``True`` in turn (3 s each) and prints each
run's own cost p50.  ``cold-start`` builds a ControllerNode in a child process with
``NUMBA_CACHE_DIR`` set to an empty directory, then again from that cache.  ``dispatch``
times the controller's two compiled calls through numba's dispatcher and through their
entry points (``firmware_model.jit.entry_point``), each call after 0.9 ms asleep (cold
caches, as in the 1 kHz loop) and back to back (hot), at SCHED_FIFO when permitted.
``hot`` feeds one controller, running, reports in its own process (``handle``, then
``command`` with its send to a peer on sma_local that does not sleep): back to back
(hot), each after 0.9 ms asleep (cold: the CPU may go idle, as in the 1 kHz loop), and
each after 0.9 ms of spinning (spun: as long a wait, the CPU kept busy), and prints both
stages' p50.  Cold against spun isolates what an idle CPU costs the next report.
``floor`` is the least any Python responder costs on this machine: two processes on a
``SOCK_SEQPACKET`` pair (what each sma_local link is), one sending a record at 1 kHz as
the rig does, the other answering each with a record and doing nothing else, both at
SCHED_FIFO 80 when permitted and not pinned, as the default bench runs.  It prints the
responder's own cost (record received -> answer sent) and its send call, as ``sma-hil
latency`` prints the bridge's: with both ends waiting asleep (as the bridge and the rig
do), then both busy-waiting (no idle CPU, no wake-up in the send; the responder then
keeps a CPU busy for the whole run), and what the first leaves of the 15 µs goal.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from drivers.transports import local_bus as lb
from drivers.transports.bus import claim
from firmware_model import dbc_frames, frames
from hil.benchmarks import latency
from hil.bench import assembly, benches, config
from hil.nodes import controller as ctl

BENCH = "virtual_rig"


def _bridge(seconds: float, compiled_frames: bool = True):
    path = benches.resolve(BENCH)
    cfg = config.load(path)
    bus_cfg, child_sets = claim(cfg.bus)
    cfg = dataclasses.replace(cfg, bus=bus_cfg)
    return latency.bridge(cfg, str(path), seconds, [a for o in child_sets for a in ("--set", o)],
                          compiled_frames=compiled_frames)


def stages(seconds: float) -> None:
    mono, rec = time.monotonic_ns, {k: [] for k in ("stamp", "h0", "h1", "c0", "f0", "f1",
                                                    "s0", "s1", "t1")}

    def timed(fn, before, after, only=lambda *a: True):
        """``fn`` with a clock read before and after each call that ``only`` selects."""
        def probed(*a):
            if not only(*a):
                return fn(*a)
            rec[before].append(mono())
            r = fn(*a)
            rec[after].append(mono())
            return r
        return probed

    def wrap(cls, name, before, after, only=lambda *a: True):
        setattr(cls, name, timed(getattr(cls, name), before, after, only))

    handle = ctl.ControllerNode.handle

    def stamped(self, msg, now):
        if msg.arbitration_id == dbc_frames.EncoderReport_ID:
            rec["stamp"].append(now)
        handle(self, msg, now)
    ctl.ControllerNode.handle = stamped
    wrap(ctl.ControllerNode, "handle", "h0", "h1",
         lambda self, msg, now: msg.arbitration_id == dbc_frames.EncoderReport_ID)
    wrap(ctl.ControllerNode, "command", "c0", "t1")
    entry = ctl.entry_point             # the node's command_out: its entry point, probed

    def probed_entry(fn, *args):
        held = entry(fn, *args)
        return timed(held, "f0", "f1") if fn is frames.command_out else held
    ctl.entry_point = probed_entry
    command_id = dbc_frames.HeaterCommand_ID.to_bytes(2, "little")   # in a record's bytes 4-5

    class ProbedSocket:          # a link's socket, its send of a HeaterCommand timed
        def __init__(self, sock):
            self._sock = sock
            self.send = timed(sock.send, "s0", "s1", lambda record, flags=0: record[4:6] == command_id)

        def __getattr__(self, name):
            return getattr(self._sock, name)
    link_init = lb._Link.__init__

    def probed_link(self, sock, *a, **k):
        link_init(self, sock, *a, **k)
        self.sock = ProbedSocket(sock)
    lb._Link.__init__ = probed_link
    try:
        _bridge(seconds)
    finally:
        ctl.entry_point, lb._Link.__init__ = entry, link_init
    a = {k: np.array(v, dtype=np.int64) for k, v in rec.items()}

    def after(t, later):               # each t's first event in ``later`` at or after it
        i = np.searchsorted(later, t)
        ok = i < len(later)
        return ok, i[ok]

    def show(name, d):
        d = d[(d >= 0) & (d < 5_000_000)] / 1e3
        print(f"{name:34s} p50 {np.percentile(d, 50):7.1f}  p90 {np.percentile(d, 90):7.1f} us"
              f"  (n = {d.size})")
    ok, c = after(a["h1"], a["c0"])
    h0, h1, stamp, c0 = a["h0"][ok], a["h1"][ok], a["stamp"][ok], a["c0"][c]
    okf, f = after(c0, a["f0"])
    oks, s = after(a["f1"][f], a["s0"])
    okt, t = after(a["s1"][s], a["t1"])
    show("stamp -> handling the report", h0 - stamp)
    show("handling the report", h1 - h0)
    show("handled -> the tick's command()", c0 - h1)
    show("command() -> the compiled call", a["f0"][f] - c0[okf])
    show("the compiled call", a["f1"][f] - a["f0"][f])
    show("-> the socket call", a["s0"][s] - a["f1"][f][oks])
    show("the socket call (kernel)", a["s1"][s] - a["s0"][s])
    show("-> command() returned", a["t1"][t] - a["s1"][s][okt])
    show("own cost: stamp -> command() returned", a["t1"][c] - stamp)


def pairs(rounds: int) -> None:
    own = {False: [], True: []}
    for _ in range(rounds):
        for compiled in (False, True):
            br = _bridge(3.0, compiled)
            assert (br.node._fast is not None) == compiled
            own[compiled].append(br.sched.stats()["response"]["p50_us"])
            print(f"compiled frames {'on ' if compiled else 'off'}: own cost p50 "
                  f"{own[compiled][-1]:.1f} us", flush=True)
    for compiled, v in own.items():
        print(f"{'on ' if compiled else 'off'}: median of {len(v)} runs {np.median(v):.1f} us")


def cold_start() -> None:
    code = ("import time, can; from hil.bench import assembly, config; from drivers.protocol "
            "import load_protocol; "
            f"cfg = config.load({benches.resolve('virtual_rig')!r}); "
            "b = can.Bus(interface='virtual', channel='cold'); t = time.perf_counter(); "
            "n = assembly.controller_node(cfg, load_protocol(), assembly.send_port(b)); "
            "print(f'{time.perf_counter() - t:.2f} s, compiled frames: {n._fast is not None}'); "
            "b.shutdown()")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for what in ("empty cache", "from that cache"):
            r = subprocess.run([sys.executable, "-c", code], env=env,
                               capture_output=True, text=True, check=True)
            print(f"ControllerNode, {what}: {r.stdout.strip()}")


def dispatch(calls: int) -> None:
    import can
    from drivers.protocol import load_protocol
    from firmware_model.jit import entry_point
    cfg = config.load(benches.resolve(BENCH))
    bus = can.Bus(interface="virtual", channel=f"dispatch-{os.getpid()}")
    try:
        node = assembly.controller_node(cfg, load_protocol(), assembly.send_port(bus))
    finally:
        bus.shutdown()
    state = [a.copy() for a in node.fw.arrays()]
    rx, tx, data = node._rx.copy(), node._tx_buf.copy(), bytearray(dbc_frames.EncoderReport_LEN)
    command_args = (*state, rx, tx, 0, False, 0, 0, float("nan"), float("nan"))
    cases = {"report_in, dispatched": (frames.report_in, (data, -1, rx)),
             "report_in, entry point": (entry_point(frames.report_in, data, -1, rx), (data, -1, rx)),
             "command_out, dispatched": (frames.command_out, command_args),
             "command_out, entry point": (entry_point(frames.command_out, *command_args),
                                          command_args)}
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(80))
    except OSError:
        pass
    clock, cold = time.perf_counter_ns, {k: [] for k in cases}
    for _ in range(calls):
        for name, (fn, args) in cases.items():
            time.sleep(0.0009)
            t0 = clock()
            fn(*args)
            cold[name].append(clock() - t0)
    for name, (fn, args) in cases.items():
        t0 = clock()
        for _ in range(calls):
            fn(*args)
        hot = (clock() - t0) / calls / 1e3
        c = np.array(cold[name][calls // 10:]) / 1e3
        print(f"{name:26s} cold p50 {np.percentile(c, 50):6.2f}  p90 {np.percentile(c, 90):6.2f}"
              f"   hot mean {hot:5.2f} us")


def hot(reports: int = 3000) -> None:
    import can
    from drivers.protocol import load_protocol
    from firmware_model.dbc_facts import RigState
    proto, channel = load_protocol(), f"hot-{os.getpid()}"
    bus = can.Bus(interface="sma_local", channel=channel)
    peer = can.Bus(interface="sma_local", channel=channel)
    try:
        bus.send_data(0x10, b"x")                         # linked both ways
        peer.recv(1.0)
        node = assembly.controller_node(config.load(benches.resolve(BENCH)), proto,
                                        assembly.send_port(bus))
        node.arm()
        node.rig_state, node.rig_status_tick = int(RigState.ARMED), 0
        snd = proto.sender("EncoderReport")
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(80))
        except OSError:
            pass
        clock = time.perf_counter_ns

        def spin(s):                 # the same wait without letting the CPU go idle
            end = time.perf_counter() + s
            while time.perf_counter() < end:
                pass
        for mode, n, wait in (("hot", 3 * reports, None), ("cold", reports, time.sleep),
                              ("spun", reports, spin)):
            handled, commanded = [], []
            for k in range(n):
                msg = can.Message(arbitration_id=dbc_frames.EncoderReport_ID, is_extended_id=False,
                                  data=snd.encode((k & 0xFF, 0.1, 0.0)))
                while peer.recv(0) is not None:
                    pass
                if wait is not None:
                    wait(0.0009)
                node.rig_status_tick = node.ticks
                t0 = clock()
                node.handle(msg, t0)
                t1 = clock()
                node.command(t1)
                t2 = clock()
                node.finish(t1)
                handled.append(t1 - t0)
                commanded.append(t2 - t1)
            assert node.fw.ran, "the controller did not run its law"
            h, c = (np.median(np.array(x[n // 10:])) / 1e3 for x in (handled, commanded))
            print(f"{mode:4s}: handle p50 {h:6.2f} us, command (with its send) p50 {c:6.2f} us")
    finally:
        bus.shutdown()
        peer.shutdown()


def _receive(sock, buf: bytearray, busy: bool) -> int:
    """One record into ``buf``: waiting asleep in the kernel, or spinning on a
    non-blocking receive (``busy``)."""
    import socket
    while busy:
        try:
            return sock.recv_into(buf, len(buf), socket.MSG_DONTWAIT)
        except BlockingIOError:
            pass
    return sock.recv_into(buf, len(buf))


def _bare_responder(sock, n: int, busy: bool) -> None:
    """The child: answer ``n`` records, timing each answer; send the medians back."""
    now, buf, own, snd = time.perf_counter_ns, bytearray(64), [], []
    for _ in range(n):
        k = _receive(sock, buf, busy)
        t0 = now()
        answer = bytes(buf[:k])
        t1 = now()
        sock.send(answer)
        t2 = now()
        own.append(t2 - t0)
        snd.append(t2 - t1)
    sock.send(f"{np.median(own) / 1e3} {np.median(snd) / 1e3}".encode())


def floor(reports: int = 3000) -> None:
    import socket
    from drivers.transports.local_wire import RECORD_SIZE
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(80))   # inherited by the child
        rt = "SCHED_FIFO 80"
    except OSError:
        rt = "not real-time (not permitted)"
    print(f"a bare responder on a SOCK_SEQPACKET pair, {reports} records at 1 kHz, {rt}, not pinned")
    asleep = None
    for label, busy in (("both asleep, as the bridge and the rig wait", False),
                        ("both busy-waiting", True)):
        rig, resp = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        pid = os.fork()
        if pid == 0:                                    # the responder: the bridge's place
            try:
                rig.close()
                _bare_responder(resp, reports, busy)
            finally:
                os._exit(0)
        resp.close()
        now, record, buf, rts = time.perf_counter_ns, bytes(RECORD_SIZE), bytearray(64), []
        due = now() + 10_000_000
        for _ in range(reports):
            wait = due - now()
            if wait > 0:
                time.sleep(wait / 1e9)
            due += 1_000_000
            t0 = now()
            rig.send(record)
            _receive(rig, buf, busy)
            rts.append(now() - t0)
        own, snd = (float(x) for x in rig.recv(64).split())
        os.waitpid(pid, 0)
        rig.close()
        print(f"{label:44s}: own cost p50 {own:5.1f} us, of which the send call {snd:5.1f} us;"
              f" round trip p50 {np.median(rts) / 1e3:5.1f} us")
        asleep = own if asleep is None else asleep
    goal = latency.GOAL_RESPONSE_P50_US
    print(f"the own-cost goal, {goal:g} us p50, leaves {goal - asleep:.1f} us with both ends asleep "
          "for all the bridge does between the two: the report's decode, the law, the command's "
          "encode (`dispatch` times the compiled two after 0.9 ms asleep)")


def blocks(count: int) -> None:
    """``count`` bridge blocks of 0.25 s, as ``sma-hil latency`` runs them: each block's
    first round trips (the rig's, report sent -> command received) and how many of its
    round trips took over 1 ms.  A block whose first answer went to a stale report
    starts at ~10 ms (the rig's backlog while the controller started)."""
    for k in range(count):
        rt = np.asarray(_bridge(0.25).round_trips_ns[-1]) / 1e3
        first = " ".join(f"{x:.0f}" for x in rt[:4])
        print(f"block {k + 1}: {len(rt)} round trips, p50 {np.median(rt):.0f} us, first four "
              f"{first} us, over 1 ms: {int((rt > 1000).sum())}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    sub.add_parser("stages").add_argument("--seconds", type=float, default=5.0)
    sub.add_parser("pairs").add_argument("--rounds", type=int, default=5)
    sub.add_parser("cold-start")
    sub.add_parser("dispatch").add_argument("--calls", type=int, default=3000)
    sub.add_parser("hot")
    sub.add_parser("floor").add_argument("--reports", type=int, default=3000)
    sub.add_parser("blocks").add_argument("--count", type=int, default=3)
    a = ap.parse_args()
    if a.what == "stages":
        stages(a.seconds)
    elif a.what == "pairs":
        pairs(a.rounds)
    elif a.what == "dispatch":
        dispatch(a.calls)
    elif a.what == "hot":
        hot()
    elif a.what == "floor":
        floor(a.reports)
    elif a.what == "blocks":
        blocks(a.count)
    else:
        cold_start()
    return 0


if __name__ == "__main__":
    sys.exit(main())
