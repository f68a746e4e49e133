"""The C rig against the Python rig on one bench: ``sma-hil run`` with each, interleaved.

    python -m hil.sil.compare_rigs [BENCH] [--runs 5] [--json PATH] [--set KEY=VALUE ...]

Each round runs the bench once with ``rig.implementation = "python"`` and once with
``"c-sil"`` (the order alternating from round to round, so a drift of this shared
machine's load falls on both alike), and compares the medians over the rounds: rise
time, steady-state error, disturbance peak, and the frames the two sides counted.  The
bounds (``BOUNDS``) are the ones the C rig is held to (both rigs apply a command the
moment it arrives; what the C rig does differently: docs/firmware.md).  The bench's
default 0.3 s scenario ends 150 ms after its last disturbance window, still settling:
its steady-state error is a transient's, and its rise falls on one step or the next of
a relay-like staircase (docs/firmware.md, "Figures"); both move from run to run on
either rig.  ``--set scenario.duration_s=1.0`` gives figures that settle.  The first line says
whether every bound held and names the machine's load; exit status 0 when it did, 1
otherwise.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

RIGS = ("python", "c-sil")
# (figure, how the two medians are compared, bound)
BOUNDS = (("rise_time_s", "abs", 0.002), ("steady_state_error_deg", "abs", 0.02),
          ("disturbance_peak_deg", "rel", 0.05))
FRAMES = ("controller.frames_sent", "controller.frames_received", "controller.frames_rejected",
          "rig.frames_sent", "rig.frames_received", "rig.frames_rejected",
          "controller.missed_reports", "rig.stale_commands_refused")


def _get(d: dict, dotted: str):
    for k in dotted.split("."):
        d = (d or {}).get(k)
    return d


def one_run(bench: str, rig: str, sets, work: str, k: int) -> dict:
    path = os.path.join(work, f"{rig}-{k}.json")
    cmd = [sys.executable, "-m", "hil", "run", bench, "--quiet", "--json", path,
           "--set", f"rig.implementation={rig}", *(a for s in sets for a in ("--set", s))]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    try:
        with open(path) as f:
            d = json.load(f)
    except OSError:
        d = {}
    d["exit_status"] = r.returncode
    if r.returncode != 0:
        d["stderr"] = r.stderr.strip().splitlines()[-1:]
    return d


def compare(runs: dict) -> dict:
    out = {"figures": {}, "frames": {}, "held": True, "problems": []}
    for rig in RIGS:
        bad = [d.get("exit_status") for d in runs[rig] if d.get("exit_status") != 0]
        if bad:
            out["held"] = False
            out["problems"].append(f"{rig}: {len(bad)} run(s) not HELD (exit {bad})")
    for name, how, bound in BOUNDS:
        med = {rig: statistics.median(d["tracking"][name] for d in runs[rig] if d.get("tracking"))
               for rig in RIGS}
        spread = {rig: (min(d["tracking"][name] for d in runs[rig]),
                        max(d["tracking"][name] for d in runs[rig])) for rig in RIGS}
        diff = med["c-sil"] - med["python"]
        value = abs(diff) if how == "abs" else abs(diff) / abs(med["python"])
        ok = value <= bound
        out["figures"][name] = {"median": med, "range": spread, "difference": diff,
                                "judged": value, "bound": bound, "how": how, "ok": ok}
        if not ok:
            out["held"] = False
            out["problems"].append(f"{name}: {value:.4g} over the bound {bound:g} ({how})")
    for name in FRAMES:
        out["frames"][name] = {rig: statistics.median(_get(d, name) or 0 for d in runs[rig])
                               for rig in RIGS}
    return out


def lines(result: dict, load: tuple) -> list[str]:
    head = "HELD" if result["held"] else "NOT HELD"
    out = [f"{head}: the C rig against the Python rig, {result['rounds']} round(s) interleaved "
           f"(load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} on {os.cpu_count()} CPUs)"]
    out += [f"  {p}" for p in result["problems"]]
    for name, f in result["figures"].items():
        m, r = f["median"], f["range"]
        out.append(f"{name:24s} python {m['python']:.5g} [{r['python'][0]:.5g}..{r['python'][1]:.5g}]"
                   f"  c-sil {m['c-sil']:.5g} [{r['c-sil'][0]:.5g}..{r['c-sil'][1]:.5g}]"
                   f"  |diff| {f['judged']:.4g}{' rel' if f['how'] == 'rel' else ''}"
                   f" (bound {f['bound']:g}) {'ok' if f['ok'] else 'OVER'}")
    for name, m in result["frames"].items():
        out.append(f"{name:32s} python {m['python']:g}  c-sil {m['c-sil']:g}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.sil.compare_rigs", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bench", nargs="?", default="virtual_rig")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    if not 1 <= a.runs <= 100:
        print("compare_rigs: --runs: 1..100 is allowed", file=sys.stderr)
        return 2
    load0 = os.getloadavg()
    runs = {rig: [] for rig in RIGS}
    with tempfile.TemporaryDirectory(prefix="sma-hil-compare-") as work:
        for k in range(a.runs):
            for rig in (RIGS if k % 2 == 0 else RIGS[::-1]):
                runs[rig].append(one_run(a.bench, rig, a.set, work, k))
    load1 = os.getloadavg()
    result = compare(runs)
    result["rounds"] = a.runs
    result["load_average"] = {"before": load0, "after": load1}
    text = lines(result, tuple(max(x, y) for x, y in zip(load0, load1)))
    print("\n".join(text))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({**result, "runs": {rig: [{k: d.get(k) for k in ("tracking", "exit_status")}
                                                 for d in v] for rig, v in runs.items()}},
                      f, indent=1, default=str)
    return 0 if result["held"] else 1


if __name__ == "__main__":
    sys.exit(main())
