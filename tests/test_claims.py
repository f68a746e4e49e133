"""The paper's claims as checks on figures (hil/measure/claims.py)."""
import math

import pytest

from hil.measure import claims


def step(settle=0.05, os=5.0, sse=0.1, peaks=None, peak=None):
    return {"scenario": "setpoint", "settling_time_s": settle, "overshoot_pct": os,
            "steady_state_error_deg": sse, "disturbance_peaks": peaks, "disturbance_peak_deg": peak}


def test_each_claim_applies_to_its_own_scenario_only():
    assert claims.holds("settling", step(0.09)) is True
    assert claims.holds("settling", step(0.11)) is False
    assert claims.holds("settling", step(None)) is False               # never settles
    assert claims.holds("settling", step(peaks=[{}], peak=0.5)) is None  # a disturbance run
    assert claims.holds("disturbance", step(peaks=[{}], peak=0.9)) is True
    assert claims.holds("disturbance", step(peaks=[{}], peak=None)) is False  # no settled window
    assert claims.holds("disturbance", step()) is None
    sine = {"scenario": "sine", "tracking_error_max_pct": 2.9}
    assert claims.holds("sine_10hz", sine) is True and claims.holds("settling", sine) is None
    with pytest.raises(ValueError):
        claims.holds("speed", sine)


def test_badness_is_zero_when_every_target_is_met_and_logarithmic_beyond():
    assert claims.badness(step(0.05, 5.0, 0.1)) == 0.0
    assert claims.badness(step(0.2, 5.0, 0.1)) == pytest.approx(math.log(2.0))
    assert claims.badness(step(None, 20.0, 0.1)) == pytest.approx(math.log(10.0) + math.log(2.0))
    assert claims.badness({"scenario": "sine", "tracking_error_rms_pct": 30.0}) == \
        pytest.approx(math.log(10.0))
