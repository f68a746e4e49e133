"""The control law of Lechevin & Rabbath as firmware: C1 (sliding mode with boundary
layer) in series with C2 (PD phase lead), and the antagonistic output stage.

Per step, with x1 = theta, x2 = theta':
    x1~ = x1 - theta_d,  x2~ = x2 - theta_d',  z = x2~ + lambda x1~          (18)
    u   = (U/b1) tanh(z/eps)                                                (19)
    z'  = (theta'' - theta_d'') + lambda x2~                                (from 18)
    u'  = (U/b1) z' / (eps cosh^2(z/eps))                                   (41)
    w   = k_p u + k_d u'                                                    (14), (41)
theta'' is not measured: it is the filtered numerical derivative of the measured
rate, D(s) = s/(tau s + 1) discretised by backward Euler (tau = 1/(2 pi f_c)).

At the rest reference (theta_d = 0 with theta_d' = theta_d'' = 0: the both-cold
equilibrium) C2's output is 0: no wire is heated, whatever the error (docs/model.md,
"At rest").

Output stage (the sign convention of docs/model.md): w > 0 asks the flap to turn
towards negative angles, so it heats the *negative* wire with duty min(w/P_max, 1);
w < 0 heats the positive wire with duty min(-w/P_max, 1).  Exactly one wire, or none,
is driven.  A non-finite input or w drives none.

Firmware form: constants are fixed at construction, the step reads only its
arguments and the law's own fields, writes its outputs into fields (no return
allocation), never reads a clock, never does I/O.  In C this is a struct holding the
constants, the two filter states and the outputs, and a void step(struct*, 5 floats);
here the struct is the array ``SlidingModeLaw.s`` (layout: the index constants below)
and the step is :func:`law_step`, compiled (firmware_model/jit.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_model import layout, reference as rf, supervisor as sv
from firmware_model.firmware import REQ_NEG, REQ_POS, firmware_supervise
from firmware_model.jit import njit
from firmware_model.law import check_gains


@dataclass(frozen=True)
class ControllerGains:
    dt_s: float                 # controller period
    lambda_per_s: float         # lambda > 0 of the sliding variable
    epsilon_rad_s: float        # boundary-layer width eps > 0 (z is in rad/s)
    U_over_b1: float            # amplitude of u, in units of the hysteresis output h
    kp_W: float                 # k_p: W per unit of u
    kd_W_s: float               # k_d: W per unit of u' (W s)
    deriv_cutoff_Hz: float      # corner of the filtered differentiator
    p_max_W: float              # heater power at duty 1, per wire

    def __post_init__(self):
        check_gains(self, ("dt_s", "lambda_per_s", "epsilon_rad_s", "U_over_b1",
                           "deriv_cutoff_Hz", "p_max_W"), ("kp_W", "kd_W_s"))


# the array: constants, then the filter state and the outputs
(LAMBDA, UB1, INV_EPS, C1, C2, INV_PMAX, KP, KD,
 OMEGA_PREV, PRIMED, ACCEL_F, Z, Z_DOT, U, U_DOT, W, W_P, W_D, DUTY_POS, DUTY_NEG,
 INPUT_FAULT, SIZE) = range(22)
STATE = OMEGA_PREV          # reset zeroes the array from here on
# the attributes that read a field, by name (TELEMETRY's attributes among them)
FIELD = {"accel_f": ACCEL_F, "z": Z, "z_dot": Z_DOT, "u": U, "u_dot": U_DOT, "w": W,
         "w_p": W_P, "w_d": W_D, "duty_pos": DUTY_POS, "duty_neg": DUTY_NEG}


@njit
def law_step(s, theta, omega, theta_d, theta_d_dot, theta_d_ddot):
    """One fixed-dt step; results in ``s[DUTY_POS]``, ``s[DUTY_NEG]`` and the terms."""
    # any NaN or infinity among the inputs makes the sum non-finite: drive nothing
    # and leave the filter state untouched
    if not math.isfinite(theta + omega + theta_d + theta_d_dot + theta_d_ddot):
        s[DUTY_POS] = 0.0
        s[DUTY_NEG] = 0.0
        s[INPUT_FAULT] = 1.0
        return
    s[INPUT_FAULT] = 0.0
    # filtered derivative of the measured rate; the first sample only primes it
    if s[PRIMED] != 0.0:
        s[ACCEL_F] = s[C1] * s[ACCEL_F] + s[C2] * (omega - s[OMEGA_PREV])
    else:
        s[PRIMED] = 1.0
    s[OMEGA_PREV] = omega

    e1 = theta - theta_d
    e2 = omega - theta_d_dot
    lam = s[LAMBDA]
    z = e2 + lam * e1
    th = math.tanh(z * s[INV_EPS])
    u = s[UB1] * th
    z_dot = (s[ACCEL_F] - theta_d_ddot) + lam * e2
    u_dot = s[UB1] * s[INV_EPS] * (1.0 - th * th) * z_dot   # sech^2 = 1 - tanh^2
    if theta_d == 0.0 and theta_d_dot == 0.0 and theta_d_ddot == 0.0:
        # the rest reference: theta = 0 is the both-cold equilibrium of (2), which u = 0
        # holds with no heat; near it both wires are below their transformation band,
        # where (31) does not hold, and heating one wire then the other is a limit
        # cycle, not a correction: the spring returns the flap (docs/model.md, "At rest")
        w_p = w_d = 0.0
    else:
        w_p = s[KP] * u
        w_d = s[KD] * u_dot
    w = w_p + w_d
    s[Z], s[Z_DOT], s[U], s[U_DOT] = z, z_dot, u, u_dot
    s[W_P], s[W_D], s[W] = w_p, w_d, w

    duty = abs(w) * s[INV_PMAX]
    if not duty <= 1.0:          # also catches NaN: saturate, then decide below
        duty = 1.0 if duty == duty else 0.0
    if w > 0.0:
        s[DUTY_POS], s[DUTY_NEG] = 0.0, duty
    elif w < 0.0:
        s[DUTY_POS], s[DUTY_NEG] = duty, 0.0
    else:                        # zero or NaN: no wire
        s[DUTY_POS] = 0.0
        s[DUTY_NEG] = 0.0


@njit
def firmware_tick(s, r, f, i, w, fresh, age, e2e, theta, omega, temp_pos, temp_neg):
    """The firmware's whole tick with this law (state ``s``): its step on a fresh sample
    while ARMED or RUNNING, then the supervisor (``firmware_supervise``)."""
    st = i[sv.STATE]
    if fresh and (st == sv.ARMED or st == sv.RUNNING):
        law_step(s, theta, omega, r[rf.THETA_D], r[rf.THETA_D_DOT], r[rf.THETA_D_DDOT])
        w[REQ_POS], w[REQ_NEG] = s[DUTY_POS], s[DUTY_NEG]
    return firmware_supervise(r, f, i, w, fresh, age, e2e, theta, omega, temp_pos, temp_neg)


class SlidingModeLaw:
    """The paper's law, registered as ``controller.law = "paper"`` (a ControlLaw)."""

    # recorded per step (column -> attribute): sliding variable, C1 and C2 outputs
    TELEMETRY = {"z_rad_s": "z", "u": "u", "w_W": "w"}
    # its compiled form (firmware_model/law.py): the whole tick, and where its fields are
    COMPILED_TICK = firmware_tick
    STATE_FIELDS = FIELD
    __slots__ = ("g", "s")

    def __init__(self, gains: ControllerGains):
        self.g = g = gains
        tau = 1.0 / (2.0 * math.pi * g.deriv_cutoff_Hz)
        self.s = s = layout.array(SIZE)
        s[LAMBDA], s[UB1], s[INV_EPS] = g.lambda_per_s, g.U_over_b1, 1.0 / g.epsilon_rad_s
        s[C1], s[C2] = tau / (tau + g.dt_s), 1.0 / (tau + g.dt_s)
        s[INV_PMAX], s[KP], s[KD] = 1.0 / g.p_max_W, g.kp_W, g.kd_W_s
        self.reset()

    accel_f = layout.real("s", ACCEL_F)
    z = layout.real("s", Z)
    z_dot = layout.real("s", Z_DOT)
    u = layout.real("s", U)
    u_dot = layout.real("s", U_DOT)
    w = layout.real("s", W)
    w_p = layout.real("s", W_P)
    w_d = layout.real("s", W_D)
    duty_pos = layout.real("s", DUTY_POS)
    duty_neg = layout.real("s", DUTY_NEG)
    input_fault = layout.flag("s", INPUT_FAULT)

    def reset(self) -> None:
        self.s[STATE:] = 0.0

    def telemetry(self) -> dict:
        """The internal terms (for logs and series; not called per tick)."""
        return {"z": self.z, "z_dot": self.z_dot, "u": self.u, "u_dot": self.u_dot,
                "w": self.w, "w_p": self.w_p, "w_d": self.w_d, "accel_f": self.accel_f}

    def step(self, theta: float, omega: float, theta_d: float, theta_d_dot: float,
             theta_d_ddot: float) -> None:
        """One fixed-dt step; results in ``duty_pos``, ``duty_neg`` and the terms."""
        law_step(self.s, float(theta), float(omega), float(theta_d), float(theta_d_dot),
                 float(theta_d_ddot))
