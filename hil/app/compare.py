"""``sma-hil compare``: several control laws on the same plant and scenarios, offline.

Each target is a bench (name or file) or a scenario family (``families/paper_rig``, a
file with ``[[scenario]]`` tables: hil/bench/family.py), which stands for its members.
Every law of ``--laws`` runs every scenario through ``sma-hil sim``'s simulator, with the
same firmware supervisor around it.  A law other than the bench's own runs with its
defaults (``controller.law = NAME``, ``controller.params = {}``); the bench's own law
keeps the bench's gains.

Held when every run latched no supervisor fault and met its bench's ``[acceptance]``
bounds; the verdict is printed first, then one table (every figure of every law on every
scenario), then the outputs: ``--json`` (rows, verdict, the command of each run),
``--plots DIR`` (one PNG per scenario, every law's angle over the reference).
"""
from __future__ import annotations

import json
import math
import re
import shlex
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import ConfigError
from firmware_model.dbc_facts import ControllerFault as F
from hil.outcome import report, verdict as vd
from hil.outcome.verdict import sim_verdict
from hil.bench import benches, config, family as fam

COLUMNS = (  # (figure, heading, scale, format)
    ("rise_time_s", "rise ms", 1e3, ".3g"), ("settling_time_s", "settle ms", 1e3, ".3g"),
    ("overshoot_pct", "os %", 1, ".3g"), ("steady_state_error_deg", "sse deg", 1, ".2g"),
    ("disturbance_peak_deg", "dist deg", 1, ".3g"),
    ("tracking_error_max_pct", "sine max %", 1, ".3g"),
    ("tracking_error_rms_pct", "rms %", 1, ".3g"), ("amplitude_ratio", "amp", 1, ".3g"),
    ("phase_lag_deg", "lag deg", 1, ".3g"), ("max_wire_temp_K", "Tmax K", 1, ".1f"),
    ("energy_J", "J", 1, ".3g"))

SERIES = ("t_s", "theta_rad", "theta_d_rad", "force_a_N")   # what --plots draws


@dataclass(frozen=True)
class Case:
    scenario: str          # the label in the table
    bench: str             # the bench file
    overrides: tuple       # the scenario's --set texts


def parse_laws(text: str) -> list[str]:
    from hil.bench import registry
    names = [n.strip() for n in text.split(",") if n.strip()]
    known = registry.available(registry.LAWS)
    for n in names:
        if n not in known:
            raise ConfigError("--laws", n, "not a registered law; registered: "
                              + ", ".join(sorted(known)))
    if not names or len(set(names)) != len(names):
        raise ConfigError("--laws", text, "a comma-separated list of distinct law names")
    return names


def check_plot_dir(path: str | None) -> None:
    from hil.outcome.outputs import check_dir
    check_dir("--plots", path)


def cases(targets: list[str]) -> list[Case]:
    """Every scenario the targets stand for, in order; each loaded once (errors now)."""
    out = []
    for t in targets:
        path = fam.resolve(t)
        if path is not None:
            f = fam.load(path)
            out += [Case(m.name, m.bench, m.overrides) for m in f.members]
            continue
        b = benches.resolve(t)
        config.load(b)
        out.append(Case(Path(b).stem, b, ()))
    labels = [c.scenario for c in out]
    if len(set(labels)) != len(labels):      # two targets with members of one name
        out = [Case(f"{Path(c.bench).stem}: {c.scenario}", c.bench, c.overrides) for c in out]
    return out


def law_overrides(cfg_law: str, law: str) -> list[str]:
    return [] if law == cfg_law else [f"controller.law={json.dumps(law)}", "controller.params={}"]


def _runs(case_list: list[Case], laws: list[str], extra: list[str]):
    """(case, law, --set texts, config) of every run, each loaded (so validated)."""
    for c in case_list:
        own = config.load(c.bench, list(c.overrides) + extra).controller.law
        for law in laws:
            sets = list(c.overrides) + law_overrides(own, law) + extra
            yield c, law, sets, config.load(c.bench, sets)


def validate(case_list: list[Case], laws: list[str], extra: list[str]) -> None:
    """Every combination loads and builds its firmware (its law's parameters, the
    paper's design): exit 2 before any run otherwise."""
    from hil.bench import build
    for *_, cfg in _runs(case_list, laws, extra):
        build.firmware(cfg)


def run_all(case_list: list[Case], laws: list[str], extra: list[str]) -> list[dict]:
    from hil.bench import assembly
    rows = []
    for c, law, sets, cfg in _runs(case_list, laws, extra):
        res = assembly.simulate(cfg)
        m = res.metrics
        v = sim_verdict(cfg, m, None, f"{law} on {c.scenario}")    # as `sma-hil sim` judges it
        rows.append({"scenario": c.scenario, "law": law, "held": v.held, "reasons": v.reasons,
                     "acceptance_bounds": len(cfg.acceptance),
                     "figures": {k: m.get(k) for k, *_ in COLUMNS},
                     "fault": F(m["supervisor_first_fault"]).name,
                     "command": shlex.join(["sma-hil", "sim", c.bench,
                                            *(a for s in sets for a in ("--set", s))]),
                     "_series": {k: res.series[k] for k in SERIES}})
    return rows


def _cell(v, scale, fmt) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return f"{v * scale:{fmt}}"


def table(rows: list[dict]) -> list[str]:
    head = ["scenario", "law"] + [h for _, h, *_ in COLUMNS] + ["fault"]
    body = [[r["scenario"], r["law"]] + [_cell(r["figures"][k], s, f) for k, _, s, f in COLUMNS]
            + [r["fault"]] for r in rows]
    widths = [max(len(x[i]) for x in [head] + body) for i in range(len(head))]
    fmt = lambda cells: "  ".join(c.ljust(w) if i < 2 else c.rjust(w)   # noqa: E731
                                  for i, (c, w) in enumerate(zip(cells, widths)))
    return [fmt(head)] + [fmt(b) for b in body]


def overlay_figure(scenario: str, rows: list[dict]):
    """One scenario's runs, a line per law over the reference, the disturbance windows
    shaded, the legend outside the data (``hil.outcome.plot``'s style); any series length."""
    import numpy as np
    from hil.outcome import plot as style
    fig = style.new_figure(9.5, 3.4)
    ax = fig.subplots()
    s0 = rows[0]["_series"]
    ax.plot(s0["t_s"], np.degrees(s0["theta_d_rad"]), "k--", lw=1, label="reference")
    for i, r in enumerate(rows):
        s = r["_series"]
        ax.plot(s["t_s"], np.degrees(s["theta_rad"]), f"C{i}", lw=1.1, label=r["law"],
                marker="o" if len(s["t_s"]) == 1 else None)
    if "force_a_N" in s0:
        style.shade(ax, style.windows_of(s0["t_s"], s0["force_a_N"]), legend=True)
    if not len(s0["t_s"]):
        style.no_data(ax)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("flap angle [deg]")
    ax.set_title(scenario)
    ax.grid(alpha=0.3)
    style.legend_outside(ax)
    return fig


def plot(rows: list[dict], directory: str) -> list[str]:
    from hil.outcome import plot as style
    from hil.outcome.outputs import make_dir
    make_dir(directory)
    out = []
    for scen in dict.fromkeys(r["scenario"] for r in rows):
        fig = overlay_figure(scen, [r for r in rows if r["scenario"] == scen])
        name = re.sub(r"[^A-Za-z0-9.+-]+", "_", scen).strip("_") or "scenario"
        out.append(style.save(fig, str(Path(directory) / f"{name}.png"), dpi=100))
    return out


def cmd_compare(args, laws: list[str], case_list: list[Case], extra: list[str]) -> int:
    rows = run_all(case_list, laws, extra)
    failed = [r for r in rows if not r["held"]]
    n = len(rows)
    bounded = sum(1 for r in rows if r["acceptance_bounds"])
    judged = ("faults only; no acceptance bounds set" if not bounded else
              "faults and every acceptance bound" if bounded == n else
              f"faults, and acceptance bounds in {bounded} of the {n} runs")
    head = (f"HELD: compare: {report.plural(n, 'run')} ({report.plural(len(laws), 'law')} x "
            f"{report.plural(len(case_list), 'scenario')}; {judged})"
            if not failed else
            f"NOT HELD: compare: {len(failed)} of {report.plural(n, 'run')} did not hold; first: "
            f"{failed[0]['law']} on {failed[0]['scenario']}: {failed[0]['reasons'][0]}")
    lines = [head] + table(rows)
    outputs = [p for p in (args.plots, args.json) if p]
    if outputs:
        lines.append("outputs   " + ", ".join(outputs))

    def json():
        report.write_json(args.json, {
            "verdict": {"held": not failed, "headline": head}, "laws": laws,
            "scenarios": [c.scenario for c in case_list],
            "rows": [{k: v for k, v in r.items() if k != "_series"} for r in rows]})
    writers = [w for w in (("--plots", args.plots, lambda: plot(rows, args.plots)),
                           ("--json", args.json, json)) if w[1]]
    # the verdict first, then the files (hil/outcome/report.py, deliver)
    return report.deliver(lines, writers, vd.EXIT_HELD if not failed else vd.EXIT_NOT_HELD)
