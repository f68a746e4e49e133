"""The paper's claims as checks on a run's figures, and the per-run badness a tuning
minimises.  One definition, used by the gain tuning (scripts/tune_family.py), the map of
where the claims hold (scripts/claims_map.py) and the docs.

Claims (section IV of the paper, read in docs/model.md):

- ``settling``: a set-point without disturbance settles (2 % band, and stays) in < 100 ms;
- ``disturbance``: a +/-3 N window hitting a settled flap moves it by < 1 deg;
- ``sine_10hz``: 10 Hz tracking error below 3 % of the amplitude (the maximum after the
  transient; the rms is reported beside it).

``ratios`` divides each applicable figure by its target (1 or less: the target is met);
a figure that does not exist for the run (a loop that never settles, no window found the
flap settled) counts as ``MISSING_RATIO`` times its target.  ``badness`` is the sum of
``log(max(ratio, 1))`` over the run's ratios: 0 when every target is met, growing with
the logarithm of the shortfall, so that no single unreachable target (10 Hz on a wide
hysteresis) swamps the others in a family's mean.
"""
from __future__ import annotations

import math

SETTLING_MAX_S = 0.100
DISTURBANCE_MAX_DEG = 1.0
SINE_ERROR_MAX_PCT = 3.0
OVERSHOOT_MAX_PCT = 10.0          # the acceptance of issue 13 for the 5 and 10 deg set-points
SSE_MAX_DEG = 0.5                 # "small steady-state error": below 0.5 deg
MISSING_RATIO = 10.0


def holds(claim: str, m: dict) -> bool | None:
    """Whether one claim holds on a run's figures (None: the run does not test it)."""
    if claim == "settling":
        if m.get("scenario") != "setpoint" or m.get("disturbance_peaks"):
            return None
        s = m.get("settling_time_s")
        return s is not None and s < SETTLING_MAX_S
    if claim == "disturbance":
        if not m.get("disturbance_peaks"):
            return None
        p = m.get("disturbance_peak_deg")
        return p is not None and p < DISTURBANCE_MAX_DEG
    if claim == "sine_10hz":
        if m.get("scenario") != "sine":
            return None
        e = m.get("tracking_error_max_pct")
        return e is not None and e < SINE_ERROR_MAX_PCT
    raise ValueError(f"unknown claim {claim!r}; claims: settling, disturbance, sine_10hz")


def _ratio(value, target: float) -> float:
    return MISSING_RATIO if value is None else value / target


def ratios(m: dict) -> dict:
    """Each applicable figure over its target."""
    if m.get("scenario") == "sine":
        return {"tracking_error_rms_pct": _ratio(m.get("tracking_error_rms_pct"), SINE_ERROR_MAX_PCT)}
    if m.get("disturbance_peaks"):
        return {"disturbance_peak_deg": _ratio(m.get("disturbance_peak_deg"), DISTURBANCE_MAX_DEG)}
    return {"settling_time_s": _ratio(m.get("settling_time_s"), SETTLING_MAX_S),
            "overshoot_pct": _ratio(m.get("overshoot_pct"), OVERSHOOT_MAX_PCT),
            "steady_state_error_deg": _ratio(m.get("steady_state_error_deg"), SSE_MAX_DEG)}


def badness(m: dict) -> float:
    return sum(math.log(max(r, 1.0)) for r in ratios(m).values())
