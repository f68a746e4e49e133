"""Configure-time design and checks: U by eqs. (20)-(21), condition (31) on k_p, k_d,
and the ultimate bound of Theorem 1, eq. (35).  Runs once, never in the loop.

Unit decisions (docs/model.md explains them):
- delta of (18) contains M_a; in eq. (2) the moment enters theta'' divided by J, so the
  bound Gamma enters Delta as Gamma/J (rad/s^2), like eta F_d = r F_d / J.
- The mu condition of (20), mu > eps b1^2 (M1 + N1), does not close dimensionally in SI
  units (rad^2/s^5 against rad/s^2 for Delta); taken literally it gives U/b1 ~ 1e4 and a
  relay.  We report it as ``U_literal`` and design with mu = mu_margin * Delta.
- z_eps, the width beyond which (26)-(27) hold, is the z where (U/2) tanh(z/eps) = Delta.
- (35) is evaluated as written; acosh(exp(x)) is computed as x + log(1 + sqrt(1 - e^-2x))
  so it stays finite for large x.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Assumption2:
    """Bounds of eqs. (11)-(12): reference M1..M3 and physical N1, N2 (rad, rad/s, rad/s^2)."""

    M1: float
    M2: float
    M3: float
    N1: float
    N2: float


@dataclass(frozen=True)
class Design:
    Delta: float
    mu: float
    U: float
    U_over_b1: float
    mu_literal: float
    U_literal: float
    z_eps: float
    z_b: float
    ultimate_bound: float
    kd_min_W_s: float
    kp_min_W: float
    violations: tuple[str, ...]
    notes: tuple[str, ...]


def design_U(*, b1, alpha_M, beta, eta, F_d, Gamma_Nm, J, lam, eps, bounds: Assumption2,
             mu_margin):
    """Delta of (21), mu, U of (20); returns (Delta, mu, U, mu_literal, U_literal)."""
    B = bounds
    Delta = ((lam + alpha_M) * B.N2 + beta * B.N1 + lam * B.M2 + B.M3 + eta * F_d
             + Gamma_Nm / J)
    mu = mu_margin * Delta
    mu_literal = eps * b1 ** 2 * (B.M1 + B.N1)
    return Delta, mu, 2.0 * (Delta + mu), mu_literal, 2.0 * (Delta + mu_literal)


def check_pd(kp, kd, a, b2, K_m) -> list[str]:
    """Condition (31): k_d > 3/(2 b2 K_m), k_p > a k_d.  Empty list when satisfied."""
    out = []
    kd_min = 3.0 / (2.0 * b2 * K_m)
    if not kd > kd_min:
        out.append(f"k_d = {kd:g} W s violates (31): must exceed 3/(2 b2 K_m) = {kd_min:g} W s")
    if not kp > a * kd:
        out.append(f"k_p = {kp:g} W violates (31): must exceed a k_d = {a * kd:g} W")
    return out


def _acosh_exp(x: float) -> float:
    if x <= 0:
        return 0.0
    return x + math.log1p(math.sqrt(-math.expm1(-2.0 * x)))


def design(*, b1, alpha_M, beta, eta, F_d, Gamma_Nm, J, lam, eps, bounds: Assumption2,
           mu_margin, kp, kd, a, b2, K_m, K_M, xi_M, U=None) -> Design:
    """Full configure-time report.  ``U`` given overrides the designed value."""
    Delta, mu, U_des, mu_lit, U_lit = design_U(
        b1=b1, alpha_M=alpha_M, beta=beta, eta=eta, F_d=F_d, Gamma_Nm=Gamma_Nm, J=J, lam=lam,
        eps=eps, bounds=bounds, mu_margin=mu_margin)
    notes = []
    U_use = U_des if U is None else float(U)
    if U is not None and U_use < 2 * Delta:
        notes.append(f"U = {U_use:g} is below 2*Delta = {2 * Delta:g}: (20) does not hold")
    ratio = 2 * Delta / U_use
    z_eps = eps * math.atanh(ratio) if ratio < 1 else math.inf
    arg = b1 * xi_M / (b2 * kd * K_m * U_use) if kd > 0 else math.inf
    z_mem = eps * math.atanh(arg) if arg < 1 else math.inf
    if arg >= 1:
        notes.append(f"b1 xi_M/(b2 k_d K_m U) = {arg:.3g} >= 1: Theorem 1 gives no finite bound")
    z_b = max(z_eps, z_mem)
    c = b2 * (kp - a * kd)
    L = max(U_use / 2, U_use / (eps * b1 ** 2), c * K_M)
    l = min(U_use / 2, U_use / b1 ** 2, c * K_m)
    if not math.isfinite(z_b) or l <= 0:
        ub = math.inf
        if l <= 0:
            notes.append("c = b2 (k_p - a k_d) <= 0: the bound of (35) is undefined")
    else:
        ub = _acosh_exp(L / l * z_b ** 2)
    return Design(Delta=Delta, mu=mu, U=U_use, U_over_b1=U_use / b1, mu_literal=mu_lit,
                  U_literal=U_lit, z_eps=z_eps, z_b=z_b, ultimate_bound=ub,
                  kd_min_W_s=3.0 / (2.0 * b2 * K_m), kp_min_W=a * kd,
                  violations=tuple(check_pd(kp, kd, a, b2, K_m)), notes=tuple(notes))


def epsilon_for_band(*, lam: float, U_over_b1: float, kp: float, p_max: float,
                     band_rad: float) -> float:
    """The boundary layer eps of (19) from a proportional band: the position error at
    rest (theta' = 0, so z = lam e and u' = 0) at which the heater reaches full power,
    k_p (U/b1) tanh(lam band / eps) = P_max.  Inside the band the law is proportional
    (power grows with the error); eps far below it makes (19) a relay whose band is
    narrower than the measurement and the hysteresis can resolve (docs/model.md)."""
    amp = kp * U_over_b1
    if not (lam > 0 and band_rad > 0 and p_max > 0):
        raise ValueError("epsilon_for_band needs lam, band and P_max > 0")
    if not amp > p_max:
        raise ValueError(f"k_p U/b1 = {amp:.4g} W never reaches P_max = {p_max:.4g} W: the heater "
                         "never saturates, so there is no band; give epsilon_rad_s instead")
    return lam * band_rad / math.atanh(p_max / amp)


RELAY_QUANTA = 10     # a proportional band narrower than this many rate quanta is a relay


def saturation_z(*, eps: float, U_over_b1: float, kp: float, p_max: float) -> float:
    """|z| at which the heater saturates at rest (u' = 0): k_p (U/b1) tanh(z/eps) = P_max;
    infinite when k_p U/b1 <= P_max (the law never asks for full power through u)."""
    amp = kp * U_over_b1
    return eps * math.atanh(p_max / amp) if amp > p_max else math.inf


def rate_bound(*, J: float, rho: float, k_theta: float, torque_max: float) -> float:
    """N2 of Assumption 2 from the rig: the largest |theta'| the pulley of eq. (2) can
    reach from rest under any torque bounded by ``torque_max`` [rad/s].

    The mechanics are linear, J th'' + rho th' + k_theta th = tau(t), so th'(t) is the
    convolution of tau with the impulse response g of th'/tau = s/(J s^2 + rho s + k_theta),
    and |th'| <= torque_max * ||g||_1 (BIBO; attained by a torque switching at g's sign
    changes).  ||g||_1 is the total variation of the rate's step response
    v(t) = e^(-sigma t) sin(wd t)/(J wd): twice the sum of its extrema, in closed form.
    Whatever the wires' temperatures, hysteresis and disturbance do within their bounds,
    a healthy rig stays inside it, so a rate beyond it is a sensor or mechanical fault."""
    if not (J > 0 and rho >= 0 and k_theta > 0 and torque_max >= 0):
        raise ValueError("rate_bound needs J > 0, rho >= 0, k_theta > 0, torque_max >= 0")
    wn = math.sqrt(k_theta / J)
    sigma = rho / (2.0 * J)
    if sigma < wn:                               # under-damped: extrema at wd t = phi + k pi
        wd = math.sqrt(wn * wn - sigma * sigma)
        phi = math.atan2(wd, sigma)
        first = math.exp(-sigma * phi / wd) / (J * wn)          # |v| at the first extremum
        l1 = 2.0 * first / (1.0 - math.exp(-sigma * math.pi / wd)) if sigma > 0 else math.inf
    else:                                        # (critically) over-damped: one peak
        s1 = -sigma + math.sqrt(max(sigma * sigma - wn * wn, 0.0))
        s2 = -sigma - math.sqrt(max(sigma * sigma - wn * wn, 0.0))
        if s1 == s2:
            l1 = 2.0 / (J * wn * math.e)
        else:
            tp = math.log(s2 / s1) / (s1 - s2)
            l1 = 2.0 * (math.exp(s1 * tp) - math.exp(s2 * tp)) / (J * (s1 - s2))
    return torque_max * l1
