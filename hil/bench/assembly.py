"""The composition root: every part of a bench assembled once, from its validated
configuration, and handed down ready.

Nothing below this module reads a bench's configuration: the nodes (``hil.nodes``), the
loops and the session runner (``hil.runtime``) and the offline loop take the parts made
here (the firmware, the rig MCU's logic with its limits, the simulated hardware, the
protocol, the send port of a bus, the real-time settings).  The commands (``hil.app``,
the console, the pytest plugin) load the bench, check it for what will run
(``hil.bench.checks``) and ask this module for the parts.

The pieces the parts are made of (the plant, the encoder, the reference, the supervisor,
the law's design) are ``hil.bench.build``'s.
"""
from __future__ import annotations

import dataclasses

from drivers.transports.bus import frame_sender
from hil.bench import build, checks
from hil.bench.config import BenchConfig
from hil.measure.series import DEFAULT_CAPACITY
from hil.nodes.base import SEND_TIMEOUT_S
from hil.nodes.controller import ControllerNode, ControllerParts
from hil.nodes.rig import RigNode, RigParts
from hil.nodes.rig_hw import SimulatedRig
from hil.nodes.rig_mcu import RigLimits, RigMcu
from hil.runtime import offline
from hil.runtime.clock import MonotonicClock
from hil.runtime.lockstep import LockstepSession, NoController
from hil.runtime.rtsetup import RealtimeRequest


def send_port(bus):
    """A node's way onto ``bus``: ``send(frame_id, data)`` (the bus stays the session's)."""
    return frame_sender(bus, SEND_TIMEOUT_S)


# -- the controller bridge ------------------------------------------------------------------
def controller_parts(cfg: BenchConfig) -> ControllerParts:
    return ControllerParts(
        firmware=build.firmware(cfg, build.law_design(cfg)), rate_Hz=cfg.controller.rate_Hz,
        counter_tolerance=cfg.runner.counter_tolerance,
        rig_status_timeout_s=cfg.safety.rig_status_timeout_s,
        reference_from_bus=cfg.reference.source == "bus", law=cfg.controller.law)


def controller_node(cfg: BenchConfig, protocol, send, series_capacity: int = DEFAULT_CAPACITY,
                    trace=None, compiled_frames: bool = True, node=ControllerNode):
    """The bridge of this bench, sending through ``send`` (``node``: the class, for a
    measurement's subclass)."""
    return node(controller_parts(cfg), protocol, send, series_capacity, trace=trace,
                compiled_frames=compiled_frames)


# -- the virtual rig ------------------------------------------------------------------------
def rig_limits(cfg: BenchConfig) -> RigLimits:
    r = cfg.rig
    return RigLimits(int(r.command_timeout_s * 1e9), int(r.ctrl_status_timeout_s * 1e9),
                     int(r.max_command_age_s * 1e9), cfg.thermal.temp_limit_K)


def simulated_rig(cfg: BenchConfig, faults=()) -> SimulatedRig:
    """The rig's hardware: the bench's plant behind its heaters, its encoder sampling every
    rig period, the scenario's disturbance, the rig faults of ``faults``."""
    period_ns = checks.rig_period_ns(cfg)
    th = cfg.thermal
    return SimulatedRig(build.plant(cfg), build.encoder(cfg, period_ns * 1e-9), period_ns,
                        checks.plant_step_ns(cfg), cfg.heater.max_power_W,
                        cfg.scenario.disturbance, th.cooling_rate_per_s / th.heating_gain_K_per_J,
                        faults)


def rig_parts(cfg: BenchConfig, faults=None) -> RigParts:
    """``faults``: the faults injected (default: the bench's [[faults]])."""
    r = cfg.rig
    return RigParts(RigMcu(rig_limits(cfg)),
                    simulated_rig(cfg, cfg.faults if faults is None else faults),
                    r.rate_Hz, r.counter_tolerance, r.status_period_s)


def rig_node(cfg: BenchConfig, protocol, send, faults=None, fault_clock=None,
             series_capacity: int = DEFAULT_CAPACITY) -> RigNode:
    return RigNode(rig_parts(cfg, faults), protocol, send, series_capacity,
                   fault_clock=fault_clock)


def lockstep(cfg: BenchConfig, protocol, faults=None, trace=None, controller: bool = True,
             monitor: bool = False, prefix: str = "sma-lockstep") -> LockstepSession:
    """The bench's two nodes on simulated time (``hil.runtime.lockstep``), the rig with
    ``faults`` (default: the bench's [[faults]]) in its hardware and on its side of the
    bus; ``controller=False``: none of the bench's own."""
    faults = tuple(cfg.faults if faults is None else faults)
    ls = LockstepSession(protocol, faults, monitor=monitor, prefix=prefix)
    ls.attach(rig_node(cfg, protocol, ls.rig_send, faults=faults, fault_clock=ls.fault_clock),
              controller_node(cfg, protocol, ls.ctl_send, trace=trace) if controller
              else NoController())
    return ls


# -- running in real time -------------------------------------------------------------------
def realtime(cfg: BenchConfig, cpu: int) -> RealtimeRequest:
    """What a real-time loop asks of the machine (``runner``), on ``cpu`` (-1: not pinned)."""
    r = cfg.runner
    return RealtimeRequest(priority=r.priority or None, cpu=None if cpu < 0 else cpu,
                           lock_memory=r.lock_memory)


def loop_clock(cfg: BenchConfig) -> MonotonicClock:
    """The loop's clock: sleep until a deadline less ``runner.spin_us``, then spin."""
    return MonotonicClock(spin_margin_ns=int(cfg.runner.spin_us * 1000))


# -- offline --------------------------------------------------------------------------------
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


def offline_parts(cfg: BenchConfig, duration_s: float | None = None) -> offline.OfflineParts:
    """The offline loop's parts: the firmware designed for the bench, the plant and the
    heaters' power of the rig it meets (``rig_of``), the encoder, the fixed steps."""
    checks.check_offline(cfg)
    design = build.law_design(cfg)
    rig = rig_of(cfg)
    dt = build.controller_dt(cfg)
    return offline.OfflineParts(
        firmware=build.firmware(cfg, design), plant=build.plant(rig), encoder=build.encoder(cfg, dt),
        dt_s=dt, plant_substeps=build.plant_substeps(cfg),
        delay_substeps=int(round(cfg.sim.actuation_delay_s / cfg.sim.plant_dt_s)),
        p_max_W=rig.heater.max_power_W, scenario=cfg.scenario,
        duration_s=cfg.scenario.duration_s if duration_s is None else duration_s,
        temp_limit_K=cfg.thermal.temp_limit_K, law_design=design)


def simulate(cfg: BenchConfig, duration_s: float | None = None,
             series_capacity: int = DEFAULT_CAPACITY) -> offline.SimResult:
    """The bench's closed loop offline (``hil.runtime.offline``), as fast as it goes."""
    return offline.simulate(offline_parts(cfg, duration_s), series_capacity)
