"""What a failed test's report carries about its benches: the signals that matter, whether
the test read them or not (the flap angle against its reference, both duties, both wire
temperatures, both states), then every other signal the test used, the figures its last
``metrics()`` call returned, the faults injected, a plot (PNG) and the trace path; the
paths also as ``user_properties`` (``sma_bench_plot``, ``sma_bench_trace``), which
pytest's JUnit XML writes as ``<property>`` elements.

The plot is titled with the test's own name (its node id) and draws those signals over
bench time, the scenario's disturbance windows and the injected faults shaded;
matplotlib's object API on an Agg canvas (``hil.outcome.plot``): no pyplot, so a test's own
backend choice is left alone.  A plot that cannot be drawn is said in the report, never
raised (the test's own failure is what matters).
"""
from __future__ import annotations

import math

#: what a failure shows of every bench, used by the test or not
ANGLE = "EncoderReport.angle"
DUTIES = ("HeaterCommand.duty_pos", "HeaterCommand.duty_neg")
TEMPS = ("RigStatus.temp_pos", "RigStatus.temp_neg")
STATES = ("ControllerStatus.state", "RigStatus.rig_state")
CORE = (ANGLE, *DUTIES, *TEMPS, *STATES)
MAX_EXTRA = 4                  # other signals the test used, one panel each, in its order
FAULT_COLOUR = "tab:red"
# figures of one scenario kind: the other kind's are None by definition, not worth saying
SINE_ONLY = ("tracking_error_max_pct", "tracking_error_rms_pct", "amplitude_ratio", "phase_lag_deg")
STEP_ONLY = ("rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error_deg",
             "disturbance_peak_deg", "hold_peak_to_peak_deg")


def _reference_text(bench) -> str:
    sc, t0 = bench.config.scenario, bench.store.scenario_t0
    what = (f"set-point {sc.setpoint_deg:g} deg" if sc.kind == "setpoint" else
            f"{sc.offset_deg:g} + {sc.amplitude_deg:g} sin(2 pi {sc.freq_Hz:g} Hz t) deg")
    start = "not started (no command applied yet)" if t0 is None else f"from t = {t0:.4f} s"
    return f"reference (the bench file's scenario, what metrics() measures against): {what}, {start}"


def _metrics_text(bench) -> list[str]:
    from hil.measure.metrics import SCALARS
    if bench.last_metrics is None:
        return []
    t, m = bench.last_metrics
    other = SINE_ONLY if m.get("scenario") == "setpoint" else STEP_ONLY
    shown = ", ".join(f"{k} {m[k]:.4g}" for k in SCALARS if isinstance(m.get(k), (int, float)))
    none = [k for k in SCALARS if m.get(k) is None and k not in other]
    return [f"metrics() at bench time {t:.4f} s: {shown or 'no figure'}"
            + (f"; None: {', '.join(none)}" if none else "")]


def text(bench, i: int) -> str:
    st = bench.store
    lines = [f"bench {i} ({bench.mode}): {bench.bench_path}, controller "
             f"{'of the bench' if bench.controller else 'the test' + chr(39) + 's'}, rig "
             f"{'virtual' if bench.virtual_rig else 'external'}, bus {bench.bus_config}, "
             f"bench time {bench.time():.4f} s",
             f"  {bench.state_line()}"]
    used = list(st.used)
    if used:
        lines.append("  signals the test used:")
        lines += [f"    {st.describe(name)}" for name in used]
    rest = [n for n in CORE if n not in used]
    if rest:
        lines.append("  the loop's signals:")
        lines += [f"    {st.describe(name)}" for name in rest]
    lines.append(f"  {_reference_text(bench)}")
    lines += [f"  {x}" for x in _metrics_text(bench)]
    for f in bench.faults:
        start = "pending" if f.start_s is None else f"{f.start_s:.4f} s"
        end = "" if f.end_s is None else f", cleared at {f.end_s:.4f} s"
        lines.append(f"  injected {f.spec}: from {start}{end}")
    counts = st.frame_counts()
    bad = {k: v for k, v in counts["rejected"].items() if v}
    odd = {k: v for k, v in counts["counter_anomalies"].items() if v}
    if bad or odd or counts["unknown_id"]:
        lines.append(f"  frames the monitor rejected (CRC, length, range): {bad}; alive-counter "
                     f"repeats or jumps: {odd}; unknown IDs: {counts['unknown_id']}")
    for kind, path in (("trace", bench.trace_path), ("plot", bench.plot_made)):
        if path:
            lines.append(f"  {kind}: {path}")
    for p in bench.problems:
        lines.append(f"  problem: {p}")
    return "\n".join(lines)


def _unit(bench, name: str) -> str:
    ring, col = bench.store.resolve(name)
    return ring.codec.layouts[col].unit


def failure_figure(bench, title: str):
    """The Figure of a failed test's bench (see the module docstring)."""
    import numpy as np
    from hil.outcome import plot
    st = bench.store
    extra = [n for n in st.used if n not in CORE][:MAX_EXTRA]
    rows = ["angle", "duties", "temps", *STATES, *extra]
    fig = plot.new_figure(10.5, 1.0 + 1.7 * len(rows))
    axes = dict(zip(rows, fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]))
    end = max(bench.time(), 1e-3)

    def trace(ax, name, label, colour, scale=1.0, steps=False):
        t, v = st.history(name)
        if len(t):
            ax.plot(t, v * scale, color=colour, lw=1.0, label=label,
                    drawstyle="steps-post" if steps else "default",
                    marker="o" if len(t) == 1 else None)
        return len(t)

    a = axes["angle"]
    seen = trace(a, ANGLE, "flap angle (EncoderReport)", "C0", math.degrees(1.0))
    t0 = st.scenario_t0
    if t0 is not None:
        from hil.testing.figures import reference_rad
        tr = np.linspace(t0, max(end, t0 + 1e-3), 400)
        a.plot(tr, np.degrees(reference_rad(bench.config, tr - t0)), "k--", lw=1.0,
               label="reference (the bench file's scenario)")
    if st.rings["Reference"].count:
        trace(a, "Reference.angle", "Reference frames", "C1", math.degrees(1.0), steps=True)
    a.set_ylabel("angle [deg]", fontsize=8)
    if not seen:
        plot.no_data(a, "no EncoderReport seen")
    d = axes["duties"]
    if not (trace(d, DUTIES[0], "duty_pos", "C3", steps=True)
            + trace(d, DUTIES[1], "duty_neg", "C2", steps=True)):
        plot.no_data(d, "no HeaterCommand seen")
    d.set_ylabel("HeaterCommand\nduty [0..1]", fontsize=8)
    h = axes["temps"]
    if not (trace(h, TEMPS[0], "temp_pos", "C3") + trace(h, TEMPS[1], "temp_neg", "C2")):
        plot.no_data(h, "no RigStatus seen")
    h.set_ylabel(f"RigStatus temp.\n[{_unit(bench, TEMPS[0])}]", fontsize=8)
    for name in (*STATES, *extra):
        ax = axes[name]
        ring, col = st.resolve(name)
        lay = ring.codec.layouts[col]
        if not trace(ax, name, name.split(".")[1], "C0", steps=bool(lay.choices)):
            plot.no_data(ax, f"no frame of {ring.codec.name} seen")
        ax.set_ylabel(name.replace(".", ".\n") + (f"\n[{lay.unit}]" if lay.unit else ""),
                      fontsize=7)
        if lay.choices:
            ax.set_yticks(list(lay.choices), list(lay.choices.values()), fontsize=6)
    windows = [] if t0 is None else [(t0 + a, t0 + b, f) for a, b, f in
                                     bench.config.scenario.disturbance]
    for k, ax in enumerate(axes.values()):
        plot.shade(ax, windows, legend=k == 0)      # the rig's disturbance, from its start
        for f in bench.faults:
            if f.start_s is not None:
                stop = f.start_s + f.fault.duration_s
                ax.axvspan(f.start_s, min(stop, f.end_s or stop, end), color=FAULT_COLOUR,
                           alpha=0.15, lw=0, label=f"injected {f.spec}" if k == 0 else None)
        ax.grid(alpha=0.3)
        ax.set_xlim(0.0, end)
        plot.legend_outside(ax)
    list(axes.values())[-1].set_xlabel(f"bench time [s] ({bench.mode}); shaded: the scenario's "
                                       "disturbance windows, injected faults (red)")
    fig.suptitle(f"{title}\n{bench.bench_path}", fontsize=9)
    return fig


def plot(bench, title: str = "") -> str | None:
    """The PNG of ``failure_figure``; its path, or None (reason in ``bench.plot_error``)."""
    if not bench.plot_path:
        return None
    try:
        fig = failure_figure(bench, title or "sma_bench")
        fig.savefig(bench.plot_path, format="png", dpi=90, metadata={"Title": title})
        return bench.plot_path
    except Exception as err:           # a failing plot must not hide the test's failure
        bench.plot_error = f"{type(err).__name__}: {err}"
        return None


def attach(item, rep, benches) -> None:
    """Add the benches' text to ``rep`` and their files to the properties."""
    parts, props = [], []
    for i, b in enumerate(benches, 1):
        b.plot_made = plot(b, item.nodeid + (f" (bench {i})" if len(benches) > 1 else ""))
        parts.append(text(b, i))
        if b.plot_error:
            parts.append(f"  plot not drawn: {b.plot_error}")
        props += [(f"sma_bench_{kind}" + (f"_{i}" if len(benches) > 1 else ""), path)
                  for kind, path in (("trace", b.trace_path), ("plot", b.plot_made)) if path]
    body = "\n".join(parts)
    title = "sma_bench: signals the test used, and the loop's"
    if isinstance(rep.longrepr, str):
        rep.longrepr = f"{rep.longrepr}\n\n{title}\n{body}"
    elif hasattr(rep.longrepr, "addsection"):
        rep.longrepr.addsection(title, body)
    else:
        rep.sections.append((title, body))
    # JUnit XML takes the teardown report's properties, which are the item's
    target = rep.user_properties if rep.when == "teardown" else item.user_properties
    target.extend(props)
