#!/usr/bin/env python3
"""Write a packaged bench from one cell of the claims map: the rig, the timing and the
gains its search found, on the paper-scale bench (paper_setpoint.toml) as the template.

    .venv/bin/python scripts/claims_preset.py --parquet docs/data/claims_map.parquet \\
        --claim sine_10hz --key r20000_d20us_f2000_s5_g8_a15_P15_k3850 \\
        --name claims_sine_10hz_20khz --description "..."

The bench is the cell's nominal run exactly (``sma-hil sim NAME`` gives the map's
figure): the script checks that every value equals the run's (``config.load`` of the
new file against the template with the run's --set texts) and says so on its first
line; its ``[acceptance]`` is the claim (``sma-hil sim NAME`` holds when the claim
does).  Then it runs the bench on the rig variants, the halved plant step and the
longer record and prints each figure with its command.  Exit 0 written and equal, 1 not
equal, 2 bad input.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import claims_search as cs  # noqa: E402

NOTES = {
    "hysteresis.levels": "2 K between levels, so that a narrow gap is resolved",
    "hysteresis.cool_center_K": "the claims map's hysteresis gap: heating minus cooling centre",
    "hysteresis.sigma_K": "the claims map's transformation band",
    "thermal.cooling_rate_per_s": "the claims map's rig",
    "heater.max_power_W": "the claims map's rig",
    "sensor.rate_filter_Hz": "the claims map's rate-filter corner",
    "controller.rate_Hz": "offline only: an inner loop on the rig's MCU, not the bridge",
    "rig.rate_Hz": "the MCU samples the encoder at the loop's rate",
    "safety.max_duty_slew_per_s": "full scale in one tick: no slew limit",
    "sim.plant_dt_s": "a tenth of the period; the delay a whole number of steps",
    "sim.actuation_delay_s": "a command applies this long after its tick (the bridge: 0.2 ms)",
    "controller.allow_condition_31_violation": "the searched gains need not meet (31)",
}
ACCEPT = {"disturbance": {"disturbance_peak_deg_max": 1.0, "disturbance_unsettled_windows_max": 0.0},
          "sine_10hz": {"tracking_error_max_pct_max": 3.0, "sine_periods_min": 10.0},
          "settling": {"settling_time_s_max": 0.1}}


def sets_of(command: str) -> list[str]:
    args = shlex.split(command)
    return [args[i + 1] for i, a in enumerate(args) if a == "--set"]


def render(template: str, sets: list[str], header: list[str], description: str, accept: dict) -> str:
    """The template with the run's values: a key the run sets to another value is written
    with the map's note (the template's comment on the old value, and a comment block
    just above it, go); a key the template lacks is added at the end of its section."""
    import tomllib
    want = {s.split("=", 1)[0]: s.split("=", 1)[1] for s in sets}
    out, section, done, skip_cont, block = [], None, set(), False, []

    def close_section():
        tail = []
        while out and not out[-1].strip():
            tail.append(out.pop())
        out.extend(_missing(want, section, done) + tail)

    lines = template.splitlines()
    body = lines[next(i for i, ln in enumerate(lines) if ln.startswith("description")) + 1:]
    for ln in body:
        m = re.match(r"^\[(\w+)\]", ln)
        if m:
            out.extend(block)
            block = []
            close_section()
            section, skip_cont = m.group(1), False
            out.append(ln)
            continue
        if re.match(r"^#", ln):
            block.append(ln)               # a comment block: kept with the key below it
            continue
        m = re.match(r"^(\w+) = ([^#]*)", ln)
        if m and f"{section}.{m.group(1)}" in want:
            key = f"{section}.{m.group(1)}"
            done.add(key)
            old = tomllib.loads(f"x = {m.group(2).strip()}")["x"]
            new = tomllib.loads(f"x = {want[key]}")["x"]
            if old == new:                 # the same value: the template's line stays
                out.extend(block + [ln])
                block, skip_cont = [], False
                continue
            note = NOTES.get(key, "tuned for this cell by the claims map" if section == "controller"
                             else "the claims map's scenario" if section == "scenario" else "")
            text = f"{m.group(1)} = {want[key]}"
            out.append(f"{text:<38} # {note}" if note else text)
            block, skip_cont = [], True
            continue
        if skip_cont and re.match(r"^\s+#", ln):
            continue                       # the old value's comment goes with it
        skip_cont = False
        out.extend(block + [ln])
        block = []
    out.extend(block)
    close_section()
    for sec in sorted({k.split(".")[0] for k in want} - {k.split(".")[0] for k in done}):
        out += ["", f"[{sec}]"] + _missing(want, sec, done)
    out += ["", "[acceptance]                           # the claim: sma-hil sim holds when it does"]
    out += [f"{k} = {v!r}" for k, v in accept.items()]
    return "\n".join(header + [f"description = {json.dumps(description)}"] + out) + "\n"


def _missing(want, section, done) -> list[str]:
    out = []
    for key, v in want.items():
        if section is not None and key.startswith(section + ".") and key not in done:
            done.add(key)
            text = f"{key.split('.', 1)[1]} = {v}"
            note = NOTES.get(key, "the claims map's scenario" if section == "scenario" else "")
            out.append(f"{text:<38} # {note}" if note else text)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--parquet", required=True)
    ap.add_argument("--claim", required=True, choices=sorted(cs.CLAIMS))
    ap.add_argument("--key", required=True, help="the cell (the parquet's key column)")
    ap.add_argument("--name", required=True, help="the bench's name (bench_configs/NAME.toml)")
    ap.add_argument("--description", required=True)
    args = ap.parse_args(argv)
    import pyarrow.parquet as pq
    from hil.bench import benches, config
    rows = [r for r in pq.read_table(args.parquet).to_pylist()
            if r["key"] == args.key and r["claim"] == args.claim and r["kind"] == "nominal"]
    if not rows:
        print(f"claims_preset: no nominal row of {args.claim} at {args.key} in {args.parquet}",
              file=sys.stderr)
        return 2
    r = rows[0]
    sets = sets_of(r["command"])
    base = benches.resolve(cs.BENCH)
    from hil.bench import assembly as offline     # assembly.simulate(cfg): the bench offline
    fig = cs.claims.FIGURE[args.claim]
    cl = cs.CLAIMS[args.claim]
    dt = config.load(base, sets).sim.plant_dt_s
    checks = [("nominal", [])] + [(n, list(v)) for n, v in cs.VARIANTS] + [
        ("plant step / 2", [f"sim.plant_dt_s={dt / 2!r}"]),
        ("longer record", [x for x in cl.long if x not in cl.sets])]
    figures = []
    for name, extra in checks:
        m = offline.simulate(config.load(base, sets + extra)).metrics
        figures.append((name, extra, cs.claims.figure(args.claim, m), m.get(fig)))
    robust = max(math.inf if v is None else v for n, _e, v, _f in figures
                 if n == "nominal" or n in dict(cs.VARIANTS))
    header = [f"# The claims map's cell {r['key']}, {args.claim}: the rig, the timing and the",
              "# gains its search found (docs/model.md, \"Where the paper's claims hold\"), written by",
              "# scripts/claims_preset.py from docs/data/claims_map.parquet.  The claim's figure",
              f"# ({fig}, threshold {r['threshold']:g}), each with: sma-hil sim {args.name} --set ...:"]
    header += [f"#   {n:<15} {'no figure' if v is None else f'{v:.4g}'}"
               + (f"   ({', '.join(e)})" if e else "") for n, e, v, _f in figures]
    header += [f"# Robust (the worst of the nominal rig and the four variants): {robust:.4g}; "
               + ("it holds there too." if robust < r["threshold"] else "it does not hold there."),
               f"# The band at rest is {r['band_quanta']:.3g} rate quanta (the boundary-layer rule "
               "asks >= 10;", "# below it the law acts as a relay).",
               "# Offline only (sma-hil sim): a loop this fast with this little delay is an inner loop",
               "# on the rig's microcontroller; the real-time bridge runs 1 kHz with ~0.2 ms."]
    text = render(Path(base).read_text(), sets, header, args.description, ACCEPT[args.claim])
    path = ROOT / "bench_configs" / f"{args.name}.toml"
    path.write_text(text)
    mine, theirs = config.load(str(path)), config.load(base, sets)
    fields = [f for f in type(mine).__dataclass_fields__
              if f not in ("path", "file", "description", "acceptance", "bus", "faults")]
    diff = [f for f in fields if getattr(mine, f) != getattr(theirs, f)]
    with tempfile.TemporaryDirectory() as tmp:
        js = Path(tmp) / "m.json"
        out = subprocess.run([sys.executable, "-m", "hil", "sim", str(path), "--json", str(js)],
                             capture_output=True, text=True, cwd=ROOT)
        got = json.loads(js.read_text()).get(fig) if js.exists() else None
    same = not diff and got == figures[0][3] == r["figure"]
    print(("HELD" if same else "NOT HELD") + f": {path.relative_to(ROOT)}: "
          + (f"sma-hil sim {args.name} gives the map's {fig} {got:.6g} "
             f"({out.stdout.splitlines()[0].split(':')[0]})" if same else
             f"differs from the map's run ({', '.join(diff) or f'{fig} {got} against {r[fig] if fig in r else r}'})"))
    for n, e, v, _f in figures:
        print(f"  {n:<15} {'no figure' if v is None else f'{v:.4g}'}   "
              + shlex.join(["sma-hil", "sim", args.name] + [x for s in e for x in ("--set", s)]))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
