"""Figures like the paper's Figs. 5-6: angle against reference (and the tracking error
when the reference moves), both heater powers, both wire temperatures, the disturbance
when there is one, the end-to-end latency when it was measured.

Drawn with matplotlib's object API on an Agg canvas (no pyplot, no screen, no global
state): ``run_figure`` returns the Figure, ``plot_run`` saves it; the helpers below are
the house style every plot of the project uses (``hil.benchmarks.latency``, ``hil.campaign.plots``,
``hil.testing.report``):

- legends outside the data, right of their axes (``legend_outside``): a legend inside
  covered the heater trace;
- disturbance windows shaded on every time axis (``shade``), found in the force series
  itself, so a run's and a simulation's plots say the same;
- latency histograms on a log axis that reaches the largest sample, with p50, p99 and
  max marked (``latency_hist``): a linear axis cut at a percentile hid the tail;
- any series length, also none or one sample: an empty record is said on the axes, never
  raised (the verdict is printed whatever the plot does).
"""
from __future__ import annotations

import numpy as np

WINDOW_COLOURS, WINDOW_ALPHA = {True: "tab:orange", False: "tab:purple"}, 0.15
NO_DATA = "no samples recorded"


def new_figure(width_in: float, height_in: float):
    """A Figure on its own Agg canvas, laid out by matplotlib's constrained layout."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save(fig, path: str, dpi: int = 110) -> str:
    """``fig`` written to ``path`` atomically, through the checked writer (hil/outcome/outputs.py)."""
    from hil.outcome.outputs import savefig
    savefig(fig, path, dpi=dpi)
    return path


def legend_outside(ax, **kw):
    """The legend right of the axes, outside the data (None when nothing is labelled)."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    return ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                     borderaxespad=0.0, fontsize=8, **kw)


def windows_of(t, force) -> list[tuple[float, float, float]]:
    """(start, end, force) of each run of one non-zero force, in the times of ``t`` (the
    end: the first sample after it, or the last sample); +3 N then -3 N are two windows."""
    t, f = np.asarray(t, dtype=float), np.asarray(force, dtype=float)
    if not len(t):
        return []
    f = np.where(np.isfinite(f), f, 0.0)
    cuts = [0, *(np.flatnonzero(np.diff(f) != 0.0) + 1), len(t)]
    return [(float(t[a]), float(t[min(b, len(t) - 1)]), float(f[a]))
            for a, b in zip(cuts, cuts[1:]) if f[a] != 0.0]


def shade(ax, windows, legend: bool = False) -> None:
    """Each window shaded, a pushing force (f_a > 0) in one colour, a pulling one in another."""
    said = set()
    for a, b, f in windows:
        sign = f > 0
        label = None
        if legend and sign not in said:
            said.add(sign)
            label = "window, f_a > 0" if sign else "window, f_a < 0"
        ax.axvspan(a, b, color=WINDOW_COLOURS[sign], alpha=WINDOW_ALPHA, lw=0, label=label)


def no_data(ax, text: str = NO_DATA) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.4")


def _line(ax, t, y, *args, **kw) -> None:
    """A trace; markers too when it is a single sample (a line of one point is invisible)."""
    ax.plot(t, y, *args, marker="o" if len(t) == 1 else None, **kw)


def latency_hist(ax, series, bins: int = 60) -> None:
    """Latency histograms, ``series`` of (values_us, label, colour), on one log x axis
    from the smallest to the largest sample of any, each with its p50, p99 and max marked
    (vertical lines, in the legend with their values).  A sample <= 0 (a tick on time)
    has no place on a log axis: it is counted in the first bin, and the label says how
    many; the marks are the samples' own."""
    kept = []
    for values, label, colour in series:
        v = np.asarray(values, dtype=float)
        kept.append((v[np.isfinite(v)], label, colour))
    allv = [v for v, _, _ in kept if v.size]
    if not allv:
        no_data(ax, "no latency samples")
        return
    pos = [v[v > 0] for v in allv if (v > 0).any()]
    lo = min(float(p.min()) for p in pos) if pos else 1.0
    hi = max(lo, max(float(v.max()) for v in allv))
    edges = np.geomspace(lo, hi * 1.0001, bins + 1) if hi > lo else np.array([lo / 1.1, lo * 1.1])
    ax.set_xscale("log")
    for v, label, colour in kept:
        if not v.size:
            continue
        low = int(np.count_nonzero(v <= 0))
        ax.hist(np.maximum(v, edges[0]), bins=edges, color=colour, alpha=0.55,
                label=f"{label} (n = {v.size}" + (f"; {low} at <= 0 µs in the first bin)"
                                                   if low else ")"))
        p50, p99 = np.percentile(v, [50, 99])
        for x, style, name in ((p50, "-", "p50"), (p99, "--", "p99"), (float(v.max()), ":", "max")):
            ax.axvline(max(x, edges[0]), color=colour, ls=style, lw=1.2, label=f"{name} {x:.0f} µs")
    ax.set_xlim(edges[0] / 1.05, edges[-1] * 1.05)


def run_figure(series: dict, title: str = "", latency_us=None):
    """The figure of one run or simulation (``series``: t_s, theta_rad, theta_d_rad,
    power_pos_W, power_neg_W, temp_pos_K, temp_neg_K, force_a_N; any length)."""
    t = np.asarray(series.get("t_s", ()), dtype=float)
    n = len(t)

    def col(key):
        v = series.get(key)
        return np.zeros(n) if v is None else np.asarray(v, dtype=float)

    theta, theta_d = np.degrees(col("theta_rad")), np.degrees(col("theta_d_rad"))
    force = col("force_a_N")
    windows = windows_of(t, force)
    moving = n > 1 and float(np.ptp(theta_d)) > 0.0
    rows = ["angle"] + (["error"] if moving else []) + ["power", "temp"] \
        + (["force"] if windows else []) + (["latency"] if latency_us is not None else [])
    fig = new_figure(10.5, 2.1 * len(rows) + 0.4)
    axes = dict(zip(rows, fig.subplots(len(rows), 1, squeeze=False)[:, 0]))
    a = axes["angle"]
    _line(a, t, theta_d, "k--", lw=1, label="reference θd")
    _line(a, t, theta, "C0", lw=1.2, label="flap angle θ")
    a.set_ylabel("angle [deg]")
    if moving:
        e = axes["error"]
        _line(e, t, theta - theta_d, "C0", lw=0.9, label="θ − θd")
        e.axhline(0.0, color="k", lw=0.6)
        e.set_ylabel("tracking\nerror [deg]")
    p = axes["power"]
    _line(p, t, col("power_pos_W"), "C3", lw=0.8, label="positive wire")
    _line(p, t, -col("power_neg_W"), "C2", lw=0.8, label="negative wire\n(drawn < 0)")
    p.set_ylabel("heater power [W]")
    h = axes["temp"]
    _line(h, t, col("temp_pos_K"), "C3", label="positive wire")
    _line(h, t, col("temp_neg_K"), "C2", label="negative wire")
    h.set_ylabel("wire temp. above\nambient [K]")
    if windows:
        f = axes["force"]
        _line(f, t, force, "C1", label="f_a")
        f.set_ylabel("aerodynamic\nforce f_a [N]")
    time_axes = [ax for k, ax in axes.items() if k != "latency"]
    for k, ax in enumerate(time_axes):
        shade(ax, windows, legend=k == 0)
        ax.grid(alpha=0.3)
        if n == 0:
            no_data(ax)
        elif n > 1:
            ax.set_xlim(t[0], t[-1])
        legend_outside(ax)
    time_axes[-1].set_xlabel("time [s]" + ("; shaded: disturbance windows" if windows else ""))
    axes["angle"].set_title(title or "closed loop")
    if latency_us is not None:
        lat = axes["latency"]
        latency_hist(lat, [(latency_us, "report sent → command received", "C4")])
        lat.set_xlabel("end-to-end latency, encoder report sent → heater command received "
                       "[µs, log scale]")
        lat.set_ylabel("count")
        lat.grid(alpha=0.3, which="both")
        legend_outside(lat)
    return fig


def plot_run(series: dict, path: str, title: str = "", latency_us=None) -> str:
    """``run_figure`` saved as ``path`` (any matplotlib format by its suffix)."""
    return save(run_figure(series, title, latency_us), path)
