"""``--plots DIR``: histograms of every figure, each figure against each key, a heatmap
for a 2-D grid.  matplotlib's Agg backend (no screen); PNG files:

- ``histograms.png``: one panel per figure that any sample has (samples that ran);
- ``scatter_<key>.png``: per varied or swept key, one panel per figure against the key,
  samples that did not hold the acceptance in red;
- ``heatmap.png`` (a [grid] of exactly two keys): per grid cell, the pass rate and the
  mean of each figure over the cell's draws.
"""
from __future__ import annotations

import math
from pathlib import Path

from hil.measure.metrics import SCALARS


def _panels(n: int):
    import matplotlib.pyplot as plt
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    flat = [a for row in axes for a in row]
    for a in flat[n:]:
        a.set_visible(False)
    return fig, flat[:n]


def _save(fig, path: Path) -> str:
    import matplotlib.pyplot as plt
    from hil.app.outputs import savefig
    fig.tight_layout()
    try:
        savefig(fig, str(path), dpi=100)
    finally:
        plt.close(fig)
    return str(path)


def _safe(key: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in key)


def write(directory: str, spec, cols: dict) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    from hil.app.outputs import make_dir
    d = Path(make_dir(directory))
    ok = [i for i, s in enumerate(cols["status"]) if s == "ok"]
    figs = [m for m in SCALARS if any(cols[m][i] is not None for i in ok)]
    written = []
    if not figs:
        return written
    fig, axes = _panels(len(figs))
    for a, m in zip(axes, figs):
        a.hist([cols[m][i] for i in ok if cols[m][i] is not None], bins=40, color="tab:blue")
        a.set_title(m, fontsize=9)
        a.set_ylabel("samples")
    written.append(_save(fig, d / "histograms.png"))
    for k in spec.keys:
        if not all(isinstance(cols[k][i], (int, float)) for i in ok):
            continue                     # a choice of strings has no axis to scatter on
        fig, axes = _panels(len(figs))
        for a, m in zip(axes, figs):
            for held, colour in ((True, "tab:blue"), (False, "tab:red")):
                pts = [(cols[k][i], cols[m][i]) for i in ok
                       if cols[m][i] is not None and bool(cols["held"][i]) == held]
                if pts:
                    a.scatter(*zip(*pts), s=4, alpha=0.5, color=colour,
                              label="held" if held else "not held")
            a.set_xlabel(k, fontsize=8)
            a.set_title(m, fontsize=9)
        axes[0].legend(fontsize=7)
        written.append(_save(fig, d / f"scatter_{_safe(k)}.png"))
    if len(spec.grid) == 2:
        written.append(_heatmap(d, spec, cols, figs))
    return written


def _heatmap(d: Path, spec, cols: dict, figs: list[str]) -> str:
    import numpy as np
    (ka, va), (kb, vb) = spec.grid
    names = ["pass rate"] + figs
    by_point: dict[int, list[int]] = {}
    for i, p in enumerate(cols["grid_point"]):
        by_point.setdefault(p, []).append(i)
    fig, axes = _panels(len(names))
    for a, name in zip(axes, names):
        z = np.full((len(va), len(vb)), np.nan)
        for ia in range(len(va)):
            for ib in range(len(vb)):
                g = ia * len(vb) + ib           # the last grid key varies fastest
                rows = by_point.get(g, [])
                if name == "pass rate":
                    vals = [1.0 if cols["held"][i] else 0.0 for i in rows]
                else:
                    vals = [cols[name][i] for i in rows
                            if cols["status"][i] == "ok" and cols[name][i] is not None]
                if vals:
                    z[ia, ib] = float(np.mean(vals))
        im = a.imshow(z, origin="lower", aspect="auto", cmap="viridis")
        a.set_xticks(range(len(vb)), [f"{x:g}" if isinstance(x, float) else str(x) for x in vb],
                     fontsize=7)
        a.set_yticks(range(len(va)), [f"{x:g}" if isinstance(x, float) else str(x) for x in va],
                     fontsize=7)
        a.set_xlabel(kb, fontsize=8)
        a.set_ylabel(ka, fontsize=8)
        a.set_title(name if name == "pass rate" else f"mean {name}", fontsize=9)
        fig.colorbar(im, ax=a)
    return _save(fig, d / "heatmap.png")
