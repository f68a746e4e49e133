"""``sma-hil console [BENCH] [--external-rig]``: start the session, run the UI, and on every
way out (q, Ctrl-C, SIGTERM, the terminal closing, an exception) stop the session with
the heaters off last; then the verdict, first.

Held when the session ended as asked: every child alive until the end, the controller's
shutdown ran (it exited, not killed), the last HeaterCommand on the bus was 0/0, no
heating command while an emergency stop was latched, and no child process is left.
Faults latched during the session (an emergency stop, a timeout) are the operator's to
see, in the summary, not a failure of the console.
Exit status: 0 held, 1 not held, 2 bad input (before any process starts), 129/130/143
interrupted (SIGHUP, Ctrl-C or SIGINT, SIGTERM).
"""
from __future__ import annotations

import signal
import time

from drivers.errors import ConfigError
from hil.outcome import summary, verdict as vd

SIGNALS = {"interrupted": signal.SIGINT}
ORDERLY_RC = (0, 1, 128 + signal.SIGTERM, 128 + signal.SIGINT, 128 + signal.SIGHUP)


def _textual():
    try:
        import textual  # noqa: F401
        import textual_plotext  # noqa: F401
    except ImportError as err:
        raise ConfigError("sma-hil console", "textual", f"not installed ({err.name}): "
                          "pip install 'sma-hil[console]'") from None


def build(args, cfg, bench: str):
    """The session and its app, nothing started yet (the app's mount launches it)."""
    _textual()
    from hil.console.app import ConsoleApp
    from hil.console.session import ConsoleSession
    session = ConsoleSession(args, cfg, bench)
    return session, ConsoleApp(session, args.record_dir)


def run(args, cfg, bench: str) -> int:
    session, app = build(args, cfg, bench)
    got = []

    def on_signal(signum, _frame):
        got.append(signum)
        app.exit(signal.Signals(signum).name)
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGHUP)}
    t0 = time.monotonic()
    result = None
    try:
        result = app.run()
    finally:
        end = session.stop()
        for s, h in old.items():
            signal.signal(s, h)
    status, lines = conclude(session, app, end, result, got[0] if got else None,
                             time.monotonic() - t0)
    _print(lines)
    return status


def _print(lines) -> None:
    try:
        print("\n".join(lines), flush=True)
    except OSError:                  # the terminal is gone (SIGHUP): nobody to tell
        pass


def conclude(session, app, end: dict, result, signum, seconds: float) -> tuple[int, list[str]]:
    """Exit status and summary of a session that has been stopped."""
    signum = signum if signum is not None else SIGNALS.get(result)
    v, lines = finish(session, app, end, result, signum, seconds)
    return vd.exit_status(signum, v), lines


def finish(session, app, end: dict, result, signum, seconds: float):
    """The verdict and the summary lines of a session that has been stopped."""
    v = vd.Verdict("bench console", interrupted=vd.signal_name(signum))
    if app.start_error is not None:
        v.add("started", False, app.start_error, "all processes up", app.start_error)
    if app.return_code not in (None, 0):          # Textual ends the app on an exception
        v.add("ui", False, app.return_code, 0, "the console's UI failed (its traceback is above)")
    v.add("processes", not session.died, "; ".join(session.died) or "all alive",
          "all alive until quit", session.died[0] if session.died else "")
    rc = end.get("controller_rc")
    if session.controller is not None:
        v.add("controller_shutdown", rc in ORDERLY_RC, rc, "exit 0, 1, 129, 130 or 143",
              f"the controller did not shut down in order (exit status {rc})")
    final = end.get("final") or {}
    duties = final.get("duties")
    if session.controller is not None:
        v.add("heaters_off_last", duties is not None and tuple(duties) == (0.0, 0.0), duties,
              "0/0", f"the last HeaterCommand on the bus was {duties}, not 0/0")
    stops = final.get("stops") or []
    heating = sum(s["heating_after"] for s in stops)
    if stops:
        v.add("no_heating_while_latched", heating == 0, heating, 0,
              f"{heating} heating commands on the bus while an emergency stop was latched")
    left = end.get("left", [])
    v.add("no_child_left", not left, left, "none", f"child processes left: {left}")
    lines = summary.verdict_lines(v.as_dict())
    lines.append(f"console   {session.bench} on {session.cfg.bus.describe()}; {seconds:.0f} s, "
                 f"ended: {result or '-'}")
    if final:
        lines.append(f"bus       {final['frames']} frames seen, {final['rejected']} rejected, "
                     f"{final['missed']} reports not answered; last command {duties}")
        lines.append("faults    " + (", ".join(final["faults_seen"]) or "none latched"))
        if final["stops"]:
            lines.append(stops_line(final["stops"]))
    c = end.get("controller_stats")
    if c:
        lines.append(f"bridge    ticks {c['controller_ticks']}, stepped {c['firmware_steps']}, "
                     f"missed reports {c['missed_reports']}; "
                     + summary.latency_text(c["loop"]["lateness"], "lateness"))
    return v, lines


def stops_line(stops) -> str:
    """The emergency stops, as measured by the agent: median / max of each leg."""
    def leg(key):
        v = sorted(s[key] for s in stops if s[key] is not None)
        return "-" if not v else f"{v[len(v) // 2]:.2f} / {v[-1]:.2f} ms"
    bad = sum(1 for s in stops if s["next_command"] not in ([0.0, 0.0], (0.0, 0.0)))
    return (f"e-stop    {len(stops)}: key -> STOP frame {leg('key_ms')}, STOP frame -> next "
            f"command 0/0 {leg('off_ms')} (median / max); not 0/0: {bad}, heating while "
            f"latched: {sum(s['heating_after'] for s in stops)}")
