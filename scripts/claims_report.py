"""The claims map's outputs from its per-cell search records (scripts/claims_search.py):
one row per (cell, claim, nominal / robust), the markdown tables of docs/model.md, the
heatmaps and the delay budgets (scripts/claims_map.py writes them)."""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

import claims_search as cs

BRIDGE_DELAY_S = 2e-4     # the bridge's report -> command, p50 ~0.2 ms (docs/realtime.md)
BRIDGE_RATE_HZ = 1000.0
ALLOYS = {"Flexinol LT": 26.0, "NiTiCu": 10.0, "R-phase": 3.0}   # sourced gaps (docs/model.md)
GAIN_COLUMNS = ("lambda_per_s", "proportional_band_deg", "kp_W", "kd_W_s", "deriv_cutoff_Hz")
CAUSES = ("ok", "invalid", "error", "fault", "hot", "unsettled", "none")
UNIT = {"disturbance": "deg", "sine_10hz": "%", "settling": "s"}


def rows(results: list[dict], grids: dict) -> list[dict]:
    """One row per (cell, claim, kind = nominal / robust): the cell (``key``, its grids,
    rate, delay, filter, sigma, gap and the gap measured on the operator, a, P_max, k_s);
    ``threshold``; ``figure`` (the best gain set's, nominal or the worst over the rig
    variants), ``figure_half_step``, ``figure_long``, ``checked`` (the worst of those and,
    robust, of every variant at both record lengths) and ``worst_run`` (which run it is);
    ``holds`` (checked < threshold); the gains as bench keys and as searched, the band in
    rate quanta; the best run's rms / unsettled windows / hottest wire; ``runs`` and
    ``runs_<cause>`` (every run of the cell's search and polish passes); ``found_in``
    (the cell whose search found the gains); ``command`` (the nominal run, ``sma-hil sim``)."""
    from hil.bench import benches, build, config
    base = benches.resolve(cs.BENCH)
    out = []
    for res in results:
        cell = cs.Cell(**res["cell"])
        pol = res.get("polish", {"runs": 0, "tried": 0, "causes": {}})   # no polish pass
        cfg = config.load(base, cell.sets())
        quantum = build.rate_quantum(cfg)
        for kind in ("nominal", "robust"):
            rec = res[kind]
            figs = rec["figures"]
            long_tags = [t for t in figs if t.startswith("long|")]
            if kind == "nominal":
                long_tags = ["long|nominal"]
            # the runs the checked figure is the worst of
            judged = ["nominal", "half|nominal"] + long_tags + (
                [v for v, _ in cs.VARIANTS] if kind == "robust" else [])
            best_row = rec["rows"]["nominal"]
            g = rec["gains"]
            row = {"key": cell.key, "claim": res["claim"], "kind": kind,
                   "grids": ",".join(sorted(grids.get(cell.key, ()))), **res["cell"],
                   "gap_measured_K": gap_of(cell.gap_K, cell.sigma_K),
                   "threshold": res["threshold"], "figure": rec["figure"], "checked": rec["checked"],
                   "holds": rec["checked"] < res["threshold"],
                   "figure_half_step": figs["half|nominal"],
                   "figure_long": max(figs[t] for t in long_tags),
                   "worst_run": max(judged, key=lambda t: (figs[t], t)),
                   **{k: g[f"controller.{k}"] for k in GAIN_COLUMNS},
                   "kp_per_W": rec["search"]["kp_per_W"], "lead_s": rec["search"]["lead_s"],
                   # the band at rest, z = lambda e, in rate quanta (the boundary-layer
                   # rule of docs/model.md asks for >= 10; below it the law is a relay)
                   "band_quanta": math.radians(g["controller.proportional_band_deg"])
                   * g["controller.lambda_per_s"] / quantum,
                   "nominal_rms_pct": best_row.get("tracking_error_rms_pct"),
                   "nominal_unsettled_windows": best_row.get("disturbance_unsettled_windows"),
                   "nominal_max_wire_temp_K": best_row.get("max_wire_temp_K"),
                   "runs": res["runs"] + pol["runs"], "candidates": res["candidates"],
                   "warm": res["warm"], "polish_tried": pol["tried"],
                   "found_in": rec.get("found_in", cell.key),
                   **{f"runs_{c}": res["causes"].get(c, 0) + pol["causes"].get(c, 0)
                      for c in CAUSES},
                   "command": rec["command"]}
            out.append(row)
    return out


_GAPS: dict = {}


def gap_of(gap: float, sigma: float) -> float:
    """The major loop's gap on the operator the cell builds: T at half transformation
    heating minus cooling (the Gaussian is cut at s_lo <= s_hi, so a small nominal gap
    comes out wider)."""
    key = (gap, sigma)
    if key not in _GAPS:
        from hil.bench import benches, config
        from hil.physics.hysteresis import KPHysteresis
        b = config.load(benches.resolve(cs.BENCH)).hysteresis
        hy = KPHysteresis.gaussian(cs.LEVELS, b.t_min_K, b.t_max_K, cs.HEAT_CENTER_K,
                                   cs.HEAT_CENTER_K - gap, sigma, b.linear_per_K)
        ts = np.linspace(hy.t_min_K - hy.a_K, hy.t_max_K + 2 * hy.a_K, 2001)
        up = np.array([hy.update(t) for t in ts])
        down = np.array([hy.update(t) for t in ts[::-1]])[::-1]
        mid = 0.5 * (up[0] + up[-1])
        _GAPS[key] = float(ts[np.argmax(up >= mid)] - ts[np.argmax(down >= mid)])
    return _GAPS[key]


def write_parquet(path: str, rows_: list[dict], meta: dict) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    cols = list(rows_[0])
    table = pa.table({c: [r.get(c) for r in rows_] for c in cols})
    table = table.replace_schema_metadata({k.encode(): v.encode() for k, v in meta.items()})
    pq.write_table(table, path)


# -- tables -------------------------------------------------------------------------------
def _fmt(v: float, claim: str) -> str:
    if not math.isfinite(v):
        return "–"
    return f"{v:.3g}" if claim != "settling" else f"{v * 1e3:.0f} ms"


def _best(rows_, **want):
    sel = [r for r in rows_ if all(r[k] == v for k, v in want.items())]
    return min(sel, key=lambda r: (r["checked"], r["key"])) if sel else None


def timing_rows(rows_):
    return [r for r in rows_ if "timing" in r["grids"].split(",")]


def budget(rows_, claim, kind, rate, **more):
    """The largest delay at which ``claim`` holds at ``rate`` (None: at none), and its row."""
    held = [r for r in timing_rows(rows_) if r["claim"] == claim and r["kind"] == kind
            and r["rate_Hz"] == rate and r["holds"] and all(r[k] == v for k, v in more.items())]
    if not held:
        return None, None
    d = max(r["delay_s"] for r in held)
    return d, min((r for r in held if r["delay_s"] == d), key=lambda r: (r["checked"], r["key"]))


def tables(rows_, args, meta) -> str:
    tr = timing_rows(rows_)
    claims_ = sorted({r["claim"] for r in rows_}, key=list(cs.CLAIMS).index)
    rates = sorted({r["rate_Hz"] for r in tr})
    delays = sorted({r["delay_s"] for r in tr})
    filters = sorted({r["filter_Hz"] for r in tr})
    sigmas = sorted({r["sigma_K"] for r in tr})
    out = [f"<!-- generated by {meta['command']} -->", ""]
    rig = tr[0] if tr else None
    for claim in claims_:
        thr = cs.claims.THRESHOLD[claim]
        out += [f"### {claim}: best checked figure, nominal / robust ({UNIT[claim]}; "
                f"holds below {_fmt(thr, claim)}, in bold)", ""]
        if rig:
            out += [f"Timing grid, rig: gap {rig['gap_K']:g} K, a = {rig['a_per_s']:g} 1/s, "
                    f"P_max = {rig['P_W']:g} W, k_s = {rig['k_s']:g} N/m; best over the rate-filter "
                    f"corners {', '.join(f'{f:g}' for f in filters)} Hz and sigma "
                    f"{', '.join(f'{s:g}' for s in sigmas)} K.", ""]
        out.append("| loop rate | " + " | ".join(f"{d * 1e3:g} ms" for d in delays) + " |")
        out.append("|---|" + "---|" * len(delays))
        for rate in rates:
            cells = []
            for d in delays:
                txt = []
                for kind in ("nominal", "robust"):
                    b = _best(tr, claim=claim, kind=kind, rate_Hz=rate, delay_s=d)
                    t = _fmt(b["checked"], claim) if b else "?"
                    txt.append(f"**{t}**" if b and b["holds"] else t)
                cells.append(" / ".join(txt))
            out.append(f"| {rate / 1e3:g} kHz | " + " | ".join(cells) + " |")
        out += ["", f"Delay budget of {claim} (the largest delay at which it holds; its "
                "rate-filter corner and sigma):", "",
                "| loop rate | nominal | robust |" + "".join(
                    f" {f:g} Hz, σ {s:g}: nominal / robust |" for f, s in itertools.product(filters, sigmas)),
                "|---|---|---|" + "---|" * (len(filters) * len(sigmas))]
        for rate in rates:
            line = f"| {rate / 1e3:g} kHz |"
            for kind in ("nominal", "robust"):
                d, b = budget(rows_, claim, kind, rate)
                line += (" none |" if d is None else
                         f" {d * 1e3:g} ms ({b['filter_Hz']:g} Hz, σ {b['sigma_K']:g} K) |")
            for f, s in itertools.product(filters, sigmas):
                parts = []
                for kind in ("nominal", "robust"):
                    d, _b = budget(rows_, claim, kind, rate, filter_Hz=f, sigma_K=s)
                    parts.append("none" if d is None else f"{d * 1e3:g} ms")
                line += " " + " / ".join(parts) + " |"
            out.append(line)
        out.append("")
        rg = [r for r in rows_ if "rig" in r["grids"].split(",") and r["claim"] == claim]
        if rg:
            out += [f"Rig grid of {claim} (gap x a x P_max x k_s): cells where it holds, and "
                    "the best checked figure and its rig:", "",
                    "| timing | nominal: holds in | best | robust: holds in | best |",
                    "|---|---|---|---|---|"]
            timings = sorted({(r["rate_Hz"], r["delay_s"], r["filter_Hz"], r["sigma_K"]) for r in rg})
            for tm in timings:
                line = f"| {tm[0] / 1e3:g} kHz, {tm[1] * 1e3:g} ms, {tm[2]:g} Hz, σ {tm[3]:g} K |"
                for kind in ("nominal", "robust"):
                    sel = [r for r in rg if r["kind"] == kind
                           and (r["rate_Hz"], r["delay_s"], r["filter_Hz"], r["sigma_K"]) == tm]
                    b = min(sel, key=lambda r: (r["checked"], r["key"]))
                    line += (f" {sum(r['holds'] for r in sel)} of {len(sel)} |"
                             f" {_fmt(b['checked'], claim)} (gap {b['gap_K']:g} K, a {b['a_per_s']:g},"
                             f" P {b['P_W']:g} W, k_s {b['k_s']:g}) |")
                out.append(line)
            out.append("")
    tot = {c: sum(r[f"runs_{c}"] for r in rows_ if r["kind"] == "nominal") for c in CAUSES}
    out += ["Runs by cause (every search; a run that is refused, latches a fault, reaches the "
            "wire's limit or has no figure scores infinity): "
            + ", ".join(f"{c} {n}" for c, n in tot.items()) + f"; {sum(tot.values())} in all.", ""]
    return "\n".join(out) + "\n"


# -- plots --------------------------------------------------------------------------------
def _norm():
    from matplotlib.colors import LogNorm
    return LogNorm(0.2, 5.0)           # figure / threshold: the threshold mid-scale


def _cmap():
    import matplotlib
    cm = matplotlib.colormaps["RdYlGn_r"].copy()
    cm.set_bad("0.75")
    return cm


def _colorbar(fig, _im, axes, claim):
    from matplotlib.cm import ScalarMappable
    thr = cs.claims.THRESHOLD[claim]
    # the scale itself, not the image's data (which may be all missing)
    cb = fig.colorbar(ScalarMappable(norm=_norm(), cmap=_cmap()), ax=axes, shrink=0.9)
    cb.set_ticks([0.2, 0.5, 1.0, 2.0, 5.0], labels=["0.2", "0.5", "1", "2", "5"])
    cb.ax.minorticks_off()
    cb.ax.axhline(1.0, color="k", lw=2)
    cb.set_label(f"checked figure / threshold ({_fmt(thr, claim)} {UNIT[claim]}: the black line; "
                 "grey: no figure)")


def plots(rows_, outdir: Path, args) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker  # noqa: F401 - the budget's axis labels
    from matplotlib.patches import Rectangle
    out = []
    tr = timing_rows(rows_)
    claims_ = sorted({r["claim"] for r in rows_}, key=list(cs.CLAIMS).index)
    rates = sorted({r["rate_Hz"] for r in tr})
    delays = sorted({r["delay_s"] for r in tr})
    filters = sorted({r["filter_Hz"] for r in tr})
    for claim in claims_:
        if not tr:
            break
        thr = cs.claims.THRESHOLD[claim]
        fig, axes = plt.subplots(2, 1 + len(filters), squeeze=False, constrained_layout=True,
                                 figsize=(3.3 * (1 + len(filters)) + 1.2, 6.4))
        for (i, kind), (j, filt) in itertools.product(enumerate(("nominal", "robust")),
                                                     enumerate([None] + filters)):
            ax = axes[i, j]
            z = np.full((len(rates), len(delays)), np.nan)
            for (a, rate), (b, d) in itertools.product(enumerate(rates), enumerate(delays)):
                want = dict(claim=claim, kind=kind, rate_Hz=rate, delay_s=d)
                if filt is not None:
                    want["filter_Hz"] = filt
                r = _best(tr, **want)
                if r and math.isfinite(r["checked"]):
                    z[a, b] = r["checked"] / thr
                    ax.text(b, a, _fmt(r["checked"], claim).replace(" ms", ""), ha="center",
                            va="center", fontsize=7, fontweight="bold" if r["holds"] else "normal")
            im = ax.imshow(np.clip(z, 0.2, 5.0), origin="lower", aspect="auto", cmap=_cmap(),
                           norm=_norm())
            ax.set_xticks(range(len(delays)), [f"{d * 1e3:g}" for d in delays], fontsize=7)
            ax.set_yticks(range(len(rates)), [f"{r / 1e3:g}" for r in rates], fontsize=7)
            ax.set_xlabel("actuation delay [ms]", fontsize=8)
            ax.set_ylabel("loop rate [kHz]", fontsize=8)
            if BRIDGE_DELAY_S in delays and BRIDGE_RATE_HZ in rates:
                x, y = delays.index(BRIDGE_DELAY_S), rates.index(BRIDGE_RATE_HZ)
                ax.axvline(x, color="k", lw=0.8, ls=":")
                ax.add_patch(Rectangle((x - 0.5, y - 0.5), 1, 1, fill=False, lw=2, ec="k"))
                ax.text(x, y + 0.42, "bridge", fontsize=6, ha="center", va="top")
            ax.set_title(f"{kind}, " + ("best of every filter and σ" if filt is None
                                        else f"rate filter {filt:g} Hz (best σ)"), fontsize=8)
        _colorbar(fig, im, axes.ravel().tolist(), claim)
        r0 = tr[0]
        fig.suptitle(f"{claim}: checked figure (bold: holds); gap {r0['gap_K']:g} K, "
                     f"a = {r0['a_per_s']:g} 1/s, P_max = {r0['P_W']:g} W; dotted: the bridge's "
                     "~0.2 ms", fontsize=9)
        path = outdir / f"claims_{claim}_timing.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        out.append(str(path))

        # the delay budget: the figure against the delay at each loop rate; a claim's
        # budget at a rate is where its line crosses the threshold
        fig, axes = plt.subplots(1, 2, squeeze=False, constrained_layout=True, figsize=(10, 3.9))
        for ax, kind in zip(axes[0], ("nominal", "robust")):
            xs = range(len(delays))
            for rate in rates:
                ys = []
                for d in delays:
                    r = _best(tr, claim=claim, kind=kind, rate_Hz=rate, delay_s=d)
                    ys.append(r["checked"] if r and math.isfinite(r["checked"]) else np.nan)
                ax.plot(xs, ys, "o-", label=f"{rate / 1e3:g} kHz")
            ax.axhline(thr, color="k", lw=1.5)
            ax.text(0, thr, f" threshold {_fmt(thr, claim)} {UNIT[claim]}", fontsize=7, va="bottom")
            if BRIDGE_DELAY_S in delays:
                x = delays.index(BRIDGE_DELAY_S)
                ax.axvline(x, color="k", ls=":", lw=1)
                ax.text(x, thr, " bridge p50 ~0.2 ms", fontsize=7, rotation=90, va="bottom")
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            ax.yaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            ax.set_xticks(list(xs), [f"{d * 1e3:g}" for d in delays])
            ax.set_xlabel("actuation delay [ms]")
            ax.set_ylabel(f"best checked figure [{UNIT[claim]}]")
            ax.set_title(f"{claim}, {kind}: best of every filter and σ (missing: no figure)",
                         fontsize=9)
            ax.legend(fontsize=7, title="loop rate", title_fontsize=7)
        path = outdir / f"claims_{claim}_budget.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        out.append(str(path))

    for claim, kind in itertools.product(claims_, ("nominal", "robust")):
        rg = [r for r in rows_ if "rig" in r["grids"].split(",") and r["claim"] == claim
              and r["kind"] == kind]
        if not rg:
            continue
        thr = cs.claims.THRESHOLD[claim]
        timings = sorted({(r["rate_Hz"], r["delay_s"], r["filter_Hz"], r["sigma_K"]) for r in rg})
        powers = sorted({r["P_W"] for r in rg})
        gaps = sorted({r["gap_K"] for r in rg})
        coolings = sorted({r["a_per_s"] for r in rg})
        stiff = sorted({r["k_s"] for r in rg})
        for ks in stiff:
            fig, axes = plt.subplots(len(timings), len(powers), squeeze=False, constrained_layout=True,
                                     figsize=(3.3 * len(powers) + 1.2, 2.7 * len(timings) + 0.5))
            for (i, tm), (j, p) in itertools.product(enumerate(timings), enumerate(powers)):
                ax = axes[i, j]
                z = np.full((len(coolings), len(gaps)), np.nan)
                for (a, c), (b, g) in itertools.product(enumerate(coolings), enumerate(gaps)):
                    r = _best(rg, rate_Hz=tm[0], delay_s=tm[1], filter_Hz=tm[2], sigma_K=tm[3],
                              P_W=p, a_per_s=c, gap_K=g, k_s=ks)
                    if r and math.isfinite(r["checked"]):
                        z[a, b] = r["checked"] / thr
                        ax.text(b, a, _fmt(r["checked"], claim).replace(" ms", ""), ha="center",
                                va="center", fontsize=7, fontweight="bold" if r["holds"] else "normal")
                im = ax.imshow(np.clip(z, 0.2, 5.0), origin="lower", aspect="auto", cmap=_cmap(),
                               norm=_norm())
                ax.set_xticks(range(len(gaps)), [f"{g:g}" for g in gaps], fontsize=7)
                ax.set_yticks(range(len(coolings)), [f"{c:g}" for c in coolings], fontsize=7)
                ax.set_xlabel("hysteresis gap [K]", fontsize=8)
                ax.set_ylabel("cooling rate a [1/s]", fontsize=8)
                for name, g in ALLOYS.items():
                    if gaps[0] <= g <= gaps[-1]:
                        x = float(np.interp(g, gaps, range(len(gaps))))
                        ax.axvline(x, color="k", lw=0.6, ls=":")
                        ax.text(x, len(coolings) - 0.55, name, rotation=90, fontsize=6, va="top", ha="right")
                ax.set_title(f"{tm[0] / 1e3:g} kHz, {tm[1] * 1e3:g} ms, filter {tm[2]:g} Hz, σ {tm[3]:g} K;"
                             f" P_max {p:g} W", fontsize=7)
            _colorbar(fig, im, axes.ravel().tolist(), claim)
            fig.suptitle(f"{claim}, {kind}: checked figure per rig (bold: holds), k_s = {ks:g} N/m",
                         fontsize=9)
            path = outdir / (f"claims_{claim}_rigs_{kind}" + (f"_ks{ks:g}" if len(stiff) > 1 else "") + ".png")
            fig.savefig(path, dpi=90)
            plt.close(fig)
            out.append(str(path))
    return out
