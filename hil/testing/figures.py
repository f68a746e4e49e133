"""A bench's figures from what its monitor observed on the bus: the figures of
``hil.measure.metrics`` (the names ``sma-hil run --json`` uses) over the EncoderReport
angles, plus what the bus shows beyond them.

Time origin: the rig's scenario start, seen from the bus as the first HeaterCommand after
a ControllerStatus ARMED (the first command the rig applies: its disturbance and its
injected faults count from there).  The step starts from the first angle after it.  The
reference is the bench file's scenario (the set-point; offset + A sin(2 pi f t)); a
controller that follows another reference (an outer loop's Reference frames) is measured
against the file's.

Beyond the tracking figures: ``max_wire_temp_K`` from RigStatus (measured temperatures
only), ``latency_us``: report sent -> command received as the virtual rig measures it
(its own clock; in lock-step the modelled transport, 200 us; None with an external rig:
a monitor's receive times cannot order two senders' frames to the microsecond), frame
counts and frames the monitor rejected.  ``energy_J`` is None: delivered power is not on
the bus.
"""
from __future__ import annotations

import math

import numpy as np

from hil.measure.metrics import tracking_metrics

#: the signals ``metrics()`` reads (the angle series and the temperatures)
FROM_SIGNALS = ("EncoderReport.angle", "RigStatus.temp_pos", "RigStatus.temp_neg")


def reference_rad(cfg, t_s: np.ndarray) -> np.ndarray:
    sc = cfg.scenario
    if sc.kind == "setpoint":
        return np.full_like(t_s, math.radians(sc.setpoint_deg))
    return (math.radians(sc.offset_deg)
            + math.radians(sc.amplitude_deg) * np.sin(2.0 * math.pi * sc.freq_Hz * t_s))


def observed_metrics(store, cfg, mode: str, latency_us: dict | None) -> dict:
    t, angle, stride = store.angle_series()
    t0 = store.scenario_t0
    keep = t >= t0 if t0 is not None else np.zeros(len(t), dtype=bool)
    ts, theta = t[keep] - (t0 or 0.0), angle[keep]
    sc = cfg.scenario
    m = tracking_metrics(ts, theta, reference_rad(cfg, ts), kind=sc.kind,
                         step_rad=math.radians(sc.setpoint_deg), freq_Hz=sc.freq_Hz,
                         amplitude_rad=math.radians(sc.amplitude_deg),
                         disturbance=sc.disturbance)
    m.update({
        "max_wire_temp_K": store.max_temp_K,
        "energy_J": None,
        "scenario_start_s": t0,
        "observed_s": float(ts[-1]) if len(ts) else 0.0,
        "series_stride": stride,
        "latency_us": latency_us,
        "frames": store.frame_counts(),
        "mode": mode,
    })
    return m
