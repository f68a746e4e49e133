"""Figures of a run, computed from its time series (the same names everywhere:
``sma-hil sim --json``, ``sma-hil run --json``).  Angles in the series are rad;
figures carry their unit in their name.  A figure that does not apply to the
scenario is None (JSON null).
"""
from __future__ import annotations

import math

import numpy as np


def tracking_metrics(t, theta, theta_d, *, kind: str, step_rad: float = 0.0,
                     freq_Hz: float = 0.0, amplitude_rad: float = 0.0,
                     disturbance=()) -> dict:
    t, theta, theta_d = np.asarray(t), np.asarray(theta), np.asarray(theta_d)
    err = np.abs(theta - theta_d)
    n = len(t)
    out = {"scenario": kind, "response_time_s": None, "overshoot_pct": None,
           "disturbance_peak_deviation_deg": None, "tracking_error_max_pct": None,
           "tracking_error_rms_pct": None}
    if n == 0:                      # the loop never ran (stopped before the first step)
        out.update(steady_state_error_deg=None, disturbance_peak_by_window_deg=None)
        return out
    tail = err[int(n * 0.8):] if n >= 5 else err
    out["steady_state_error_deg"] = float(np.degrees(tail.mean())) if len(tail) else None
    start = 0.0
    if kind == "setpoint" and step_rad != 0.0:
        inside = np.nonzero(err <= 0.05 * abs(step_rad))[0]
        if len(inside):
            out["response_time_s"] = float(t[inside[0]])
            start = float(t[inside[0]])
        peak = np.max((theta - theta_d) * math.copysign(1.0, step_rad))
        out["overshoot_pct"] = float(max(0.0, peak) / abs(step_rad) * 100.0)
    out["disturbance_peak_by_window_deg"] = None
    if kind == "setpoint" and disturbance and out["response_time_s"] is not None:
        peaks = []
        for a, b, _f in disturbance:
            w = (t >= a) & (t < b) & (t >= start)
            peaks.append(float(np.degrees(err[w].max())) if w.any() else None)
        out["disturbance_peak_by_window_deg"] = peaks
        if any(p is not None for p in peaks):
            out["disturbance_peak_deviation_deg"] = max(p for p in peaks if p is not None)
    if kind == "sine" and freq_Hz > 0 and amplitude_rad > 0:
        two = 2.0 / freq_Hz
        mask = t >= t[-1] - two
        if t[-1] - t[0] >= two:
            e = err[mask] / abs(amplitude_rad) * 100.0
            out["tracking_error_max_pct"] = float(e.max())
            out["tracking_error_rms_pct"] = float(np.sqrt(np.mean(e ** 2)))
    return out
