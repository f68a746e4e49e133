"""Baseline law: the relay variable-structure controller of Grant & Hayward (IEEE Control
Systems Magazine 17(3), 1997) for an antagonistic SMA pair, as firmware.

The switching function is the tracking error's sliding variable, signed so that s > 0
asks for positive motion (which the positive wire makes):

    s = lambda (theta_d - theta) + (theta_d' - omega)        [rad/s]

and the relay with a dead band of half-width delta = lambda * deadband [rad/s]:

    s >  delta:   positive wire at on_duty, negative off
    s < -delta:   negative wire at on_duty, positive off
    |s| <= delta: the wire driven last at hold_duty, the other off (hold_duty = 0: both
                  off, the plain relay with a dead band)

The dead band is stated as the position error at rest (omega = theta_d' = 0) that
switches the relay, ``deadband`` [rad].  ``hold_duty`` is this project's addition (0
reproduces the relay); an SMA wire holds its position without power while it cools
through its hysteresis gap, so the dead band alone holds the flap for a while.

Firmware form, like sliding_mode.py; a non-finite input drives neither wire.
"""
from __future__ import annotations

from dataclasses import dataclass

from firmware_model.law import check_gains, refuse_non_finite


@dataclass(frozen=True)
class RelayGains:
    lambda_per_s: float
    deadband_rad: float
    on_duty: float
    hold_duty: float

    def __post_init__(self):
        check_gains(self, ("lambda_per_s", "on_duty"), ("deadband_rad", "hold_duty"))
        if self.on_duty > 1 or self.hold_duty > 1:
            raise ValueError(f"duties are in [0, 1]: on_duty {self.on_duty}, hold_duty {self.hold_duty}")


class RelayVscLaw:
    """Registered as ``controller.law = "relay"`` (a ControlLaw)."""

    TELEMETRY = {"relay_s_rad_s": "s", "relay_side": "side"}
    __slots__ = ("g", "_delta", "s", "side", "duty_pos", "duty_neg", "input_fault")

    def __init__(self, gains: RelayGains):
        self.g = gains
        self._delta = gains.lambda_per_s * gains.deadband_rad
        self.reset()

    def reset(self) -> None:
        self.s = 0.0
        self.side = 0.0                # +1 the positive wire was driven last, -1 negative
        self.duty_pos = self.duty_neg = 0.0
        self.input_fault = False

    def telemetry(self) -> dict:
        return {"s": self.s, "side": self.side}

    def step(self, theta: float, omega: float, theta_d: float, theta_d_dot: float,
             theta_d_ddot: float) -> None:
        if refuse_non_finite(self, theta, omega, theta_d, theta_d_dot, theta_d_ddot):
            return
        g = self.g
        s = g.lambda_per_s * (theta_d - theta) + (theta_d_dot - omega)
        self.s = s
        if s > self._delta:
            self.side = 1.0
            self.duty_pos, self.duty_neg = g.on_duty, 0.0
        elif s < -self._delta:
            self.side = -1.0
            self.duty_pos, self.duty_neg = 0.0, g.on_duty
        elif self.side > 0.0:
            self.duty_pos, self.duty_neg = g.hold_duty, 0.0
        elif self.side < 0.0:
            self.duty_pos, self.duty_neg = 0.0, g.hold_duty
        else:
            self.duty_pos = self.duty_neg = 0.0
