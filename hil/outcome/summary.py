"""What a person reads at the end of a run: the verdict first, then one line per topic.

At most 25 lines by default (the verdict, the checks that failed, tracking, loop,
latency, frames, faults, memory, outputs); ``--verbose`` adds every figure as a flat
``a.b.c  value`` table, and ``--json`` carries everything.  Enums are printed by name.
"""
from __future__ import annotations

from hil.outcome import report

MAX_LINES = 25


def figure(v, fmt: str = ".3g", unit: str = "") -> str:
    """One figure as printed: ``-`` for none, a float in ``fmt``, with its ``unit``."""
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:{fmt}}{unit}"
    return f"{v}{unit}"


def _ms(v) -> str:
    return "-" if v is None else f"{v * 1e3:.1f} ms"


def _unsettled(m: dict) -> str:
    """How many of the disturbance windows hit a flap still moving (their peaks count in
    the figure, hil/measure/metrics.py)."""
    n, rows = m.get("disturbance_unsettled_windows"), m.get("disturbance_peaks") or ()
    return f" ({n:.0f} of {len(rows)} windows unsettled)" if n else ""


def tracking_line(m: dict) -> str:
    if m.get("scenario") == "sine":
        return (f"tracking  sine: error max {figure(m.get('tracking_error_max_pct'), '.3g', ' %')}"
                f" / rms {figure(m.get('tracking_error_rms_pct'), '.3g', ' %')}, amplitude ratio "
                f"{figure(m.get('amplitude_ratio'))}, phase lag {figure(m.get('phase_lag_deg'), '.3g', ' deg')}"
                f"; max wire {figure(m.get('max_wire_temp_K'), '.1f', ' K')}")
    return (f"tracking  rise {_ms(m.get('rise_time_s'))}, settling {_ms(m.get('settling_time_s'))}"
            f", overshoot {figure(m.get('overshoot_pct'), '.3g', ' %')}, sse "
            f"{figure(m.get('steady_state_error_deg'), '.3g', ' deg')}, disturbance peak "
            f"{figure(m.get('disturbance_peak_deg'), '.3g', ' deg')}{_no_peak(m)}{_unsettled(m)}, max wire "
            f"{figure(m.get('max_wire_temp_K'), '.1f', ' K')}")


def _no_peak(m: dict) -> str:
    """Why there is no disturbance peak: every window is measured (hil/measure/metrics.py),
    so only a scenario without one has none."""
    return " (no disturbance)" if m.get("disturbance_peak_deg") is None else ""


def latency_text(d: dict | None, name: str) -> str:
    """A latency summary (``LatencyRecorder.summary``: p50, p99, max in us, count) in words."""
    if not d or not d.get("count"):
        return f"{name} -"
    return (f"{name} p50 {figure(d.get('p50_us'), '.0f')} / p99 {figure(d.get('p99_us'), '.0f')} / max "
            f"{figure(d.get('max_us'), '.0f')} us (n = {d['count']})")


def verdict_lines(v: dict) -> list[str]:
    """The headline, then the failed checks it does not already say: each reason once."""
    failed = [f"  FAIL {k}: {figure(c['value'])} (bound {figure(c['bound'])})"
              for k, c in v["checks"].items() if not c["ok"]]
    if not v.get("interrupted"):
        failed = failed[1:]            # the first failed check is the headline's reason
    return [v["headline"]] + failed[:5] + ([f"  ... {len(failed) - 5} more failed checks"]
                                           if len(failed) > 5 else [])


def run_lines(out: dict) -> list[str]:
    """The summary of ``sma-hil run``."""
    lp, c, r = out["loop"], out["controller"], out.get("rig") or {}
    lines = verdict_lines(out["verdict"])
    ended = out["ended"]
    if ended not in ("duration", None) and not str(ended).startswith("interrupted"):
        ended = "early (why: the verdict above)"       # its reason, said once
    lines.append(f"bench     {out['bench']} on {out['bus']}; ended: {ended}")
    lines.append(tracking_line(out["tracking"]))
    ticks = lp["ticks"] or 0
    pct = 100.0 * lp["overruns"] / ticks if ticks else 0.0
    lines.append(f"loop      {report.plural(ticks, 'tick')}, stepped "
                 f"{figure(out.get('stepped_pct'), '.1f', ' %')}, "
                 f"overruns {lp['overruns']} ({pct:.2g} %), without a report {lp['skipped']}; "
                 + latency_text(lp.get("response_us"), "report -> command sent"))
    lines.append("latency   " + latency_text(out.get("latency_us"), "round trip, report sent -> command "
                                     "received (by the rig)"))
    lines.append(f"frames    controller sent {c['frames_sent']}, received {c['frames_received']}, "
                 f"rejected {c['frames_rejected']}, missed reports {c['missed_reports']}")
    if r:
        lines.append(f"          rig sent {r.get('frames_sent')}, received {r.get('frames_received')}, "
                     f"rejected {r.get('frames_rejected')}, stale commands refused "
                     f"{r.get('stale_commands_refused')}")
    how = out.get("rig_process", "child" if r else "external")
    rig_part = (f"rig {r.get('rig_state')} (first fault {r.get('rig_first_fault')})" if r
                else "rig: external, not seen" if how == "external"
                else "rig: its process died, its state unknown")
    lines.append(f"faults    controller {c['controller_state']} (first fault "
                 f"{c['controller_first_fault']}), {rig_part}")
    mem, rmem = out.get("memory") or {}, r.get("memory") or {}
    if mem:
        g = mem.get("rss_growth_after_first_minute_MB")
        lines.append(f"memory    controller rss max {figure(mem.get('rss_max_MB'), '.0f')} MB"
                     + (f", rig {figure(rmem.get('rss_max_MB'), '.0f')} MB" if rmem else "")
                     + ", growth after the first minute "
                     + ("n/a (needs a run over 61 s)" if g is None else figure(g, '.2f', ' MB')))
    lines.append(f"realtime  {lp.get('realtime', '-')}")
    if "trace" in out:
        t = out["trace"]
        lines.append(f"trace     {t['path']}: {t['frames_recorded']} frames recorded, "
                     f"{t['frames_counted']} counted")
    if out.get("outputs"):
        lines.append("outputs   " + ", ".join(out["outputs"]))
    return lines[:MAX_LINES]


def flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def verbose(out: dict, title: str) -> str:
    return report.table(flat(out), title)
