"""Reference generator: theta_d and its first two derivatives (Assumption 2).

Fixed step, no clock: ``step()`` advances one controller period and writes
``theta_d``, ``theta_d_dot``, ``theta_d_ddot`` (rad, rad/s, rad/s^2).  The set-point
is a step at t = 0 (its derivatives are zero after it); the sinusoid is
``offset + amplitude * sin(2 pi f t)``.  C mapping: a struct with the three outputs and
a tick counter; time is ``tick * dt`` so it never drifts.  Here the struct is the array
``Reference.r`` (layout: the index constants below) and the step is
:func:`reference_step`, compiled (firmware_model/jit.py).  A reference of kind EXTERNAL
(firmware_model/bus_reference.py) writes the outputs into the same array itself: the
compiled tick reads them and its step leaves them alone.
"""
from __future__ import annotations

import math

from firmware_model import layout
from firmware_model.jit import njit, py

SETPOINT, SINE, EXTERNAL = 0, 1, 2
# the array: constants, then state (the tick is a float: exact below 2**53)
(KIND, DT, OFFSET, AMPLITUDE, OMEGA, TICK, THETA_D, THETA_D_DOT, THETA_D_DDOT, SIZE) = range(10)


@njit
def reference_eval(r, t):
    """The outputs at time ``t`` [s] (EXTERNAL: the owner's, untouched)."""
    if r[KIND] == SETPOINT:
        r[THETA_D], r[THETA_D_DOT], r[THETA_D_DDOT] = r[OFFSET], 0.0, 0.0
    elif r[KIND] == SINE:
        w, a = r[OMEGA], r[AMPLITUDE]
        s, c = math.sin(w * t), math.cos(w * t)
        r[THETA_D] = r[OFFSET] + a * s
        r[THETA_D_DOT] = a * w * c
        r[THETA_D_DDOT] = -a * w * w * s


@njit
def reference_reset(r):
    r[TICK] = 0.0
    reference_eval(r, 0.0)


@njit
def reference_step(r):
    """Advance to the next controller tick."""
    r[TICK] += 1.0
    reference_eval(r, r[TICK] * r[DT])


class Reference:
    __slots__ = ("kind", "dt", "offset", "amplitude", "omega", "r")

    def __init__(self, kind: int, dt: float, offset_rad: float, amplitude_rad: float = 0.0,
                 freq_Hz: float = 0.0):
        if kind not in (SETPOINT, SINE):
            raise ValueError(f"reference kind must be SETPOINT (0) or SINE (1), got {kind}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.kind, self.dt = kind, float(dt)
        self.offset, self.amplitude = float(offset_rad), float(amplitude_rad)
        self.omega = 2.0 * math.pi * float(freq_Hz)
        self.r = r = layout.array(SIZE)
        r[KIND], r[DT], r[OFFSET], r[AMPLITUDE], r[OMEGA] = (kind, self.dt, self.offset,
                                                             self.amplitude, self.omega)
        self.reset()

    tick = layout.integer("r", TICK)
    theta_d = layout.real("r", THETA_D)
    theta_d_dot = layout.real("r", THETA_D_DOT)
    theta_d_ddot = layout.real("r", THETA_D_DDOT)

    def reset(self) -> None:
        py(reference_reset)(self.r)

    def step(self) -> None:
        """Advance to the next controller tick."""
        py(reference_step)(self.r)

    def bounds(self) -> tuple[float, float, float]:
        """M1, M2, M3 of eq. (11) for this reference."""
        a, w = abs(self.amplitude), self.omega
        if self.kind == SETPOINT:
            return abs(self.offset), 0.0, 0.0
        return abs(self.offset) + a, a * w, a * w * w
