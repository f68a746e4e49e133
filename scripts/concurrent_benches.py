"""Benches sharing a machine, the hard way: one `sma-hil run` is under way when two more
start together, so their start-up (imports, numba's cache, going real time) falls in the
first bench's loop.  Repeated ``--rounds`` times; every run must hold.

    .venv/bin/python scripts/concurrent_benches.py --rounds 10

Prints HELD / NOT HELD first (with the count of runs that latched), then one line per
round; exit 0 only when every run of every round held.  tests/test_bench_isolation.py starts three
at once; this staggered start is what found start-up work done under SCHED_FIFO
(docs/realtime.md).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def start(work: Path, name: str, duration_s: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "hil", "run", "--duration", f"{duration_s:g}", "--quiet",
         "--json", str(work / f"{name}.json")],
        cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def first_line(text: str) -> str:
    return next((ln for ln in text.splitlines() if "HELD" in ln), text.strip()[:120])


def one_round(work: Path, lead_s: float, delay_s: float, duration_s: float) -> list[tuple]:
    runs = [("a", start(work, "a", lead_s))]
    time.sleep(delay_s)
    runs += [(n, start(work, n, duration_s)) for n in ("b", "c")]
    out = []
    for name, p in runs:
        text, _ = p.communicate(timeout=lead_s + duration_s + 120)
        out.append((name, p.returncode, first_line(text)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5, help="rounds of three runs (default 5)")
    ap.add_argument("--lead-s", type=float, default=4.0, help="the first run's duration, s")
    ap.add_argument("--delay-s", type=float, default=1.2,
                    help="when the other two start, s after the first (default 1.2: the "
                         "first one's loop is running by then)")
    ap.add_argument("--duration-s", type=float, default=3.0, help="the other two's duration, s")
    ap.add_argument("--json", help="write every round's exit statuses and first lines here")
    a = ap.parse_args(argv)
    if a.rounds < 1 or min(a.lead_s, a.delay_s, a.duration_s) <= 0:
        ap.error("--rounds must be >= 1 and the durations > 0")
    rounds = []
    with tempfile.TemporaryDirectory(prefix="sma-hil-concurrent-") as d:
        for k in range(a.rounds):
            rounds.append(one_round(Path(d), a.lead_s, a.delay_s, a.duration_s))
            print(f"  round {k + 1}: exit " + " ".join(str(rc) for _, rc, _ in rounds[-1]),
                  file=sys.stderr, flush=True)
    bad = [(k + 1, n, rc, line) for k, r in enumerate(rounds) for n, rc, line in r if rc != 0]
    total = 3 * a.rounds
    if bad:
        print(f"NOT HELD: {len(bad)} of {total} runs did not hold")
    else:
        print(f"HELD: {total} of {total} runs held ({a.rounds} rounds; one run under way, "
              f"two more started together {a.delay_s:g} s later)")
    for k, n, rc, line in bad:
        print(f"  round {k} run {n}: exit {rc}: {line}")
    if a.json:
        Path(a.json).write_text(json.dumps(
            {"held": not bad, "runs": total, "not_held": len(bad),
             "rounds": [[{"run": n, "exit": rc, "first_line": line} for n, rc, line in r]
                        for r in rounds]}, indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
