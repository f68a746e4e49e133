"""Plots a user reads, checked on the figures' artists (each plot function returns its
Figure before it is saved): legends outside the data, disturbance windows shaded where
the scenario puts them, latency marks at the samples' percentiles, axes reaching the
largest sample, a tracking-error panel for a moving reference and no panel of an
all-zero force, campaign histograms with their acceptance bounds and missing values
counted, refused grid cells drawn alike in every panel, any series length."""
import math

import numpy as np
import pytest
from matplotlib.patches import Rectangle

from hil.outcome import plot
from hil.benchmarks.latency import latency_figure
from hil.bench import benches, config
from hil.campaign import plots as cplots
from hil.bench import assembly


@pytest.fixture(scope="module")
def setpoint():
    return assembly.simulate(config.load(benches.resolve("paper_setpoint"))).series


def drawn(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def assert_legends_outside(fig):
    r = drawn(fig)
    checked = 0
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None:
            continue
        lb, ab = leg.get_window_extent(r), ax.get_window_extent(r)
        assert lb.x0 >= ab.x1 or lb.y1 <= ab.y0, (ax.get_ylabel(), lb, ab)
        checked += 1
    return checked


def spans(ax):
    return sorted((round(p.get_x(), 6), round(p.get_x() + p.get_width(), 6))
                  for p in ax.patches if isinstance(p, Rectangle) and p.get_alpha() == plot.WINDOW_ALPHA)


def test_run_figure_legends_outside_windows_shaded_latency_marked(setpoint):
    lat = np.concatenate([np.full(900, 150.0), np.linspace(200, 842.0, 100)])
    fig = plot.run_figure(setpoint, "paper", latency_us=lat)
    *time_axes, hist = fig.axes
    assert [a.get_ylabel().split(" [")[0].split("\n")[0] for a in time_axes] == \
        ["angle", "heater power", "wire temp. above", "aerodynamic"]
    assert assert_legends_outside(fig) == len(fig.axes)
    # the scenario's windows, [0.05, 0.10] +3 N and [0.10, 0.15] -3 N, on every time axis
    sc = config.load(benches.resolve("paper_setpoint")).scenario
    want = [(a, b) for a, b, _f in sc.disturbance]
    for ax in time_axes:
        got = spans(ax)
        assert len(got) == 2 and all(abs(g[0] - w[0]) < 1e-3 and abs(g[1] - w[1]) < 1e-3
                                     for g, w in zip(got, want)), got
    marks = {ln.get_label().split()[0]: ln.get_xdata()[0] for ln in hist.get_lines()}
    assert marks["p50"] == pytest.approx(np.percentile(lat, 50))
    assert marks["p99"] == pytest.approx(np.percentile(lat, 99))
    assert marks["max"] == 842.0 and hist.get_xlim()[1] >= 842.0


def test_a_sine_gets_its_error_panel_and_no_empty_force_panel():
    s = assembly.simulate(config.load(benches.resolve("paper_sine_10hz"))).series
    fig = plot.run_figure(s, "sine")
    names = [a.get_ylabel().split("\n")[0] for a in fig.axes]
    assert names == ["angle [deg]", "tracking", "heater power [W]", "wire temp. above"]
    err = fig.axes[1].get_lines()[0].get_ydata()
    want = np.degrees(np.asarray(s["theta_rad"]) - np.asarray(s["theta_d_rad"]))
    assert np.allclose(err, want)
    assert all(spans(a) == [] for a in fig.axes)


@pytest.mark.parametrize("n", [0, 1])
def test_every_writer_takes_an_empty_or_one_sample_series(tmp_path, n):
    s = {k: np.zeros(n) for k in ("t_s", "theta_rad", "theta_d_rad", "power_pos_W",
                                  "power_neg_W", "temp_pos_K", "temp_neg_K", "force_a_N")}
    out = plot.plot_run(s, str(tmp_path / "r.png"), latency_us=np.zeros(n))
    assert (tmp_path / "r.png").stat().st_size > 1000 and out.endswith("r.png")
    f = latency_figure(np.zeros(n), np.zeros(n), np.zeros(n), None, "t")
    drawn(f)


def test_lat_png_has_a_title_and_reaches_the_largest_sample():
    rng = np.random.default_rng(1)
    raw = rng.normal(120e3, 20e3, 1000).clip(40e3)
    e2e = np.append(rng.normal(170e3, 20e3, 999).clip(60e3), 842e3)
    late = np.append(rng.exponential(4e3, 999), 0.0)           # a tick on time: 0 us
    fig = latency_figure(raw, e2e, late, {"p99_us": 30.0}, "sma-hil latency: bench")
    top, bottom = fig.axes
    assert top.get_title() == "sma-hil latency: bench"
    assert top.get_xlim()[1] >= 842.0 and bottom.get_xlim()[1] >= late.max() / 1e3
    assert {ln.get_label().split()[0] for ln in top.get_lines()} == {"p50", "p99", "max"}
    assert any("cyclictest p99" in ln.get_label() for ln in bottom.get_lines())
    assert any("1 at <= 0" in t.get_text() for t in bottom.get_legend().get_texts())
    assert assert_legends_outside(fig) == 2


class Spec:
    def __init__(self, grid):
        self.grid = grid
        self.keys = [k for k, _ in grid]


def grid_cols():
    """A 2 x 2 grid, 2 samples a cell; cell (1, 0) refused (both invalid), and one sample
    that ran without a settling time."""
    st = ["ok", "ok", "ok", "ok", "invalid", "invalid", "ok", "ok"]
    return {"status": st, "held": [True, False, True, True, False, False, True, False],
            "grid_point": [0, 0, 1, 1, 2, 2, 3, 3],
            "a": [1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0], "b": [10.0, 10.0, 20.0, 20.0] * 2,
            **{m: [None] * 8 for m in cplots.SCALARS},
            "overshoot_pct": [5.0, 40.0, 10.0, 12.0, None, None, 8.0, 50.0],
            "settling_time_s": [0.1, None, 0.2, 0.1, None, None, 0.3, 0.2]}


def test_campaign_histograms_show_the_bounds_and_the_samples_without_a_value():
    fig = cplots.histograms_figure(grid_cols(), {"overshoot_pct_max": 35.0})
    by = {a.get_title().split("\n")[0]: a for a in fig.axes if a.get_visible()}
    assert set(by) == {"overshoot_pct", "settling_time_s"}
    ov, st = by["overshoot_pct"], by["settling_time_s"]
    assert [ln.get_xdata()[0] for ln in ov.get_lines()] == [35.0]
    assert st.get_lines() == []
    assert st.get_title().split("\n")[1] == "5 of 6 that ran; 1 without a value"
    assert ov.get_title().split("\n")[1] == "6 of 6 that ran"
    assert fig._suptitle.get_text() == "8 samples, 6 ran, 2 refused (invalid or raised)"


def test_refused_grid_cells_are_drawn_alike_in_every_panel():
    fig = cplots.heatmap_figure(Spec([("a", [1.0, 2.0]), ("b", [10.0, 20.0])]), grid_cols())
    panels = [a for a in fig.axes if a.get_title()]          # colorbars have none
    assert [a.get_title() for a in panels] == \
        ["pass rate", "mean settling_time_s", "mean overshoot_pct"]    # SCALARS' order
    for a in panels:
        z = a.get_images()[0].get_array()
        assert np.ma.getmaskarray(z)[1, 0] or math.isnan(z[1, 0]), a.get_title()  # no colour
        hatched = [p for p in a.patches if p.get_gid() == "refused"]
        assert [(p.get_x(), p.get_y()) for p in hatched] == [(-0.5, 0.5)], a.get_title()
        assert [t.get_text() for t in a.texts] == ["refused"]
    rate = panels[0].get_images()[0].get_array()
    assert rate[0, 0] == 0.5 and rate[0, 1] == 1.0 and rate[1, 1] == 0.5


def test_compare_overlays_shade_the_windows_and_keep_the_legend_outside():
    from hil.app import compare
    s = assembly.simulate(config.load(benches.resolve("paper_setpoint"))).series
    rows = [{"law": law, "_series": s} for law in ("paper", "pid")]
    fig = compare.overlay_figure("paper_setpoint", rows)
    assert [ln.get_label() for ln in fig.axes[0].get_lines()] == ["reference", "paper", "pid"]
    assert len(spans(fig.axes[0])) == 2 and assert_legends_outside(fig) == 1
    empty = {k: s[k][:0] for k in ("t_s", "theta_rad", "theta_d_rad", "force_a_N")}
    drawn(compare.overlay_figure("none", [{"law": "paper", "_series": empty}]))
