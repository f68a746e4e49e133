"""This project's own laws and plant, registered in code (``hil.bench.registry``) exactly
as a user's package registers its own: the paper's law ``paper`` (C1 in series with C2,
designed from the bench: eqs. 20-21, 31, 35), the baselines ``pid`` and ``relay``, and
the plant ``kp_pulley`` (the pulley of eq. 2, two wires with KP hysteresis).

The baselines' parameters come from ``[controller.params]``; every one has a default, the
gains tuned on the paper-scale rig's scenario family (``scripts/tune_family.py --law pid``
and ``--law relay``; docs/model.md, "Baselines"), so ``--set controller.law=pid`` runs
any bench.  A rig far from the paper-scale one (``physical_setpoint``: a 200x slower
wire) needs its own tuning: the defaults run there, they are not good there.  The
paper's keys are in ``[controller]`` (its ``params`` table stays empty); what it needs of
them it checks in its design (:func:`paper_design`, declared as ``paper_law.design``).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from drivers.errors import ConfigError
from firmware_model.design import (RELAY_QUANTA, Assumption2, Design, design, epsilon_for_band,
                                   saturation_z)
from firmware_model.pid import PidGains, PidLaw
from firmware_model.relay_vsc import RelayGains, RelayVscLaw
from firmware_model.sliding_mode import ControllerGains, SlidingModeLaw
from hil.bench import build, registry
from hil.physics.plant import Plant

PER_DEG = 180.0 / math.pi          # a gain per degree, per radian

# tuned on bench_configs/families/paper_rig.toml at the default offline timing (0.2 ms),
# docs/data/tune_pid.json and tune_relay.json (docs/model.md, "Baselines"); integral_max
# is not tuned: the integral may carry the whole duty
PID_DEFAULTS = {"kp_per_deg": 0.1666, "ki_per_deg_s": 1.091, "kd_s_per_deg": 0.001266,
                "deriv_filter_Hz": 11.94, "integral_max": 1.0, "ff_gain": 0.8264}
RELAY_DEFAULTS = {"lambda_per_s": 72.4, "deadband_deg": 0.01616, "on_duty": 0.9298,
                  "hold_duty": 0.1732}


def _params(given: dict, defaults: dict) -> dict:
    out = dict(defaults)
    for k, v in given.items():
        if k not in defaults:
            raise ValueError(f"unknown parameter {k!r}; allowed: {', '.join(defaults)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{k} must be a finite number, got {v!r}")
        out[k] = float(v)
    return out


def hold_table(cfg, points: int = 48) -> tuple:
    """((theta, duty), ...): the duty that holds each angle theta >= 0 at rest with the
    positive wire on its ascending major branch from cold and the negative wire cold,
    from the bench's own model: the static balance of the pulley (plant.py) gives the
    wire's h, the major branch its temperature, eq. (3) the power a T / b."""
    p, t = cfg.plant, cfg.thermal
    hy = build.hysteresis(cfg)
    temps = np.linspace(0.0, hy.t_max_K + 2 * hy.a_K, 801)
    h_up = np.array([hy.update(x) for x in temps])           # from cold: the major branch
    hy.reset()
    h_cold = h_up[0]
    reach = (h_up[-1] - h_cold) * p.contraction_force_N / 2    # the force one wire can add
    theta_max = (reach - p.cold_resistance_force_N) / (p.stiffness_N_per_m * p.pulley_radius_m)
    rows = [(0.0, 0.0)]
    for th in np.linspace(0.0, max(theta_max, 0.0), points)[1:]:
        f_d = p.cold_resistance_force_N * min(th / p.stroke_rad, 1.0)
        h_need = h_cold + 2.0 * (p.stiffness_N_per_m * p.pulley_radius_m * th + f_d) \
            / p.contraction_force_N
        j = int(np.searchsorted(h_up, h_need))        # first grid temperature at or above
        if j >= len(temps):
            T = float(temps[-1])
        else:                                          # linear between the bracketing points
            h0, h1 = (h_up[j - 1], h_up[j]) if j > 0 else (h_up[0], h_up[0])
            f = (h_need - h0) / (h1 - h0) if h1 > h0 else 1.0
            T = float(temps[j - 1] + f * (temps[j] - temps[j - 1])) if j > 0 else float(temps[0])
        duty = t.cooling_rate_per_s * T / (t.heating_gain_K_per_J * cfg.heater.max_power_W)
        rows.append((float(th), min(max(duty, 0.0), 1.0)))
    return tuple(rows)


def pid_law(ctx: registry.LawContext) -> PidLaw:
    """``pid``: PID on the angle, antagonistic split (firmware_model/pid.py)."""
    q = _params(ctx.params, PID_DEFAULTS)
    table = hold_table(ctx.cfg) if q["ff_gain"] > 0 else ()
    return PidLaw(PidGains(ctx.dt_s, q["kp_per_deg"] * PER_DEG, q["ki_per_deg_s"] * PER_DEG,
                           q["kd_s_per_deg"] * PER_DEG, q["deriv_filter_Hz"], q["integral_max"],
                           q["ff_gain"], table))


def relay_law(ctx: registry.LawContext) -> RelayVscLaw:
    """``relay``: Grant & Hayward's relay VSC (firmware_model/relay_vsc.py)."""
    q = _params(ctx.params, RELAY_DEFAULTS)
    return RelayVscLaw(RelayGains(q["lambda_per_s"], math.radians(q["deadband_deg"]),
                                  q["on_duty"], q["hold_duty"]))


# -- the paper's law ------------------------------------------------------------------------
PAPER_KEYS = ("lambda_per_s", "kp_W", "kd_W_s")     # [controller] keys it needs


def paper_design(cfg) -> build.LawDesign:
    """The paper's law designed for the bench (eqs. 20-21, 31, 35): the keys it needs, the
    boundary layer from exactly one rule, condition (31) unless allowed to fail."""
    c, prm = cfg.controller, build.plant_params(cfg)
    for key in PAPER_KEYS:
        if getattr(c, key) is None:
            raise ConfigError(cfg.path, f"controller.{key}",
                              'missing; required by controller.law = "paper"')
    if (c.epsilon_rad_s is None) == (c.proportional_band_deg is None):
        raise ConfigError(cfg.path, "controller.epsilon_rad_s", "give exactly one of "
                          "epsilon_rad_s and proportional_band_deg (the rule that sizes it)")
    ab = build.affine_bounds(cfg)
    M1, M2, M3 = build.reference(cfg).bounds()

    def design_with(eps: float) -> Design:
        return design(
            b1=prm.b1, alpha_M=prm.alpha * (1 + c.friction_uncertainty), beta=prm.beta,
            eta=prm.eta, F_d=prm.cold_resistance_force_N,
            Gamma_Nm=prm.pulley_radius_m * c.disturbance_bound_N, J=prm.inertia_kg_m2,
            lam=c.lambda_per_s, eps=eps,
            bounds=Assumption2(M1, M2, M3, math.radians(c.max_angle_deg),
                               build.max_rate_rad_s(cfg)),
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
    quanta = z_sat / build.rate_quantum(cfg)
    if quanta < RELAY_QUANTA:
        d = dataclasses.replace(d, notes=d.notes + (
            f"the heater saturates at |z| = {z_sat:.3g} rad/s, {quanta:.2g} rate quanta: below "
            f"{RELAY_QUANTA}, the law is a relay (docs/model.md, 'Boundary layer')",))
    if d.violations and not c.allow_condition_31_violation:
        raise ConfigError(cfg.path, "controller.kd_W_s" if d.violations[0].startswith("k_d")
                          else "controller.kp_W",
                          d.violations[0] + " (set controller.allow_condition_31_violation = true"
                          " to run anyway)")
    gains = ControllerGains(build.controller_dt(cfg), c.lambda_per_s, eps, d.U_over_b1,
                            c.kp_W, c.kd_W_s, c.deriv_cutoff_Hz, cfg.heater.max_power_W)
    return build.LawDesign(ab, d, gains)


def paper_law(ctx: registry.LawContext) -> SlidingModeLaw:
    """``paper``: C1 in series with C2, designed from the bench."""
    if ctx.params:
        raise ValueError(f"takes no [controller.params] (its keys are in [controller]); "
                         f"got {', '.join(ctx.params)}")
    d = ctx.design if ctx.design is not None else paper_design(ctx.cfg)
    return SlidingModeLaw(d.gains)


paper_law.design = paper_design          # the declared capability (hil.bench.registry)


# -- the plant ------------------------------------------------------------------------------
def kp_pulley_plant(ctx: registry.PlantContext) -> Plant:
    """``kp_pulley``: the pulley of eq. (2), two wires with KP hysteresis."""
    if ctx.params:
        raise ValueError(f"takes no [plant.params] (its keys are in [plant]); got "
                         f"{', '.join(ctx.params)}")
    return Plant(build.plant_params(ctx.cfg), build.hysteresis(ctx.cfg), ctx.dt_s)
