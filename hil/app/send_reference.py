"""``sma-hil send-reference DEG``: Reference frames (0x160) on a bench's channel, as any CAN
tool could send them (docs/protocol.md, "Reference from the bus"): one (``--once``), or
one per period (default: the DBC's 10 ms cycle) so that the controller's reference stays
fresh, for ``--duration`` seconds or until interrupted.  ``--rate`` makes a ramp,
angle = DEG + RATE t in ANGLE_RATE mode, held (rate 0) once it reaches the bench's
``reference.max_angle_deg``.

It joins a channel another node holds, so on ``sma_local`` the bench must name one
(``--set bus.channel=NAME``: the console shows its own), and somebody must be on it.  The
values are checked against the bench's ``[reference]`` limits before anything is sent: a
frame the controller would refuse is bad input here (exit 2).

Verdict: held when every frame went out; interrupted (Ctrl-C: 130) once it was sending
periodically without ``--duration``.
"""
from __future__ import annotations

import math
import sys
import time

from drivers.transports.bus import claim, open_bus, send_frame
from drivers.errors import ConfigError, SmaHilError, TransportError
from drivers.protocol import load_protocol
from firmware_model.dbc_facts import CYCLE_S, ReferenceMode
from hil.outcome import summary, verdict as vd
from hil.runtime.loops import StopFlag

SEND_TIMEOUT_S = 0.005


def check_request(cfg, deg: float, rate: float, period: float | None) -> None:
    """Bad input before any work: what the controller of this bench would refuse."""
    r = cfg.reference
    if abs(deg) > r.max_angle_deg:
        raise ConfigError(cfg.path, "DEG", f"{deg:g} deg: allowed |DEG| <= reference.max_angle_deg "
                          f"= {r.max_angle_deg:g} (the controller refuses more)")
    if abs(rate) > r.max_rate_deg_s:
        raise ConfigError(cfg.path, "--rate", f"{rate:g} deg/s: allowed |RATE| <= "
                          f"reference.max_rate_deg_s = {r.max_rate_deg_s:g}")
    if period is not None and period >= r.timeout_s:
        raise ConfigError(cfg.path, "--period", f"{period:g} s: must be below reference.timeout_s "
                          f"= {r.timeout_s:g} s, or the reference goes stale between frames")
    if cfg.bus.interface == "sma_local" and cfg.bus.channel is None:
        raise ConfigError(cfg.path, "bus.channel", "sma-hil send-reference joins the channel of "
                          "a running bench: name it with --set bus.channel=NAME (the console "
                          "shows its own)")


def ramp(deg: float, rate: float, t: float, max_deg: float) -> tuple[float, float]:
    """(angle, rate) in degrees at ``t`` seconds: DEG + RATE t, held at +-max_deg."""
    a = deg + rate * t
    if abs(a) >= max_deg and rate != 0.0:
        return math.copysign(max_deg, a), 0.0
    return a, rate


def run(args, cfg, bench: str) -> int:
    period = CYCLE_S["Reference"] if args.period is None else args.period
    rate = args.rate or 0.0
    proto = load_protocol()
    codec, sender = proto.codec("Reference"), proto.sender("Reference")
    bus_cfg, _ = claim(cfg.bus, join=True)
    bus = open_bus(bus_cfg)
    stop = StopFlag().install()
    sent = 0
    try:
        if bus_cfg.interface == "sma_local" and bus.peers == 0:
            raise SmaHilError(f"nobody is on sma_local channel {bus_cfg.channel!r}: start the "
                              "bench first (sma-hil console, sma-hil controller)")
        t0 = time.monotonic()
        end = None if args.duration is None else t0 + args.duration
        k = 0
        while not stop.set:
            a, w = ramp(args.deg, rate, k * period, cfg.reference.max_angle_deg)
            m = ReferenceMode.ANGLE_RATE if w != 0.0 else ReferenceMode.ANGLE
            send_frame(bus, codec.frame_id, sender.encode((m, math.radians(a), math.radians(w))),
                       SEND_TIMEOUT_S)
            sent += 1
            k += 1
            due = t0 + k * period
            if args.once or (end is not None and due > end):
                break
            time.sleep(max(0.0, due - time.monotonic()))
    except TransportError as err:
        raise SmaHilError(f"sending failed after {sent} frames: {err}") from err
    finally:
        bus.shutdown()
    v = vd.Verdict("send Reference frames", interrupted=vd.signal_name(stop.signal))
    v.add("frames_sent", sent > 0, sent, ">= 1", "no frame was sent")
    what = (f"ramp from {args.deg:g} deg at {rate:g} deg/s (ANGLE_RATE)" if args.rate is not None
            else f"{args.deg:g} deg (ANGLE)")
    print("\n".join(summary.verdict_lines(v.as_dict()) + [
        f"sent      {sent} Reference frame{'s' if sent != 1 else ''}: {what}, "
        + ("once" if args.once else f"every {period * 1e3:g} ms"),
        f"bus       {bus_cfg.describe()} ({bench})"]), file=sys.stdout)
    return vd.exit_status(stop.signal, v)
