"""The paper's claims as checks on a run's figures, and the per-run badness a tuning
minimises.  One definition, used by the gain tuning (scripts/tune_family.py), the map of
where the claims hold (scripts/claims_map.py) and the docs.

Claims (section IV of the paper, read in docs/model.md):

- ``settling``: a set-point without disturbance settles (2 % band, and stays) in < 100 ms;
- ``disturbance``: every +/-3 N window hits a flap settled on its set-point and moves
  it by < 1 deg (``disturbance_peak_deg``: the largest over every window).  A run with a
  window that started unsettled (``disturbance_unsettled_windows`` > 0), or outside the
  record, does not hold: a loop cannot pass by leaving a window unsettled, nor by
  resting off its set-point where the wires answer a force more easily (a gain search
  finds both);
- ``sine_10hz``: 10 Hz tracking error below 3 % of the amplitude: the maximum after the
  transient, over at least ``SINE_MIN_PERIODS`` whole periods (fewer: the run does not
  test the claim; the rms is reported beside it).

``figure`` is the number a claim is judged on, what a search for a claim minimises.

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
OVERSHOOT_MAX_PCT = 10.0          # the tuned gains' acceptance for the 5 and 10 deg set-points
SSE_MAX_DEG = 0.5                 # "small steady-state error": below 0.5 deg
# the maximum over a few periods of a gain set searched on them is a lucky draw of the
# loop's cycle-to-cycle spread: the claim is judged over 10 periods at least
SINE_MIN_PERIODS = 10
MISSING_RATIO = 10.0
#: the figure each claim is judged on, and its threshold (the claim: figure < threshold)
FIGURE = {"settling": "settling_time_s", "disturbance": "disturbance_peak_deg",
          "sine_10hz": "tracking_error_max_pct"}
THRESHOLD = {"settling": SETTLING_MAX_S, "disturbance": DISTURBANCE_MAX_DEG,
             "sine_10hz": SINE_ERROR_MAX_PCT}


def applies(claim: str, m: dict) -> bool:
    """Whether a run's scenario tests ``claim`` (see ``holds``)."""
    if claim == "settling":
        return m.get("scenario") == "setpoint" and not m.get("disturbance_peaks")
    if claim == "disturbance":
        return (bool(m.get("disturbance_peaks"))
                or m.get("disturbance_unsettled_windows") is not None)
    if claim == "sine_10hz":
        return (m.get("scenario") == "sine" and m.get("sine_periods") is not None
                and m["sine_periods"] >= SINE_MIN_PERIODS)
    raise ValueError(f"unknown claim {claim!r}; claims: {', '.join(FIGURE)}")


def figure(claim: str, m: dict) -> float | None:
    """The figure ``claim`` is judged on (None: the run does not test it, or has no such
    figure: a loop that never settles; a disturbance window that did not start from the
    settled flap or lies outside the record, which ``disturbance_unsettled_windows``
    counts)."""
    if not applies(claim, m):
        return None
    if claim == "disturbance" and m.get("disturbance_unsettled_windows") != 0:
        return None
    v = m.get(FIGURE[claim])
    return None if v is None else float(v)


def holds(claim: str, m: dict) -> bool | None:
    """Whether one claim holds on a run's figures (None: the run does not test it)."""
    if not applies(claim, m):
        return None
    v = figure(claim, m)
    return v is not None and v < THRESHOLD[claim]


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
