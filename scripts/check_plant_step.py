#!/usr/bin/env python3
"""Do the reported figures move with the plant's integration step?

    .venv/bin/python scripts/check_plant_step.py                       # the paper presets
    .venv/bin/python scripts/check_plant_step.py paper_setpoint --steps 5e-5,2.5e-5,1e-5
    .venv/bin/python scripts/check_plant_step.py families/paper_rig --law pid

Runs each bench (or each member of a scenario family) at each ``sim.plant_dt_s`` of
``--steps`` (each must divide the controller period), and at the coarsest step twice more
with the rig changed by ``--perturb`` (default 0.1 %: k_s, a and P_max all up, then all
down), a change no rig is built to.  Prints every figure per run, then the verdict:
HELD when no figure moves, between the coarsest step and the finest, by more than the
larger of its tolerance and its spread under the perturbation:

- tolerances: times (rise, settling) one controller period (the figures are read on the
  ticks); overshoot, sine errors 0.5 percentage points; angles (steady-state error,
  disturbance peaks) 0.02 deg (the encoder resolves 0.0055); amplitude ratio 0.005,
  phase lag 0.5 deg: the digits docs/model.md quotes;
- the perturbation's spread: a figure that a 0.1 % change of the rig moves by more than
  the plant step does is decided by sub-tick timing, not by the integration; the step
  is then fine enough, and that spread is the figure's own uncertainty (it is printed).

Exit status 0 held, 1 not held, 2 bad input.  The plant is
exact for the linear mechanics (zero-order hold); the one error is holding the wire and
disturbance torque over a step, O(dt) (hil/physics/plant.py).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from drivers.errors import ConfigError  # noqa: E402
from hil.app.compare import cases, law_overrides  # noqa: E402
from hil.bench import build, checks, config  # noqa: E402

DEFAULT = ["paper_setpoint", "paper_sine_10hz", "paper_sine_10hz_fast_wire"]
TOL = {"rise_time_s": "tick", "settling_time_s": "tick", "overshoot_pct": 0.5,
       "steady_state_error_deg": 0.02, "disturbance_peak_deg": 0.02,
       "tracking_error_max_pct": 0.5, "tracking_error_rms_pct": 0.5,
       "amplitude_ratio": 0.005, "phase_lag_deg": 0.5}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("benches", nargs="*", default=DEFAULT)
    ap.add_argument("--steps", default="5e-5,2.5e-5,1e-5", help="plant steps [s] (default %(default)s)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--law", help="run this registered law (its defaults) instead of the bench's")
    ap.add_argument("--perturb", type=float, default=1e-3, help="relative (default %(default)s)")
    args = ap.parse_args(argv)
    from hil.bench import assembly
    try:
        steps = sorted({float(x) for x in args.steps.split(",")}, reverse=True)
        cfgs, names = {}, []
        for c in cases(args.benches):
            own = config.load(c.bench, list(c.overrides)).controller.law
            law = law_overrides(own, args.law) if args.law else []
            names.append(c.scenario)
            for dt in steps:
                cfg = config.load(c.bench, list(c.overrides) + law + args.set
                                  + [f"sim.plant_dt_s={dt!r}"])
                checks.check_offline(cfg)               # the step must divide the period
                cfgs[c.scenario, dt] = cfg
            base = cfgs[c.scenario, steps[0]]
            for sign in (1, -1):
                f = 1 + sign * args.perturb
                cfgs[c.scenario, sign] = config.load(c.bench, list(c.overrides) + law + args.set + [
                    f"sim.plant_dt_s={steps[0]!r}",
                    f"plant.stiffness_N_per_m={base.plant.stiffness_N_per_m * f!r}",
                    f"thermal.cooling_rate_per_s={base.thermal.cooling_rate_per_s * f!r}",
                    f"heater.max_power_W={base.heater.max_power_W * f!r}"])
    except (ValueError, ConfigError) as err:
        print(f"check_plant_step: {err}", file=sys.stderr)
        return 2
    lines, moved = [], []
    for b in names:
        figs = {x: assembly.simulate(cfgs[b, x]).metrics for x in steps + [1, -1]}
        tick = build.controller_dt(cfgs[b, steps[0]])
        lines.append(f"{b}  (controller period {tick * 1e3:g} ms)")
        for k, tol in TOL.items():
            vals = [figs[dt][k] for dt in steps]
            pert = [figs[x][k] for x in (steps[0], 1, -1)]
            if all(v is None for v in vals + pert):
                continue
            tol_v = tick * 1.0001 if tol == "tick" else tol
            spread = (max(pert) - min(pert)) if None not in pert else None
            coarse, fine = vals[0], vals[-1]
            ok = (coarse is None) == (fine is None) and (
                coarse is None or abs(coarse - fine) <= max(tol_v, spread or 0.0))
            if (coarse is None) != (fine is None) and None in pert:
                ok = True          # exists or not depending on a 0.1 % change: ill-conditioned
            lines.append(f"  {'ok  ' if ok else 'MOVE'} {k:<24} " + "  ".join(
                f"{dt:g}: {'-' if v is None else f'{v:.4g}'}" for dt, v in zip(steps, vals))
                + f"  (tolerance {tol_v:.3g}; +/-{args.perturb:g} rig: "
                + ("-" if spread is None else f"{spread:.3g}") + ")")
            if not ok:
                moved.append(f"{b} {k}")
    head = ("HELD: no figure moves beyond its tolerance between plant steps "
            f"{steps[0]:g} and {steps[-1]:g} s" if not moved else
            f"NOT HELD: {len(moved)} figures move with the plant step: " + ", ".join(moved[:4]))
    print("\n".join([head] + lines))
    return 0 if not moved else 1


if __name__ == "__main__":
    sys.exit(main())
