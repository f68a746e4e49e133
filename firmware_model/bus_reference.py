"""A reference from the bus: theta_d and its first two derivatives from Reference frames
(0x160), with the staleness rule.  Used in place of ``firmware_model.reference.Reference``
(the same outputs ``theta_d``, ``theta_d_dot``, ``theta_d_ddot``, ``reset()``, ``step()``,
``bounds()``) when a bench says ``reference.source = "bus"``; docs/protocol.md, "Reference
from the bus", states the rule for a firmware author.

Two inputs, like the encoder sample: ``frame(mode, angle, rate)`` when a valid frame
arrives (the bridge's receive handler; the newest frame before a tick wins), and
``tick()`` at the start of every controller tick, running or not, because staleness is
the receive side's clock, not the loop's (a frame received while IDLE must not look fresh
an hour later).  ``step()``, the firmware's advance after a tick that ran the loop, does
nothing: the frames carry the trajectory's time.

Per tick, with ``age`` the ticks since the last accepted frame (0: it arrived since the
last tick):
- fresh (age <= ``timeout_ticks``), ANGLE: theta_d = angle, derivatives 0;
- fresh, ANGLE_RATE: a second-order hold, theta_d = angle + rate tau + a tau^2 / 2 with
  tau = age dt, for at most ``extrapolate_ticks``, then held with derivatives 0; ``a`` is
  the backward difference of the last two frames' rates over the ticks between them
  (0 after an ANGLE frame or a stale gap), clamped to +-M3;
- stale, RAMP: from where it is towards ``safe_rad`` at ``ramp_rad_s`` (theta_d_dot the
  ramp's rate), then there;
- stale, LATCH: held, derivatives 0, ``timed_out`` set: the bridge trips
  REFERENCE_TIMEOUT while the firmware is ARMED or RUNNING.
theta_d is clamped to +-M1 (derivatives 0 while clamped).  Before the first frame the
reference is stale, at the safe angle.  Frames beyond the bounds the law was designed for
(|angle| > M1, |rate| > M2, non-finite, an unknown mode) are refused and counted: they do
not refresh the reference.

Firmware form: constants at construction, floats and ints only, no clock, no I/O; in C a
struct and two functions, ``ref_frame`` (from the CAN receive interrupt, into a pending
slot) and ``ref_tick``.  The outputs live in a ``Reference``-layout array ``r`` of kind
EXTERNAL, which the compiled firmware tick reads like a scenario reference's.
"""
from __future__ import annotations

import math

from firmware_model import layout, reference as rf
from firmware_model.dbc_facts import ReferenceMode
from firmware_model.law import check_number

ANGLE, ANGLE_RATE = ReferenceMode.ANGLE, ReferenceMode.ANGLE_RATE
RAMP, LATCH = 0, 1
AGE_NEVER = 1 << 30                # "no frame since reset"; ages saturate here


class BusReference:
    __slots__ = ("dt", "timeout_ticks", "extrapolate_ticks", "on_stale", "safe", "ramp",
                 "M1", "M2", "M3",
                 "r", "age", "timed_out",
                 "_pending", "_p_mode", "_p_angle", "_p_rate",
                 "_mode", "_angle", "_rate", "_accel",
                 "frames", "refused", "timeouts")

    def __init__(self, dt: float, timeout_ticks: int, extrapolate_ticks: int, on_stale: int,
                 safe_rad: float, ramp_rad_s: float, max_angle_rad: float,
                 max_rate_rad_s: float, max_accel_rad_s2: float):
        check_number("dt", dt, 0.0, strict=True)
        for name, v in (("timeout_ticks", timeout_ticks), ("extrapolate_ticks", extrapolate_ticks)):
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < AGE_NEVER:
                raise ValueError(f"{name} must be an integer in [0, {AGE_NEVER}), got {v!r}")
        if on_stale not in (RAMP, LATCH):
            raise ValueError(f"on_stale must be RAMP ({RAMP}) or LATCH ({LATCH}), got {on_stale!r}")
        for name, v in (("max_angle_rad", max_angle_rad), ("max_rate_rad_s", max_rate_rad_s),
                        ("max_accel_rad_s2", max_accel_rad_s2)):
            check_number(name, v, 0.0)
        check_number("ramp_rad_s", ramp_rad_s, 0.0)
        if not (0 < ramp_rad_s <= max_rate_rad_s):
            raise ValueError(f"ramp_rad_s must be in (0, max_rate_rad_s = {max_rate_rad_s!r}], "
                             f"got {ramp_rad_s!r}")
        if not (math.isfinite(safe_rad) and abs(safe_rad) <= max_angle_rad):
            raise ValueError(f"safe_rad must be within +-max_angle_rad = {max_angle_rad!r}, "
                             f"got {safe_rad!r}")
        self.dt = float(dt)
        self.timeout_ticks, self.extrapolate_ticks, self.on_stale = timeout_ticks, extrapolate_ticks, on_stale
        self.safe, self.ramp = float(safe_rad), float(ramp_rad_s)
        self.M1, self.M2, self.M3 = float(max_angle_rad), float(max_rate_rad_s), float(max_accel_rad_s2)
        self.frames = self.refused = self.timeouts = 0
        self.r = layout.array(rf.SIZE)
        self.r[rf.KIND], self.r[rf.DT] = rf.EXTERNAL, self.dt
        self.reset()

    theta_d = layout.real("r", rf.THETA_D)
    theta_d_dot = layout.real("r", rf.THETA_D_DOT)
    theta_d_ddot = layout.real("r", rf.THETA_D_DDOT)

    def reset(self) -> None:
        """No frame yet: stale, at the safe angle (LATCH: timed out)."""
        self.age = AGE_NEVER
        self._pending = False
        self._p_mode, self._p_angle, self._p_rate = ANGLE, 0.0, 0.0
        self._mode, self._angle, self._rate, self._accel = ANGLE, self.safe, 0.0, 0.0
        self.theta_d, self.theta_d_dot, self.theta_d_ddot = self.safe, 0.0, 0.0
        self.timed_out = self.on_stale == LATCH

    @property
    def fresh(self) -> bool:
        return self.age <= self.timeout_ticks

    # -- inputs ---------------------------------------------------------------------
    def frame(self, mode: int, angle: float, rate: float) -> bool:
        """A valid Reference frame; applied at the next ``tick()``.  False: refused."""
        if mode == ANGLE:
            rate = 0.0                       # "ignored (send 0)" in ANGLE mode
        elif mode != ANGLE_RATE:
            self.refused += 1
            return False
        if not (abs(angle) <= self.M1 and abs(rate) <= self.M2):   # NaN fails too
            self.refused += 1
            return False
        self._pending = True
        self._p_mode, self._p_angle, self._p_rate = mode, float(angle), float(rate)
        self.frames += 1
        return True

    def tick(self) -> None:
        """The start of a controller tick: take a pending frame, age, evaluate."""
        if self._pending:
            self._take()
        elif self.age < AGE_NEVER:
            self.age += 1
            if self.age == self.timeout_ticks + 1:
                self.timeouts += 1
        if self.age <= self.timeout_ticks:
            self.timed_out = False
            self._hold()
        elif self.on_stale == RAMP:
            self._ramp()
        else:
            self.timed_out = True
            self.theta_d_dot = self.theta_d_ddot = 0.0

    def step(self) -> None:
        """The firmware's advance after a tick that ran the loop: nothing (see above)."""

    def bounds(self) -> tuple[float, float, float]:
        """M1, M2, M3 of eq. (11): what a frame may ask (beyond: refused)."""
        return self.M1, self.M2, self.M3

    # -- helpers ---------------------------------------------------------------------
    def _take(self) -> None:
        self._pending = False
        interval = self.age + 1                 # ticks between the previous frame and this
        accel = 0.0
        if self._p_mode == ANGLE_RATE and self._mode == ANGLE_RATE \
                and self.age <= self.timeout_ticks:
            accel = (self._p_rate - self._rate) / (interval * self.dt)
            accel = accel if accel <= self.M3 else self.M3
            accel = accel if accel >= -self.M3 else -self.M3
        self._mode, self._angle, self._rate, self._accel = \
            self._p_mode, self._p_angle, self._p_rate, accel
        self.age = 0

    def _hold(self) -> None:
        if self._mode == ANGLE:
            th, dot, ddot = self._angle, 0.0, 0.0
        else:
            n = self.age if self.age < self.extrapolate_ticks else self.extrapolate_ticks
            tau = n * self.dt
            a = self._accel
            th = self._angle + self._rate * tau + 0.5 * a * tau * tau
            if self.age < self.extrapolate_ticks:
                dot, ddot = self._rate + a * tau, a
            else:
                dot = ddot = 0.0
        if th > self.M1 or th < -self.M1:
            th, dot, ddot = (self.M1 if th > 0 else -self.M1), 0.0, 0.0
        self.theta_d, self.theta_d_dot, self.theta_d_ddot = th, dot, ddot

    def _ramp(self) -> None:
        d = self.safe - self.theta_d
        step = self.ramp * self.dt
        if abs(d) <= step:
            self.theta_d, self.theta_d_dot = self.safe, 0.0
        elif d > 0:
            self.theta_d, self.theta_d_dot = self.theta_d + step, self.ramp
        else:
            self.theta_d, self.theta_d_dot = self.theta_d - step, -self.ramp
        self.theta_d_ddot = 0.0
