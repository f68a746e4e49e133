"""Real-time runs on a shared machine, in tests that check a mechanism (the loop closes, a
trace is complete, benches do not disturb each other), not this machine's timing.

The default bench latches on a 10 ms gap in reports and a 20 ms gap in commands, as it
must; a CI machine with two shared vCPUs stalls a process that long now and then (22 ms
in an hour's soak: docs/realtime.md).  A run is started again only when both hold:
- it did not hold *only* because of timing: every failed check is a latched timeout or
  overrun (or the stepped fraction those leave, or a latency measurement short of
  samples), nothing else (:func:`stall_reason`);
- the machine, not the code, was late: while it ran, one of its processes sat runnable
  without running (or its CPU was taken by the host) for at least the timeout that
  latched (hil/measure/runqueue.py; evidence from outside the product).  A controller
  that is slow, or stops answering, is not waiting to run: it is never retried.
At most ``ATTEMPTS`` times per run, at most ``SESSION_RETRIES`` in a test session (past
that, the failure stands and says so), with a warning in the test report naming what
the earlier attempt measured and the evidence.  The fault matrix's process rows
(hil/app/fault_process.py) follow the same rule.

A user's test that bounds a *figure* of a real-time run (the examples' steady-state error)
has no verdict to read: :func:`trace_stall` finds the stall in its bench's trace instead,
and the same evidence decides.
"""
from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

from hil.app.fault_process import STALL_FAULTS as TIMING_FAULTS   # the matrix's own set
from hil.app.fault_process import latched_timeout_s
from hil.outcome.verdict import root_fault
from hil.measure.runqueue import RunQueueWatch, machine_late

ATTEMPTS = 3
SESSION_RETRIES = 3       # more retries than this in one test session: the machine, or the code, is too slow
_retries = 0
# a latched fault (judged below), the stepped fraction it leaves, and a measurement of
# `sma-hil latency` short of its samples (pings unanswered within 5 ms: a stall of the
# echo's or the bridge's process; a broken echo loses them all, on every attempt)
TIMING_CHECKS = {"fault", "stepped", "raw_echo_samples", "udp_loopback_samples",
                 "bridge_samples"}
PING_TIMEOUT_S = 0.005    # sma-hil latency: a ping unanswered this long is lost
STEPPED_MIN_PCT = 95.0    # the verdict's bound on the stepped fraction


@dataclass(frozen=True)
class Stall:
    """A failure that reads as timing alone, and the hold that would explain it: some
    process held back ``needed_s`` within ``window_s``."""
    reason: str
    needed_s: float
    window_s: float

    def __str__(self) -> str:
        return self.reason

    @staticmethod
    def all_of(stalls, names=None) -> "Stall":
        """Several runs' stalls as one: the evidence must cover the longest hold."""
        names = names or [""] * len(stalls)
        worst = max(stalls, key=lambda s: s.needed_s)
        return Stall("; ".join(f"{n}{s.reason}" for n, s in zip(names, stalls)),
                     worst.needed_s, worst.window_s)


def _bench_config(m: dict, settings):
    from hil.bench import benches, config
    return config.load(benches.resolve(m.get("bench") or "virtual_rig"), settings)


def stall_reason(returncode: int, out: Path, settings=()) -> Stall | None:
    """What makes this failed run read as a stall of the machine; None if it held, or
    failed for anything else (then it is the test's failure).  ``settings``: the run's
    ``--set`` overrides (its timeouts)."""
    if returncode != 1 or not Path(out).exists():
        return None
    m = json.loads(Path(out).read_text())
    v = m.get("verdict") or {}
    failed = {k for k, c in (v.get("checks") or {}).items() if not c["ok"]}
    if v.get("held") or not failed or not failed <= TIMING_CHECKS:
        return None
    c, r = m.get("controller") or {}, m.get("rig") or {}
    # the root fault (the other side's follows it) is a timing one
    root, _ = root_fault(c.get("controller_first_fault", "NONE"), r.get("rig_first_fault"))
    if "fault" in failed and (root is None or root.split(":")[-1] not in TIMING_FAULTS):
        return None
    loop = m.get("loop") or {}
    text = (f"{v.get('headline', 'NOT HELD')}; missed reports {c.get('missed_reports')} "
            f"(at most {c.get('max_missed_reports_in_a_row')} in a row), tick work max "
            f"{(loop.get('work_us') or {}).get('max_us')} us")
    cfg = _bench_config(m, settings)
    if "fault" in failed:
        t = latched_timeout_s(root.split(":")[-1], cfg)
        return Stall(text, t, t)
    if failed & {"raw_echo_samples", "udp_loopback_samples", "bridge_samples"}:
        return Stall(text, PING_TIMEOUT_S, PING_TIMEOUT_S)
    # the stepped fraction alone: the ticks short of the bound, held back over the run
    ticks, period = loop.get("ticks") or 0, 1.0 / cfg.controller.rate_Hz
    short = max(1.0, (STEPPED_MIN_PCT - float(m.get("stepped_pct") or 0.0)) / 100.0 * ticks)
    return Stall(text, short * period, float("inf"))


def again(what: str, attempt: int, why, watch: RunQueueWatch) -> bool:
    """Warn and say whether to start ``what`` again after ``attempt`` failed on timing
    (``why``: a :class:`Stall`); only on the watch's evidence that the machine was late,
    and within the attempts and the session's budget."""
    global _retries
    hold = machine_late(watch, why.needed_s, why.window_s)
    if hold is None:
        warnings.warn(f"{what}: attempt {attempt} failed on timing ({why}), but no process "
                      f"of the run was held back by the machine for {why.needed_s * 1e3:.1f} ms "
                      f"(longest: {watch.longest_hold(why.window_s)}): not started again",
                      stacklevel=2)
        return False
    if attempt >= ATTEMPTS:
        return False
    if _retries >= SESSION_RETRIES:
        warnings.warn(f"{what}: not started again: this test session already retried "
                      f"{_retries} runs (its budget)", stacklevel=2)
        return False
    _retries += 1
    warnings.warn(f"{what}: attempt {attempt} of {ATTEMPTS} failed on timing alone, started "
                  f"again: {why}; evidence: {hold}", stacklevel=2)
    return True


def rerun_on_stall(run, out: Path, what: str, settings=()):
    """``run()`` (returns an object with ``returncode``, having written ``out``), started
    again while it failed on timing alone and the machine was seen to be late; the last
    result.  ``settings``: the run's ``--set`` overrides."""
    for attempt in range(1, ATTEMPTS + 1):
        with RunQueueWatch() as watch:
            r = run()
        why = stall_reason(r.returncode, out, settings)
        if why is None or not again(what, attempt, why, watch):
            return r


def rearm_on_stall(what: str, attempt: int, fault: str, watch: RunQueueWatch,
                   settings=()) -> bool:
    """A console test's arming whose loop latched ``fault`` (a ControllerFault's or a
    rig's name) on its own: arm again only when it is a timeout or an overrun and the
    machine held a process of the run back that long while ``watch`` ran (:func:`again`);
    any other fault, or no such hold, is the test's failure."""
    name = fault.split(":")[-1]
    if name not in TIMING_FAULTS:
        return False
    t = latched_timeout_s(name, _bench_config({}, settings))
    return again(what, attempt, Stall(f"the loop latched {fault} on its own", t, t), watch)


STALL_GAP_S = 0.010     # the default bench's report staleness: 10 periods of 1 ms


def trace_stall(path: Path) -> Stall | None:
    """A stall in a bench's trace (the plugin's ``sma_bench-N.log``, candump): the longest
    gap between two frames of one ID that is sent every period (EncoderReport,
    HeaterCommand), if it is ``STALL_GAP_S`` or more; None if there is none (or no
    trace).  A controller that stops answering leaves such a gap too: the gap alone is
    no evidence, :func:`again` asks the machine for a hold as long."""
    import can
    from firmware_model import dbc_frames
    periodic = (dbc_frames.EncoderReport_ID, dbc_frames.HeaterCommand_ID)
    last, gap = {}, {fid: 0.0 for fid in periodic}
    try:
        for msg in can.LogReader(str(path)):
            fid = msg.arbitration_id
            if fid in gap:
                if fid in last:
                    gap[fid] = max(gap[fid], msg.timestamp - last[fid])
                last[fid] = msg.timestamp
    except (OSError, ValueError):
        return None
    fid = max(gap, key=gap.get)
    if gap[fid] < STALL_GAP_S:
        return None
    return Stall(f"a {gap[fid] * 1e3:.1f} ms gap between two frames 0x{fid:x} in "
                 f"{Path(path).name}", STALL_GAP_S, gap[fid])


def candump(path, gap_at=None, gap_s=0.0, n=50):
    """A bench's trace for the tests of :func:`trace_stall` (candump format): a report and
    its command every 1 ms; one longer gap if asked."""
    t, lines = 1_700_000_000.0, []
    for k in range(n):
        t += 0.001 + (gap_s if k == gap_at else 0.0)
        lines += [f"({t:.6f}) bench 110#0011223344556677", f"({t + 0.0003:.6f}) bench 120#00112233"]
    path.write_text("\n".join(lines) + "\n")
    return path
