"""Real-time runs on a shared machine, in tests that check a mechanism (the loop closes, a
trace is complete, benches do not disturb each other), not this machine's timing.

The default bench latches on a 10 ms gap in reports and a 20 ms gap in commands, as it
must; a CI machine with two shared vCPUs stalls a process that long now and then (22 ms
in an hour's soak: docs/realtime.md).  A run that did not hold *only* because of timing —
every failed check is a latched timeout or overrun (or the stepped fraction those leave,
or a latency measurement short of samples), nothing else — is started again, at most
``ATTEMPTS`` times, with a warning in the test report naming what the earlier attempt
measured.  The same policy as the fault matrix's
process rows (hil/app/fault_process.py).  A slow bridge fails every attempt; a wrong
trace, a wrong figure or a crash fails the first.

A user's test that bounds a *figure* of a real-time run (the examples' steady-state error)
has no verdict to read: :func:`trace_stall` finds the stall in its bench's trace instead.
"""
from __future__ import annotations

import json
import warnings
from pathlib import Path

from hil.app.fault_process import STALL_FAULTS as TIMING_FAULTS   # the matrix's own set
from hil.app.verdict import root_fault

ATTEMPTS = 3
# a latched fault (judged below), the stepped fraction it leaves, and a measurement of
# `sma-hil latency` short of its samples (pings unanswered within 5 ms: a stall of the
# echo's or the bridge's process; a broken echo loses them all, on every attempt)
TIMING_CHECKS = {"fault", "stepped", "raw_echo_samples", "udp_loopback_samples",
                 "bridge_samples"}


def stall_reason(returncode: int, out: Path) -> str | None:
    """What makes this failed run read as a stall of the machine; None if it held, or
    failed for anything else (then it is the test's failure)."""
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
    return (f"{v.get('headline', 'NOT HELD')}; missed reports {c.get('missed_reports')} "
            f"(at most {c.get('max_missed_reports_in_a_row')} in a row), tick work max "
            f"{(loop.get('work_us') or {}).get('max_us')} us")


STALL_GAP_S = 0.010     # the default bench's report staleness: 10 periods of 1 ms


def trace_stall(path: Path) -> str | None:
    """A stall in a bench's trace (the plugin's ``sma_bench-N.log``, candump): the longest
    gap between two frames of one ID that is sent every period (EncoderReport,
    HeaterCommand), if it is ``STALL_GAP_S`` or more; None if there is none (or no
    trace)."""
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
    return f"a {gap[fid] * 1e3:.1f} ms gap between two frames 0x{fid:x} in {Path(path).name}"


def candump(path, gap_at=None, gap_s=0.0, n=50):
    """A bench's trace for the tests of :func:`trace_stall` (candump format): a report and
    its command every 1 ms; one longer gap if asked."""
    t, lines = 1_700_000_000.0, []
    for k in range(n):
        t += 0.001 + (gap_s if k == gap_at else 0.0)
        lines += [f"({t:.6f}) bench 110#0011223344556677", f"({t + 0.0003:.6f}) bench 120#00112233"]
    path.write_text("\n".join(lines) + "\n")
    return path


def again(what: str, attempt: int, why: str) -> bool:
    """Warn and say whether to start ``what`` again after ``attempt`` failed on timing."""
    if attempt >= ATTEMPTS:
        return False
    warnings.warn(f"{what}: attempt {attempt} of {ATTEMPTS} failed on timing alone, started "
                  f"again: {why}", stacklevel=2)
    return True


def rerun_on_stall(run, out: Path, what: str):
    """``run()`` (returns an object with ``returncode``, having written ``out``), started
    again while it failed on timing alone; the last result."""
    for attempt in range(1, ATTEMPTS + 1):
        r = run()
        why = stall_reason(r.returncode, out)
        if why is None or not again(what, attempt, why):
            return r
