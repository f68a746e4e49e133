"""Offline closed loop: the firmware against the plant, as fast as it goes.

Each controller tick: the encoder samples the plant, the firmware updates (the law on
the sample, then the supervisor that alone sets the duties), and the plant runs its fixed
sub-steps with the duties held (a zero-order hold at the controller's rate, as on a
bench) and the disturbance held over the tick; with ``sim.actuation_delay_s`` > 0 each
tick's duties apply that long after the tick, as a rig applies a command when it
arrives: the previous duties stay on until then, and a delay longer than the period
keeps the commands in flight in a queue (any loop rate with any delay).  Series live in
fixed memory (``hil.measure.series``: any duration; long runs are decimated by the
stated rule); nothing is logged per tick.  The rig's temperature
sensors are read every tick, so the supervisor always has a measurement; the sample is
always fresh (no bus).

The ticks are ``hil.runtime.closed_loop.run_ticks``: compiled, in blocks of
``BLOCK_TICKS``, for the paper's law on the KP pulley plant; the same function as Python
for any other law or plant (``SimResult.metrics["compiled_loop"]`` says which ran).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.measure.metrics import tracking_metrics
from hil.measure.series import DEFAULT_CAPACITY, SeriesBuffer
from hil.physics import aero
from hil.physics.jit import py
from hil.physics.plant import Plant
from hil.runtime import closed_loop as cl

BLOCK_TICKS = 1 << 14        # ticks per compiled call (the encoder's noise drawn per block)

COLUMNS = cl.COLUMNS              # the series' columns before the law's telemetry


@dataclass(frozen=True)
class OfflineParts:
    """What the offline loop runs, assembled from a bench (``hil.bench.assembly``)."""
    firmware: Any                 # firmware_model.firmware.Firmware, booted
    plant: Any                    # the simulated rig's plant (docs/api.md)
    encoder: Any                  # hil.physics.sensor.Encoder, sampling every tick
    dt_s: float                   # the controller's period
    plant_substeps: int           # plant steps per period
    delay_substeps: int           # plant steps before a tick's duties apply
    p_max_W: float                # the simulated heaters' power at duty 1
    scenario: Any                 # the bench's [scenario]: what the figures judge
    duration_s: float
    temp_limit_K: float
    law_design: Any               # hil.bench.build.LawDesign: its ultimate bound, if any


@dataclass
class SimResult:
    series: dict
    metrics: dict
    law_design: Any


def simulate(parts: OfflineParts, series_capacity: int = DEFAULT_CAPACITY) -> SimResult:
    fw, plant, enc = parts.firmware, parts.plant, parts.encoder
    fw.arm()
    dt, n_sub, n_delay = parts.dt_s, parts.plant_substeps, parts.delay_substeps
    n = int(round(parts.duration_s / dt)) + 1
    # no more rows than the run has ticks (even, as the buffer needs): the same series,
    # without touching 16.8 MB of pages for a 0.3 s run (most of a campaign sample's cost
    # beside the loop when two workers share the memory bus)
    buf = SeriesBuffer(COLUMNS + fw.telemetry_columns(), min(series_capacity, max(2, n + n % 2)))
    compiled = (fw.compiled_tick is cl.FIRMWARE_TICK and type(plant) is Plant
                and cl.run_ticks is not py(cl.run_ticks))
    tele = fw.telemetry_index
    run, fw_arg, plant_arg = ((cl.run_ticks, fw.arrays(), plant.arrays()) if compiled
                              else (py(cl.run_ticks), fw, plant))
    out = np.zeros(cl.OUT_TELEMETRY + len(fw.telemetry_columns()))
    held = np.zeros((cl.delay_slots(n_delay, n_sub), 2))     # the commands in flight
    meta, windows = buf.counters(), aero.table(parts.scenario.disturbance)
    args = (dt, n_sub, n_delay, parts.p_max_W)              # the rig's watts per unit duty
    tail = (enc.e, fw_arg, plant_arg, out, tele, held, buf.rows, meta)
    plant.advance(0.0, 0.0, 0.0, 0)      # compiled code loads before the timed loop
    run(0, 0, *args, enc.draw(0), windows, *tail)
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    for k0 in range(0, n, BLOCK_TICKS):
        m = min(BLOCK_TICKS, n - k0)
        run(k0, m, *args, enc.draw(m), windows, *tail)
    wall, cpu = time.perf_counter() - wall0, time.thread_time() - cpu0
    buf.set_counters(meta)
    s = buf.as_dict()
    metrics = figures(parts, s, n * dt, buf.stride * dt, wall)
    # the same per CPU second of this thread: what the loop costs, whatever else ran
    # meanwhile (a 0.3 s run takes ~0.4 ms: one preemption on a loaded machine is more)
    metrics["cpu_time_factor"] = n * dt / cpu if cpu > 0 else None
    metrics["series_stride"] = buf.stride
    metrics["compiled_loop"] = compiled
    metrics["supervisor_state"] = fw.state
    metrics["supervisor_fault"] = fw.fault
    metrics["supervisor_first_fault"] = fw.first_fault
    return SimResult(s, metrics, parts.law_design)


def figures(parts: OfflineParts, s: dict, sim_time: float, row_dt: float,
            wall_s: float) -> dict:
    sc, b = parts.scenario, parts.law_design
    m = tracking_metrics(s["t_s"], s["theta_rad"], s["theta_d_rad"], kind=sc.kind,
                         step_rad=math.radians(sc.setpoint_deg), freq_Hz=sc.freq_Hz,
                         amplitude_rad=math.radians(sc.amplitude_deg), disturbance=sc.disturbance)
    ub = None if b.design is None else b.design.ultimate_bound
    m.update({
        "sim_time_s": sim_time,
        "wall_time_s": wall_s,
        "real_time_factor": sim_time / wall_s if wall_s > 0 else None,
        "max_wire_temp_K": float(max(s["temp_pos_K"].max(), s["temp_neg_K"].max())),
        "temp_limit_K": parts.temp_limit_K,
        "ultimate_bound": ub if ub is not None and math.isfinite(ub) else None,
        "energy_J": float((s["power_pos_W"].sum() + s["power_neg_W"].sum()) * row_dt),
        "both_wires_driven_ticks": int(np.count_nonzero((s["duty_pos"] > 0) & (s["duty_neg"] > 0))),
    })
    return m
