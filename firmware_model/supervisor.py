"""The firmware's safety supervisor: the only path from the control law to the heaters.

States (= ControllerStatus.state)::

    BOOT --boot_done()--> IDLE --arm()--> ARMED --step on a sample of this tick--> RUNNING
    ARMED/RUNNING --a protection trips in step()--> FAULT (latched, reason in ``fault``)
    any state --trip(code)--> FAULT      (faults detected outside: RIG_FAULT, OVERRUN, ...)
    ARMED/RUNNING --disarm()--> IDLE     FAULT --clear_fault(), every cause gone--> IDLE

Heaters are driven only in RUNNING; every other state outputs 0/0.  A fault latches the
first reason; ``clear_fault`` returns to IDLE (never straight back to RUNNING: re-arming
is an explicit act) and only when every cause is gone (docs/safety.md, "Clearing").

Per ``step`` (one firmware tick, fixed dt) the supervisor
  1. ages the encoder sample: older than ``stale_after_s`` is never used;
  2. windows the cumulative E2E error count (a ring of the last tolerance+1 error ticks);
  3. checks the angle and rate against N1, N2 of Assumption 2 (NaN fails the check);
  4. takes the thermal observer's estimate, raised to the rig's measurement when finite;
  5. turns the control law's requests into duties: saturate -> interlock -> derate ->
     rise-slew limit; and
  6. advances the observer, eq. (3) dT/dt = -a T + b P, exactly over the tick with the
     power actually commanded.

Firmware form, like sliding_mode.py: constants at construction, no clock, no I/O, results
in fields, no allocation per step.  In C: one struct (the fields below, the ring as
``uint32_t err_tick[TOL_MAX + 1]``) and ``void sup_step(sup_t *, ...)``; tick arithmetic
is unsigned differences, so it is wrap-safe.  Here the struct is two arrays,
``Supervisor.f`` (reals) and ``Supervisor.i`` (integers, the ring at its end), laid out
by the index constants below, and the step is :func:`supervisor_step`, compiled
(firmware_model/jit.py); the class gives the fields back as attributes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_model import layout
from firmware_model.dbc_facts import ControllerFault, ControllerState
from firmware_model.jit import njit, py

# states and fault codes are ControllerStatus's, from the DBC's value tables
BOOT, IDLE, ARMED, RUNNING, FAULT = ControllerState
F = ControllerFault
(F_NONE, F_ENCODER_TIMEOUT, F_RIG_STATUS_TIMEOUT, F_E2E_ERRORS, F_RIG_FAULT, F_OVERRUN,
 F_REFERENCE_TIMEOUT, F_OUT_OF_RANGE, F_OVERTEMP, F_INTERLOCK, F_INVALID_REQUEST,
 F_OPERATOR_STOP) = F
# F_OVERTEMP: a wire's temperature (estimate or measurement) at/above temp_limit_K;
# F_INTERLOCK: the law asked for both wires at once; F_INVALID_REQUEST: non-finite
# requests for longer than the staleness limit; F_OVERRUN: the loop cannot keep its
# period (detected by the real-time runner, hil/runtime/loops.py, tripped here);
# F_REFERENCE_TIMEOUT: a reference from the bus went stale (tripped by its source, under
# reference.on_stale = "latch"); F_OPERATOR_STOP: the operator's emergency stop (an
# OperatorCommand STOP frame, tripped by the bridge; cleared like any other fault)
E2E_TOLERANCE_MAX = 255   # bounds the ring in C
SLEW_SNAP = 1e-9          # a ramp within this of its target has reached it (float sums)


def _check(name, v, ok, allowed):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not ok(v):
        raise ValueError(f"{name} must be {allowed}, got {v!r}")


@dataclass(frozen=True, kw_only=True)
class SupervisorLimits:
    dt_s: float                    # [s] firmware period
    stale_after_s: float           # [s] older encoder samples are never used
    e2e_error_tolerance: int       # [-] E2E errors allowed within e2e_window_s
    e2e_window_s: float            # [s]
    max_angle_rad: float           # [rad] N1 of Assumption 2
    max_rate_rad_s: float          # [rad/s] N2 of Assumption 2
    p_max_W: float                 # [W] heater power at duty 1
    cooling_rate_per_s: float      # [1/s] a of eq. (3), the observer's model
    heating_gain_K_per_J: float    # [K/J] b of eq. (3)
    derate_start_K: float          # [K above ambient] duty scaled down linearly from here ...
    temp_limit_K: float            # [K above ambient] ... to 0 here; at/above -> FAULT OVERTEMP
    max_duty: float = 1.0          # [-] saturation
    max_duty_slew_per_s: float     # [1/s] rise-rate limit per wire; inf = none

    def __post_init__(self):
        fin = math.isfinite
        for name in ("dt_s", "e2e_window_s", "max_angle_rad", "max_rate_rad_s", "p_max_W",
                     "cooling_rate_per_s", "heating_gain_K_per_J", "temp_limit_K"):
            _check(name, getattr(self, name), lambda v: fin(v) and v > 0, "a finite number > 0")
        _check("stale_after_s", self.stale_after_s, lambda v: fin(v) and v >= 0,
               "a finite number >= 0")
        _check("e2e_error_tolerance", self.e2e_error_tolerance,
               lambda v: isinstance(v, int) and 0 <= v <= E2E_TOLERANCE_MAX,
               f"an integer in [0, {E2E_TOLERANCE_MAX}]")
        _check("e2e_window_s", self.e2e_window_s, lambda v: v >= self.dt_s,
               f"at least dt_s = {self.dt_s!r}")
        _check("derate_start_K", self.derate_start_K,
               lambda v: fin(v) and 0 <= v < self.temp_limit_K,
               f"a finite number in [0, temp_limit_K = {self.temp_limit_K!r})")
        _check("max_duty", self.max_duty, lambda v: 0 < v <= 1, "in (0, 1]")
        _check("max_duty_slew_per_s", self.max_duty_slew_per_s, lambda v: v > 0,
               "a number > 0 (inf: no limit)")
        for name in ("stale_after_s", "e2e_window_s"):   # tick counts fit a C int32
            _check(name, getattr(self, name), lambda v: v / self.dt_s < 2.0 ** 31,
                   f"below 2**31 ticks of dt_s = {self.dt_s!r}")

    @property
    def stale_ticks(self) -> int:
        """Largest sample age n (ticks) with n * dt_s <= stale_after_s, in float arithmetic
        exactly as written, so ``age * dt_s > stale_after_s`` <=> ``age > stale_ticks``."""
        n = int(self.stale_after_s / self.dt_s)
        while n * self.dt_s > self.stale_after_s:
            n -= 1
        while (n + 1) * self.dt_s <= self.stale_after_s:
            n += 1
        return n

    @property
    def e2e_window_ticks(self) -> int:
        """An error counted at tick j is in the window at tick k while k - j < this."""
        return max(1, int(round(self.e2e_window_s / self.dt_s)))


# the real array: constants, then state
(E, G, INV_BAND, SLEW_STEP, MAX_ANGLE, MAX_RATE, P_MAX, TEMP_LIMIT, DERATE_START, MAX_DUTY,
 DUTY_POS, DUTY_NEG, TEMP_POS, TEMP_NEG, MEAS_POS, MEAS_NEG, DERATE, DERATE_POS, DERATE_NEG,
 F_SIZE) = range(20)
# the integer array: constants, then state, then the ring of error ticks (CAP entries)
(STALE_TICKS, WIN, CAP, STATE, FAULT_CODE, FAULT_TICK, TICK, SAMPLE_OK, REQUEST_OK,
 E2E_IN_WINDOW, ERR_HEAD, ERR_N, E2E_LAST, ARMED_TICKS, BAD_REQ_TICKS, RING) = range(16)
_STATES, _FAULTS = tuple(ControllerState), tuple(ControllerFault)


# -- the step and its helpers (inline functions in C) --------------------------------------
@njit
def latch(f, i, code):
    """First reason wins: a later fault never overwrites the root cause."""
    if i[STATE] != FAULT:
        i[STATE], i[FAULT_CODE], i[FAULT_TICK] = FAULT, code, i[TICK]
    f[DUTY_POS] = 0.0
    f[DUTY_NEG] = 0.0


@njit
def _saturate(f, r):
    if not r > 0.0:                # negative, zero, NaN
        return 0.0
    return r if r < f[MAX_DUTY] else f[MAX_DUTY]     # +inf -> max_duty


@njit
def _derate(f, t):
    x = (f[TEMP_LIMIT] - t) * f[INV_BAND]
    return 1.0 if x >= 1.0 else (x if x > 0.0 else 0.0)


@njit
def _slew(f, target, prev):
    up = prev + f[SLEW_STEP]
    return target if target <= up or target - up < SLEW_SNAP else up


@njit
def _e2e_window(i, k):
    """Errors within the window ending at tick k, newest first, counted up to CAP."""
    cap, n = i[CAP], 0
    while n < i[ERR_N] and k - i[RING + (i[ERR_HEAD] - 1 - n) % cap] < i[WIN]:
        n += 1                     # stop at the first one out of the window
    return n


@njit
def supervisor_step(f, i, sample_age_ticks, e2e_errors_total, theta, omega, duty_pos_req,
                    duty_neg_req, temp_pos_meas_K, temp_neg_meas_K):
    """One firmware tick (Supervisor.step says what the arguments are)."""
    i[TICK] += 1
    k = i[TICK]
    # 1., 3. the encoder sample: too old (or a negative age) is never looked at
    stale = not 0 <= sample_age_ticks <= i[STALE_TICKS]
    in_range = abs(theta) <= f[MAX_ANGLE] and abs(omega) <= f[MAX_RATE]   # NaN: False
    i[SAMPLE_OK] = not stale and in_range
    # 2. E2E: push this tick's new errors (at most tolerance+1 matter) into the ring
    cap = i[CAP]
    new = e2e_errors_total - i[E2E_LAST]
    i[E2E_LAST] = e2e_errors_total
    if new > cap:
        new = cap
    while new > 0:                 # a counter that went backwards (reset) adds nothing
        i[RING + i[ERR_HEAD]] = k
        i[ERR_HEAD] = (i[ERR_HEAD] + 1) % cap
        if i[ERR_N] < cap:
            i[ERR_N] += 1
        new -= 1
    n_win = _e2e_window(i, k)
    i[E2E_IN_WINDOW] = n_win
    e2e_bad = n_win >= cap         # more than the tolerance
    # 4. temperatures: a finite measurement raises the estimate (never lowers it)
    tp, tn = f[TEMP_POS], f[TEMP_NEG]
    f[MEAS_POS], f[MEAS_NEG] = temp_pos_meas_K, temp_neg_meas_K
    if math.isfinite(temp_pos_meas_K) and temp_pos_meas_K > tp:
        tp = temp_pos_meas_K
    if math.isfinite(temp_neg_meas_K) and temp_neg_meas_K > tn:
        tn = temp_neg_meas_K
    dr_p, dr_n = _derate(f, tp), _derate(f, tn)
    f[DERATE_POS], f[DERATE_NEG] = dr_p, dr_n
    f[DERATE] = dr_p if dr_p < dr_n else dr_n
    hot = tp >= f[TEMP_LIMIT] or tn >= f[TEMP_LIMIT]
    # 5a. requests: saturate into [0, max_duty]; NaN and negative mean "off"
    finite_req = math.isfinite(duty_pos_req) and math.isfinite(duty_neg_req)
    rp = _saturate(f, duty_pos_req)
    rn = _saturate(f, duty_neg_req)
    both = rp > 0.0 and rn > 0.0
    i[REQUEST_OK] = finite_req and not both
    # state machine: measurement faults first, then the ARMED -> RUNNING edge, then the
    # request faults (which only matter while the output could follow them)
    st = i[STATE]
    if st == ARMED or st == RUNNING:
        cause = F_NONE
        fresh = sample_age_ticks == 0    # received this tick: the only way into RUNNING
        if st == RUNNING and stale:
            cause = F_ENCODER_TIMEOUT
        elif st == ARMED and not fresh:  # waiting for a first sample, not for ever
            i[ARMED_TICKS] += 1
            if i[ARMED_TICKS] > i[STALE_TICKS]:
                cause = F_ENCODER_TIMEOUT
        if cause == F_NONE and e2e_bad:
            cause = F_E2E_ERRORS
        if cause == F_NONE and not stale and not in_range:
            cause = F_OUT_OF_RANGE
        if cause == F_NONE and hot:
            cause = F_OVERTEMP
        if cause == F_NONE and st == ARMED and fresh:
            i[STATE] = st = RUNNING
        if cause == F_NONE and st == RUNNING:
            i[BAD_REQ_TICKS] = 0 if finite_req else i[BAD_REQ_TICKS] + 1
            if both:
                cause = F_INTERLOCK
            elif i[BAD_REQ_TICKS] > i[STALE_TICKS]:
                cause = F_INVALID_REQUEST
        if cause != F_NONE:
            latch(f, i, cause)
            st = FAULT
    # 5b. output: derate, then limit the rise (falling is always allowed: cutting heat
    # is safe, and an instant fall keeps the wires exclusive when the request swaps)
    if st == RUNNING:
        dp = _slew(f, rp * dr_p, f[DUTY_POS])
        dn = _slew(f, rn * dr_n, f[DUTY_NEG])
    else:
        dp = dn = 0.0
    f[DUTY_POS], f[DUTY_NEG] = dp, dn
    # 6. observer: exact step of eq. (3) with the power held over the coming tick
    p = f[P_MAX]
    f[TEMP_POS] = tp * f[E] + f[G] * (dp * p)
    f[TEMP_NEG] = tn * f[E] + f[G] * (dn * p)


@njit
def supervisor_reset(f, i):
    """Power-on: BOOT, heaters off, wires assumed at ambient, no history."""
    i[STATE], i[FAULT_CODE], i[FAULT_TICK], i[TICK] = BOOT, F_NONE, 0, 0
    f[DUTY_POS] = f[DUTY_NEG] = 0.0
    f[TEMP_POS] = f[TEMP_NEG] = 0.0
    f[MEAS_POS] = f[MEAS_NEG] = math.nan
    f[DERATE] = f[DERATE_POS] = f[DERATE_NEG] = 1.0
    i[SAMPLE_OK] = 0               # last step: fresh, finite, within N1/N2
    i[REQUEST_OK] = 1              # last step: finite requests, not both wires
    i[E2E_IN_WINDOW] = 0           # errors in the window, counted up to tolerance+1
    i[ERR_HEAD] = i[ERR_N] = i[E2E_LAST] = i[ARMED_TICKS] = i[BAD_REQ_TICKS] = 0
    i[RING:] = 0


@njit
def supervisor_clear_fault(f, i, cool):
    """Supervisor.clear_fault, on the arrays; ``cool`` = derate_start_K."""
    if i[STATE] != FAULT:
        return False
    clean = i[ERR_N] == 0 or i[TICK] - i[RING + (i[ERR_HEAD] - 1) % i[CAP]] >= i[WIN]
    if not (i[SAMPLE_OK] and i[REQUEST_OK] and clean
            and f[TEMP_POS] < cool and f[TEMP_NEG] < cool
            and not (math.isfinite(f[MEAS_POS]) and f[MEAS_POS] >= cool)
            and not (math.isfinite(f[MEAS_NEG]) and f[MEAS_NEG] >= cool)):
        return False
    i[STATE], i[FAULT_CODE] = IDLE, F_NONE
    return True


class Supervisor:
    """State arrays + step.  Outputs: ``duty_pos``, ``duty_neg``, ``state``, ``fault``."""
    __slots__ = ("lim", "f", "i")

    def __init__(self, limits: SupervisorLimits):
        self.lim = L = limits
        a, dt = L.cooling_rate_per_s, L.dt_s
        self.f = f = layout.array(F_SIZE)
        f[E] = math.exp(-a * dt)                                  # exact step of eq. (3)
        f[G] = L.heating_gain_K_per_J * -math.expm1(-a * dt) / a  # K per W held over dt
        f[INV_BAND] = 1.0 / (L.temp_limit_K - L.derate_start_K)
        f[SLEW_STEP] = L.max_duty_slew_per_s * dt
        f[MAX_ANGLE], f[MAX_RATE], f[P_MAX] = L.max_angle_rad, L.max_rate_rad_s, L.p_max_W
        f[TEMP_LIMIT], f[DERATE_START], f[MAX_DUTY] = (L.temp_limit_K, L.derate_start_K,
                                                       L.max_duty)
        cap = L.e2e_error_tolerance + 1           # the ring: fixed at construction (a C array)
        self.i = i = layout.array(RING + cap, np.int64)
        i[STALE_TICKS], i[WIN], i[CAP] = L.stale_ticks, L.e2e_window_ticks, cap
        self.reset()

    state = layout.member("i", STATE, _STATES)
    fault = layout.member("i", FAULT_CODE, _FAULTS)
    fault_tick = layout.integer("i", FAULT_TICK)
    tick = layout.integer("i", TICK)
    sample_ok = layout.flag("i", SAMPLE_OK, "last step: fresh, finite, within N1/N2")
    request_ok = layout.flag("i", REQUEST_OK, "last step: finite requests, not both wires")
    e2e_in_window = layout.integer("i", E2E_IN_WINDOW, "errors in the window, up to tolerance+1")
    duty_pos = layout.real("f", DUTY_POS)
    duty_neg = layout.real("f", DUTY_NEG)
    temp_pos_K = layout.real("f", TEMP_POS, "the observer's estimate")
    temp_neg_K = layout.real("f", TEMP_NEG)
    meas_pos_K = layout.real("f", MEAS_POS, "the last measurement given (NaN: none)")
    meas_neg_K = layout.real("f", MEAS_NEG)
    derate = layout.real("f", DERATE)
    derate_pos = layout.real("f", DERATE_POS)
    derate_neg = layout.real("f", DERATE_NEG)

    def reset(self) -> None:
        """Power-on: BOOT, heaters off, wires assumed at ambient, no history."""
        py(supervisor_reset)(self.f, self.i)

    # -- commands (between steps) ----------------------------------------------------------
    def boot_done(self) -> None:
        if self.i[STATE] == BOOT:
            self.i[STATE] = IDLE

    def arm(self) -> bool:
        """IDLE -> ARMED.  False, and nothing changes, in any other state."""
        i = self.i
        if i[STATE] != IDLE:
            return False
        i[STATE] = ARMED
        i[ARMED_TICKS] = i[BAD_REQ_TICKS] = 0
        return True

    def disarm(self) -> None:
        """ARMED/RUNNING -> IDLE, heaters off.  A latched FAULT stays latched, BOOT stays."""
        if self.i[STATE] in (ARMED, RUNNING):
            self.i[STATE] = IDLE
        self.f[DUTY_POS] = self.f[DUTY_NEG] = 0.0

    def trip(self, code: int) -> None:
        """Latch a fault detected outside the supervisor (RIG_FAULT, OVERRUN, ...)."""
        if isinstance(code, bool) or not (isinstance(code, int) and code in F.__members__.values()
                                          and code != F_NONE):
            raise ValueError(f"fault code must be one of {', '.join(f'{f.value} {f.name}' for f in F if f)}, "
                             f"got {code!r}")
        py(latch)(self.f, self.i, int(code))

    def clear_fault(self) -> bool:
        """FAULT -> IDLE only if every cause is gone, as seen by the last step: a fresh,
        in-range sample; finite, exclusive requests; no E2E error within the window; both
        wires (estimate and any measurement) below derate_start_K.  False otherwise."""
        return bool(py(supervisor_clear_fault)(self.f, self.i, self.lim.derate_start_K))

    # -- the tick -------------------------------------------------------------------------
    def step(self, sample_age_ticks: int, e2e_errors_total: int, theta: float, omega: float,
             duty_pos_req: float, duty_neg_req: float,
             temp_pos_meas_K: float = math.nan, temp_neg_meas_K: float = math.nan) -> None:
        """One firmware tick; writes ``duty_pos``, ``duty_neg`` and the status fields.
        sample_age_ticks: ticks since the encoder sample the control law used this tick was
        received (0: this tick).  e2e_errors_total: cumulative rejected frames (E2E, length,
        range).  duty_*_req: the control law's output.  temp_*_meas_K: the rig's measurement
        above ambient, NaN (or any non-finite value) when it has none."""
        supervisor_step(self.f, self.i, int(sample_age_ticks), int(e2e_errors_total),
                        float(theta), float(omega), float(duty_pos_req), float(duty_neg_req),
                        float(temp_pos_meas_K), float(temp_neg_meas_K))

    # -- for tests and logs ------------------------------------------------------------------
    def is_safe_output(self) -> bool:
        """The output invariant: duties in [0, max_duty], never both wires, and zero unless
        RUNNING on a sample that was fresh, finite and in range."""
        dp, dn, m = self.duty_pos, self.duty_neg, self.lim.max_duty
        if not (0.0 <= dp <= m and 0.0 <= dn <= m) or (dp > 0.0 and dn > 0.0):
            return False
        return (dp == 0.0 and dn == 0.0) or (self.state == RUNNING and self.sample_ok)
