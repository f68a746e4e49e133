"""A failed test's report and plot (hil.testing.report): the signals that matter whether
the test read them or not, the figures of its last metrics(), the plot titled with the
test's own name.  Lock-step benches: deterministic and fast.  Oracles: the report's text
and the PNG's own title (pytester, a user's test file outside the repository), and the
figure's artists (in this process)."""
from pathlib import Path

import pytest
from matplotlib.colors import to_rgb

from hil.testing import report

USER_TEST = """
def test_the_overshoot_is_small(sma_bench):
    sma_bench.wait_for("ControllerStatus.state", "RUNNING", timeout_s=1)
    sma_bench.run_for(0.3)
    assert sma_bench.metrics()["overshoot_pct"] < 1.0
"""


def test_a_failed_assert_on_metrics_shows_the_loops_signals_and_the_figures(pytester):
    pytester.makepyfile(test_user=USER_TEST)
    r = pytester.runpytest_subprocess("--sma-mode", "lockstep", "--junitxml=junit.xml")
    r.assert_outcomes(failed=1)
    r.stdout.fnmatch_lines([
        "*sma_bench: signals the test used, and the loop's*",
        "*signals the test used:*",
        "*ControllerStatus.state: * changes: *RUNNING*",
        "*EncoderReport.angle [[]rad[]]: * values held*",
        "*RigStatus.temp_pos [[]K above ambient[]]: * values held*",
        "*the loop's signals:*",
        "*HeaterCommand.duty_pos: * values held*",
        "*HeaterCommand.duty_neg: * values held*",
        "*RigStatus.rig_state: * changes: *ARMED*",
        "*reference (the bench file's scenario*): set-point 14.3 deg, from t = *",
        "*metrics() at bench time 0.3* s: rise_time_s *overshoot_pct *max_wire_temp_K *"])
    from xml.etree import ElementTree as ET
    case = next(ET.parse(pytester.path / "junit.xml").iter("testcase"))
    png = Path({p.get("name"): p.get("value") for p in case.iter("property")}["sma_bench_plot"])
    from PIL import Image
    with Image.open(png) as im:
        assert im.info["Title"] == "test_user.py::test_the_overshoot_is_small"


def test_the_figure_draws_angle_reference_duties_temperatures_states(sma_bench_factory):
    b = sma_bench_factory(mode="lockstep")
    b.wait_for("ControllerStatus.state", "RUNNING", timeout_s=1)
    b.run_for(0.3)
    b.metrics()
    with b.inject("sensor_dropout@0.01+0.02"):
        b.run_for(0.05)
    fig = report.failure_figure(b, "tests/x.py::test_y")
    assert fig._suptitle.get_text().splitlines()[0] == "tests/x.py::test_y"
    axes = fig.axes
    labels = [[ln.get_label() for ln in a.get_lines()] for a in axes]
    assert labels[0] == ["flap angle (EncoderReport)", "reference (the bench file's scenario)"]
    assert labels[1] == ["duty_pos", "duty_neg"] and labels[2] == ["temp_pos", "temp_neg"]
    assert [a.get_ylabel().replace("\n", "") for a in axes[3:5]] == \
        ["ControllerStatus.state", "RigStatus.rig_state"]
    # 1 kHz reports and commands, 100 Hz statuses over 0.35 s
    assert [len(a.get_lines()[0].get_xdata()) > n for a, n in zip(axes, (300, 300, 30))] == [True] * 3
    # the injected fault shaded on every axis, every legend outside the data
    f = b.faults[0]
    span = (f.start_s, min(f.start_s + f.fault.duration_s, f.end_s))
    for a in axes:
        (p,) = [p for p in a.patches if p.get_facecolor()[:3] == to_rgb(report.FAULT_COLOUR)]
        assert (p.get_x(), p.get_x() + p.get_width()) == pytest.approx(span)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    for a in axes:
        leg = a.get_legend()
        assert leg is not None and leg.get_window_extent(r).x0 >= a.get_window_extent(r).x1
    text = report.text(b, 1)
    assert "metrics() at bench time" in text and "injected sensor_dropout@0.01+0.02" in text


@pytest.mark.parametrize("frames", [0, 1])
def test_a_bench_with_no_or_one_frame_still_gets_its_figure(sma_bench_factory, frames):
    b = sma_bench_factory(mode="lockstep")
    if frames:
        b.run_for(0.001)
    fig = report.failure_figure(b, "t")
    assert len(fig.axes) == 5
    fig.canvas.draw()
