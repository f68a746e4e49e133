"""Benchmark of the pytest plugin (docs/testing.md, "Measured"): how long the example
tests take in each mode, and the three benches of test_benches_in_parallel.py on two
pytest-xdist workers against the same three one after another, in the same run.

    .venv/bin/python -m hil.benchmarks.plugin [--runs 3] [--shared-machine]

Each pytest runs in a fresh directory outside the repository, as a user's would; the
figures are pytest's own JUnit times (setup + call + teardown per test: a bench's start
and stop included) and the wall time of each pytest process (its start-up included).
``--shared-machine`` passes the widened timeouts of the soak (docs/realtime.md).
Held (exit 0) when every pytest run passed; 1 otherwise, with the failing run named.
The example tests are a source checkout's (``examples/tests``): run it from one.
"""
import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "tests"   # the checkout's
PARALLEL = "test_benches_in_parallel.py"


def run(args, shared) -> tuple[bool, float, dict]:
    """One pytest over a copy of the examples: (passed, wall s, {test: seconds})."""
    from hil.bench.benches import SHARED_MACHINE_SETTINGS as DRIFT_SETTINGS
    with tempfile.TemporaryDirectory(prefix="sma-bench-plugin-") as d:
        for f in EXAMPLES.glob("*.py"):
            shutil.copy(f, d)
        extra = [a for o in DRIFT_SETTINGS for a in ("--sma-set", o)] if shared else []
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                            "--junitxml=j.xml", *args, *extra], cwd=d, capture_output=True,
                           text=True)
        wall = time.perf_counter() - t0
        times = {}
        if Path(d, "j.xml").exists():
            for c in ET.parse(Path(d, "j.xml")).iter("testcase"):
                times[c.get("name")] = float(c.get("time"))
        if p.returncode != 0:
            print(p.stdout[-3000:], file=sys.stderr)
        return p.returncode == 0, wall, times


def _timed(fn, seconds: float) -> tuple[float, float]:
    """(simulated s per wall s, per CPU s of this process) of ``fn(seconds)``."""
    w, c = time.perf_counter(), time.process_time()
    fn(seconds)
    return seconds / (time.perf_counter() - w), seconds / (time.process_time() - c)


def lockstep_speed(seconds: float = 5.0) -> tuple[float, float, float, float, float]:
    """A lock-step bench's speed (wall, CPU), the bare nodes' stepped by
    hil.runtime.lockstep (the baseline: wall, CPU), the trace's bytes per s."""
    from drivers.protocol import load_protocol
    from hil.bench import assembly, benches, config
    from hil.testing.lockstep import LockstepBench
    from hil.testing.spec import BenchSpec
    cfg, proto = config.load(benches.resolve(None)), load_protocol()
    ls = assembly.lockstep(cfg, proto)
    bare = _timed(ls.run, seconds)
    ls.close()
    with tempfile.TemporaryDirectory(prefix="sma-bench-plugin-") as d:
        b = LockstepBench(BenchSpec(mode="lockstep", trace_path=f"{d}/t.log"))
        bench = _timed(b.run_for, seconds)
        b.close()
        return (*bench, *bare, Path(d, "t.log").stat().st_size / seconds)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, choices=range(1, 21), metavar="N")
    ap.add_argument("--shared-machine", action="store_true")
    a = ap.parse_args()
    if not EXAMPLES.is_dir():
        print(f"hil.benchmarks.plugin: no example tests at {EXAMPLES}: run it from a source "
              "checkout", file=sys.stderr)
        return 2
    failed, per_mode, walls = [], {}, {"serial": [], "parallel": []}
    for _ in range(a.runs):
        for mode in ("lockstep", "realtime"):
            ok, wall, times = run(["--sma-mode", mode, "-p", "no:xdist"], a.shared_machine)
            if not ok:
                failed.append(f"examples, {mode}")
            for name, s in times.items():
                per_mode.setdefault(name, {}).setdefault(mode, []).append(s)
        for how, args in (("serial", ["-p", "no:xdist"]), ("parallel", ["-n", "2"])):
            ok, wall, _ = run([*args, PARALLEL], a.shared_machine)
            walls[how].append(wall)
            if not ok:
                failed.append(f"{PARALLEL}, {how}")
    print(f"{'HELD' if not failed else 'NOT HELD'}: plugin benchmark, {a.runs} run(s)"
          + (f"; failed: {', '.join(failed)}" if failed else ""))
    print("median seconds per example test (setup + call + teardown), lockstep / realtime:")
    for name, m in sorted(per_mode.items()):
        ls, rt = (statistics.median(m[k]) if m.get(k) else float("nan")
                  for k in ("lockstep", "realtime"))
        print(f"  {name:<60} {ls:6.2f} / {rt:6.2f}")
    s, p = statistics.median(walls["serial"]), statistics.median(walls["parallel"])
    print(f"{PARALLEL} (3 benches, realtime), pytest wall time: one after another {s:.1f} s, "
          f"two xdist workers {p:.1f} s, ratio {p / s:.2f}")
    speeds = [lockstep_speed() for _ in range(a.runs)]
    bw, bc, nw, nc, trace = (statistics.median(x[i] for x in speeds) for i in range(5))
    print(f"lock-step, s simulated per s (5 s runs), wall / CPU: bench {bw:.2f} / {bc:.2f}, "
          f"bare nodes {nw:.2f} / {nc:.2f}, ratio of CPU figures {bc / nc:.2f}; trace "
          f"{trace / 1e3:.0f} kB per s of bench time")
    return 0 if not failed else 1


if __name__ == "__main__":
    sys.exit(main())
