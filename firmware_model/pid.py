"""Baseline law: PID on the flap angle with an antagonistic split, as firmware.

Per step, with e = theta_d - theta [rad] (positive: the flap must turn positive, which
the positive wire does):

    p   = k_p e
    d   = -k_d omega_f         derivative on the measurement, never on the reference, so
                               a set-point step gives no derivative kick; omega_f is the
                               measured rate through a first-order low-pass (backward
                               Euler, corner f_d), the encoder's difference being noisy
    ff  = g_ff * hold(theta_d) optional feed-forward: the duty that holds theta_d at rest
                               (a table made at configure time from the plant model,
                               hil/bench/builtin.py), signed like theta_d
    v   = p + i + d + ff       signed duty: v > 0 heats the positive wire, v < 0 the
                               negative one, |v| saturated to 1; never both
    i  += k_i e dt             anti-windup by conditional integration: not while v is
                               saturated and e would push it further; |i| <= i_max

Units: duty (0..1 of P_max) per rad, per rad s, rad/s.  An SMA wire only heats: the
integral carries the power that holds a wire in its band, and crosses zero (hands over
to the other wire) when the flap must go the other way.

Firmware form, like sliding_mode.py: constants at construction, ``step`` reads its
arguments and its fields, writes its outputs into fields, no clock, no I/O; a
non-finite input drives neither wire and leaves the state untouched.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from firmware_model.law import check_gains, refuse_non_finite


@dataclass(frozen=True)
class PidGains:
    dt_s: float
    kp_per_rad: float             # duty per rad of error
    ki_per_rad_s: float           # duty per rad s
    kd_s_per_rad: float           # duty per rad/s of measured rate
    deriv_filter_Hz: float        # corner of the measured rate's low-pass
    integral_max: float           # |i| bound, in duty
    ff_gain: float                # 0: no feed-forward
    hold_table: tuple = ()        # ((theta_rad, duty), ...) for theta >= 0, increasing theta

    def __post_init__(self):
        check_gains(self, ("dt_s", "deriv_filter_Hz"),
                    ("kp_per_rad", "ki_per_rad_s", "kd_s_per_rad", "integral_max", "ff_gain"))
        th = [p[0] for p in self.hold_table]
        if self.ff_gain > 0 and (len(th) < 2 or any(b <= a for a, b in zip(th, th[1:]))):
            raise ValueError("feed-forward needs a hold table of >= 2 points, theta increasing")


def table_lookup(table, x: float, xs=None) -> float:
    """Linear interpolation in ((x, y), ...), held constant beyond both ends.  ``xs``: the
    table's x column, made once by a caller that looks up every tick (a bisection, no
    allocation)."""
    if xs is None:
        xs = [p[0] for p in table]
    if x <= xs[0]:
        return table[0][1]
    i = bisect.bisect_left(xs, x)            # the first x_i >= x; i >= 1 here
    if i == len(xs):
        return table[-1][1]
    (x0, y0), (x1, y1) = table[i - 1], table[i]
    return y0 + (y1 - y0) * (x - x0) / (x1 - x0)


class PidLaw:
    """Registered as ``controller.law = "pid"`` (a ControlLaw)."""

    TELEMETRY = {"pid_p": "p", "pid_i": "i", "pid_d": "d", "pid_ff": "ff", "pid_v": "v"}
    __slots__ = ("g", "_a", "_b", "_xs", "omega_f", "_primed", "p", "i", "d", "ff", "v",
                 "duty_pos", "duty_neg", "input_fault")

    def __init__(self, gains: PidGains):
        self.g = gains
        tau = 1.0 / (2.0 * math.pi * gains.deriv_filter_Hz)
        self._a = tau / (tau + gains.dt_s)           # backward-Euler low-pass
        self._b = gains.dt_s / (tau + gains.dt_s)
        self._xs = tuple(p[0] for p in gains.hold_table)
        self.reset()

    def reset(self) -> None:
        self.omega_f = 0.0
        self._primed = False
        self.p = self.i = self.d = self.ff = self.v = 0.0
        self.duty_pos = self.duty_neg = 0.0
        self.input_fault = False

    def telemetry(self) -> dict:
        return {"p": self.p, "i": self.i, "d": self.d, "ff": self.ff, "v": self.v,
                "omega_f": self.omega_f}

    def step(self, theta: float, omega: float, theta_d: float, theta_d_dot: float,
             theta_d_ddot: float) -> None:
        if refuse_non_finite(self, theta, omega, theta_d, theta_d_dot, theta_d_ddot):
            return
        g = self.g
        if self._primed:
            self.omega_f = self._a * self.omega_f + self._b * omega
        else:                              # the first sample starts the filter at itself
            self.omega_f, self._primed = omega, True
        e = theta_d - theta
        p = g.kp_per_rad * e
        d = -g.kd_s_per_rad * self.omega_f
        ff = 0.0
        if g.ff_gain > 0.0:
            ff = g.ff_gain * math.copysign(table_lookup(g.hold_table, abs(theta_d), self._xs), theta_d)
        v = p + self.i + d + ff
        # conditional integration: integrate unless saturated with e pushing further out
        if not ((v >= 1.0 and e > 0.0) or (v <= -1.0 and e < 0.0)):
            i = self.i + g.ki_per_rad_s * e * g.dt_s
            self.i = min(max(i, -g.integral_max), g.integral_max)
        self.p, self.d, self.ff, self.v = p, d, ff, v
        duty = min(abs(v), 1.0)
        if v > 0.0:
            self.duty_pos, self.duty_neg = duty, 0.0
        elif v < 0.0:
            self.duty_pos, self.duty_neg = 0.0, duty
        else:
            self.duty_pos = self.duty_neg = 0.0
