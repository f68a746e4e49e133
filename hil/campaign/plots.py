"""``--plots DIR``: histograms of every figure, each figure against each key, a heatmap
for a 2-D grid.  matplotlib's object API on an Agg canvas (``hil.outcome.plot``); PNG files:

- ``histograms.png``: one panel per figure that any sample has (samples that ran), with
  the acceptance bounds on it (a red line at each ``_max`` / ``_min``) and, in its title,
  how many samples it shows and how many that ran have no value (a loop that never
  settled has no settling time);
- ``scatter_<key>.png``: per varied or swept key, one panel per figure against the key,
  samples that did not hold the acceptance in red;
- ``heatmap.png`` (a [grid] of exactly two keys): per grid cell, the pass rate (held over
  every sample of the cell, the campaign's own definition) and the mean of each figure
  over the cell's samples that ran.  A cell where no sample ran (each was refused:
  invalid, or raised) is drawn the same in every panel: hatched, no colour, "refused".

Each figure is built by a function that returns it (``histograms_figure``,
``scatter_figure``, ``heatmap_figure``) and ``write`` saves them.
"""
from __future__ import annotations

import math
from pathlib import Path

from hil.outcome import plot
from hil.measure.metrics import SCALARS

BOUND_STYLE = {"color": "tab:red", "lw": 1.4}


def _panels(n: int, title: str = ""):
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig = plot.new_figure(4.2 * cols, 3.2 * rows + (0.4 if title else 0.0))
    axes = fig.subplots(rows, cols, squeeze=False)
    flat = [a for row in axes for a in row]
    for a in flat[n:]:
        a.set_visible(False)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig, flat[:n]


def _safe(key: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in key)


def _ran(cols) -> list[int]:
    return [i for i, s in enumerate(cols["status"]) if s == "ok"]


def figures_of(cols) -> list[str]:
    """The figures any sample that ran has."""
    ok = _ran(cols)
    return [m for m in SCALARS if any(cols[m][i] is not None for i in ok)]


def _count_line(cols) -> str:
    n, ok = len(cols["status"]), len(_ran(cols))
    from hil.outcome.report import plural
    return (f"{plural(n, 'sample')}, {ok} ran"
            + (f", {n - ok} refused (invalid or raised)" if n > ok else ""))


def histograms_figure(cols, acceptance: dict | None = None):
    """One histogram per figure, the bounds marked, the samples without a value counted."""
    acceptance = acceptance or {}
    ok, figs = _ran(cols), figures_of(cols)
    if not figs:
        return None
    fig, axes = _panels(len(figs), _count_line(cols))
    for a, m in zip(axes, figs):
        vals = [cols[m][i] for i in ok if cols[m][i] is not None]
        a.hist(vals, bins=40, color="tab:blue")
        for side, style in (("max", "--"), ("min", ":")):
            bound = acceptance.get(f"{m}_{side}")
            if bound is not None:
                a.axvline(bound, ls=style, label=f"acceptance {'<=' if side == 'max' else '>='} "
                          f"{bound:g}", **BOUND_STYLE)
        missing = len(ok) - len(vals)
        a.set_title(f"{m}\n{len(vals)} of {len(ok)} that ran"
                    + (f"; {missing} without a value" if missing else ""), fontsize=9)
        a.set_ylabel("samples")
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.18), frameon=False)
    return fig


def scatter_figure(cols, key: str):
    ok, figs = _ran(cols), figures_of(cols)
    if not figs or not all(isinstance(cols[key][i], (int, float)) for i in ok):
        return None                    # a choice of strings has no axis to scatter on
    fig, axes = _panels(len(figs), _count_line(cols))
    for a, m in zip(axes, figs):
        for held, colour in ((True, "tab:blue"), (False, "tab:red")):
            pts = [(cols[key][i], cols[m][i]) for i in ok
                   if cols[m][i] is not None and bool(cols["held"][i]) == held]
            if pts:
                a.scatter(*zip(*pts), s=4, alpha=0.5, color=colour,
                          label="held" if held else "not held")
        a.set_xlabel(key, fontsize=8)
        a.set_title(m, fontsize=9)
    plot.legend_outside(axes[-1])
    return fig


def heatmap_figure(spec, cols):
    """Pass rate and mean figures per cell of a two-key grid (None for another grid)."""
    import numpy as np
    if len(spec.grid) != 2:
        return None
    (ka, va), (kb, vb) = spec.grid
    names = ["pass rate"] + figures_of(cols)
    by_point: dict[int, list[int]] = {}
    for i, p in enumerate(cols["grid_point"]):
        by_point.setdefault(p, []).append(i)
    refused = np.zeros((len(va), len(vb)), dtype=bool)
    for ia in range(len(va)):
        for ib in range(len(vb)):
            rows = by_point.get(ia * len(vb) + ib, [])      # the last grid key varies fastest
            refused[ia, ib] = bool(rows) and all(cols["status"][i] != "ok" for i in rows)
    fig, axes = _panels(len(names), _count_line(cols) + "; hatched: refused cells")
    for a, name in zip(axes, names):
        z = np.full((len(va), len(vb)), np.nan)
        for ia in range(len(va)):
            for ib in range(len(vb)):
                rows = by_point.get(ia * len(vb) + ib, [])
                if refused[ia, ib]:
                    continue                                # no colour in any panel
                if name == "pass rate":
                    vals = [1.0 if cols["held"][i] else 0.0 for i in rows]
                else:
                    vals = [cols[name][i] for i in rows
                            if cols["status"][i] == "ok" and cols[name][i] is not None]
                if vals:
                    z[ia, ib] = float(np.mean(vals))
        im = a.imshow(z, origin="lower", aspect="auto", cmap="viridis",
                      **({"vmin": 0.0, "vmax": 1.0} if name == "pass rate" else {}))
        for ia, ib in zip(*np.nonzero(refused)):
            a.add_patch(_cell_patch(ib, ia))
            a.text(ib, ia, "refused", ha="center", va="center", fontsize=6, color="0.25")
        a.set_xticks(range(len(vb)), [f"{x:g}" if isinstance(x, float) else str(x) for x in vb],
                     fontsize=7)
        a.set_yticks(range(len(va)), [f"{x:g}" if isinstance(x, float) else str(x) for x in va],
                     fontsize=7)
        a.set_xlabel(kb, fontsize=8)
        a.set_ylabel(ka, fontsize=8)
        a.set_title(name if name == "pass rate" else f"mean {name}", fontsize=9)
        fig.colorbar(im, ax=a)
    return fig


def _cell_patch(x: int, y: int):
    from matplotlib.patches import Rectangle
    return Rectangle((x - 0.5, y - 0.5), 1.0, 1.0, fill=False, hatch="///", edgecolor="0.5",
                     lw=0.0, gid="refused")


def write(directory: str, spec, cols: dict, acceptance: dict | None = None) -> list[str]:
    from hil.outcome.outputs import make_dir
    d = Path(make_dir(directory))
    written = []
    fig = histograms_figure(cols, acceptance)
    if fig is None:
        return written
    written.append(plot.save(fig, str(d / "histograms.png"), dpi=100))
    for k in spec.keys:
        if (fig := scatter_figure(cols, k)) is not None:
            written.append(plot.save(fig, str(d / f"scatter_{_safe(k)}.png"), dpi=100))
    if (fig := heatmap_figure(spec, cols)) is not None:
        written.append(plot.save(fig, str(d / "heatmap.png"), dpi=100))
    return written
