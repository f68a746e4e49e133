"""What a failed test's report carries about its benches: the recent history of every
signal the test used, the states last seen, the faults injected, a plot (PNG) and the
trace path; the paths also as ``user_properties`` (``sma_bench_plot``,
``sma_bench_trace``), which pytest's JUnit XML writes as ``<property>`` elements.

The plot draws with matplotlib's object API on an Agg canvas: no pyplot, so a test's own
backend choice is left alone.  A plot that cannot be drawn is said in the report, never
raised (the test's own failure is what matters).
"""
from __future__ import annotations

MAX_PLOTTED = 6
DEFAULT_PLOTTED = ("EncoderReport.angle", "HeaterCommand.duty_pos", "HeaterCommand.duty_neg")


def text(bench, i: int) -> str:
    st = bench.store
    lines = [f"bench {i} ({bench.mode}): {bench.bench_path}, controller "
             f"{'of the bench' if bench.controller else 'the test' + chr(39) + 's'}, rig "
             f"{'virtual' if bench.virtual_rig else 'external'}, bus {bench.bus_config}, "
             f"bench time {bench.time():.4f} s",
             f"  {bench.state_line()}"]
    lines += [f"  {st.describe(name)}" for name in st.used]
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


def plot(bench) -> str | None:
    """The PNG of the signals the test used (else the angle and duties); its path, or
    None (reason in ``bench.plot_error``)."""
    if not bench.plot_path:
        return None
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        names = [n for n in bench.store.used][:MAX_PLOTTED] or list(DEFAULT_PLOTTED)
        fig = Figure(figsize=(9.0, 1.0 + 1.8 * len(names)))
        FigureCanvasAgg(fig)
        axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
        end = bench.time()
        for ax, name in zip(axes, names):
            t, v = bench.store.history(name)
            ring, col = bench.store.resolve(name)
            lay = ring.codec.layouts[col]
            ax.plot(t, v, drawstyle="steps-post" if lay.choices else "default", lw=1.0)
            ax.set_ylabel(f"{name}" + (f"\n[{lay.unit}]" if lay.unit else ""), fontsize=7)
            if lay.choices:
                ax.set_yticks(list(lay.choices), list(lay.choices.values()), fontsize=6)
            for f in bench.faults:
                if f.start_s is not None:
                    stop = f.start_s + f.fault.duration_s
                    ax.axvspan(f.start_s, min(stop, f.end_s or stop, end), color="tab:red",
                               alpha=0.15, lw=0)
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel(f"bench time [s] ({bench.mode}); shaded: injected faults")
        fig.suptitle(f"{bench.bench_path}", fontsize=8)
        fig.tight_layout()
        fig.savefig(bench.plot_path, format="png", dpi=90)
        return bench.plot_path
    except Exception as err:           # a failing plot must not hide the test's failure
        bench.plot_error = f"{type(err).__name__}: {err}"
        return None


def attach(item, rep, benches) -> None:
    """Add the benches' text to ``rep`` and their files to the properties."""
    parts, props = [], []
    for i, b in enumerate(benches, 1):
        b.plot_made = plot(b)
        parts.append(text(b, i))
        if b.plot_error:
            parts.append(f"  plot not drawn: {b.plot_error}")
        props += [(f"sma_bench_{kind}" + (f"_{i}" if len(benches) > 1 else ""), path)
                  for kind, path in (("trace", b.trace_path), ("plot", b.plot_made)) if path]
    body = "\n".join(parts)
    title = "sma_bench: signals the test used"
    if isinstance(rep.longrepr, str):
        rep.longrepr = f"{rep.longrepr}\n\n{title}\n{body}"
    elif hasattr(rep.longrepr, "addsection"):
        rep.longrepr.addsection(title, body)
    else:
        rep.sections.append((title, body))
    # JUnit XML takes the teardown report's properties, which are the item's
    target = rep.user_properties if rep.when == "teardown" else item.user_properties
    target.extend(props)
