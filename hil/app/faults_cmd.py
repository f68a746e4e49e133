"""``sma-hil faults``: the fault matrix, its table and its verdict (rows: lock-step in
``hil.app.fault_matrix``, real processes in ``hil.app.fault_process``).  SIGINT, SIGTERM
or SIGHUP end it after the row under way: the rows run so far are printed and written,
``INTERRUPTED: ...`` first, exit status 130/143/129."""
from __future__ import annotations

import dataclasses

from hil.app import fault_matrix as fm, fault_process as fp, report, verdict as vd
from hil.runtime.loops import StopFlag


def run(args, base, bench: str) -> int:
    stop = StopFlag().install()
    rows = []
    for f, e, x in fm.ROWS:
        if stop.set:
            break
        rows.append(fm.run_lockstep_fault(base, f, e, x))
    if not args.no_processes and not stop.set:
        extra = [a for o in args.set or () for a in ("--set", o)]
        rows += fp.process_rows(bench, base, extra, stop)
    v = vd.Verdict("fault matrix", interrupted=vd.signal_name(stop.signal))
    for r in rows:
        v.add(f"{r.fault}/{r.direction}", r.passed, r.observed, r.expect or "no fault",
              f"{r.fault} ({r.direction}): {'; '.join(r.problems)}")
    if args.json:                  # the file first: a reader gone (| head) loses no figures
        report.write_json(args.json, {"bench": bench, "verdict": v.as_dict(),
                                      "rows": [dataclasses.asdict(r) for r in rows]})
    print(v.headline())            # the verdict first, as every command says it
    _print(rows)
    return vd.exit_status(stop.signal, v)


def _print(rows) -> None:
    def ms(v):
        return "-" if v is None else f"{v * 1e3:.1f}"
    print(f"{'fault':<17} {'dir':<13} {'must latch':<27} {'det ms':>7} {'off ms':>7} "
          f"{'peak K':>7} {'recov':<5} {'frames':>11} {'ok':<4} observed")
    for r in rows:
        rec = "-" if r.recovered is None else ("yes" if r.recovered else "no")
        fr = f"{'-' if r.frames_recorded is None else r.frames_recorded}/{r.frames_counted}"
        print(f"{r.fault:<17} {r.direction:<13} {r.expect or 'no fault':<27} "
              f"{ms(r.detection_latency_s):>7} {ms(r.heaters_off_after_s):>7} "
              f"{r.peak_wire_temp_K:7.1f} {rec:<5} {fr:>11} {'PASS' if r.passed else 'FAIL':<4} "
              f"{r.observed}")
    print(f"{sum(r.passed for r in rows)} of {len(rows)} rows as expected")
