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

Firmware form, like controller.py: constants at construction, no clock, no I/O, results
in fields, no allocation per step beyond Python's floats.  In C: one struct (the fields
below, the ring as ``uint32_t err_tick[TOL_MAX + 1]``) and ``void sup_step(sup_t *, ...)``;
tick arithmetic is unsigned differences, so it is wrap-safe.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_model.dbc_facts import ControllerFault, ControllerState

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


def _finite_at_least(v: float, bound: float) -> bool:
    return math.isfinite(v) and v >= bound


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


class Supervisor:
    """State struct + step.  Outputs: ``duty_pos``, ``duty_neg``, ``state``, ``fault``."""

    __slots__ = ("lim", "_stale_ticks", "_win", "_cap", "_e", "_g", "_inv_band", "_slew_step",
                 "state", "fault", "fault_tick", "tick", "duty_pos", "duty_neg",
                 "temp_pos_K", "temp_neg_K", "meas_pos_K", "meas_neg_K",
                 "derate", "derate_pos", "derate_neg",
                 "sample_ok", "request_ok", "e2e_in_window",
                 "_err_tick", "_err_head", "_err_n", "_e2e_last", "_armed_ticks", "_bad_req_ticks")

    def __init__(self, limits: SupervisorLimits):
        self.lim = L = limits
        self._stale_ticks = L.stale_ticks
        self._win = L.e2e_window_ticks
        self._cap = L.e2e_error_tolerance + 1
        a, dt = L.cooling_rate_per_s, L.dt_s
        self._e = math.exp(-a * dt)                                   # exact step of eq. (3)
        self._g = L.heating_gain_K_per_J * -math.expm1(-a * dt) / a   # K per W held over dt
        self._inv_band = 1.0 / (L.temp_limit_K - L.derate_start_K)
        self._slew_step = L.max_duty_slew_per_s * dt
        self._err_tick = [0] * self._cap          # fixed at construction (a C array)
        self.reset()

    def reset(self) -> None:
        """Power-on: BOOT, heaters off, wires assumed at ambient, no history."""
        self.state, self.fault, self.fault_tick, self.tick = BOOT, F_NONE, 0, 0
        self.duty_pos = self.duty_neg = 0.0
        self.temp_pos_K = self.temp_neg_K = 0.0
        self.meas_pos_K = self.meas_neg_K = math.nan
        self.derate = self.derate_pos = self.derate_neg = 1.0
        self.sample_ok = False          # last step: fresh, finite, within N1/N2
        self.request_ok = True          # last step: finite requests, not both wires
        self.e2e_in_window = 0          # errors in the window, counted up to tolerance+1
        for i in range(self._cap):
            self._err_tick[i] = 0
        self._err_head = self._err_n = 0
        self._e2e_last = 0
        self._armed_ticks = self._bad_req_ticks = 0

    # -- commands (between steps) ----------------------------------------------------------
    def boot_done(self) -> None:
        if self.state == BOOT:
            self.state = IDLE

    def arm(self) -> bool:
        """IDLE -> ARMED.  False, and nothing changes, in any other state."""
        if self.state != IDLE:
            return False
        self.state = ARMED
        self._armed_ticks = self._bad_req_ticks = 0
        return True

    def disarm(self) -> None:
        """ARMED/RUNNING -> IDLE, heaters off.  A latched FAULT stays latched, BOOT stays."""
        if self.state in (ARMED, RUNNING):
            self.state = IDLE
        self.duty_pos = self.duty_neg = 0.0

    def trip(self, code: int) -> None:
        """Latch a fault detected outside the supervisor (RIG_FAULT, OVERRUN, ...)."""
        if isinstance(code, bool) or not (isinstance(code, int) and code in F.__members__.values()
                                          and code != F_NONE):
            raise ValueError(f"fault code must be one of {', '.join(f'{f.value} {f.name}' for f in F if f)}, "
                             f"got {code!r}")
        code = F(code)
        self._latch(code)

    def clear_fault(self) -> bool:
        """FAULT -> IDLE only if every cause is gone, as seen by the last step: a fresh,
        in-range sample; finite, exclusive requests; no E2E error within the window; both
        wires (estimate and any measurement) below derate_start_K.  False otherwise."""
        if self.state != FAULT:
            return False
        cool = self.lim.derate_start_K
        if not (self.sample_ok and self.request_ok and self._e2e_clean()
                and self.temp_pos_K < cool and self.temp_neg_K < cool
                and not _finite_at_least(self.meas_pos_K, cool)
                and not _finite_at_least(self.meas_neg_K, cool)):
            return False
        self.state, self.fault = IDLE, F_NONE
        return True

    # -- the tick -------------------------------------------------------------------------
    def step(self, sample_age_ticks: int, e2e_errors_total: int, theta: float, omega: float,
             duty_pos_req: float, duty_neg_req: float,
             temp_pos_meas_K: float = math.nan, temp_neg_meas_K: float = math.nan) -> None:
        """One firmware tick; writes ``duty_pos``, ``duty_neg`` and the status fields.

        sample_age_ticks: ticks since the encoder sample the control law used this tick was
        received (0: this tick).  e2e_errors_total: cumulative rejected frames (E2E, length,
        range).  duty_*_req: the control law's output.  temp_*_meas_K: the rig's measurement
        above ambient, NaN (or any non-finite value) when it has none."""
        L = self.lim
        self.tick = k = self.tick + 1

        # 1., 3. the encoder sample: too old (or a negative age) is never looked at
        stale = not 0 <= sample_age_ticks <= self._stale_ticks
        in_range = abs(theta) <= L.max_angle_rad and abs(omega) <= L.max_rate_rad_s  # NaN: False
        self.sample_ok = not stale and in_range

        # 2. E2E: push this tick's new errors (at most tolerance+1 matter) into the ring
        new = e2e_errors_total - self._e2e_last
        self._e2e_last = e2e_errors_total
        if new > self._cap:
            new = self._cap
        while new > 0:                 # a counter that went backwards (reset) adds nothing
            self._err_tick[self._err_head] = k
            self._err_head = (self._err_head + 1) % self._cap
            if self._err_n < self._cap:
                self._err_n += 1
            new -= 1
        n_win = 0
        while n_win < self._err_n and \
                k - self._err_tick[(self._err_head - 1 - n_win) % self._cap] < self._win:
            n_win += 1                 # newest first: stop at the first one out of the window
        self.e2e_in_window = n_win
        e2e_bad = n_win >= self._cap   # more than the tolerance

        # 4. temperatures: a finite measurement raises the estimate (never lowers it)
        tp, tn = self.temp_pos_K, self.temp_neg_K
        self.meas_pos_K, self.meas_neg_K = temp_pos_meas_K, temp_neg_meas_K
        if math.isfinite(temp_pos_meas_K) and temp_pos_meas_K > tp:
            tp = temp_pos_meas_K
        if math.isfinite(temp_neg_meas_K) and temp_neg_meas_K > tn:
            tn = temp_neg_meas_K
        self.derate_pos = dr_p = self._derate(tp)
        self.derate_neg = dr_n = self._derate(tn)
        self.derate = dr_p if dr_p < dr_n else dr_n
        hot = tp >= L.temp_limit_K or tn >= L.temp_limit_K

        # 5a. requests: saturate into [0, max_duty]; NaN and negative mean "off"
        finite_req = math.isfinite(duty_pos_req) and math.isfinite(duty_neg_req)
        rp = self._saturate(duty_pos_req)
        rn = self._saturate(duty_neg_req)
        both = rp > 0.0 and rn > 0.0
        self.request_ok = finite_req and not both

        # state machine: measurement faults first, then the ARMED -> RUNNING edge, then the
        # request faults (which only matter while the output could follow them)
        st = self.state
        if st == ARMED or st == RUNNING:
            cause = F_NONE
            fresh = sample_age_ticks == 0    # received this tick: the only way into RUNNING
            if st == RUNNING and stale:
                cause = F_ENCODER_TIMEOUT
            elif st == ARMED and not fresh:  # waiting for a first sample, not for ever
                self._armed_ticks += 1
                if self._armed_ticks > self._stale_ticks:
                    cause = F_ENCODER_TIMEOUT
            if cause == F_NONE and e2e_bad:
                cause = F_E2E_ERRORS
            if cause == F_NONE and not stale and not in_range:
                cause = F_OUT_OF_RANGE
            if cause == F_NONE and hot:
                cause = F_OVERTEMP
            if cause == F_NONE and st == ARMED and fresh:
                self.state = st = RUNNING
            if cause == F_NONE and st == RUNNING:
                self._bad_req_ticks = 0 if finite_req else self._bad_req_ticks + 1
                if both:
                    cause = F_INTERLOCK
                elif self._bad_req_ticks > self._stale_ticks:
                    cause = F_INVALID_REQUEST
            if cause != F_NONE:
                self._latch(cause)
                st = FAULT

        # 5b. output: derate, then limit the rise (falling is always allowed: cutting heat
        # is safe, and an instant fall keeps the wires exclusive when the request swaps)
        if st == RUNNING:
            dp = self._slew(rp * dr_p, self.duty_pos)
            dn = self._slew(rn * dr_n, self.duty_neg)
        else:
            dp = dn = 0.0
        self.duty_pos, self.duty_neg = dp, dn

        # 6. observer: exact step of eq. (3) with the power held over the coming tick
        p = L.p_max_W
        self.temp_pos_K = tp * self._e + self._g * (dp * p)
        self.temp_neg_K = tn * self._e + self._g * (dn * p)

    # -- helpers (inline functions in C) -----------------------------------------------------
    def _latch(self, code: int) -> None:
        """First reason wins: a later fault never overwrites the root cause."""
        if self.state != FAULT:
            self.state, self.fault, self.fault_tick = FAULT, code, self.tick
        self.duty_pos = self.duty_neg = 0.0

    def _saturate(self, r: float) -> float:
        if not r > 0.0:                # negative, zero, NaN
            return 0.0
        return r if r < self.lim.max_duty else self.lim.max_duty     # +inf -> max_duty

    def _derate(self, t: float) -> float:
        f = (self.lim.temp_limit_K - t) * self._inv_band
        return 1.0 if f >= 1.0 else (f if f > 0.0 else 0.0)

    def _slew(self, target: float, prev: float) -> float:
        up = prev + self._slew_step
        return target if target <= up or target - up < SLEW_SNAP else up

    def _e2e_clean(self) -> bool:
        """No E2E error counted within the window ending at the last step."""
        return self._err_n == 0 or \
            self.tick - self._err_tick[(self._err_head - 1) % self._cap] >= self._win

    # -- for tests and logs ------------------------------------------------------------------
    def is_safe_output(self) -> bool:
        """The output invariant: duties in [0, max_duty], never both wires, and zero unless
        RUNNING on a sample that was fresh, finite and in range."""
        dp, dn, m = self.duty_pos, self.duty_neg, self.lim.max_duty
        if not (0.0 <= dp <= m and 0.0 <= dn <= m) or (dp > 0.0 and dn > 0.0):
            return False
        return (dp == 0.0 and dn == 0.0) or (self.state == RUNNING and self.sample_ok)
