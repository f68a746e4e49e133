"""The figures of the rig equality tests, in one run (docs/firmware.md quotes them):

    .venv/bin/python -m tests.helpers.rig_figures

the scripted scenarios and random sequences of tests/test_fw_core.py through the Python rig
and the C core: steps and frames compared, the one-LSB differences per signal, the largest
difference of the unrounded rates; then each rule of rig_rules.h removed, and the first
case and step where the outputs differ.  The first line says whether they were equal."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from tests.helpers import rig_c, rig_oracle, rig_scenarios
from tests.test_fw_core import RANDOM_SEEDS, bench, random_case
from tests.test_fw_mutants import RULES, SAFETY_NETS, first_difference


class _Tmp:
    def mktemp(self, name: str) -> Path:
        return Path(tempfile.mkdtemp(prefix=f"sma-hil-{name}-"))


def main() -> int:
    t0 = time.monotonic()
    ffi, lib = rig_c.build(_Tmp())
    cases = []
    for name, (overrides, builder) in rig_scenarios.SCENARIOS.items():
        cfg, values = bench(overrides)
        cases.append((name, cfg, values, builder()[0]))
    for seed in RANDOM_SEEDS:
        cases.append((f"random seed {seed}", *random_case(seed)))
    lsb: dict = {}
    done = []
    steps = frames = 0
    try:
        for name, cfg, values, script in cases:
            outs, diff = rig_oracle.run_both(cfg, values, ffi, lib, script)
            done.append((name, cfg, values, script, outs))
            steps += len(script)
            frames += sum(len(o.frames) for o in outs)
            for k, v in diff.items():
                lsb[k] = max(lsb.get(k, 0.0), v) if isinstance(k, str) else lsb.get(k, 0) + v
    except AssertionError as err:
        print(f"DIFFERENT: {name}: {str(err).splitlines()[0]}")
        return 1
    print(f"EQUAL: {len(cases)} cases, {steps} steps, {frames} frames out compared")
    for (msg, sig), n in sorted((k, v) for k, v in lsb.items() if isinstance(k, tuple)):
        print(f"  {msg}.{sig}: {n} frames one LSB apart, each next to a rounding boundary")
    print(f"  unrounded rate: at most {lsb['rate_error_max_lsb']:.2g} LSB apart "
          f"(allowed {rig_oracle.RATE_EPS_LSB})")
    mffi, mlib = rig_c.build(_Tmp(), mutants=True)
    print("rules removed one at a time:")
    for i, rule in enumerate(RULES, start=1):
        mlib.rig_mutant = i
        found = first_difference(mffi, mlib, done)
        mlib.rig_mutant = 0
        note = f"  (safety net: {SAFETY_NETS[rule]})" if rule in SAFETY_NETS else ""
        print(f"  {rule:24s} {found or 'no difference'}{note}")
    print(f"({time.monotonic() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
