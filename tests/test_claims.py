"""The paper's claims as checks on figures (hil/measure/claims.py)."""
import math

import numpy as np
import pytest

from hil.measure import claims, metrics


def step(settle=0.05, os=5.0, sse=0.1, peaks=None, peak=None):
    unsettled = None if peaks is None else float(sum(not w["settled_before"] for w in peaks))
    return {"scenario": "setpoint", "settling_time_s": settle, "overshoot_pct": os,
            "steady_state_error_deg": sse, "disturbance_peaks": peaks, "disturbance_peak_deg": peak,
            "disturbance_unsettled_windows": unsettled}


def window(peak, settled=True):
    return {"start_s": 0.2, "end_s": 0.25, "force_N": 3.0, "peak_deg": peak,
            "settled_before": settled}


def sine(err, periods=10.0):
    return {"scenario": "sine", "tracking_error_max_pct": err, "sine_periods": periods}


def test_each_claim_applies_to_its_own_scenario_only():
    assert claims.holds("settling", step(0.09)) is True
    assert claims.holds("settling", step(0.11)) is False
    assert claims.holds("settling", step(None)) is False               # never settles
    assert claims.holds("settling", step(peaks=[window(0.5)], peak=0.5)) is None  # a disturbance run
    assert claims.holds("disturbance", step(peaks=[window(0.9)], peak=0.9)) is True
    assert claims.holds("disturbance", step()) is None
    assert claims.holds("sine_10hz", sine(2.9)) is True and claims.holds("settling", sine(2.9)) is None
    assert claims.holds("sine_10hz", sine(3.1)) is False
    with pytest.raises(ValueError):
        claims.holds("speed", sine(2.9))


def test_a_window_the_record_does_not_cover_fails_the_disturbance_claim():
    # (a window outside the record has no peak and is not settled: not shown to hold)
    run = step(peaks=[window(0.5), window(None, settled=False)], peak=0.5)
    assert claims.figure("disturbance", run) is None
    assert claims.holds("disturbance", run) is False


def test_a_flap_resting_off_its_set_point_does_not_pass_the_disturbance_claim():
    """Found by a gain search: a loop that never reaches 14.3 deg (it rests at 10.3,
    where the wires answer a force more easily) moves 0.93 deg in each window.  Every
    window starts unsettled: the claim does not hold, whatever the peaks."""
    dt, target = 1e-4, math.radians(14.3)
    t = (np.arange(5000) + 0.5) * dt
    theta = np.full_like(t, math.radians(10.3))
    theta[0] = 0.0
    for a in (0.2, 0.35):
        w = (t >= a) & (t < a + 0.1)
        theta[w] += math.radians(0.93) * np.sin(math.pi * (t[w] - a) / 0.1)
    m = metrics.tracking_metrics(t, theta, np.full_like(t, target), kind="setpoint", step_rad=target,
                                 disturbance=[(0.2, 0.25, 3.0), (0.35, 0.4, -3.0)])
    assert m["disturbance_peak_deg"] == pytest.approx(0.93, rel=1e-3)
    assert m["disturbance_unsettled_windows"] == 2.0
    assert claims.holds("disturbance", m) is False


def test_a_sine_of_fewer_than_ten_periods_does_not_test_the_10_hz_claim():
    # the maximum over 4 periods: too short a record to judge the claim on
    assert claims.holds("sine_10hz", sine(2.0, periods=4.0)) is None
    assert claims.figure("sine_10hz", sine(2.0, periods=4.0)) is None
    assert claims.holds("sine_10hz", sine(2.0, periods=None)) is None


def test_a_gain_set_that_leaves_one_window_unsettled_does_not_pass():
    """The gamed case, from a trajectory through the metrics: the flap steps to 14.3 deg
    and settles, the first window moves it 0.49 deg; then the loop swings (2.29 deg
    amplitude, far outside the 2 % band) from 0.3 s, so the second window starts
    unsettled and its peak is over 1 deg.  Judging only the windows that start settled
    would say 0.49 deg: the claim holds.  It must not."""
    dt, target = 1e-4, math.radians(14.3)
    t = (np.arange(5000) + 0.5) * dt                    # no sample on a window's edge
    theta = np.full_like(t, target)
    theta[0] = 0.0                                      # the step (its 2 % band: 0.29 deg)
    first = (t >= 0.2) & (t < 0.3)
    theta[first] += math.radians(0.49) * np.sin(math.pi * (t[first] - 0.2) / 0.1)
    swing = t >= 0.3
    theta[swing] += math.radians(2.29) * np.sin(2 * math.pi * (t[swing] - 0.3) / 0.2)
    windows = [(0.2, 0.25, 3.0), (0.35, 0.4, -3.0)]
    m = metrics.tracking_metrics(t, theta, np.full_like(t, target), kind="setpoint",
                                 step_rad=target, disturbance=windows)
    first_w, second_w = m["disturbance_peaks"]
    assert first_w["settled_before"] and first_w["peak_deg"] == pytest.approx(0.49, rel=1e-3)
    assert not second_w["settled_before"] and second_w["peak_deg"] > 1.0
    assert m["disturbance_unsettled_windows"] == 1.0
    assert m["disturbance_peak_deg"] == second_w["peak_deg"]
    assert claims.holds("disturbance", m) is False
    # the same run with the second window removed passes: the claim reads every window
    m1 = metrics.tracking_metrics(t, theta, np.full_like(t, target), kind="setpoint",
                                  step_rad=target, disturbance=windows[:1])
    assert claims.holds("disturbance", m1) is True


def test_badness_is_zero_when_every_target_is_met_and_logarithmic_beyond():
    assert claims.badness(step(0.05, 5.0, 0.1)) == 0.0
    assert claims.badness(step(0.2, 5.0, 0.1)) == pytest.approx(math.log(2.0))
    assert claims.badness(step(None, 20.0, 0.1)) == pytest.approx(math.log(10.0) + math.log(2.0))
    assert claims.badness({"scenario": "sine", "tracking_error_rms_pct": 30.0}) == \
        pytest.approx(math.log(10.0))
