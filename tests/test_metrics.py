"""The figures by their standard definitions, against independent computations:
python-control's ``step_info`` for step responses (closed-form responses and the
simulator's own ``--csv`` series), a DFT bin for the sine's amplitude and phase."""
import csv
import json
import math
import subprocess
import sys

import control
import numpy as np
import pytest

from hil.measure.metrics import disturbance_figures, sine_figures, step_figures, tracking_metrics

DT = 1e-4


def second_order(zeta, wn, t, final=1.0):
    """The unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), closed form."""
    if zeta < 1:
        wd = wn * math.sqrt(1 - zeta ** 2)
        phi = math.acos(zeta)
        return final * (1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1 - zeta ** 2))
    return final * (1 - (1 + wn * t) * np.exp(-wn * t))            # critically damped


@pytest.mark.parametrize("zeta,wn,final", [(0.2, 40.0, 1.0), (0.6, 60.0, 0.25),
                                           (1.0, 80.0, -0.2), (0.05, 30.0, 0.1)])
def test_step_figures_match_python_control(zeta, wn, final):
    t = np.arange(0.0, 1.5, DT)
    y = second_order(zeta, wn, t, final)
    ours = step_figures(t, y, final)
    ref = control.step_info(y, timepts=t, final_output=final)
    # one sample either way: the two pick the first sample past a level, or the one before
    assert ours["rise_time_s"] == pytest.approx(ref["RiseTime"], abs=2 * DT)
    if math.isnan(ref["SettlingTime"]):          # python-control: never settles in the record
        assert ours["settling_time_s"] is None
    else:
        assert ours["settling_time_s"] == pytest.approx(ref["SettlingTime"], abs=2 * DT)
    assert ours["overshoot_pct"] == pytest.approx(ref["Overshoot"], abs=1e-6)


def test_a_response_still_outside_the_band_at_the_end_has_no_settling_time():
    t = np.arange(0.0, 0.5, DT)
    y = 1.0 + 0.05 * np.sin(2 * math.pi * 20 * t)       # a limit cycle of +/- 5 %
    assert step_figures(t, y, 1.0)["settling_time_s"] is None


def test_the_simulators_csv_gives_the_same_step_figures_as_its_json(tmp_path):
    """The acceptance of the issue: figures match an independent computation from the
    --csv series (no disturbance, so the step response is the whole record)."""
    out, series = tmp_path / "m.json", tmp_path / "s.csv"
    r = subprocess.run([sys.executable, "-m", "hil", "sim", "paper_setpoint", "--set",
                        "scenario.disturbance=[]", "--set", "scenario.duration_s=0.5",
                        "--json", str(out), "--csv", str(series)], capture_output=True, text=True)
    assert r.returncode in (0, 1), r.stderr
    m = json.loads(out.read_text())
    with open(series) as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(x["t_s"]) for x in rows])
    theta = np.array([float(x["theta_rad"]) for x in rows])
    target = math.radians(14.3)
    ref = control.step_info(theta, timepts=t, final_output=target)
    dt = t[1] - t[0]
    assert m["rise_time_s"] == pytest.approx(ref["RiseTime"], abs=2 * dt)
    assert m["overshoot_pct"] == pytest.approx(ref["Overshoot"], abs=1e-6)
    if m["settling_time_s"] is None:     # still outside the band at the end (a limit cycle)
        assert abs(theta[-1] - target) > 0.02 * target
    else:
        assert m["settling_time_s"] == pytest.approx(ref["SettlingTime"], abs=2 * dt)
    tail = theta[int(len(theta) * 0.8):]
    assert m["steady_state_error_deg"] == pytest.approx(math.degrees(np.abs(tail - target).mean()))


def test_sine_amplitude_ratio_and_phase_lag_against_a_dft_bin():
    f, a = 5.0, math.radians(7.0)
    t = np.arange(0.0, 2.0, DT)
    ref = a * np.sin(2 * math.pi * f * t)
    y = 0.8 * a * np.sin(2 * math.pi * f * t - math.radians(30.0)) + 0.001 * np.cos(40 * t)
    m = sine_figures(t, y, ref, a, f)
    keep = t >= 0.2                           # the metric's transient: max(1/f, 50 ms)
    n = int(round((t[keep][-1] - 0.2) * f)) * int(round(1 / (f * DT)))
    yy, rr = y[keep][:n], ref[keep][:n]
    k = int(round(f * n * DT))                # the drive frequency's DFT bin
    Y, R = np.fft.rfft(yy)[k], np.fft.rfft(rr)[k]
    assert m["amplitude_ratio"] == pytest.approx(abs(Y) / abs(R), rel=1e-3)
    assert m["phase_lag_deg"] == pytest.approx(math.degrees(np.angle(R / Y)), abs=0.1)
    assert m["amplitude_ratio"] == pytest.approx(0.8, rel=2e-3)
    assert m["phase_lag_deg"] == pytest.approx(30.0, abs=0.2)
    e = np.abs(y - ref)[keep] / a * 100
    assert m["tracking_error_max_pct"] == pytest.approx(e.max())
    assert m["tracking_error_rms_pct"] == pytest.approx(math.sqrt(np.mean(e ** 2)))


def test_a_disturbance_peak_is_measured_from_the_value_just_before_its_window():
    t = np.arange(0.0, 0.4, DT)
    theta = np.full_like(t, 0.25)                     # settled on the target
    bump = (t >= 0.2) & (t < 0.3)
    theta[bump] += 0.01 * np.sin(math.pi * (t[bump] - 0.2) / 0.1)
    (row,) = disturbance_figures(t, theta, 0.25, 0.25, [(0.2, 0.25, 3.0)])
    assert row["settled_before"] is True
    assert row["peak_deg"] == pytest.approx(math.degrees(0.01), rel=1e-4)  # the peak is at 0.25 s
    m = tracking_metrics(t, theta, np.full_like(t, 0.25), kind="setpoint", step_rad=0.25,
                         disturbance=[(0.2, 0.25, 3.0)])
    # the record starts on the target: a step of zero, hence no band, hence not "settled"
    assert m["disturbance_peaks"][0]["peak_deg"] == pytest.approx(math.degrees(0.01), rel=1e-4)


def test_a_window_during_the_rise_is_measured_and_flagged_unsettled():
    """A window that hits a flap still moving is flagged, and its peak still counts in
    the scalar figure (the definition: every window; a window left out because it
    started unsettled is how a searched loop passes without rejecting anything).  The
    peak is the rise's own motion from the angle before the window, computed here
    directly from the closed form (samples between the window's edges: no tie)."""
    t = (np.arange(3000) + 0.5) * DT
    theta = 0.25 * (1 - np.exp(-t / 0.05))            # still rising at 0.05 s
    m = tracking_metrics(t, theta, np.full_like(t, 0.25), kind="setpoint", step_rad=0.25,
                         disturbance=[(0.05, 0.1, 3.0)])
    row = m["disturbance_peaks"][0]
    assert row["settled_before"] is False and m["disturbance_unsettled_windows"] == 1.0
    pre = (t >= 0.045) & (t < 0.05)
    win = (t >= 0.05) & (t < 0.15)
    want = math.degrees(np.abs(theta[win] - theta[pre].mean()).max())
    assert row["peak_deg"] == pytest.approx(want) and m["disturbance_peak_deg"] == row["peak_deg"]


def test_a_disturbance_figure_is_the_largest_of_every_window():
    t = np.arange(0.0, 0.6, DT)
    theta = np.full_like(t, 0.25)
    for a, h in ((0.2, 0.004), (0.4, 0.009)):
        w = (t >= a) & (t < a + 0.1)
        theta[w] += h * np.sin(math.pi * (t[w] - a) / 0.1)
    theta[0] = 0.0                                    # a step, so that a band exists
    m = tracking_metrics(t, theta, np.full_like(t, 0.25), kind="setpoint", step_rad=0.25,
                         disturbance=[(0.2, 0.25, 3.0), (0.4, 0.45, -3.0)])
    peaks = [r["peak_deg"] for r in m["disturbance_peaks"]]
    assert peaks == pytest.approx([math.degrees(0.004), math.degrees(0.009)], rel=1e-4)
    assert m["disturbance_peak_deg"] == max(peaks) and m["disturbance_unsettled_windows"] == 0.0


def test_sine_periods_counts_the_whole_periods_after_the_transient():
    for dur, f, want in ((1.1, 10.0, 10), (0.5, 10.0, 4), (0.59, 10.0, 4), (2.0, 1.0, 1)):
        t = np.arange(0.0, dur + DT / 2, DT)
        ref = 0.1 * np.sin(2 * math.pi * f * t)
        m = tracking_metrics(t, ref, ref, kind="sine", freq_Hz=f, amplitude_rad=0.1)
        assert m["sine_periods"] == want, (dur, f)
