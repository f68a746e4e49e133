"""``sma-hil faults``: the fault matrix, its table and its verdict (rows: lock-step in
``hil.app.fault_matrix``, real processes in ``hil.app.fault_process``)."""
from __future__ import annotations

import dataclasses

from hil.app import fault_matrix as fm, fault_process as fp, report, verdict as vd


def run(args, base, bench: str) -> int:
    rows = [fm.run_lockstep_fault(base, f, e, x) for f, e, x in fm.ROWS]
    if not args.no_processes:
        extra = [a for o in args.set or () for a in ("--set", o)]
        rows += fp.process_rows(bench, base, extra)
    v = vd.Verdict("fault matrix")
    for r in rows:
        v.add(f"{r.fault}/{r.direction}", r.passed, r.observed, r.expect or "no fault",
              f"{r.fault} ({r.direction}): {'; '.join(r.problems)}")
    out = {"bench": bench, "verdict": v.as_dict(), "rows": [dataclasses.asdict(r) for r in rows]}
    writers = [("--json", args.json, lambda: report.write_json(args.json, out))] if args.json else []
    # the verdict first, then the file (hil/app/report.py, deliver)
    return report.deliver([v.headline(), *_lines(rows)], writers, vd.exit_status(None, v))


def _lines(rows) -> list[str]:
    def ms(v):
        return "-" if v is None else f"{v * 1e3:.1f}"
    out = [f"{'fault':<17} {'dir':<13} {'must latch':<27} {'det ms':>7} {'off ms':>7} "
           f"{'peak K':>7} {'recov':<5} {'frames':>11} {'ok':<4} observed"]
    for r in rows:
        rec = "-" if r.recovered is None else ("yes" if r.recovered else "no")
        fr = f"{'-' if r.frames_recorded is None else r.frames_recorded}/{r.frames_counted}"
        out.append(f"{r.fault:<17} {r.direction:<13} {r.expect or 'no fault':<27} "
                   f"{ms(r.detection_latency_s):>7} {ms(r.heaters_off_after_s):>7} "
                   f"{r.peak_wire_temp_K:7.1f} {rec:<5} {fr:>11} "
                   f"{'PASS' if r.passed else 'FAIL':<4} {r.observed}")
    out.append(f"{sum(r.passed for r in rows)} of {len(rows)} rows as expected")
    return out
