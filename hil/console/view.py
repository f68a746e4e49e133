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
    """The panel, at most 20 lines of at most 50 characters: states, faults and the
    emergency stop first (what an operator must see at once).  ``live``: the controller's
    live line, ``rig``: the virtual rig's (None: none yet, or an external rig)."""
    lines = [f"bench       {info.get('bench', '-')}", f"processes   {info.get('processes', '-')}"]
    if snap is None:
        return lines + ["", "waiting for the bus agent ..."]
    c, r = snap["controller"], snap["rig"]
    ref = live.get("reference") if live else None
    lines += [
        "",
        f"controller  {c['state'] or '-':<11} {c['fault'] or '-'}",
        f"rig         {r['state'] or '-':<11} {r['fault'] or '-'}",
        "latched     " + _fit(", ".join(snap["faults_seen"][-2:]) or "none", 38),
    ]
    stop = snap.get("stop")
    if stop is not None:
        lines.append("e-stop      " + estop_text(stop))
    lines += [
        "",
        f"angle       {_f(snap['angle_deg'], '7.2f', ' deg')}",
        f"reference   {_f(snap['ref_deg'], '7.2f', ' deg')}  {_sending(snap)}",
        "followed    " + ("-" if live is None else f"{live['theta_d_deg']:7.2f} deg  "
                          + ("(fresh)" if ref is None or ref["fresh"] else "(stale)")),
        f"wires       pos {_f(snap['temps_K'][0], '5.1f')}  neg {_f(snap['temps_K'][1], '5.1f')} K"
        f"  on {'+' if snap['heaters_on'][0] else '.'}{'-' if snap['heaters_on'][1] else '.'}",
        f"duties      {_duties(snap['duties'])}",
        "",
        f"frames      {snap['frames']}  rejected {snap['rejected']}"
        + ("" if not snap.get("recording") else f"  rec {snap['recorded']}"),
        f"unanswered  {snap['missed']} reports (bus)"
        + ("" if live is None else f", {live['missed_reports']} ticks without"),
        "latency     " + ("-" if rig is None else f"{_lat(_us(rig['latency']))} rig"),
        "response    " + ("-" if live is None else f"{_lat(_us(live['response']))} bridge"),
        "lateness    " + ("-" if live is None else f"{_lat(_us(live['lateness']))} loop"),
    ]
    return lines


def estop_text(stop: dict) -> str:
    """The last emergency stop in at most 38 characters: the command that followed it,
    how soon, heating commands while it stayed latched (a defect: must stay none), and
    whether it was cleared since (then the loop's heating is its own, not counted)."""
    if stop["ack_ms"] is None:
        return "sent, not acknowledged yet"
    n = stop["heating_after"]
    if n:                                      # what matters then, and only that
        return f"{min(n, 999)}{'+' if n > 999 else ''} HEATING commands while latched"
    nc = stop["next_command"]
    text = f"then {'-' if nc is None else _duties(nc)}, +{min(stop['off_ms'] or 0, 999):.2f} ms"
    return text + ("; cleared" if stop.get("cleared_ms") is not None else "")


def _sending(snap) -> str:
    mode = snap["sending"]["mode"]
    if mode is None:
        return "(other)" if snap.get("ref_source") == "bus" else "(not sent)"
    return "(scenario)" if mode == "scenario" else "(set-point)"


def _fit(text: str, width: int) -> str:
    return text if len(text) <= width else text[:width - 3] + "..."


def _duties(d) -> str:
    return "-" if d is None else f"{d[0]:.3f} / {d[1]:.3f}"


def _us(d):
    return None if d is None else {"p50": d.get("p50_us"), "p99": d.get("p99_us")}
