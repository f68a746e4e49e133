#!/usr/bin/env python3
"""docs/results.md from ``--json`` runs: the project's measured figures in one place.

    nice -n 10 .venv/bin/python scripts/results.py [--output docs/results.md]

Runs the commands a user would run (``sma-hil sim`` on every packaged bench, ``run``,
``latency``, ``faults``, ``compare``, ``bench-plant``, ``campaign``, ``identify``) in an
empty directory, reads the JSON each one writes, and writes one markdown page: the date
and the machine at the top, then one table per command with the command that reproduces
it.  Nothing here knows a figure: every number on the page is read from a run's JSON.

Each run held when its exit status is 0 and its JSON's ``verdict.held`` is true (the
command's own judgement; a goal the command leaves unjudged stays a figure).  The first
line printed is the verdict over all runs; exit 0 when every run held, 1 when one did not
(the page is still written, and says which), 2 for a bad option, 130 when interrupted
(nothing written).  Only the standard library: the script reads the commands' outputs, not
the package's modules.
"""
from __future__ import annotations

import argparse
import datetime as dt
import importlib.metadata as md
import json
import math
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT_S = 1800


# -- running ----------------------------------------------------------------------------
def sma_hil() -> list[str]:
    """The sma-hil of this interpreter's environment (a checkout's .venv, or a pip install)."""
    beside = Path(sys.executable).with_name("sma-hil")
    if beside.exists():
        return [str(beside)]
    found = shutil.which("sma-hil")
    return [found] if found else [sys.executable, "-m", "hil"]


class Run:
    """One command: its arguments as a user types them, its exit status, JSON and verdict."""

    def __init__(self, key: str, args: list[str], json_name: str, shown: str | None = None):
        self.key, self.args, self.json_name = key, args, json_name
        self.shown = shown or "sma-hil " + shlex.join(args)
        self.rc, self.wall_s, self.data, self.first_line, self.why = None, None, None, "", ""

    @property
    def held(self) -> bool:
        return not self.why

    def run(self, exe: list[str], work: Path) -> "Run":
        print(f"results: {self.shown}", file=sys.stderr, flush=True)
        t0 = time.monotonic()
        try:
            p = subprocess.run(exe + self.args, cwd=work, capture_output=True, text=True,
                               timeout=TIMEOUT_S, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            self.wall_s = time.monotonic() - t0
            self.why = f"no exit within {TIMEOUT_S} s"
            return self
        self.wall_s = time.monotonic() - t0
        self.rc = p.returncode
        lines = (p.stdout or p.stderr).splitlines()
        self.first_line = lines[0] if lines else ""
        try:
            self.data = json.loads((work / self.json_name).read_text())
        except (OSError, ValueError) as err:
            self.why = f"exit {self.rc}, no JSON ({err.__class__.__name__})"
            return self
        held = bool((self.data.get("verdict") or {}).get("held"))
        if self.rc != 0 or not held:
            self.why = f"exit {self.rc}, verdict.held {held}: {self.first_line}"
        return self


# -- formatting --------------------------------------------------------------------------
def num(x, sig: int = 3, scale: float = 1.0) -> str:
    """``x * scale`` to ``sig`` significant digits, without an exponent; '–' for none."""
    if x is None or isinstance(x, bool) or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, int) and scale == 1.0:
        return str(x)
    x = float(x) * scale
    if x == 0:
        return "0"
    if abs(x) < 1e-3:                   # a tiny figure keeps its digits, not a row of zeros
        return f"{x:.{sig - 1}e}"
    decimals = max(sig - 1 - math.floor(math.log10(abs(x))), 0)
    return f"{x:.{decimals}f}"


def pct(p50, p99, mx, sig=3) -> str:
    return " / ".join(num(v, sig) for v in (p50, p99, mx))


def share(x) -> str:
    return "–" if x is None else f"{num(x * 100)} %"


def table(head: list[str], rows: list[list]) -> list[str]:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out + [""]


def code(s: str) -> str:
    return "`" + s.replace("|", "\\|") + "`"


# -- the machine -------------------------------------------------------------------------
def machine(load_start) -> list[list[str]]:
    cpu = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else "?"

    def version(dist):
        try:
            return md.version(dist)
        except md.PackageNotFoundError:
            return "not installed"
    commit = "not a git checkout"
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               check=True).stdout.strip()
        commit = head + (" with uncommitted changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        pass
    return [
        ["CPUs", f"{os.cpu_count()} ({usable} usable by this process): {cpu}"],
        ["kernel", f"{platform.system()} {platform.release()} {platform.machine()}"],
        ["Python", platform.python_version()],
        ["load average at start (1 / 5 / 15 min)", " / ".join(f"{v:.2f}" for v in load_start)],
        ["sma-hil", f"{version('sma-hil')}, commit {commit}"],
        ["numpy, numba, python-can", ", ".join(version(d) for d in ("numpy", "numba", "python-can"))],
    ]


# -- the runs ----------------------------------------------------------------------------
STEP_VARIANTS = (("5° step, no disturbance", 5), ("10° step, no disturbance", 10),
                 ("14.3° step, no disturbance", None))


def plan(exe: list[str], work: Path, opts) -> list[Run]:
    listing = subprocess.run(exe + ["benches"], capture_output=True, text=True, cwd=work)
    if listing.returncode != 0:
        raise SystemExit(f"results: sma-hil benches failed (exit {listing.returncode}): "
                         f"{listing.stderr.strip()}")
    benches = [ln.split()[0] for ln in listing.stdout.splitlines()[1:] if ln.strip()]
    runs = [Run(f"sim:{b}", ["sim", b, "--json", f"sim-{b}.json"], f"sim-{b}.json")
            for b in benches]
    for label, deg in STEP_VARIANTS:
        name = f"sim-step-{deg or 'nominal'}.json"
        sets = ([] if deg is None else ["--set", f"scenario.setpoint_deg={deg}"]) + [
            "--set", "scenario.disturbance=[]", "--set", "scenario.duration_s=0.4"]
        runs.append(Run(f"step:{label}", ["sim", "paper_setpoint", *sets, "--json", name], name))
    runs.append(Run("compare", ["compare", "paper_setpoint", "paper_sine_10hz", "--laws",
                                "paper,pid,relay", "--json", "compare.json"], "compare.json"))
    runs.append(Run("run", ["run", "--duration", f"{opts.run_seconds:g}", "--json", "run.json"],
                    "run.json"))
    runs.append(Run("latency", ["latency", "--seconds", f"{opts.latency_seconds:g}", "--json",
                                "latency.json"], "latency.json"))
    faults = ["faults", "--json", "faults.json"] + (["--no-processes"] if opts.no_processes else [])
    runs.append(Run("faults", faults, "faults.json"))
    runs.append(Run("bench-plant", ["bench-plant", "--json", "bench-plant.json"],
                    "bench-plant.json"))
    runs.append(Run("campaign", ["campaign", "paper_10k", "--samples", str(opts.campaign_samples),
                                 "--no-progress", "--json", "campaign.json", "--parquet",
                                 "campaign.parquet"], "campaign.json"))
    data = subprocess.run(exe + ["path", "data", "flexinol_50MPa_isobaric"], capture_output=True,
                          text=True, cwd=work).stdout.strip()
    id_args = ["--temp-col", "temperature_C", "--output-col", "strain", "--temp-unit", "C",
               "--ambient-C", "20", "--json", "identify.json", "-o", "identify_weights.csv",
               "--snippet", "identify.toml"]
    runs.append(Run("identify", ["identify", data or "flexinol_50MPa_isobaric.csv", *id_args],
                    "identify.json", shown='sma-hil identify "$(sma-hil path data '
                    'flexinol_50MPa_isobaric)" ' + shlex.join(id_args)))
    return runs


# -- the page ----------------------------------------------------------------------------
def peaks(d: dict) -> tuple[str, str]:
    """(the settled windows' largest peak, every window's largest with the unsettled count)."""
    rows = d.get("disturbance_peaks") or []
    settled = [r["peak_deg"] for r in rows if r.get("settled_before")]
    every = [r["peak_deg"] for r in rows]
    if not every:
        return "–", "–"
    unsettled = len(every) - len(settled)
    return (num(max(settled)) if settled else "–",
            f"{num(max(every))} ({unsettled} of {len(every)} unsettled)")


def offline_rows(runs: list[Run], label_of) -> list[list]:
    rows = []
    for r in runs:
        d = r.data or {}
        settled, every = peaks(d)
        sine = (f"{num(d.get('tracking_error_max_pct'))} / {num(d.get('tracking_error_rms_pct'))}"
                if d.get("tracking_error_max_pct") is not None else "–")
        rows.append([label_of(r), num(d.get("rise_time_s"), scale=1e3),
                     num(d.get("settling_time_s"), scale=1e3), num(d.get("overshoot_pct")),
                     num(d.get("steady_state_error_deg")), settled, every, sine,
                     num(d.get("amplitude_ratio")), num(d.get("phase_lag_deg")),
                     num(d.get("hold_peak_to_peak_deg")), num(d.get("max_wire_temp_K")),
                     num(d.get("energy_J")), d.get("supervisor_first_fault", "–"),
                     "held" if r.held else "**NOT HELD**"])
    return rows


OFFLINE_HEAD = ["bench", "rise ms", "settling ms", "overshoot %", "steady-state error °",
                "disturbance peak °, settled windows", "disturbance peak °, every window",
                "sine error max / rms %", "amplitude ratio", "lag °", "hold peak-to-peak °",
                "max wire K", "energy J", "first fault", "verdict"]


def page(runs: dict[str, Run], when: str, wall_s: float, mach, load_end, argv) -> str:
    allruns = list(runs.values())
    failed = [r for r in allruns if not r.held]
    L = ["# Measured figures", "",
         f"Written by `{shlex.join(['python', 'scripts/results.py', *argv])}` on {when} in {wall_s / 60:.1f} min; do not edit "
         "by hand, run it again. Every figure on this page is read from the `--json` of the "
         "command beside it, run once by the script in an empty directory; run that command to "
         "reproduce it. Offline figures (`sma-hil sim`, `compare`, `campaign` rows, `identify`) "
         "are deterministic: the same on any machine up to the rounding of its libm. Timing "
         "figures (real-time factors, latency, loop lateness, wall times) are this machine's "
         "at this hour and move with its load.", ""]
    L += table(["machine", ""], mach + [["load average at the end",
                                        " / ".join(f"{v:.2f}" for v in load_end)]])
    if failed:
        L += [f"**NOT HELD: {len(failed)} of {len(allruns)} runs did not hold:** "
              + "; ".join(f"{code(r.shown)}: {r.why}" for r in failed), ""]
    else:
        L += [f"Every run held ({len(allruns)} of {len(allruns)}: exit status 0 and "
              "`verdict.held` in its JSON).", ""]

    sims = [r for k, r in runs.items() if k.startswith("sim:")]
    L += ["## Offline: every packaged bench", "",
          "`sma-hil sim BENCH --json out.json` at each bench's own timing. Rise 10–90 %, "
          "settling 2 % that stays until the end, disturbance peak from the angle before each "
          "window (\"settled\": the window started on a settled flap); definitions in docs/model.md.",
          ""]
    L += table(OFFLINE_HEAD, offline_rows(sims, lambda r: code(r.key.split(":", 1)[1])))
    steps = [r for k, r in runs.items() if k.startswith("step:")]
    L += ["Steps of `paper_setpoint` without the disturbance:", ""]
    L += table(["run", "command"] + OFFLINE_HEAD[1:5] + ["max wire K", "verdict"],
               [[r.key.split(":", 1)[1], code(r.shown)] + row[1:5] + [row[11], row[14]]
                for r, row in zip(steps, offline_rows(steps, lambda r: r.key))])
    L += ["Offline speed (the compiled loop's simulated seconds per wall second, and the "
          "whole command's wall time with a warm compile cache):", ""]
    L += table(["bench", "simulated s", "real-time factor", "command wall s"],
               [[code(r.key.split(":", 1)[1]), num((r.data or {}).get("sim_time_s")),
                 num((r.data or {}).get("real_time_factor")), num(r.wall_s)] for r in sims])

    c = runs["compare"]
    L += ["## Other laws on the same plant", "", f"{code(c.shown)}: {c.first_line}", ""]
    crow = []
    for row in (c.data or {}).get("rows", []):
        f = row["figures"]
        crow.append([row["scenario"], row["law"], num(f.get("rise_time_s"), scale=1e3),
                     num(f.get("settling_time_s"), scale=1e3), num(f.get("overshoot_pct")),
                     num(f.get("steady_state_error_deg")), num(f.get("disturbance_peak_deg")),
                     num(f.get("tracking_error_max_pct")), num(f.get("tracking_error_rms_pct")),
                     num(f.get("amplitude_ratio")), num(f.get("phase_lag_deg")),
                     num(f.get("max_wire_temp_K")), num(f.get("energy_J")), row.get("fault")])
    L += table(["scenario", "law", "rise ms", "settling ms", "overshoot %", "sse °",
                "disturbance peak ° (every window)", "sine max %", "sine rms %", "amplitude",
                "lag °", "max wire K", "energy J", "fault"], crow)

    r = runs["run"]
    d = r.data or {}
    tr, lp, ctl, rig = (d.get(k) or {} for k in ("tracking", "loop", "controller", "rig"))
    resp, lat = lp.get("response_us") or {}, d.get("latency_us") or {}
    L += ["## Real time: the default bench", "", f"{code(r.shown)}: {r.first_line}", ""]
    L += table(["figure", "value"], [
        ["rise / settling ms", f"{num(tr.get('rise_time_s'), scale=1e3)} / "
                               f"{num(tr.get('settling_time_s'), scale=1e3)}"],
        ["overshoot %, steady-state error °", f"{num(tr.get('overshoot_pct'))}, "
                                              f"{num(tr.get('steady_state_error_deg'))}"],
        ["max wire K", num(tr.get("max_wire_temp_K"))],
        ["controller ticks, stepped %, overruns, ticks without a report",
         f"{lp.get('ticks')}, {num(d.get('stepped_pct'), 4)}, {lp.get('overruns')}, {lp.get('skipped')}"],
        ["bridge: report received → command sent, p50 / p99 / max µs",
         pct(resp.get("p50_us"), resp.get("p99_us"), resp.get("max_us"))],
        ["round trip, report sent → command received (by the rig), p50 / p99 / max µs",
         pct(lat.get("p50_us"), lat.get("p99_us"), lat.get("max_us"))],
        ["frames: controller sent / received / rejected",
         f"{ctl.get('frames_sent')} / {ctl.get('frames_received')} / {ctl.get('frames_rejected')}"],
        ["rig: stale commands refused, command timeouts",
         f"{rig.get('stale_commands_refused')}, {rig.get('command_timeouts')}"],
        ["resident memory max MB: controller / rig",
         f"{num((d.get('memory') or {}).get('rss_max_MB'))} / "
         f"{num((rig.get('memory') or {}).get('rss_max_MB'))}"],
        ["real-time settings", lp.get("realtime", "–")],
    ])

    r = runs["latency"]
    d = r.data or {}

    def q(key):
        s = d.get(key) or {}
        return pct(s.get("p50_us"), s.get("p99_us"), s.get("max_us"))
    iv = d.get("round_trip_ratio_p50_interval95") or [None, None]
    L += ["## Latency: the bridge against the bus's and the machine's floors", "",
          f"{code(r.shown)}: {r.first_line}", "",
          "The raw echo is a python-can program that only answers each record (the bus's floor); "
          "the bridge's blocks are interleaved with it (docs/realtime.md). The goals (round trip "
          "≤ 1.3× the raw echo, own cost ≤ 15 µs) are figures here: `--max-ratio 1.3` judges "
          "the first.", ""]
    L += table(["figure (µs unless stated)", "p50 / p99 / max"], [
        ["raw echo round trip, sma_local", q("raw_echo_round_trip_us")],
        ["raw echo round trip, sma_udp_loopback", q("udp_loopback_raw_echo_round_trip_us")],
        ["sma_local / udp loopback, p50 ratio", num(d.get("bus_ratio_p50_vs_udp_loopback"))],
        ["bridge round trip (report → command, by the rig)", q("bridge_round_trip_us")],
        ["bridge's own cost (report received → command sent)", q("bridge_response_us")],
        ["of which the command's send call", q("bridge_command_send_us")],
        ["controller loop lateness", q("loop_lateness_us")],
        ["cyclictest lateness (the machine)", q("cyclictest_us") if d.get("cyclictest_us")
         else (d.get("cyclictest_note") or "not run")],
        ["round trip ratio p50, 95 % interval from the blocks",
         f"{num(d.get('round_trip_ratio_p50'))} ({num(iv[0])}–{num(iv[1])}); goal ≤ 1.3: "
         + ("met (the whole interval lies below it)" if (iv[1] or math.inf) <= 1.3
            else "not met (the whole interval lies above it)" if (iv[0] or 0) > 1.3
            else "undecided (the interval crosses it)")],
        ["round trip ratio p99", num(d.get("round_trip_ratio_p99"))],
        ["own cost p50 ≤ 15 µs", "met" if d.get("goal_response_p50_within_15us") else "not met"],
        ["blocks of the bridge", f"{d.get('blocks_run')} of {d.get('blocks')}"],
    ])

    r = runs["faults"]
    L += ["## The fault matrix", "", f"{code(r.shown)}: {r.first_line}", "",
          "Each row must latch the one fault it names (docs/safety.md): detection from the "
          "fault's start to the latch, heaters off, the hottest wire after the start, recovery "
          "after the documented clear and re-arm, frames in the trace against frames counted.", ""]
    frows = []
    for row in (r.data or {}).get("rows", []):
        frames = (f"{row['frames_recorded'] if row.get('frames_recorded') is not None else '–'}"
                  f"/{row.get('frames_counted')}")
        rec = {True: "yes", False: "no", None: "–"}[row.get("recovered")]
        frows.append([row["fault"], row["direction"], row.get("expect") or "no fault",
                      num(row.get("detection_latency_s"), scale=1e3),
                      num(row.get("heaters_off_after_s"), scale=1e3),
                      num(row.get("peak_wire_temp_K")), rec, frames,
                      "pass" if row.get("passed") else "**FAIL**", row.get("observed", "")])
    L += table(["fault", "direction", "must latch", "detected ms", "heaters off ms", "peak K",
                "recovered", "frames", "row", "observed"], frows)

    r = runs["bench-plant"]
    d = {k: v for k, v in (r.data or {}).items() if k not in ("bench", "verdict")}
    L += ["## Plant step cost", "", f"{code(r.shown)}: {r.first_line}", ""]
    L += table(["figure", "value"], [[k, num(v, 4) if isinstance(v, (int, float))
                                      and not isinstance(v, bool) else v] for k, v in d.items()])

    r = runs["campaign"]
    d = r.data or {}
    t = d.get("timing") or {}
    ps = t.get("per_sample_ms") or {}
    L += ["## A campaign", "", f"{code(r.shown)}: {r.first_line}", ""]
    L += table(["figure", "value"], [
        ["samples: finished / ran / invalid / raised / held",
         " / ".join(str(d.get(k)) for k in ("finished", "ran", "invalid", "raised", "held"))],
        ["pass rate (acceptance of the spec)", share(d.get("pass_rate"))],
        ["failures by first failed check", ", ".join(f"{k} {v}" for k, v in
                                                     (d.get("failures") or {}).items()) or "none"],
        ["campaign wall s (cluster start s), workers", f"{num(t.get('wall_s'))} "
                                                       f"({num(t.get('startup_s'))}), {t.get('workers')}"],
        ["per sample in a worker, ms: load, design and setup, loop, total",
         ", ".join(num(ps.get(k)) for k in ("load", "design_and_setup", "loop", "total_in_worker"))],
        ["share of worker time in Dask or idle", share(t.get("overhead_share"))],
        ["command wall s", num(r.wall_s)],
    ])
    figs = {k: v for k, v in (d.get("figures") or {}).items() if v.get("n")}
    L += ["Each figure over the samples that have it (figures no sample has are left out):", ""]
    L += table(["figure", "n", "no value", "p5", "p50", "p95", "max"],
               [[k, v.get("n"), v.get("null"), num(v.get("p5")), num(v.get("p50")),
                 num(v.get("p95")), num(v.get("max"))] for k, v in figs.items()])

    r = runs["identify"]
    d = r.data or {}
    L += ["## Identifying a wire", "", f"{code(r.shown)}: {r.first_line}", ""]
    L += table(["figure", "value"], [
        ["points, temperature reversals", f"{d.get('points')}, {d.get('temperature_reversals')}"],
        ["grid: K, from .. to K, step K", f"{d.get('levels')}, {num(d.get('t_min_K'))} .. "
                                          f"{num(d.get('t_max_K'))}, {num(d.get('a_K'))}"],
        ["rms error, % of the output's span", num(d.get("rms_pct"))],
        ["max error, % of the output's span", num(d.get("max_error_pct"))],
    ])

    L += ["## Every run", ""]
    L += table(["command", "exit", "wall s", "first line"],
               [[code(r.shown), r.rc, num(r.wall_s), r.first_line.replace("|", "\\|")]
                for r in allruns])
    return "\n".join(L).rstrip() + "\n"


def write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--output", default=str(ROOT / "docs" / "results.md"),
                    help="the page to write (default: docs/results.md of this checkout)")
    ap.add_argument("--run-seconds", type=float, default=2.0, help="sma-hil run --duration")
    ap.add_argument("--latency-seconds", type=float, default=5.0, help="sma-hil latency --seconds")
    ap.add_argument("--campaign-samples", type=int, default=500,
                    help="sma-hil campaign paper_10k --samples")
    ap.add_argument("--no-processes", action="store_true",
                    help="sma-hil faults --no-processes (lock-step rows only)")
    ap.add_argument("--workdir", help="keep every run's JSON here (an empty or new directory; "
                                      "default: a temporary directory, removed at the end)")
    opts = ap.parse_args(argv)
    out = Path(opts.output)
    if not out.parent.is_dir():
        ap.exit(2, f"results: --output: {out.parent} is not a directory\n")
    if opts.workdir and Path(opts.workdir).exists() and any(Path(opts.workdir).iterdir()):
        ap.exit(2, f"results: --workdir: {opts.workdir} is not empty\n")
    exe = sma_hil()
    load_start = os.getloadavg()
    when = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    mach = machine(load_start)
    t0 = time.monotonic()
    tmp = None if opts.workdir else tempfile.TemporaryDirectory(prefix="sma-hil-results-")
    work = Path(opts.workdir or tmp.name)
    work.mkdir(parents=True, exist_ok=True)
    try:
        runs = {r.key: r.run(exe, work) for r in plan(exe, work, opts)}
    except KeyboardInterrupt:
        print("INTERRUPTED: results: nothing written", flush=True)
        return 130
    finally:
        if tmp is not None:
            tmp.cleanup()
    wall = time.monotonic() - t0
    shown = [a for a in (sys.argv[1:] if argv is None else argv)]
    write_atomic(out, page(runs, when, wall, mach, os.getloadavg(), shown))
    failed = [r for r in runs.values() if not r.held]
    if failed:
        print(f"NOT HELD: {len(failed)} of {len(runs)} runs did not hold: "
              + "; ".join(f"{r.shown}: {r.why}" for r in failed))
    else:
        print(f"HELD: every run held ({len(runs)} of {len(runs)})")
    print(f"wrote {out} in {wall:.0f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
