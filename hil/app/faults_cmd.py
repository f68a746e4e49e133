"""``sma-hil faults``: the fault matrix, its table and its verdict (rows: lock-step in
``hil.app.fault_matrix``, real processes in ``hil.app.fault_process``).  SIGINT, SIGTERM
or SIGHUP end it after the row under way: the rows run so far are printed and written,
``INTERRUPTED: ...`` first, exit status 130/143/129."""
from __future__ import annotations

import dataclasses

from hil.app import fault_matrix as fm, fault_process as fp
from hil.outcome import report, verdict as vd
from hil.nodes.faults import BUS_KINDS
from hil.runtime.loops import StopFlag


def run(args, base, bench: str) -> int:
    stop = StopFlag().install()
    rows = []
    extra = [a for o in args.set or () for a in ("--set", o)]
    if base.rig.implementation == "c-sil":      # the C rig: real processes only
        from hil.app import fault_rig_rows as rig_rows
        rows = [rig_rows.not_applicable(f, e, x, C_SIL_LOCKSTEP[f.kind in BUS_KINDS])
                for f, e, x in fm.ROWS]
        rows += rig_rows.run_rows(bench, base, extra, stop)
    for f, e, x in fm.ROWS if base.rig.implementation != "c-sil" else ():
        if stop.set:
            break
        rows.append(fm.run_lockstep_fault(base, f, e, x))
    if not args.no_processes and not stop.set:
        rows += fp.process_rows(bench, base, extra, stop)
    v = vd.Verdict("fault matrix", interrupted=vd.signal_name(stop.signal))
    skipped = [r for r in rows if not r.applies]
    if skipped:
        v.note(f"{report.plural(len(skipped), 'row')} not applicable to this rig (the table "
               "says why)")
    for r in rows:
        if not r.applies:
            continue
        v.add(f"{r.fault}/{r.direction}", r.passed, r.observed, r.expect or "no fault",
              f"{r.fault} ({r.direction}): {'; '.join(r.problems)}")
    out = {"bench": bench, "verdict": v.as_dict(), "rows": [dataclasses.asdict(r) for r in rows]}
    writers = [("--json", args.json, lambda: report.write_json(args.json, out))] if args.json else []
    # the verdict first, then the file (hil/outcome/report.py, deliver)
    return report.deliver([v.headline(), *_lines(rows)], writers, vd.exit_status(stop.signal, v))


# why the lock-step rows do not run against the C rig (the table says it on each): a bus
# fault, a rig fault
C_SIL_LOCKSTEP = {True: "injected by the Python rig's bus wrapper, in lock-step; the C rig's "
                        "links are its firmware's own: see the rig-side rows",
                  False: "lock-step runs the Python rig in this process; the C rig's hardware "
                         "faults: see the rig-side rows"}

COLUMNS = (("fault", "<"), ("dir", "<"), ("must latch", "<"), ("det ms", ">"), ("off ms", ">"),
           ("peak K", ">"), ("recov", "<"), ("frames", ">"), ("ok", "<"), ("observed", "<"))


def table_lines(rows) -> list[str]:
    """The matrix as aligned text: each column as wide as its widest cell (a clock_skew
    row's "clock_skew +50 ppm" is wider than the kinds of the lock-step rows)."""
    def ms(v):
        return "-" if v is None else f"{v * 1e3:.1f}"
    cells = [[r.fault, r.direction, r.expect or "no fault", ms(r.detection_latency_s),
              ms(r.heaters_off_after_s), f"{r.peak_wire_temp_K:.1f}",
              "-" if r.recovered is None else ("yes" if r.recovered else "no"),
              f"{'-' if r.frames_recorded is None else r.frames_recorded}/{r.frames_counted}",
              "n/a" if not r.applies else "PASS" if r.passed else "FAIL", r.observed]
             for r in rows]
    heads = [h for h, _ in COLUMNS]
    widths = [max(len(x) for x in col) for col in zip(heads, *cells)]
    widths[-1] = 0                                   # the last column is not padded
    return [" ".join(f"{x:{al}{w}}" for x, (_, al), w in zip(line, COLUMNS, widths)).rstrip()
            for line in (heads, *cells)]


def _lines(rows) -> list[str]:
    return [*table_lines(rows),
            f"{sum(r.passed for r in rows if r.applies)} of "
            f"{report.plural(sum(r.applies for r in rows), 'row')} as expected"
            + ("" if all(r.applies for r in rows) else
               f"; {sum(not r.applies for r in rows)} not applicable to this rig (said above)")]
