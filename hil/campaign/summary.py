"""A campaign's summary, computed from its rows: verdict, pass rate, figures, worst
samples, sensitivities and timing; as a dict (``--json``) and as printed lines.

Pass rate: samples that held the acceptance (no supervisor fault and every bound of the
bench's ``[acceptance]``, with the spec's merged in) over every sample of the campaign;
an invalid or raising sample did not hold.  ``pass_rate_of_ran`` divides by the samples
that ran instead.

Worst samples: per figure, the samples with the worst values among those that ran.
"Worst" is the direction the acceptance bounds (a ``_max`` bound: largest; ``_min``:
smallest); for an unbounded figure, the default of ``WORSE``.  Samples where a figure
is null (a loop that never settled has no settling time) are counted, not ranked.

Sensitivity: Spearman's rank correlation between each key's values and each figure over
the samples that ran and have that figure: the Pearson correlation of the two columns'
ranks (ties get their average rank).  Why ranks: the responses here are monotone but not
linear (a settling time falls steeply and then flattens as the cooling rate grows),
figures are skewed and keys may be lognormal; ranks measure any monotone dependence, are
scale-free and are not pulled by a few outliers, and with keys drawn independently (as
``sampling`` does) each rho is that key's own effect.  Standardised regression
coefficients would assume a linear response.  Under independence rho has a standard
deviation of about 1/sqrt(n - 1): |rho| below ``noise_floor`` (1.96/sqrt(n - 1)) is
indistinguishable from none at 95 %.
"""
from __future__ import annotations

import math
from collections import Counter

import numpy as np

from hil.outcome import report, verdict as vd
from hil.measure.metrics import SCALARS

WORSE = {"rise_time_s": "max", "settling_time_s": "max", "overshoot_pct": "max",
         "steady_state_error_deg": "max", "disturbance_peak_deg": "max",
         "tracking_error_max_pct": "max", "tracking_error_rms_pct": "max",
         "amplitude_ratio": "far from 1", "phase_lag_deg": "abs", "max_wire_temp_K": "max",
         "energy_J": "max"}
WORST_K = 5


def direction(metric: str, acceptance: dict) -> str:
    sides = {s for s in ("max", "min") if f"{metric}_{s}" in acceptance}
    return sides.pop() if len(sides) == 1 else WORSE.get(metric, "max")


def badness(x: float, how: str) -> float:
    if how == "max":
        return x
    if how == "min":
        return -x
    if how == "abs":
        return abs(x)
    return abs(math.log(x)) if x > 0 else math.inf          # far from 1


def spearman(x, y) -> float | None:
    """Spearman's rho (scipy's, ties at their average rank), None when undefined: fewer
    than 3 pairs or a constant column."""
    if len(x) < 3 or len(set(x)) < 2 or len(set(y)) < 2:
        return None
    from scipy import stats
    return float(stats.spearmanr(x, y).statistic)


def _numeric(v):
    if isinstance(v, bool):
        return float(v)
    return float(v) if isinstance(v, (int, float)) else None


def _stats(v: np.ndarray, nulls: int) -> dict:
    if not len(v):
        return {"n": 0, "null": nulls}
    q = np.percentile(v, [5, 50, 95])
    return {"n": int(len(v)), "null": nulls, "mean": float(v.mean()),
            "sd": float(v.std(ddof=1)) if len(v) > 1 else 0.0, "min": float(v.min()),
            "p5": float(q[0]), "p50": float(q[1]), "p95": float(q[2]), "max": float(v.max())}


def _failures(cols: dict) -> dict:
    c = Counter()
    for st, chk, fault, err in zip(cols["status"], cols["failed_check"],
                                   cols["supervisor_first_fault"], cols["error"]):
        if st != "ok":
            c[f"{st} {(err or '').split(':')[0]}"] += 1
        elif chk is not None:
            c[f"fault {fault}" if chk == "fault" else chk] += 1
    return dict(c.most_common())


def compute(spec, cols: dict, acceptance: dict, command, timing: dict,
            min_pass_rate: float | None = None, signum: int | None = None) -> dict:
    """``cols``: the Parquet columns; ``command(index)``: the command reproducing a sample."""
    n = len(cols["index"])
    status = Counter(cols["status"])
    ran = [i for i, s in enumerate(cols["status"]) if s == "ok"]
    held = sum(1 for h in cols["held"] if h)
    out = {"spec": spec.path, "bench": spec.bench, "seed": spec.seed, "rows": spec.rows,
           "finished": n, "ran": status["ok"], "invalid": status["invalid"],
           "raised": status["error"], "held": held,
           "pass_rate": held / n if n else None,
           "pass_rate_of_ran": held / len(ran) if ran else None,
           "acceptance": acceptance, "failures": _failures(cols)}

    v = vd.Verdict("campaign", interrupted=vd.signal_name(signum))
    errs = [i for i, s in enumerate(cols["status"]) if s == "error"]
    first = f" (first: #{cols['index'][errs[0]]} {cols['error'][errs[0]]})" if errs else ""
    v.add("samples_raised", not errs, len(errs), 0, f"{len(errs)} of {n} samples raised{first}",
          group="errors")
    pr = out["pass_rate"] or 0.0
    if min_pass_rate is not None:
        v.add("pass_rate", pr >= min_pass_rate, pr, f">= {min_pass_rate:g}",
              f"pass rate {pr:.4g} below --min-pass-rate {min_pass_rate:g} "
              f"({held} of {n} samples held the acceptance)",
              group=f"the pass rate {100 * pr:.4g} % >= {100 * min_pass_rate:.4g} %")
    else:
        v.note(f"the pass rate {100 * pr:.4g} % not judged: --min-pass-rate judges it")
    # a sample shorter than the bench's scenario is judged as `sma-hil sim` judges it (its
    # reproducing command): faults only, its acceptance bounds not judged (engine's reason)
    unjudged = sum(1 for h, r in zip(cols["held"], cols["reason"]) if h and r)
    if unjudged:
        v.note(f"{unjudged} of {n} samples held without their acceptance bounds judged "
               "(shorter than the bench's scenario: the reason column says so)")
    out["held_bounds_not_judged"] = unjudged
    out["verdict"] = v.as_dict()

    figures, worst, sens = {}, {}, {}
    keys = spec.keys
    for m in SCALARS:
        col = cols[m]
        idx = [i for i in ran if col[i] is not None and math.isfinite(col[i])]
        figures[m] = _stats(np.array([col[i] for i in idx], dtype=float), len(ran) - len(idx))
        if not idx:
            continue
        how = direction(m, acceptance)
        top = sorted(idx, key=lambda i: (-badness(col[i], how), cols["index"][i]))[:WORST_K]
        worst[m] = {"worst_is": how, "samples": [
            {"index": cols["index"][i], "value": col[i], "held": cols["held"][i],
             "command": command(cols["index"][i])} for i in top]}
        sens[m] = {}
        for k in keys:
            pairs = [(x, col[i]) for i in idx if (x := _numeric(cols[k][i])) is not None]
            rho = spearman(*map(list, zip(*pairs))) if len(pairs) >= 3 else None
            sens[m][k] = {"rho": rho, "n": len(pairs),
                          "noise_floor": 1.96 / math.sqrt(len(pairs) - 1) if len(pairs) > 1 else None}
    out["figures"], out["worst"] = figures, worst
    out["sensitivity"] = {"measure": "spearman rank correlation", "table": sens}
    out["timing"] = timing_figures(cols, timing)
    return out


def timing_figures(cols: dict, t: dict) -> dict:
    """Per-sample means over the samples that ran, and the cluster's share of the time."""
    ok = [i for i, s in enumerate(cols["status"]) if s == "ok"]
    mean = (lambda c: float(np.mean([cols[c][i] for i in ok])) if ok else None)
    load, simt, loop, wall = (mean(c) for c in ("time_load_s", "time_simulate_s",
                                                "time_loop_s", "wall_time_s"))
    busy = float(sum(w for w in cols["wall_time_s"] if w is not None))
    capacity = t["workers"] * t["wall_s"]
    out = dict(t)
    out.update({
        "per_sample_ms": None if not ok else {
            "load": load * 1e3, "design_and_setup": (simt - loop) * 1e3, "loop": loop * 1e3,
            "verdict_and_rest": (wall - load - simt) * 1e3, "total_in_worker": wall * 1e3},
        "samples_busy_s": busy,
        "overhead_share": 1.0 - busy / capacity if capacity > 0 else None,
        "samples_per_s": len(cols["index"]) / t["wall_s"] if t["wall_s"] > 0 else None})
    return out


def _f(x, fmt=".4g"):
    return "-" if x is None else format(x, fmt)


def lines(s: dict, outputs: list[str]) -> list[str]:
    from hil.outcome.summary import verdict_lines
    out = verdict_lines(s["verdict"])
    t = s["timing"]
    out.append(f"campaign  {s['spec']}: bench {s['bench']}, {report.plural(s['rows'], 'sample')}, "
               f"seed {s['seed']}")
    out.append(f"samples   {s['finished']} finished: {s['ran']} ran, {s['invalid']} invalid "
               f"(refused by the bench), {s['raised']} raised; {s['held']} held the acceptance: "
               f"pass rate {_f(None if s['pass_rate'] is None else 100 * s['pass_rate'], '.4g')} %")
    if s["failures"]:
        out.append("failed    " + ", ".join(f"{k} {v}" for k, v in list(s["failures"].items())[:6]))
    ps = t["per_sample_ms"] or {}
    out.append(f"timing    {t['wall_s']:.3g} s on {report.plural(t['workers'], 'worker')} "
               f"({report.plural(t['tasks'], 'task')} of "
               f"<= {t['batch']}; cluster start {_f(t.get('startup_s'), '.2g')} s); per sample "
               f"{_f(ps.get('total_in_worker'), '.3g')} ms in a worker: load "
               f"{_f(ps.get('load'), '.2g')}, design+setup {_f(ps.get('design_and_setup'), '.2g')}"
               f", loop {_f(ps.get('loop'), '.2g')}; dask and idle "
               f"{_f(None if t['overhead_share'] is None else 100 * t['overhead_share'], '.2g')} %")
    if outputs:
        out.append("outputs   " + ", ".join(outputs))
    return out


def tables(s: dict, keys: list[str]) -> str:
    figs = {m: f for m, f in s["figures"].items() if f["n"]}
    if not figs:
        return "no figures: no sample ran"
    w = max(len(m) for m in figs)
    head = f"{'figure':<{w}}  {'n':>6} {'null':>6} " + " ".join(
        f"{c:>10}" for c in ("mean", "sd", "min", "p5", "p50", "p95", "max"))
    rows = [head] + [f"{m:<{w}}  {f['n']:>6} {f['null']:>6} " + " ".join(
        f"{report.fmt(f[c]):>10}" for c in ("mean", "sd", "min", "p5", "p50", "p95", "max"))
        for m, f in figs.items()]
    sens = s["sensitivity"]["table"]
    if keys:
        kw = [max(len(k), 6) for k in keys]
        rows += ["", "sensitivity: Spearman rank correlation (|rho| under 1.96/sqrt(n-1) is noise)",
                 f"{'figure':<{w}}  " + "  ".join(f"{k:>{n}}" for k, n in zip(keys, kw))]
        for m in figs:
            cells = [sens[m][k]["rho"] for k in keys]
            rows.append(f"{m:<{w}}  " + "  ".join(
                f"{'-' if c is None else format(c, '+.3f'):>{n}}" for c, n in zip(cells, kw)))
    rows += ["", "worst samples (each reproduced alone by its command):"]
    for m, ws in s["worst"].items():
        top = ws["samples"][0]
        rows.append(f"  {m} {report.fmt(top['value'])} ({ws['worst_is']}) at #{top['index']}: "
                    f"{top['command']}")
    return "\n".join(rows)
