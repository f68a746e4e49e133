"""Figures of a run, by their standard definitions, computed from its time series.

The same names everywhere (``sma-hil sim --json``, ``sma-hil run --json``, campaigns,
acceptance bounds).  Angles in the series are rad; figures carry their unit in their
name.  A figure that does not apply to the scenario, or does not exist for this run (a
loop that never settles has no settling time), is None (JSON null).

Set-point (a step from the flap's start angle theta_0 to the target r at t = 0; the
step size is |r - theta_0|, the target is the reference, not the last sample):

- ``rise_time_s``: first time theta reaches 90 % of the step minus the first time it
  reaches 10 % (the 10-90 % rise time of python-control's ``step_info``).
- ``settling_time_s``: the time after which |theta - r| stays within 2 % of the step
  until the end of the record (``step_info``'s SettlingTime with threshold 0.02).  None
  when the last sample is outside the band: the loop has not settled in this record.
- ``overshoot_pct``: the largest excursion beyond the target, in % of the step (0 if none).
- ``steady_state_error_deg``: mean |theta - r| over the last 20 % of the record.
- disturbance windows ``[start_s, end_s, force_N]``: ``disturbance_peaks`` lists, per
  window, the largest |theta - theta_before| from the window's start until one window
  length after its end (the rebound counts; never past the next window's start), where
  theta_before is the mean angle over the 5 ms before the window; ``settled_before`` says
  whether theta was inside the 2 % band over those 5 ms.  ``disturbance_peak_deg`` is the
  largest peak of every window, settled or not (None only when no window lies in the
  record), and ``disturbance_unsettled_windows`` counts the windows that did not start
  from a settled flap.  A window that hits a flap still moving measures its motion with
  the disturbance's, so its peak is no rejection figure, but it is not left out: leaving
  out the windows that start unsettled would let a loop pass by never settling before
  one (a gain search finds that).  Place the windows after the settling to measure
  rejection alone, and read the count.

Holding (set-point scenarios): ``hold_peak_to_peak_deg``, max - min of theta over the
record's last ``HOLD_WINDOW_S`` (1 s): a limit cycle that outlives the transient shows
here (a few encoder counts at most for a flap that holds).  None for a record shorter
than that.

Sine (reference offset + A sin(2 pi f t)): after a transient of max(1/f, 50 ms),
``tracking_error_max_pct`` and ``tracking_error_rms_pct`` of |theta - theta_d| in % of A;
``sine_periods``: how many whole periods that is (the maximum over few periods is a
lucky draw more easily: the paper's claim is judged over at least 10,
hil/measure/claims.py); ``amplitude_ratio`` and ``phase_lag_deg`` of theta's component at
f (least-squares fit of c + a sin + b cos over the whole periods after the transient)
against the reference's.
"""
from __future__ import annotations

import math

import numpy as np

SETTLING_BAND = 0.02          # of the step
RISE_LIMITS = (0.1, 0.9)
SSE_TAIL = 0.2                # last fraction of the record
PRE_WINDOW_S = 0.005          # the settled value before a disturbance window
SINE_TRANSIENT_MIN_S = 0.05
HOLD_WINDOW_S = 1.0           # the last second: what a flap that holds does

#: the figures an ``[acceptance]`` table may bound (``<name>_max`` / ``<name>_min``)
SCALARS = ("rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error_deg",
           "disturbance_peak_deg", "disturbance_unsettled_windows", "tracking_error_max_pct",
           "tracking_error_rms_pct", "sine_periods", "amplitude_ratio", "phase_lag_deg",
           "max_wire_temp_K", "energy_J", "hold_peak_to_peak_deg")


def _first(mask: np.ndarray):
    i = np.flatnonzero(mask)
    return int(i[0]) if i.size else None


def step_figures(t, theta, target_rad: float) -> dict:
    """Rise, settling, overshoot and steady-state error of a step to ``target_rad``."""
    out = {"rise_time_s": None, "settling_time_s": None, "overshoot_pct": None,
           "steady_state_error_deg": None}
    if len(t) == 0:
        return out
    err = np.abs(theta - target_rad)
    tail = err[int(len(err) * (1 - SSE_TAIL)):] if len(err) >= 5 else err
    out["steady_state_error_deg"] = float(np.degrees(tail.mean()))
    step = target_rad - theta[0]
    if step == 0.0:
        return out
    frac = (theta - theta[0]) / step           # 0 at the start, 1 at the target
    i10, i90 = _first(frac >= RISE_LIMITS[0]), _first(frac >= RISE_LIMITS[1])
    if i10 is not None and i90 is not None:
        out["rise_time_s"] = float(t[i90] - t[i10])
    outside = np.flatnonzero(err > SETTLING_BAND * abs(step))
    if not outside.size:
        out["settling_time_s"] = float(t[0])
    elif outside[-1] < len(t) - 1:
        out["settling_time_s"] = float(t[outside[-1] + 1])
    out["overshoot_pct"] = float(max(0.0, (frac.max() - 1.0)) * 100.0)
    return out


def disturbance_figures(t, theta, target_rad: float, step_rad: float, windows) -> list[dict]:
    """One entry per window (see the module docstring)."""
    out = []
    band = SETTLING_BAND * abs(step_rad) if step_rad else 0.0
    starts = sorted(a for a, _b, _f in windows)
    for a, b, f in windows:
        later = [s for s in starts if s > a]
        end = min(b + (b - a), later[0] if later else math.inf)
        pre = (t >= a - PRE_WINDOW_S) & (t < a)
        win = (t >= a) & (t < end)
        row = {"start_s": a, "end_s": b, "force_N": f, "peak_deg": None, "settled_before": False}
        if pre.any() and win.any():
            before = float(theta[pre].mean())
            row["peak_deg"] = float(np.degrees(np.abs(theta[win] - before).max()))
            row["settled_before"] = bool(np.all(np.abs(theta[pre] - target_rad) <= band))
        out.append(row)
    return out


def hold_peak_to_peak_deg(t, theta) -> float | None:
    """max - min of theta over the last HOLD_WINDOW_S of the record, deg (None: shorter)."""
    if len(t) < 2 or t[-1] - t[0] < HOLD_WINDOW_S:
        return None
    tail = theta[t >= t[-1] - HOLD_WINDOW_S]
    return float(np.degrees(tail.max() - tail.min()))


def sine_figures(t, theta, theta_d, amplitude_rad: float, freq_Hz: float) -> dict:
    out = {"tracking_error_max_pct": None, "tracking_error_rms_pct": None, "sine_periods": None,
           "amplitude_ratio": None, "phase_lag_deg": None}
    if len(t) < 2 or not (amplitude_rad > 0 and freq_Hz > 0):
        return out
    t0 = t[0] + max(1.0 / freq_Hz, SINE_TRANSIENT_MIN_S)
    keep = t >= t0
    if keep.sum() < 2:
        return out
    e = np.abs(theta[keep] - theta_d[keep]) / amplitude_rad * 100.0
    out["tracking_error_max_pct"] = float(e.max())
    out["tracking_error_rms_pct"] = float(np.sqrt(np.mean(e ** 2)))
    # whole periods after the transient (a hair of float slack: 1.1 s at 10 Hz is 10)
    periods = math.floor((t[-1] - t0) * freq_Hz + 1e-9)
    out["sine_periods"] = float(periods)
    if periods >= 1:
        w = (t >= t0) & (t < t0 + periods / freq_Hz)
        amp_y, ph_y = _component(t[w], theta[w], freq_Hz)
        amp_r, ph_r = _component(t[w], theta_d[w], freq_Hz)
        out["amplitude_ratio"] = amp_y / amp_r
        out["phase_lag_deg"] = float((math.degrees(ph_r - ph_y) + 180.0) % 360.0 - 180.0)
    return out


def _component(t, y, freq_Hz):
    """Amplitude and phase of y's component at freq_Hz: y ~ c + a sin(wt) + b cos(wt)."""
    w = 2 * math.pi * freq_Hz
    basis = np.column_stack((np.ones_like(t), np.sin(w * t), np.cos(w * t)))
    (_c, a, b), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return float(math.hypot(a, b)), float(math.atan2(b, a))


def tracking_metrics(t, theta, theta_d, *, kind: str, step_rad: float = 0.0,
                     freq_Hz: float = 0.0, amplitude_rad: float = 0.0,
                     disturbance=()) -> dict:
    """Every tracking figure of one run (the names of :data:`SCALARS` and lists)."""
    t, theta, theta_d = (np.asarray(x, dtype=float) for x in (t, theta, theta_d))
    out = {"scenario": kind, **step_figures(t[:0], theta[:0], 0.0),
           "disturbance_peak_deg": None, "disturbance_unsettled_windows": None,
           "disturbance_peaks": None, "hold_peak_to_peak_deg": None,
           **sine_figures(t[:0], theta[:0], theta_d[:0], 0.0, 0.0)}
    if len(t) == 0:                 # the loop never ran (stopped before the first step)
        return out
    if kind == "setpoint":
        out.update(step_figures(t, theta, step_rad))
        out["hold_peak_to_peak_deg"] = hold_peak_to_peak_deg(t, theta)
        if disturbance:
            rows = disturbance_figures(t, theta, step_rad, step_rad - theta[0], disturbance)
            out["disturbance_peaks"] = rows
            peaks = [r["peak_deg"] for r in rows if r["peak_deg"] is not None]
            out["disturbance_peak_deg"] = max(peaks) if peaks else None
            out["disturbance_unsettled_windows"] = float(sum(not r["settled_before"] for r in rows))
    elif kind == "sine":
        out.update(sine_figures(t, theta, theta_d, amplitude_rad, freq_Hz))
    return out
