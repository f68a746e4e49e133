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

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from hil.bench import build, checks
from hil.bench.config import BenchConfig
from hil.measure.metrics import tracking_metrics
from hil.measure.series import DEFAULT_CAPACITY, SeriesBuffer
from hil.physics import aero
from hil.physics.jit import py
from hil.physics.plant import Plant
from hil.runtime import closed_loop as cl

BLOCK_TICKS = 1 << 14        # ticks per compiled call (the encoder's noise drawn per block)

COLUMNS = cl.COLUMNS              # the series' columns before the law's telemetry


@dataclass
class SimResult:
    series: dict
    metrics: dict
    law_design: build.LawDesign


def delay_substeps(cfg: BenchConfig) -> int:
    """``sim.actuation_delay_s`` as a whole number of plant steps (any number of
    controller periods: the loop queues the commands in flight; ``checks.check_offline``)."""
    return int(round(cfg.sim.actuation_delay_s / cfg.sim.plant_dt_s))


def rig_of(cfg: BenchConfig) -> BenchConfig:
    """The simulated rig: the bench, with the ``sim.rig_*_factor`` mismatches applied to
    the plant's cooling rate and spring and to the heater's power per unit duty.  The
    firmware is built from the bench itself, so it is designed and supervised for the
    rig as the bench states it, and meets one that is off (the bench itself when every
    factor is 1)."""
    s = cfg.sim
    if (s.rig_cooling_rate_factor, s.rig_stiffness_factor, s.rig_power_factor) == (1.0, 1.0, 1.0):
        return cfg
    th, pl, ht = cfg.thermal, cfg.plant, cfg.heater
    return dataclasses.replace(
        cfg,
        thermal=dataclasses.replace(th, cooling_rate_per_s=th.cooling_rate_per_s
                                    * s.rig_cooling_rate_factor),
        plant=dataclasses.replace(pl, stiffness_N_per_m=pl.stiffness_N_per_m
                                  * s.rig_stiffness_factor),
        heater=dataclasses.replace(ht, max_power_W=ht.max_power_W * s.rig_power_factor))


def simulate(cfg: BenchConfig, duration_s: float | None = None,
             series_capacity: int = DEFAULT_CAPACITY) -> SimResult:
    checks.check_offline(cfg)
    b = build.law_design(cfg)
    rig = rig_of(cfg)
    plant = build.plant(rig)
    fw = build.firmware(cfg, b)
    fw.arm()
    dt = build.controller_dt(cfg)
    enc = build.encoder(cfg, dt)
    n_sub = build.plant_substeps(cfg)
    n_delay = delay_substeps(cfg)
    duration = cfg.scenario.duration_s if duration_s is None else duration_s
    n = int(round(duration / dt)) + 1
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
    meta, windows = buf.counters(), aero.table(cfg.scenario.disturbance)
    args = (dt, n_sub, n_delay, rig.heater.max_power_W)     # the rig's watts per unit duty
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
    metrics = figures(cfg, b, s, n * dt, buf.stride * dt, wall)
    # the same per CPU second of this thread: what the loop costs, whatever else ran
    # meanwhile (a 0.3 s run takes ~0.4 ms: one preemption on a loaded machine is more)
    metrics["cpu_time_factor"] = n * dt / cpu if cpu > 0 else None
    metrics["series_stride"] = buf.stride
    metrics["compiled_loop"] = compiled
    metrics["supervisor_state"] = fw.state
    metrics["supervisor_fault"] = fw.fault
    metrics["supervisor_first_fault"] = fw.first_fault
    return SimResult(s, metrics, b)


def figures(cfg: BenchConfig, b: build.LawDesign, s: dict, sim_time: float, row_dt: float,
            wall_s: float) -> dict:
    sc = cfg.scenario
    m = tracking_metrics(s["t_s"], s["theta_rad"], s["theta_d_rad"], kind=sc.kind,
                         step_rad=math.radians(sc.setpoint_deg), freq_Hz=sc.freq_Hz,
                         amplitude_rad=math.radians(sc.amplitude_deg), disturbance=sc.disturbance)
    ub = None if b.design is None else b.design.ultimate_bound
    m.update({
        "sim_time_s": sim_time,
        "wall_time_s": wall_s,
        "real_time_factor": sim_time / wall_s if wall_s > 0 else None,
        "max_wire_temp_K": float(max(s["temp_pos_K"].max(), s["temp_neg_K"].max())),
        "temp_limit_K": cfg.thermal.temp_limit_K,
        "ultimate_bound": ub if ub is not None and math.isfinite(ub) else None,
        "energy_J": float((s["power_pos_W"].sum() + s["power_neg_W"].sum()) * row_dt),
        "both_wires_driven_ticks": int(np.count_nonzero((s["duty_pos"] > 0) & (s["duty_neg"] > 0))),
    })
    return m
