"""Assemble the pieces of a bench from its validated configuration.

The offline simulator, the virtual rig and the real-time bridge all build their plant,
sensor, reference and firmware here, so the same file means the same rig everywhere.
The law and the plant come from the registry (``controller.law``, ``plant.model``),
this project's exactly as a user's (``hil.bench.registry``, ``hil.bench.builtin``).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import ConfigError
from firmware_model.bus_reference import LATCH, RAMP, BusReference
from firmware_model.dbc_facts import CYCLE_S, RANGE
from firmware_model.design import Design, rate_bound
from firmware_model.firmware import Firmware
from firmware_model.reference import SETPOINT, SINE, Reference
from firmware_model.sliding_mode import ControllerGains
from firmware_model.supervisor import Supervisor, SupervisorLimits
from hil.bench import registry
from hil.bench.config import BenchConfig
from hil.physics.hysteresis import AffineBounds, KPHysteresis
from hil.physics.plant import PlantParams
from hil.physics.sensor import Encoder


def hysteresis(cfg: BenchConfig) -> KPHysteresis:
    h = cfg.hysteresis
    if h.weights == "gaussian":
        try:
            return KPHysteresis.gaussian(h.levels, h.t_min_K, h.t_max_K, h.heat_center_K,
                                         h.cool_center_K, h.sigma_K, h.linear_per_K)
        except ValueError as err:       # centres so far off the grid that no weight is left
            raise ConfigError(cfg.path, "hysteresis.heat_center_K, hysteresis.cool_center_K",
                              f"{err} (grid {h.t_min_K:g}..{h.t_max_K:g} K)") from err
    path = Path(cfg.file).parent / h.weights
    try:
        w = KPHysteresis.load_weights(path, h.levels)
        return KPHysteresis(h.levels, h.t_min_K, h.t_max_K, w, h.linear_per_K)
    except ValueError as err:
        raise ConfigError(cfg.path, "hysteresis.weights", str(err)) from err


_FACTS: dict = {}         # (hysteresis section, weights file stamp) -> _OperatorFacts
_FACTS_MAX = 64


@dataclass(frozen=True)
class _OperatorFacts:
    bounds: AffineBounds      # eqs. (8)-(10)
    weight_sum: float         # sum(theta): the kernels' part of max |h|
    m: float                  # the linear term


def _facts_of(hy: KPHysteresis) -> _OperatorFacts:
    return _OperatorFacts(hy.affine_bounds(), float(hy.weights.sum()), hy.m)


def _operator_facts(cfg: BenchConfig) -> _OperatorFacts:
    """What the design and N2 need of the operator, cached: building and sweeping it
    costs ~30 ms, almost all of a design, and depends only on the [hysteresis] section and
    its weights file, which a campaign varying other keys designs thousands of times.  A
    file's key carries its path, mtime and size, so an edited file is read again."""
    h, stamp = cfg.hysteresis, None
    if h.weights != "gaussian":
        path = Path(cfg.file).parent / h.weights
        try:
            st = os.stat(path)
        except OSError:
            return _facts_of(hysteresis(cfg))          # raises the ConfigError naming the key
        stamp = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    key = (h, stamp)
    facts = _FACTS.get(key)
    if facts is None:
        facts = _facts_of(hysteresis(cfg))
        if len(_FACTS) >= _FACTS_MAX:
            _FACTS.pop(next(iter(_FACTS)))             # the oldest entry
        _FACTS[key] = facts
    return facts


def forget_operator_facts() -> None:
    """Empty the cache of ``_operator_facts`` (a measurement of the cold design)."""
    _FACTS.clear()


def affine_bounds(cfg: BenchConfig) -> AffineBounds:
    """The operator's bounds (eqs. 8-10), cached (``_operator_facts``)."""
    return _operator_facts(cfg).bounds


def plant_params(cfg: BenchConfig) -> PlantParams:
    p, t = cfg.plant, cfg.thermal
    return PlantParams(p.pulley_radius_m, p.inertia_kg_m2, p.viscous_friction_Nms_per_rad,
                       p.stiffness_N_per_m, p.contraction_force_N, p.cold_resistance_force_N,
                       p.stroke_rad, t.cooling_rate_per_s, t.heating_gain_K_per_J)


def max_rate_rad_s(cfg: BenchConfig) -> float:
    """N2 of Assumption 2 (the design's and the supervisor's): the number given, or for
    ``"rig"`` the largest rate this rig can show from rest (docs/model.md, "N1, N2"): the
    pulley's BIBO bound under the largest torque its wires, cold-wire resistance and
    disturbance can make, r (k_c/2 max|h_pos - h_neg| + F_d + max|f_a|), plus what the
    encoder's backward difference adds (one count, and 6 sigma of noise on each of its
    two samples, per sample period)."""
    c = cfg.controller
    if c.max_rate_deg_s != "rig":
        return math.radians(c.max_rate_deg_s)
    p, t, sn = cfg.plant, cfg.thermal, cfg.sensor
    op = _operator_facts(cfg)
    t_top = t.heating_gain_K_per_J * cfg.heater.max_power_W / t.cooling_rate_per_s  # eq. (3)
    h_max = op.weight_sum + op.m * t_top
    f_a = max([c.disturbance_bound_N] + [abs(f) for _a, _b, f in cfg.scenario.disturbance])
    torque = p.pulley_radius_m * (p.contraction_force_N * h_max + p.cold_resistance_force_N + f_a)
    n2 = rate_bound(J=p.inertia_kg_m2, rho=p.viscous_friction_Nms_per_rad,
                    k_theta=p.stiffness_N_per_m * p.pulley_radius_m ** 2, torque_max=torque)
    dt = 1.0 / max(c.rate_Hz, cfg.rig.rate_Hz)
    n2 += (2 * math.pi / sn.counts_per_rev + 12 * math.radians(sn.angle_noise_deg)) / dt
    top = RANGE["EncoderReport.rate"][1]
    if not n2 < top:
        raise ConfigError(cfg.path, "controller.max_rate_deg_s",
                          f'"rig" gives N2 = {n2:.4g} rad/s, not below what an EncoderReport '
                          f"carries ({top:g} rad/s): this rig can outrun its report; give N2")
    return n2


def rate_quantum(cfg: BenchConfig) -> float:
    """The measured rate's resolution [rad/s]: the smallest step of what the law reads,
    one encoder count over one sample period through the rig MCU's low-pass (backward
    Euler at sensor.rate_filter_Hz, hil/physics/sensor.py: a new count moves its output
    by dt / (tau + dt) of a raw step)."""
    dt = 1.0 / max(cfg.controller.rate_Hz, cfg.rig.rate_Hz)
    tau = 1.0 / (2 * math.pi * cfg.sensor.rate_filter_Hz)
    return dt / (tau + dt) * 2 * math.pi / cfg.sensor.counts_per_rev / dt


def controller_dt(cfg: BenchConfig) -> float:
    return 1.0 / cfg.controller.rate_Hz


def plant_substeps(cfg: BenchConfig) -> int:
    """Plant steps per controller period (a whole number: ``checks``)."""
    return int(round(controller_dt(cfg) / cfg.sim.plant_dt_s))


def reference(cfg: BenchConfig) -> Reference | BusReference:
    """The scenario's reference, or (``reference.source = "bus"``) one fed by frames."""
    if cfg.reference.source == "bus":
        return bus_reference(cfg)
    s = cfg.scenario
    if s.kind == "setpoint":
        return Reference(SETPOINT, controller_dt(cfg), math.radians(s.setpoint_deg))
    return Reference(SINE, controller_dt(cfg), math.radians(s.offset_deg),
                     math.radians(s.amplitude_deg), s.freq_Hz)


# an ANGLE_RATE frame is extrapolated for at most this many of the DBC's Reference cycles
EXTRAPOLATE_CYCLES = 2


def bus_reference(cfg: BenchConfig) -> BusReference:
    r, dt = cfg.reference, controller_dt(cfg)
    return BusReference(dt, _ticks_within(r.timeout_s, dt),
                        _ticks_within(EXTRAPOLATE_CYCLES * CYCLE_S["Reference"], dt),
                        LATCH if r.on_stale == "latch" else RAMP, math.radians(r.safe_angle_deg),
                        math.radians(r.ramp_deg_s), math.radians(r.max_angle_deg),
                        math.radians(r.max_rate_deg_s), math.radians(r.max_accel_deg_s2))


def _ticks_within(seconds: float, dt: float) -> int:
    """The largest n with n dt <= seconds, in float arithmetic as written (the quotient's
    rounding is off by at most one either way)."""
    n = int(seconds / dt)
    n -= n * dt > seconds
    n += (n + 1) * dt <= seconds
    return n


@dataclass(frozen=True)
class LawDesign:
    """What the law's declared design (``registry``: ``design(cfg)``) made of the bench:
    the operator's bounds, the design's figures and the gains; all None for a law that
    declares none."""
    bounds: AffineBounds | None = None
    design: Design | None = None
    gains: ControllerGains | None = None


def law_design(cfg: BenchConfig) -> LawDesign:
    """The bench's law designed, if the law declares a design; every check it makes on
    the bench (its own keys, its conditions) raises the one-line ConfigError."""
    make = registry.factory(registry.LAWS, cfg.controller.law, cfg.path, "controller.law")
    design_of = getattr(make, "design", None)
    return LawDesign() if design_of is None else design_of(cfg)


def law(cfg: BenchConfig, design: LawDesign | None = None):
    ctx = registry.LawContext(cfg, controller_dt(cfg), cfg.heater.max_power_W,
                              dict(cfg.controller.params), design)
    return registry.make(registry.LAWS, cfg.controller.law, ctx, cfg.path, "controller.law")


def plant(cfg: BenchConfig):
    ctx = registry.PlantContext(cfg, cfg.sim.plant_dt_s, dict(cfg.plant.params))
    return registry.make(registry.PLANTS, cfg.plant.model, ctx, cfg.path, "plant.model")


def encoder(cfg: BenchConfig, dt_s: float) -> Encoder:
    s = cfg.sensor
    return Encoder(s.counts_per_rev, dt_s, s.rate_filter_Hz, s.angle_noise_deg, s.seed)


def supervisor(cfg: BenchConfig) -> Supervisor:
    """The firmware's safety supervisor, with this bench's thresholds."""
    c, th = cfg.controller, cfg.thermal
    return Supervisor(SupervisorLimits(
        dt_s=controller_dt(cfg), stale_after_s=cfg.runner.watchdog_s,
        e2e_error_tolerance=cfg.safety.e2e_error_tolerance, e2e_window_s=cfg.safety.e2e_window_s,
        max_angle_rad=math.radians(c.max_angle_deg), max_rate_rad_s=max_rate_rad_s(cfg),
        p_max_W=cfg.heater.max_power_W, cooling_rate_per_s=th.cooling_rate_per_s,
        heating_gain_K_per_J=th.heating_gain_K_per_J, derate_start_K=cfg.safety.derate_start_K,
        temp_limit_K=th.temp_limit_K, max_duty_slew_per_s=cfg.safety.max_duty_slew_per_s))


def firmware(cfg: BenchConfig, design: LawDesign | None = None) -> Firmware:
    """The firmware of this bench: its law, its reference, the supervisor; booted (IDLE)."""
    return Firmware(law(cfg, design), supervisor(cfg), reference(cfg))

