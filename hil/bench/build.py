"""Assemble the pieces of a bench from its validated configuration.

The offline simulator, the virtual rig and the real-time bridge all build their plant,
sensor, reference and firmware here, so the same file means the same rig everywhere.
The law and the plant come from the registry (``controller.law``, ``plant.model``);
the paper's law and this project's plant are registered like a user's would be
(pyproject.toml), through :func:`paper_law` and :func:`kp_pulley_plant`.
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import ConfigError
from firmware_model.bus_reference import LATCH, RAMP, BusReference
from firmware_model.dbc_facts import CYCLE_S, RANGE
from firmware_model.design import (RELAY_QUANTA, Assumption2, Design, design, epsilon_for_band,
                                   rate_bound, saturation_z)
from firmware_model.firmware import Firmware
from firmware_model.reference import SETPOINT, SINE, Reference
from firmware_model.sliding_mode import ControllerGains, SlidingModeLaw
from firmware_model.supervisor import Supervisor, SupervisorLimits
from hil.bench import registry
from hil.bench.config import BenchConfig
from hil.physics.hysteresis import AffineBounds, KPHysteresis
from hil.physics.plant import Plant, PlantParams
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
    """Plant steps per controller period; the period must be a whole number of them."""
    n = controller_dt(cfg) / cfg.sim.plant_dt_s
    if abs(n - round(n)) > 1e-6 * n or round(n) < 1:
        raise ConfigError(cfg.path, "sim.plant_dt_s",
                          f"must divide the controller period {controller_dt(cfg):g} s "
                          f"into a whole number of steps (got {n:.4g})")
    return int(round(n))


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
class Bench:
    """The validated bench, and the paper law's design when that is the law (else None)."""
    cfg: BenchConfig
    params: PlantParams
    bounds: AffineBounds | None
    design: Design | None
    gains: ControllerGains | None


PAPER_KEYS = ("lambda_per_s", "kp_W", "kd_W_s")


def bench(cfg: BenchConfig) -> Bench:
    """Validate the combination and, for the paper's law, design it (eqs. 20-21, 31, 35)."""
    prm = plant_params(cfg)
    c = cfg.controller
    M1 = reference(cfg).bounds()[0]
    if M1 > math.radians(c.max_angle_deg):
        raise ConfigError(cfg.path, "controller.max_angle_deg",
                          f"N1 = {c.max_angle_deg} deg is below the reference bound M1 = "
                          f"{math.degrees(M1):.3g} deg")
    if c.law != "paper":
        return Bench(cfg, prm, None, None, None)
    for key in PAPER_KEYS:
        if getattr(c, key) is None:
            raise ConfigError(cfg.path, f"controller.{key}",
                              'missing; required by controller.law = "paper"')
    if (c.epsilon_rad_s is None) == (c.proportional_band_deg is None):
        raise ConfigError(cfg.path, "controller.epsilon_rad_s", "give exactly one of "
                          "epsilon_rad_s and proportional_band_deg (the rule that sizes it)")
    ab = affine_bounds(cfg)
    M1, M2, M3 = reference(cfg).bounds()

    def design_with(eps: float) -> Design:
        return design(
            b1=prm.b1, alpha_M=prm.alpha * (1 + c.friction_uncertainty), beta=prm.beta,
            eta=prm.eta, F_d=prm.cold_resistance_force_N,
            Gamma_Nm=prm.pulley_radius_m * c.disturbance_bound_N, J=prm.inertia_kg_m2,
            lam=c.lambda_per_s, eps=eps,
            bounds=Assumption2(M1, M2, M3, math.radians(c.max_angle_deg), max_rate_rad_s(cfg)),
            mu_margin=c.mu_margin, kp=c.kp_W, kd=c.kd_W_s, a=prm.cooling_rate_per_s,
            b2=prm.heating_gain_K_per_J, K_m=ab.K_m, K_M=ab.K_M, xi_M=ab.xi_M,
            U=None if c.U == "design" else float(c.U))

    eps = c.epsilon_rad_s
    if eps is None:                # U/b1 does not depend on eps: design once for it
        try:
            eps = epsilon_for_band(lam=c.lambda_per_s, U_over_b1=design_with(1.0).U_over_b1,
                                   kp=c.kp_W, p_max=cfg.heater.max_power_W,
                                   band_rad=math.radians(c.proportional_band_deg))
        except ValueError as err:
            raise ConfigError(cfg.path, "controller.proportional_band_deg", str(err)) from err
    d = design_with(eps)
    z_sat = saturation_z(eps=eps, U_over_b1=d.U_over_b1, kp=c.kp_W, p_max=cfg.heater.max_power_W)
    quanta = z_sat / rate_quantum(cfg)
    if quanta < RELAY_QUANTA:
        d = dataclasses.replace(d, notes=d.notes + (
            f"the heater saturates at |z| = {z_sat:.3g} rad/s, {quanta:.2g} rate quanta: below "
            f"{RELAY_QUANTA}, the law is a relay (docs/model.md, 'Boundary layer')",))
    if d.violations and not c.allow_condition_31_violation:
        raise ConfigError(cfg.path, "controller.kd_W_s" if d.violations[0].startswith("k_d")
                          else "controller.kp_W",
                          d.violations[0] + " (set controller.allow_condition_31_violation = true"
                          " to run anyway)")
    gains = ControllerGains(controller_dt(cfg), c.lambda_per_s, eps, d.U_over_b1,
                            c.kp_W, c.kd_W_s, c.deriv_cutoff_Hz, cfg.heater.max_power_W)
    return Bench(cfg, prm, ab, d, gains)


# -- the registered pieces ----------------------------------------------------------------
def paper_law(ctx: registry.LawContext) -> SlidingModeLaw:
    """Entry point ``paper``: C1 in series with C2, designed from the bench."""
    if ctx.params:
        raise ValueError(f"takes no [controller.params] (its keys are in [controller]); "
                         f"got {', '.join(ctx.params)}")
    b = ctx.bench if ctx.bench is not None else bench(ctx.cfg)
    return SlidingModeLaw(b.gains)


def kp_pulley_plant(ctx: registry.PlantContext) -> Plant:
    """Entry point ``kp_pulley``: the pulley of eq. (2), two wires with KP hysteresis."""
    if ctx.params:
        raise ValueError(f"takes no [plant.params] (its keys are in [plant]); got "
                         f"{', '.join(ctx.params)}")
    return Plant(plant_params(ctx.cfg), hysteresis(ctx.cfg), ctx.dt_s)


def law(cfg: BenchConfig, b: Bench | None = None):
    ctx = registry.LawContext(cfg, controller_dt(cfg), cfg.heater.max_power_W,
                              dict(cfg.controller.params), b)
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


def firmware(cfg: BenchConfig, b: Bench | None = None) -> Firmware:
    """The firmware of this bench: its law, its reference, the supervisor; booted (IDLE)."""
    return Firmware(law(cfg, b), supervisor(cfg), reference(cfg))

