#!/usr/bin/env python3
"""Tune a law's gains for a scenario family: seeded random search, then local refinement.

    .venv/bin/python scripts/tune_family.py --law paper --seed 1
    .venv/bin/python scripts/tune_family.py --law pid --seed 1 --json docs/data/tune_pid.json

Every candidate runs on every member of the family (default: the paper-scale rig's,
bench_configs/families/paper_rig.toml).  Candidates are ranked by
(acceptance violations, mean badness over the members):

- acceptance violations: a supervisor fault or a wire at its temperature limit on any
  member; a set-point member without disturbance still swinging more than 0.1 deg peak
  to peak over the last 20 % of its record (a sustained limit cycle); and each of the
  set-point members of 5 and 10 deg (either sign) that does not settle or overshoots
  more than 10 % (the tuned gains' acceptance, docs/model.md);
- badness (hil/measure/claims.py): per member, sum of log(max(figure/target, 1)) over
  settling < 100 ms, overshoot < 10 %, sse < 0.5 deg (set-points), disturbance peak < 1 deg,
  sine rms error < 3 %: 0 where the paper's targets are met.

Every candidate runs every member in each of ``VARIANTS`` (nominal, the plant step
halved, the rig slightly off): violations count in any variant, badness is the mean over
variants.  A closed loop this close to a relay is sensitive to sub-tick timing, so gains
tuned on one exact simulation are tuned to it; these variants are the cheapest
stand-in for the rig's own spread.  Set-point members that mirror another (opposite
sign, all else equal) are run once: the rig and the laws are antisymmetric.

Search: ``--samples`` draws log-uniform over each law's ranges (``SPACES``), then
``--rounds`` rounds of ``--per-round`` log-normal perturbations around the best four
(spread halving each round); ``--start`` adds a previous run's best 16, run again, to the
draws, so a search can be continued.  Every draw comes from numpy's Generator seeded with
(seed, round): the same command gives the same candidates and, the simulator being
deterministic, the same result.  Prints the verdict first (HELD: the best candidate
meets the acceptance), the best gains as bench lines, and its figures per member; exit
status 0 held, 1 not held, 2 bad input.  Offline only; uses 2 worker processes.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from multiprocessing import Pool
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from drivers.errors import ConfigError  # noqa: E402
from hil.bench import family as fam  # noqa: E402
from hil.measure import claims  # noqa: E402

# (key, low, high, log?) per law; keys are bench keys (controller.*) or law params
SPACES = {
    "paper": [("controller.lambda_per_s", 5.0, 5000.0, True),
              ("controller.proportional_band_deg", 0.05, 5.0, True),
              ("controller.kp_W", 2.0, 200.0, True),
              ("controller.kd_W_s", 0.04, 2.0, True),
              ("controller.deriv_cutoff_Hz", 3.0, 300.0, True)],
    "pid": [("controller.params.kp_per_deg", 0.005, 2.0, True),
            ("controller.params.ki_per_deg_s", 0.01, 50.0, True),
            ("controller.params.kd_s_per_deg", 1e-5, 0.05, True),
            ("controller.params.deriv_filter_Hz", 5.0, 300.0, True),
            ("controller.params.ff_gain", 0.0, 1.2, False)],
    "relay": [("controller.params.lambda_per_s", 2.0, 400.0, True),
              ("controller.params.deadband_deg", 0.005, 1.0, True),
              ("controller.params.on_duty", 0.2, 1.0, False),
              ("controller.params.hold_duty", 0.0, 0.8, False)],
}
# every candidate runs every member in each variant: the nominal rig, the plant step
# halved, the rig a little off (5 % faster cooling, 3 % softer, 3 % less heater power);
# a gain set whose figures hold only in one of them is tuned to the simulator, not the rig
VARIANTS = (("nominal", {}),
            ("plant step / 2", {"sim.plant_dt_s": 0.5}),
            ("rig off", {"thermal.cooling_rate_per_s": 1.05, "plant.stiffness_N_per_m": 0.97,
                         "heater.max_power_W": 0.97}))
ACCEPT_SETPOINTS_DEG = (5.0, 10.0)
LIMIT_CYCLE_PP_DEG = 0.1     # a set-point member still swinging this much at the end cycles
FIGURES = ("rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error_deg",
           "disturbance_peak_deg", "tracking_error_max_pct", "tracking_error_rms_pct",
           "amplitude_ratio", "phase_lag_deg", "max_wire_temp_K")


def constrain(law: str, v: dict, rate_quantum: float) -> dict:
    """Keep a candidate inside what the law accepts and the rules say: the paper's (31),
    k_p > a k_d; its proportional band no narrower than RELAY_QUANTA rate quanta (the
    boundary-layer rule, docs/model.md), at rest z = lambda e."""
    if law == "paper":
        from firmware_model.design import RELAY_QUANTA
        v["controller.kp_W"] = max(v["controller.kp_W"], 20.0 * v["controller.kd_W_s"])
        # a hair above the floor, so that the band rounded to 4 digits in a bench stays on it
        floor = 1.0005 * math.degrees(RELAY_QUANTA * rate_quantum / v["controller.lambda_per_s"])
        v["controller.proportional_band_deg"] = max(v["controller.proportional_band_deg"], floor)
    return v


def draw(rng, space, n: int) -> list[dict]:
    out = []
    for _ in range(n):
        v = {}
        for key, lo, hi, log in space:
            v[key] = float(math.exp(rng.uniform(math.log(lo), math.log(hi))) if log
                           else rng.uniform(lo, hi))
        out.append(v)
    return out


def perturb(rng, space, base: dict, spread: float, n: int) -> list[dict]:
    out = []
    for _ in range(n):
        v = {}
        for key, lo, hi, log in space:
            x = base[key] * math.exp(spread * rng.standard_normal()) if log \
                else base[key] + spread * (hi - lo) * rng.standard_normal()
            v[key] = float(min(max(x, lo), hi))
        out.append(v)
    return out


def overrides(law: str, v: dict) -> list[str]:
    return [f"controller.law={json.dumps(law)}"] + [f"{k}={x!r}" for k, x in v.items()]


_FAMILY = None


def variant_sets(cfg, factors: dict) -> list[str]:
    """``factors`` (key: multiplier) as --set texts from the member's own values."""
    out = []
    for key, f in factors.items():
        sec, name = key.split(".")
        out.append(f"{key}={getattr(getattr(cfg, sec), name) * f!r}")
    return out


def _member_figures(args):
    law, v, i, k = args
    from hil.bench import assembly
    global _FAMILY
    if _FAMILY is None:
        raise RuntimeError("worker not initialised")
    m = _FAMILY.members[i]
    try:
        sets = overrides(law, v)
        if VARIANTS[k][1]:
            sets += variant_sets(m.load(sets), VARIANTS[k][1])
        r = assembly.simulate(m.load(sets))
    except ConfigError as err:
        return {"invalid": f"{err.key}: {err.problem}"}
    met = r.metrics
    out = {k: met.get(k) for k in FIGURES}
    th = r.series["theta_rad"]
    tail = th[int(len(th) * 0.8):]           # the last 20 % of the record
    out["tail_pp_deg"] = float(math.degrees(tail.max() - tail.min())) if len(tail) else None
    out.update(scenario=met["scenario"], disturbance_peaks=met["disturbance_peaks"],
               fault=int(met["supervisor_first_fault"]), temp_limit_K=met["temp_limit_K"])
    return out


def _init(path: str) -> None:
    global _FAMILY
    _FAMILY = fam.load(path)      # the operator's bounds: cached by hil.bench.build


def verdict(f: fam.Family, rows: list[dict]) -> tuple[list[str], float]:
    """(acceptance violations, mean badness) of one candidate's member figures."""
    bad, scores = [], []
    for m, r in zip(f.members, rows):
        if "invalid" in r:
            bad.append(f"{m.name}: invalid ({r['invalid']})")
            scores.append(50.0)
            continue
        if r["fault"]:
            bad.append(f"{m.name}: supervisor fault {r['fault']}")
        if r["max_wire_temp_K"] is not None and r["max_wire_temp_K"] >= r["temp_limit_K"]:
            bad.append(f"{m.name}: wire at {r['max_wire_temp_K']:.1f} K")
        cfg_sp = _setpoint(m)
        if cfg_sp is not None and not r["disturbance_peaks"] and r["tail_pp_deg"] > LIMIT_CYCLE_PP_DEG:
            bad.append(f"{m.name}: limit cycle, {r['tail_pp_deg']:.2f} deg peak to peak at the end")
        if cfg_sp is not None and abs(cfg_sp) in ACCEPT_SETPOINTS_DEG and not r["disturbance_peaks"]:
            if r["settling_time_s"] is None:
                bad.append(f"{m.name}: does not settle")
            elif r["overshoot_pct"] > claims.OVERSHOOT_MAX_PCT:
                bad.append(f"{m.name}: overshoot {r['overshoot_pct']:.1f} %")
        scores.append(claims.badness(r))
    return bad, float(np.mean(scores))


def _setpoint(m: fam.Member):
    kind = sp = None
    for o in m.overrides:
        k, _, v = o.partition("=")
        if k == "scenario.kind":
            kind = json.loads(v)
        elif k == "scenario.setpoint_deg":
            sp = float(v)
    return sp if kind == "setpoint" else None


def mirrors(f: fam.Family) -> dict[int, int]:
    """Member i -> member j it mirrors (a set-point of the opposite sign, all else equal).
    The rig and this project's laws are antisymmetric (the two wires alike, the split by
    sign; tests/test_compare.py checks it), so a mirror's figures are its twin's."""
    key = {}
    for i, m in enumerate(f.members):
        sp = _setpoint(m)
        rest = tuple(o for o in m.overrides if not o.startswith("scenario.setpoint_deg="))
        if sp is not None and not any(o.startswith("scenario.disturbance=[[") for o in m.overrides):
            key[i] = (rest, sp)
    out = {}
    for i, (rest, sp) in key.items():
        for j, (rest2, sp2) in key.items():
            if j < i and rest == rest2 and sp2 == -sp and j not in out:
                out[i] = j
    return out


def evaluate(pool, f: fam.Family, law: str, cands: list[dict]) -> list[dict]:
    n, nv = len(f.members), len(VARIANTS)
    twin = mirrors(f)
    own = [i for i in range(n) if i not in twin]
    jobs = [(law, v, i, k) for v in cands for i in own for k in range(nv)]
    figs = iter(pool.map(_member_figures, jobs, chunksize=max(1, len(jobs) // 64)))
    out = []
    for v in cands:
        got = {(i, k): next(figs) for i in own for k in range(nv)}
        per = [[got[twin.get(i, i), k] for i in range(n)] for k in range(nv)]
        bad, scores = [], []
        for k, rows in enumerate(per):
            b, sc = verdict(f, rows)
            bad += [f"{x} ({VARIANTS[k][0]})" for x in b]
            scores.append(sc)
        out.append({"params": v, "violations": bad, "badness": float(np.mean(scores)),
                    "badness_per_variant": scores, "members": per[0], "variants": per})
    return out


def slim(ranked: list[dict]) -> list[dict]:
    """The candidates as written: gains, violations and badness (all a --start or the
    claims map reads); the member figures are the best's alone ("best"): a thousand
    candidates' figures are tens of MB."""
    return [{k: r[k] for k in ("params", "violations", "badness", "badness_per_variant")}
            for r in ranked]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--law", required=True, choices=sorted(SPACES))
    ap.add_argument("--family", default="paper_rig", help="family name or file (default %(default)s)")
    ap.add_argument("--samples", type=int, default=160)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--per-round", type=int, default=32)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--start", help="a previous run's --json: its best 16 candidates are run "
                    "again (not trusted) beside the --samples draws, and the rounds refine them")
    ap.add_argument("--json", help="write every candidate and the best as JSON")
    args = ap.parse_args(argv)
    if min(args.per_round, args.workers) < 1 or min(args.rounds, args.samples) < 0 \
            or args.samples + (args.start is not None) < 1:
        print("tune_family: --per-round, --workers >= 1, --rounds >= 0, --samples >= 1 "
              "(>= 0 with --start)", file=sys.stderr)
        return 2
    start = []
    if args.start is not None:
        try:
            prev = json.loads(Path(args.start).read_text())
            if prev.get("law") != args.law:
                raise ValueError(f"a tuning of {prev.get('law')!r}, not of {args.law!r}")
            keys = {k for k, *_ in SPACES[args.law]}
            ranked = sorted(prev["candidates"], key=lambda r: (len(r["violations"]), r["badness"]))
            start = [{k: float(r["params"][k]) for k in keys} for r in ranked[:16]]
        except (OSError, ValueError, KeyError, TypeError) as err:
            print(f"tune_family: --start {args.start}: {err}", file=sys.stderr)
            return 2
    path = fam.resolve(args.family)
    if path is None:
        print(f"tune_family: {args.family}: not a family file or packaged family", file=sys.stderr)
        return 2
    try:
        f = fam.load(path)
    except ConfigError as err:
        print(f"tune_family: configuration error: {err}", file=sys.stderr)
        return 2
    space = SPACES[args.law]
    from hil.bench import build
    q = build.rate_quantum(f.members[0].load())
    fix = lambda v: constrain(args.law, v, q)  # noqa: E731
    key = lambda r: (len(r["violations"]), r["badness"])  # noqa: E731
    with Pool(args.workers, initializer=_init, initargs=(path,)) as pool:
        rng = np.random.default_rng([args.seed, 0])
        every = evaluate(pool, f, args.law, [fix(v) for v in start + draw(rng, space, args.samples)])
        spread = 0.5
        for rnd in range(1, args.rounds + 1):
            rng = np.random.default_rng([args.seed, rnd])
            best = sorted(every, key=key)[:4]
            # --per-round in all, shared over the best (fewer than 4 when few were drawn)
            share = [args.per_round // len(best) + (j < args.per_round % len(best))
                     for j in range(len(best))]
            cands = [fix(v) for b, n in zip(best, share)
                     for v in perturb(rng, space, b["params"], spread, n)]
            every += evaluate(pool, f, args.law, cands)
            spread /= 2
    every.sort(key=key)
    top = every[0]
    held = not top["violations"]
    print(("HELD" if held else "NOT HELD") + f": {args.law} on {path}: best of {len(every)} candidates "
          + ("meets the acceptance on every member" if held else
             f"violates {len(top['violations'])}: " + "; ".join(top["violations"][:3]))
          + f"; mean badness {top['badness']:.3f}")
    for k, x in top["params"].items():
        print(f"  {k} = {x:.4g}")
    for m, r in zip(f.members, top["members"]):
        print(f"  {m.name:<34} " + " ".join(
            f"{k}={r[k]:.3g}" for k in FIGURES if isinstance(r.get(k), float)))
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"law": args.law, "family": os.path.relpath(path, ROOT), "seed": args.seed, "samples": args.samples,
             "rounds": args.rounds, "per_round": args.per_round, "start": args.start,
             "command": " ".join(["scripts/tune_family.py"] + (argv if argv is not None
                                                                else sys.argv[1:])),
             "held": held,
             "best": top, "candidates": slim(every)}, indent=1) + "\n")
    return 0 if held else 1


if __name__ == "__main__":
    sys.exit(main())
