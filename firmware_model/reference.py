"""Reference generator: theta_d and its first two derivatives (Assumption 2).

Fixed step, no clock: ``step()`` advances one controller period and writes
``theta_d``, ``theta_d_dot``, ``theta_d_ddot`` (rad, rad/s, rad/s^2).  The set-point
is a step at t = 0 (its derivatives are zero after it); the sinusoid is
``offset + amplitude * sin(2 pi f t)``.  C mapping: a struct with the three outputs and
a tick counter; time is ``tick * dt`` so it never drifts.
"""
from __future__ import annotations

import math

SETPOINT, SINE = 0, 1


class Reference:
    __slots__ = ("kind", "dt", "offset", "amplitude", "omega", "tick",
                 "theta_d", "theta_d_dot", "theta_d_ddot")

    def __init__(self, kind: int, dt: float, offset_rad: float, amplitude_rad: float = 0.0,
                 freq_Hz: float = 0.0):
        if kind not in (SETPOINT, SINE):
            raise ValueError(f"reference kind must be SETPOINT (0) or SINE (1), got {kind}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.kind, self.dt = kind, float(dt)
        self.offset, self.amplitude = float(offset_rad), float(amplitude_rad)
        self.omega = 2.0 * math.pi * float(freq_Hz)
        self.reset()

    def reset(self) -> None:
        self.tick = 0
        self.theta_d = self.theta_d_dot = self.theta_d_ddot = 0.0
        self._eval(0.0)

    def _eval(self, t: float) -> None:
        if self.kind == SETPOINT:
            self.theta_d, self.theta_d_dot, self.theta_d_ddot = self.offset, 0.0, 0.0
        else:
            s, c = math.sin(self.omega * t), math.cos(self.omega * t)
            a, w = self.amplitude, self.omega
            self.theta_d = self.offset + a * s
            self.theta_d_dot = a * w * c
            self.theta_d_ddot = -a * w * w * s

    def step(self) -> None:
        """Advance to the next controller tick."""
        self.tick += 1
        self._eval(self.tick * self.dt)

    def bounds(self) -> tuple[float, float, float]:
        """M1, M2, M3 of eq. (11) for this reference."""
        a, w = abs(self.amplitude), self.omega
        if self.kind == SETPOINT:
            return abs(self.offset), 0.0, 0.0
        return abs(self.offset) + a, a * w, a * w * w
