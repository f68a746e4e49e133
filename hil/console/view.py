"""What the console shows, as plain data and text (no Textual here, so it is testable and
the app stays a thin shell): the plot series over the last ``SPAN_S`` seconds, and the
status panel's lines from the agent's snapshot and the controller's live line."""
from __future__ import annotations

from collections import deque

SPAN_S = 10.0
MAX_POINTS = 600               # 50 samples a second over SPAN_S, and some


class Series:
    """The plot data: time, angle, reference, both wire temperatures."""

    def __init__(self):
        self.t, self.angle, self.ref, self.tp, self.tn = (deque(maxlen=MAX_POINTS) for _ in range(5))

    def extend(self, samples) -> None:
        for t, angle, ref, tp, tn in samples:
            for d, v in ((self.t, t), (self.angle, angle), (self.ref, ref), (self.tp, tp),
                         (self.tn, tn)):
                d.append(v)

    def window(self, values) -> tuple[list, list]:
        """(t, v) of the last SPAN_S seconds, gaps (None) left out."""
        if not self.t:
            return [], []
        t0 = self.t[-1] - SPAN_S
        pts = [(t, v) for t, v in zip(self.t, values) if v is not None and t >= t0]
        return [p[0] for p in pts], [p[1] for p in pts]


def _f(v, fmt=".2f", unit="") -> str:
    return "-" if v is None else f"{v:{fmt}}{unit}"


def _lat(d) -> str:
    if not d or d.get("p50") is None:
        return "-"
    return f"p50 {d['p50']:.0f} / p99 {d['p99']:.0f} us"


def status_lines(snap: dict | None, live: dict | None, rig: dict | None, info: dict) -> list[str]:
    """The panel: states and faults first (what an operator must see at once).  ``live``:
    the controller's live line, ``rig``: the virtual rig's (None: none yet, or external)."""
    lines = [f"bench       {info.get('bench', '-')}", f"channel     {info.get('channel', '-')}",
             f"processes   {info.get('processes', '-')}"]
    if snap is None:
        return lines + ["", "waiting for the bus agent ..."]
    c, r = snap["controller"], snap["rig"]
    stop = snap.get("stop")
    lines += [
        "",
        f"controller  {c['state'] or '-':<9} fault {c['fault'] or '-'}",
        f"rig         {r['state'] or '-':<9} fault {r['fault'] or '-'}",
        f"latched     {', '.join(snap['faults_seen']) or 'none'}",
        "",
        f"angle       {_f(snap['angle_deg'], '7.2f', ' deg')}",
        f"reference   {_f(snap['ref_deg'], '7.2f', ' deg')}  " + _sending(snap, live),
        f"wires       pos {_f(snap['temps_K'][0], '.1f', ' K')}  neg {_f(snap['temps_K'][1], '.1f', ' K')}"
        f"  heaters {'+' if snap['heaters_on'][0] else '.'}{'-' if snap['heaters_on'][1] else '.'}",
        f"duties      {_duties(snap['duties'])}",
        "",
        f"frames      {snap['frames']}  rejected {snap['rejected']}  unknown {snap['unknown']}",
        f"missed      {snap['missed']} reports not answered (bus)"
        + ("" if live is None else f"; {live['missed_reports']} (controller)"),
        "latency     " + ("-" if rig is None else f"{_lat(_us(rig['latency']))} (rig: "
                          "report sent -> command received, last second)"),
        "response    " + ("-" if live is None else f"{_lat(_us(live['response']))} (controller: "
                          "report received -> command sent)"),
        "lateness    " + ("-" if live is None else
                          f"{_lat(_us(live['lateness']))}, work {_lat(_us(live['work']))}"
                          f" (controller loop, last second)"),
    ]
    if stop is not None:
        nc = stop["next_command"]
        lines.append("e-stop      " + ("not acknowledged yet" if stop["ack_ms"] is None else
                     f"ack {stop['ack_ms']:.2f} ms, next command "
                     f"{'-' if nc is None else _duties(nc)}"
                     + ("" if stop["off_ms"] is None else f" at {stop['off_ms']:.2f} ms")
                     + f", heating after {stop['heating_after']}"))
    if snap.get("recording"):
        lines.append(f"recording   {snap['recording']} ({snap['recorded']} frames)")
    return lines


def _sending(snap, live) -> str:
    s = snap["sending"]
    who = {"scenario": "console: scenario", "setpoint": "console: set-point",
           None: "console: not sending"}[s["mode"]]
    if snap.get("ref_source") == "bus":
        who += ", another sender on the bus"
    if live is not None and live.get("reference") is not None:
        fresh = live["reference"]["fresh"]
        who += f"; controller follows {live['theta_d_deg']:.2f} deg" + ("" if fresh else " (stale)")
    return f"({who})"


def _duties(d) -> str:
    return "-" if d is None else f"pos {d[0]:.3f}  neg {d[1]:.3f}"


def _us(d):
    return None if d is None else {"p50": d.get("p50_us"), "p99": d.get("p99_us")}
