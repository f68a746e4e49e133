"""What the rig's microcontroller measures and reports: encoder angle and rate.

Angle: the true angle plus optional Gaussian noise, quantised to the encoder's
counts per revolution (round to the nearest count, ties to even).  Rate: as an MCU
computes it, the backward difference of successive quantised angles over the time
between them, through a first-order low-pass (backward Euler, corner
``rate_filter_Hz``).  Deterministic for a given seed.  A non-finite angle (a plant that
diverged) reads as NaN, which the firmware's range check refuses.

The sensor's state is the array ``Encoder.e`` (layout: the index constants below) and a
sample is :func:`encoder_sample`, compiled; the noise is drawn by the caller (the
object from its generator, the compiled offline loop in blocks from the same one).
"""
from __future__ import annotations

import math

import numpy as np

from hil.physics.jit import njit

(Q, DT, TAU, C1, C2, NOISE_RAD, PREV, RATE, ANGLE, PRIMED, SIZE) = range(11)


@njit
def encoder_sample(e, theta, z, dt_s):
    """One sample of angle ``theta`` [rad] with standard-normal draw ``z`` (used only with
    noise), ``dt_s`` after the previous one; results in ``e[ANGLE]``, ``e[RATE]``."""
    if e[NOISE_RAD] > 0.0:
        theta += e[NOISE_RAD] * z
    x = theta / e[Q]
    angle = round(x) * e[Q] if math.isfinite(x) else math.nan
    if e[PRIMED] != 0.0:
        if dt_s == e[DT]:
            raw = (angle - e[PREV]) / e[DT]
            e[RATE] = e[C1] * e[RATE] + e[C2] * raw
        else:
            raw = (angle - e[PREV]) / dt_s
            e[RATE] = (e[TAU] * e[RATE] + dt_s * raw) / (e[TAU] + dt_s)
    e[PRIMED] = 1.0
    e[PREV] = angle
    e[ANGLE] = angle


class Encoder:
    # dt and noise_rad also as floats: each sample reads them, cheaper than the array
    __slots__ = ("dt", "noise_rad", "rng", "e")

    def __init__(self, counts_per_rev: int, dt_s: float, rate_filter_Hz: float,
                 angle_noise_deg: float = 0.0, seed: int = 1):
        self.dt = float(dt_s)
        tau = 1.0 / (2.0 * math.pi * rate_filter_Hz)
        self.noise_rad = math.radians(angle_noise_deg)
        self.rng = np.random.default_rng(seed)
        self.e = e = np.zeros(SIZE)
        e[Q], e[DT], e[TAU] = 2.0 * math.pi / counts_per_rev, self.dt, tau
        e[NOISE_RAD] = self.noise_rad
        e[C1], e[C2] = tau / (tau + dt_s), dt_s / (tau + dt_s)
        self.reset()
        encoder_sample(e.copy(), 0.0, 0.0, self.dt)   # load the compiled sample now

    rate = property(lambda self: float(self.e[RATE]))
    angle = property(lambda self: float(self.e[ANGLE]))

    def reset(self) -> None:
        self.e[PREV:] = 0.0

    def draw(self, n: int) -> np.ndarray:
        """The next ``n`` noise draws (zeros without noise: nothing is drawn)."""
        return self.rng.standard_normal(n) if self.noise_rad > 0.0 else np.zeros(n)

    def sample(self, theta_rad: float, dt_s: float | None = None) -> None:
        """Take one sample; results in ``angle`` (rad) and ``rate`` (rad/s).

        ``dt_s``: the time since the previous sample when it is not the nominal period
        (a late tick in real time): an MCU divides by the time that actually elapsed."""
        z = float(self.rng.standard_normal()) if self.noise_rad > 0.0 else 0.0
        encoder_sample(self.e, float(theta_rad), z, self.dt if dt_s is None else float(dt_s))
