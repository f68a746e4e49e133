#!/usr/bin/env python3
"""Where do the paper's claims hold?  A sweep of the rig's physics with heatmaps, run
with the campaign engine (``sma-hil campaign``, docs/campaign.md).

    .venv/bin/python scripts/claims_map.py --gains docs/data/tune_paper.json \
        --work claims_work --parquet docs/data/claims_map.parquet --plots docs/img

Axes: the hysteresis gap (the KP weights' heating and cooling centres apart, heating
centre fixed at 73 K; the gap measured on the operator's major loop is recorded too),
the cooling rate a, the heater power P_max, and optionally the stiffness k_s
(``--stiffness``).  Everything else is the paper-scale rig (paper_setpoint.toml) with a
finer KP grid (``--levels``, 2 K between levels by default, so that a 2 K gap is
resolved).  At each point the paper's law runs the three claim scenarios
(hil/measure/claims.py) with each of ``--candidates`` gain sets: the best of the family
tuning (``--gains``, a scripts/tune_family.py JSON) and seeded log-normal perturbations
of the best (the band rule sizes eps at each point).  A claim holds at a point when one of the gain sets meets it; ``joint`` when one
gain set meets all three.  So the map is a lower bound on where a claim can hold.

Every point runs at each of ``--controller-rates`` (default 1 kHz, the bridge's, and 10
kHz, offline only), with the duty slew limit at one full scale per tick, a plant step
of at most a tenth of the period, and the command applied the bridge's 0.2 ms late
(sim.actuation_delay_s's default) or one period late when the period is shorter.

One campaign spec per (controller rate, gain set, scenario) is written into ``--work``
(a grid over the four axes, ``samples = 0``), each runnable alone with
``sma-hil campaign``, its Parquet beside it; all of them run on one local Dask cluster.
The combined ``--parquet`` has one row per (point, gain set, scenario, rate) with the
figure, whether the claim holds, and the spec that ran it (``sma-hil campaign`` prints
any sample's command); then heatmaps per claim.  Prints the verdict first: HELD when every
run ran (a claim failing is a finding, not a failure of the command; a run the bench
refused or that raised leaves a hole in the map); exit 1 otherwise, 2 on bad input.  Needs the campaign extra
(pip install -e '.[campaign]').
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from drivers.errors import ConfigError  # noqa: E402
from hil.bench import benches, config, schema  # noqa: E402
from hil.measure import claims  # noqa: E402

HEAT_CENTER_K = 73.0
# sourced hysteresis gaps (docs/model.md, "Where the paper's claims hold")
ALLOYS = {"Flexinol LT": 26.0, "NiTiCu": 10.0, "R-phase": 3.0}
SCENARIOS = {
    "settling": ['scenario.kind="setpoint"', "scenario.setpoint_deg=14.3",
                 "scenario.disturbance=[]", "scenario.duration_s=0.3"],
    "disturbance": ['scenario.kind="setpoint"', "scenario.setpoint_deg=14.3",
                    "scenario.disturbance=[[0.2, 0.25, 3.0], [0.35, 0.4, -3.0]]",
                    "scenario.duration_s=0.5"],
    "sine_10hz": ['scenario.kind="sine"', "scenario.offset_deg=0.0", "scenario.amplitude_deg=7.0",
                  "scenario.freq_Hz=10.0", "scenario.disturbance=[]", "scenario.duration_s=0.5"],
}
FIGURE = {"settling": "settling_time_s", "disturbance": "disturbance_peak_deg",
          "sine_10hz": "tracking_error_max_pct"}
TARGET = {"settling": claims.SETTLING_MAX_S, "disturbance": claims.DISTURBANCE_MAX_DEG,
          "sine_10hz": claims.SINE_ERROR_MAX_PCT}
GAIN_KEYS = ("controller.lambda_per_s", "controller.proportional_band_deg", "controller.kp_W",
             "controller.kd_W_s", "controller.deriv_cutoff_Hz")


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def candidates(path: str, n: int, seed: int) -> list[dict]:
    """The family tuning's best distinct gain sets, then perturbations of the best.
    The gains are not rescaled with P_max: the band rule (docs/model.md) makes the
    law's duty a function of z / z_band whatever P_max is."""
    data = json.loads(Path(path).read_text())
    if data.get("law") != "paper":
        raise ValueError(f"{path}: a tuning of the paper law is needed, got {data.get('law')!r}")
    ranked = sorted(data["candidates"], key=lambda r: (len(r["violations"]), r["badness"]))
    out, seen = [], set()
    for r in ranked:
        key = tuple(round(r["params"][k], 6) for k in GAIN_KEYS)
        if key not in seen:
            seen.add(key)
            out.append({k: r["params"][k] for k in GAIN_KEYS})
        if len(out) >= max(1, n // 2):
            break
    rng = np.random.default_rng([seed, 7])
    while len(out) < n:
        out.append({k: out[0][k] * math.exp(0.7 * rng.standard_normal()) for k in GAIN_KEYS})
    return out


def fixed_sets(rate, levels, cand, scenario) -> list[str]:
    """Everything but the grid's axes: the finer KP grid, the gains, the scenario, the
    controller rate with its slew limit and plant step."""
    s = [f"hysteresis.levels={levels}", f"hysteresis.heat_center_K={HEAT_CENTER_K!r}",
         "controller.allow_condition_31_violation=true"]
    s += [f"{k}={v!r}" for k, v in cand.items()]
    s += SCENARIOS[scenario]
    # the duty may move full scale in one tick at any rate (the slew limit is a limiter);
    # the command arrives the bridge's 0.2 ms late (the default), or one period late when
    # the period is shorter: the most the offline loop holds
    delay = min(schema.SimSection.__dataclass_fields__["actuation_delay_s"].default, 1.0 / rate)
    s += [f"controller.rate_Hz={rate!r}", f"rig.rate_Hz={rate!r}",
          f"safety.max_duty_slew_per_s={rate!r}", f"sim.plant_dt_s={min(5e-5, 0.1 / rate)!r}",
          f"sim.actuation_delay_s={delay!r}"]
    return s


def grid(gaps, rates, powers, stiff) -> dict:
    return {"hysteresis.cool_center_K": [HEAT_CENTER_K - g for g in gaps],
            "thermal.cooling_rate_per_s": rates, "heater.max_power_W": powers,
            "plant.stiffness_N_per_m": stiff}


def combined(rows, key, levels) -> list[dict]:
    """The campaign's rows as the map's: one per point, with the claim's verdict."""
    out = []
    scen = key["scenario"]
    for r in rows:
        gap = HEAT_CENTER_K - r["hysteresis.cool_center_K"]
        fig = r.get(FIGURE[scen]) if r["status"] == "ok" else None
        out.append(dict(key, gap_K=round(gap, 9), a_per_s=r["thermal.cooling_rate_per_s"],
                        P_W=r["heater.max_power_W"], k_s=r["plant.stiffness_N_per_m"],
                        gap_measured_K=gap_of(levels, gap), status=r["status"],
                        error=r["error"] or "", figure=fig,
                        holds=fig is not None and fig < TARGET[scen],
                        fault=r["supervisor_first_fault"], max_wire_temp_K=r["max_wire_temp_K"],
                        tracking_error_rms_pct=r["tracking_error_rms_pct"],
                        overshoot_pct=r["overshoot_pct"],
                        steady_state_error_deg=r["steady_state_error_deg"]))
    return out


_GAPS: dict = {}


def gap_of(levels: int, gap: float) -> float:
    """The major loop's gap on the operator the bench builds: T at half transformation
    heating minus cooling (the Gaussian is cut at the diagonal s_lo <= s_hi, so a small
    nominal gap comes out wider)."""
    key = (levels, gap)
    if key not in _GAPS:
        from hil.physics.hysteresis import KPHysteresis
        base = config.load(benches.resolve("paper_setpoint")).hysteresis
        hy = KPHysteresis.gaussian(levels, base.t_min_K, base.t_max_K, HEAT_CENTER_K,
                                   HEAT_CENTER_K - gap, base.sigma_K, base.linear_per_K)
        ts = np.linspace(hy.t_min_K - hy.a_K, hy.t_max_K + 2 * hy.a_K, 2001)
        up = np.array([hy.update(t) for t in ts])
        down = np.array([hy.update(t) for t in ts[::-1]])[::-1]
        mid = 0.5 * (up[0] + up[-1])
        _GAPS[key] = float(ts[np.argmax(up >= mid)] - ts[np.argmax(down >= mid)])
    return _GAPS[key]


def summarise(rows: list[dict]) -> tuple[dict, dict]:
    """Per (point, claim): the best figure over the gain sets and whether one met the
    claim; per point: whether one gain set met all three (``joint``)."""
    best, per_cand = {}, {}
    for r in rows:
        if r["status"] != "ok":
            continue
        pt = (r["gap_K"], r["a_per_s"], r["P_W"], r["k_s"], r["rate_Hz"])
        fig, held = best.get((pt, r["scenario"]), (math.inf, False))
        v = r["figure"] if r["figure"] is not None else math.inf
        best[pt, r["scenario"]] = (min(fig, v), held or r["holds"])
        per_cand.setdefault((pt, r["candidate"]), {})[r["scenario"]] = r["holds"]
    joint = {}
    for (pt, _c), d in per_cand.items():
        joint[pt] = joint.get(pt, False) or (len(d) == len(SCENARIOS) and all(d.values()))
    return best, joint


def heatmaps(rows, outdir: Path, gaps, rates, powers, stiff, ctl_rates) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    best, joint = summarise(rows)
    out = []
    for claim in list(SCENARIOS) + ["joint"]:
        for ks in stiff:
            fig, axes = plt.subplots(len(ctl_rates), len(powers), squeeze=False,
                                     figsize=(3.2 * len(powers) + 1, 3.0 * len(ctl_rates) + 0.4),
                                     constrained_layout=True)
            for ax, (hz, p) in zip(axes.flat, itertools.product(ctl_rates, powers)):
                z = np.full((len(rates), len(gaps)), np.nan)
                held = np.zeros(z.shape, dtype=bool)
                for i, a in enumerate(rates):
                    for j, g in enumerate(gaps):
                        pt = (g, a, p, ks, hz)
                        if claim == "joint":
                            held[i, j] = joint.get(pt, False)
                            z[i, j] = float(held[i, j])
                        elif (pt, claim) in best:
                            v, held[i, j] = best[pt, claim]
                            z[i, j] = v / TARGET[claim]
                if claim == "joint":
                    im = ax.imshow(z, origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
                else:
                    zz = np.where(np.isfinite(z), z, 50.0)
                    im = ax.imshow(np.clip(zz, 0.1, 50.0), origin="lower", cmap="RdYlGn_r",
                                   norm=LogNorm(0.1, 50.0), aspect="auto")
                for i, j in zip(*np.nonzero(held)):
                    ax.text(j, i, "ok", ha="center", va="center", fontsize=8, color="k")
                ax.set_xticks(range(len(gaps)), [f"{g:g}" for g in gaps])
                ax.set_yticks(range(len(rates)), [f"{a:g}" for a in rates])
                ax.set_xlabel("hysteresis gap [K]")
                ax.set_title(f"P_max = {p:g} W, controller {hz / 1e3:g} kHz", fontsize=9)
                for name, g in ALLOYS.items():
                    x = float(np.interp(g, gaps, range(len(gaps))))
                    ax.axvline(x, color="k", lw=0.8, ls=":")
                    ax.text(x, len(rates) - 0.55, name, rotation=90, fontsize=7, va="top", ha="right")
            for row in axes:
                row[0].set_ylabel("cooling rate a [1/s]")
            label = {"settling": "settling time / 100 ms (never: top)",
                     "disturbance": "disturbance peak / 1 deg", "sine_10hz": "10 Hz max error / 3 %",
                     "joint": "one gain set meets all three"}[claim]
            fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.9, label=label)
            fig.suptitle(f"{claim}: best of the gain sets per cell ('ok': the claim holds), "
                         f"k_s = {ks:g} N/m", fontsize=10)
            path = outdir / (f"claims_{claim}" + (f"_ks{ks:g}" if len(stiff) > 1 else "") + ".png")
            fig.savefig(path, dpi=90)
            plt.close(fig)
            out.append(str(path))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gains", required=True, help="scripts/tune_family.py --law paper --json output")
    ap.add_argument("--gaps", default="2,4,8,14,20,26", help="K (default %(default)s)")
    ap.add_argument("--rates", default="15,30,60,120", help="a [1/s] (default %(default)s)")
    ap.add_argument("--powers", default="5,10,20,40", help="P_max [W] (default %(default)s)")
    ap.add_argument("--stiffness", default="3850", help="k_s [N/m] (default %(default)s)")
    ap.add_argument("--controller-rates", default="1000,10000",
                    help="controller (and rig) rates [Hz] (default %(default)s)")
    ap.add_argument("--levels", type=int, default=36, help="KP grid (default %(default)s: 2 K)")
    ap.add_argument("--candidates", type=int, default=6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default: the cores)")
    ap.add_argument("--work", required=True, help="directory for the campaign specs and their rows")
    ap.add_argument("--parquet", required=True)
    ap.add_argument("--plots", help="directory for the heatmaps")
    args = ap.parse_args(argv)
    try:
        import distributed  # noqa: F401
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        print("claims_map: needs the campaign extra: pip install -e '.[campaign]'", file=sys.stderr)
        return 2
    from campaign_runs import Cluster, spec_text
    try:
        gaps, rates, powers, stiff, hzs = (floats(x) for x in (
            args.gaps, args.rates, args.powers, args.stiffness, args.controller_rates))
        cands = candidates(args.gains, args.candidates, args.seed)
        work = Path(args.work)
        work.mkdir(parents=True, exist_ok=True)
        specs = []
        for hz, (ci, cand), scen in itertools.product(hzs, enumerate(cands), SCENARIOS):
            path = work / f"claims_{scen}_{hz:g}Hz_gains{ci}.toml"
            path.write_text(spec_text(
                bench="paper_setpoint", seed=args.seed, samples=0,
                sets=fixed_sets(hz, args.levels, cand, scen), grid=grid(gaps, rates, powers, stiff),
                description=f"claims map: {scen}, controller {hz:g} Hz, gain set {ci}"))
            specs.append((path, dict(rate_Hz=hz, candidate=ci, scenario=scen,
                                     **{k.split(".")[-1]: v for k, v in cand.items()})))
        from hil.campaign import spec as spec_mod
        for path, _ in specs:
            spec_mod.load(str(path))           # every spec checked before any sample runs
    except (ValueError, OSError, KeyError, ConfigError) as err:
        print(f"claims_map: {err}", file=sys.stderr)
        return 2
    rows = []
    with Cluster(args.workers) as cl:
        for path, key in specs:
            rows += [dict(r, spec=path.name) for r in combined(cl.run(path), key, args.levels)]
    cols = sorted({k for r in rows for k in r})
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    meta = {"command": " ".join(["scripts/claims_map.py"] + (argv if argv is not None else sys.argv[1:])),
            "gains": args.gains, "seed": str(args.seed),
            "specs": "one campaign spec per (rate, gain set, scenario), column 'spec'"}
    table = table.replace_schema_metadata({k.encode(): v.encode() for k, v in meta.items()})
    pq.write_table(table, args.parquet)
    outputs = [args.parquet, f"{work}/ ({len(specs)} specs and their Parquet)"]
    if args.plots:
        Path(args.plots).mkdir(parents=True, exist_ok=True)
        outputs += heatmaps(rows, Path(args.plots), gaps, rates, powers, stiff, hzs)
    bad = [r for r in rows if r["status"] != "ok"]        # a map with holes is not a map
    best, joint = summarise(rows)
    npts = len(gaps) * len(rates) * len(powers) * len(stiff) * len(hzs)
    print(("HELD" if not bad else "NOT HELD") + f": claims map, {len(rows)} runs over {npts} "
          "points (rig x controller rate)"
          + ("" if not bad else f"; {len(bad)} did not run ({bad[0]['status']}): {bad[0]['error']}"))
    for c in SCENARIOS:
        n = sum(1 for (_pt, cl), (_v, h) in best.items() if cl == c and h)
        print(f"  {c:<12} holds at {n} of {npts} points")
    print(f"  {'joint':<12} holds at {sum(joint.values())} of {npts} points")
    print("outputs   " + ", ".join(outputs))
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
