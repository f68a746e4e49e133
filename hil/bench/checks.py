"""The one validation pass over a loaded bench: every rule that ties keys together.

One key's own type, range or choices is checked where it is read, next to the key
(``hil.bench.schema``'s metadata, ``hil.bench.config``); what is fine alone but wrong
together is here, in three passes by what will run:

- :func:`check`, at every load (``config.load``): what any use of the bench needs;
- :func:`check_offline`, before an offline run: what the offline loop's fixed steps need;
- :func:`check_realtime`, before a real-time run (``run``, ``rig``, ``controller``, the
  console, the pytest plugin's benches): what a rig and a bridge on a bus need.

What only a model can tell is said where the model is built: a law's own keys and its
design's conditions by the law (``hil.bench.registry``: its factory, its declared
``design``), N2 from the rig's mechanics by ``hil.bench.build.max_rate_rad_s``.
Each failure is one ``ConfigError(file, key, what is allowed)``, exit status 2.
"""
from __future__ import annotations

import math
import os

from drivers.errors import ConfigError
from firmware_model.dbc_facts import RANGE

# what the EncoderReport can carry (drivers/sma_rig.dbc): bounds beyond it would be unseeable
REPORT_ANGLE_MAX_DEG = math.degrees(RANGE["EncoderReport.angle"][1])
REPORT_RATE_MAX_DEG_S = math.degrees(RANGE["EncoderReport.rate"][1])
_STEP_TOLERANCE = 1e-6      # a quotient this close to a whole number is one


def check(cfg) -> None:
    """Values each fine alone but wrong together, whatever runs the bench."""
    path, c, rig, run = cfg.path, cfg.controller, cfg.rig, cfg.runner
    h = cfg.hysteresis
    if not h.t_max_K > h.t_min_K:
        raise ConfigError(path, "hysteresis.t_max_K", f"must exceed hysteresis.t_min_K ({h.t_min_K})")
    if run.watchdog_s < 2.0 / c.rate_Hz:
        raise ConfigError(path, "runner.watchdog_s", f"{run.watchdog_s} s is shorter than two "
                          f"controller periods ({2.0 / c.rate_Hz:g} s): one late report would trip it")
    if rig.command_timeout_s < 2.0 / rig.rate_Hz:
        raise ConfigError(path, "rig.command_timeout_s", f"{rig.command_timeout_s} s is shorter "
                          f"than two rig periods ({2.0 / rig.rate_Hz:g} s)")
    if rig.max_command_age_s < 1.0 / rig.rate_Hz:
        raise ConfigError(path, "rig.max_command_age_s", f"{rig.max_command_age_s} s is shorter "
                          f"than one rig period ({1.0 / rig.rate_Hz:g} s): every command would be stale")
    if c.max_angle_deg > REPORT_ANGLE_MAX_DEG:
        raise ConfigError(path, "controller.max_angle_deg", f"N1 = {c.max_angle_deg} deg exceeds what "
                          f"an EncoderReport carries ({REPORT_ANGLE_MAX_DEG:.1f} deg)")
    # strictly inside: a reading the rig clipped to the report's range must trip
    if c.max_rate_deg_s != "rig" and not c.max_rate_deg_s < REPORT_RATE_MAX_DEG_S:
        raise ConfigError(path, "controller.max_rate_deg_s", f"N2 = {c.max_rate_deg_s} deg/s is not "
                          f"below what an EncoderReport carries ({REPORT_RATE_MAX_DEG_S:.0f} deg/s)")
    ref = cfg.reference
    if abs(ref.safe_angle_deg) > ref.max_angle_deg:
        raise ConfigError(path, "reference.safe_angle_deg", f"{ref.safe_angle_deg} deg is beyond "
                          f"reference.max_angle_deg ({ref.max_angle_deg} deg)")
    if ref.ramp_deg_s > ref.max_rate_deg_s:
        raise ConfigError(path, "reference.ramp_deg_s", f"{ref.ramp_deg_s} deg/s exceeds "
                          f"reference.max_rate_deg_s ({ref.max_rate_deg_s} deg/s)")
    if ref.timeout_s < 2.0 / c.rate_Hz:
        raise ConfigError(path, "reference.timeout_s", f"{ref.timeout_s} s is shorter than two "
                          f"controller periods ({2.0 / c.rate_Hz:g} s)")
    scen = cfg.scenario
    if scen.kind == "setpoint" and abs(scen.setpoint_deg) > c.max_angle_deg:
        raise ConfigError(path, "scenario.setpoint_deg", f"{scen.setpoint_deg} deg is "
                          f"beyond N1 = controller.max_angle_deg ({c.max_angle_deg} deg)")
    if not cfg.safety.derate_start_K < cfg.thermal.temp_limit_K:
        raise ConfigError(path, "safety.derate_start_K",
                          f"must be below thermal.temp_limit_K ({cfg.thermal.temp_limit_K})")
    if scen.kind == "sine" and not scen.freq_Hz > 0:
        raise ConfigError(path, "scenario.freq_Hz", "must be > 0 for kind = \"sine\"")
    M1 = reference_angle_bound_rad(cfg)
    if M1 > math.radians(c.max_angle_deg):
        raise ConfigError(path, "controller.max_angle_deg",
                          f"N1 = {c.max_angle_deg} deg is below the reference bound M1 = "
                          f"{math.degrees(M1):.3g} deg")


def reference_angle_bound_rad(cfg) -> float:
    """M1 of eq. (11): the largest angle the reference can ask, as the firmware's
    reference computes it (``Reference.bounds``, ``BusReference.bounds``)."""
    if cfg.reference.source == "bus":
        return math.radians(cfg.reference.max_angle_deg)
    s = cfg.scenario
    if s.kind == "setpoint":
        return abs(math.radians(s.setpoint_deg))
    return abs(math.radians(s.offset_deg)) + abs(math.radians(s.amplitude_deg))


def check_offline(cfg) -> None:
    """The offline loop's fixed steps: whole plant steps per controller period, and an
    actuation delay of whole plant steps (any number of periods)."""
    s, period = cfg.sim, 1.0 / cfg.controller.rate_Hz
    n = period / s.plant_dt_s
    if abs(n - round(n)) > _STEP_TOLERANCE * n or round(n) < 1:
        raise ConfigError(cfg.path, "sim.plant_dt_s",
                          f"must divide the controller period {period:g} s "
                          f"into a whole number of steps (got {n:.4g})")
    d = s.actuation_delay_s / s.plant_dt_s
    if abs(d - round(d)) > _STEP_TOLERANCE * max(d, 1.0):
        raise ConfigError(cfg.path, "sim.actuation_delay_s",
                          f"must be a whole number of plant steps (sim.plant_dt_s = "
                          f"{s.plant_dt_s:g} s; got {d:.4g} steps)")


# The fastest loop the bridge closes in real time: its period must hold the round trip
# report -> command, which is about 0.2 ms at p50 and 0.5 ms at p99 on the 2-vCPU machines
# measured (docs/results.md, `sma-hil latency`), so 0.5 ms.  Faster loops are for the
# offline simulator (the claims map's 20 kHz presets) or an inner loop on the rig's MCU.
REALTIME_MAX_RATE_HZ = 2000.0


def check_realtime(cfg, wall_clock: bool = True) -> None:
    """What a real-time run needs beyond an offline one: a loop the bridge can close, the
    controller answers every report, the virtual rig's period is whole plant steps, the
    CPUs named are usable.  ``wall_clock`` False: a lock-step run (simulated time), which
    answers every report too but has no round trip to fit in a period."""
    if wall_clock and cfg.controller.rate_Hz > REALTIME_MAX_RATE_HZ:
        raise ConfigError(cfg.path, "controller.rate_Hz", f"{cfg.controller.rate_Hz:g} Hz: "
                          f"at most {REALTIME_MAX_RATE_HZ:g} Hz in real time (a period must hold "
                          "the bridge's report -> command round trip, ~0.5 ms at p99); this "
                          "bench is for sma-hil sim")
    if cfg.rig.rate_Hz != cfg.controller.rate_Hz:
        raise ConfigError(cfg.path, "rig.rate_Hz", f"{cfg.rig.rate_Hz:g} Hz: must equal "
                          f"controller.rate_Hz ({cfg.controller.rate_Hz:g} Hz) in real time: "
                          "the controller answers every encoder report")
    period_ns, plant_ns = rig_period_ns(cfg), plant_step_ns(cfg)
    if period_ns % plant_ns:
        raise ConfigError(cfg.path, "sim.plant_dt_s", f"must divide the rig period "
                          f"{period_ns} ns")
    _check_cpus(cfg)


def rig_period_ns(cfg) -> int:
    return int(round(1e9 / cfg.rig.rate_Hz))


def plant_step_ns(cfg) -> int:
    return int(round(cfg.sim.plant_dt_s * 1e9))


def _check_cpus(cfg) -> None:
    """``runner.cpu`` and ``runner.rig_cpu``: -1 (not pinned), or a CPU this process may
    run on (its affinity mask: the machine's CPUs, less what a cgroup or taskset took)."""
    try:
        usable = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return                              # no affinity on this system: nothing pinned
    for key in ("cpu", "rig_cpu"):
        v = getattr(cfg.runner, key)
        if v >= 0 and v not in usable:
            raise ConfigError(cfg.path, f"runner.{key}", f"CPU {v} is not one this process "
                              f"may run on ({', '.join(map(str, usable))}); -1 pins nothing")


def injectable_faults(cfg, specs=()) -> tuple:
    """The bench's [[faults]] and ``--fault`` specs, which a rig can inject (a process
    fault is run by ``sma-hil faults``, not injected)."""
    from hil.nodes.faults import BUS_KINDS, PROCESS_KINDS, RIG_KINDS, parse   # (python-can: not at every load)
    faults = tuple(cfg.faults) + tuple(parse(f) for f in specs or ())
    for f in faults:
        if f.kind in PROCESS_KINDS:
            raise ConfigError(cfg.path, f.kind, "process faults are run by `sma-hil faults`, "
                              "not injected into a rig")
        if f.kind in BUS_KINDS and cfg.rig.implementation == "c-sil":
            raise ConfigError(cfg.path, f.kind, "bus faults are injected by the Python rig's "
                              "bus wrapper; the C rig's links are its firmware's own "
                              '(rig.implementation = "c-sil"): its hardware faults are '
                              + ", ".join(RIG_KINDS))
    return faults
