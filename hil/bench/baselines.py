"""The baseline laws' factories: ``controller.law = "pid"`` and ``"relay"``, registered
through the ``sma_hil.control_laws`` entry point like the paper's law (pyproject.toml).

Their parameters come from ``[controller.params]``; every one has a default, the gains
tuned on the paper-scale rig's scenario family (``scripts/tune_family.py --law pid``
and ``--law relay``; docs/model.md, "Baselines"), so ``--set controller.law=pid`` runs
any bench.  A rig far from the paper-scale one (``physical_setpoint``: a 200x slower
wire) needs its own tuning: the defaults run there, they are not good there.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_model.pid import PidGains, PidLaw
from firmware_model.relay_vsc import RelayGains, RelayVscLaw
from hil.bench import build, registry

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
    """Entry point ``pid``: PID on the angle, antagonistic split (firmware_model/pid.py)."""
    q = _params(ctx.params, PID_DEFAULTS)
    table = hold_table(ctx.cfg) if q["ff_gain"] > 0 else ()
    return PidLaw(PidGains(ctx.dt_s, q["kp_per_deg"] * PER_DEG, q["ki_per_deg_s"] * PER_DEG,
                           q["kd_s_per_deg"] * PER_DEG, q["deriv_filter_Hz"], q["integral_max"],
                           q["ff_gain"], table))


def relay_law(ctx: registry.LawContext) -> RelayVscLaw:
    """Entry point ``relay``: Grant & Hayward's relay VSC (firmware_model/relay_vsc.py)."""
    q = _params(ctx.params, RELAY_DEFAULTS)
    return RelayVscLaw(RelayGains(q["lambda_per_s"], math.radians(q["deadband_deg"]),
                                  q["on_duty"], q["hold_duty"]))
