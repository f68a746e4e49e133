"""Safety supervisor: each protection at its threshold, the state machine, the output
invariants for any input sequence, determinism."""
import dataclasses
import math
import pathlib
import re

import pytest
from hypothesis import given, settings, strategies as st

from firmware_model import supervisor as sv
from firmware_model.supervisor import (ARMED, BOOT, FAULT, IDLE, RUNNING, Supervisor,
                                       SupervisorLimits)

BASE = dict(dt_s=1e-3, stale_after_s=5e-3, e2e_error_tolerance=2, e2e_window_s=10e-3,
            max_angle_rad=0.5, max_rate_rad_s=40.0, p_max_W=5.0, cooling_rate_per_s=15.0,
            heating_gain_K_per_J=400.0, derate_start_K=80.0, temp_limit_K=100.0,
            max_duty_slew_per_s=math.inf)


def limits(**over) -> SupervisorLimits:
    return SupervisorLimits(**{**BASE, **over})


def running(**over) -> Supervisor:
    s = Supervisor(limits(**over))
    s.boot_done()
    assert s.arm()
    s.step(0, 0, 0.0, 0.0, 0.0, 0.0)
    assert s.state == RUNNING
    return s


def go(s, pos=0.0, neg=0.0, age=0, errs=0, theta=0.0, omega=0.0, tp=math.nan, tn=math.nan):
    s.step(age, errs, theta, omega, pos, neg, tp, tn)
    return s.duty_pos, s.duty_neg


def test_states_and_codes_are_the_dbcs_enums():
    """The supervisor's states and fault codes are the DBC's value tables, through the
    generated facts (held against the DBC itself in tests/test_protocol_facts.py)."""
    from firmware_model.dbc_facts import ControllerFault, ControllerState
    assert (sv.BOOT, sv.IDLE, sv.ARMED, sv.RUNNING, sv.FAULT) == tuple(ControllerState)
    assert sv.F_ENCODER_TIMEOUT is ControllerFault.ENCODER_TIMEOUT
    assert (sv.F_OVERTEMP, sv.F_INTERLOCK, sv.F_INVALID_REQUEST) == (8, 9, 10)


# -- limits ------------------------------------------------------------------------------
@pytest.mark.parametrize("field, bad", [
    ("dt_s", 0.0), ("dt_s", math.nan), ("stale_after_s", -1e-3), ("stale_after_s", math.inf),
    ("e2e_error_tolerance", -1), ("e2e_error_tolerance", 1.5), ("e2e_error_tolerance", 256),
    ("e2e_error_tolerance", True), ("e2e_window_s", 1e-4), ("max_angle_rad", 0.0),
    ("max_rate_rad_s", -1.0), ("p_max_W", math.inf), ("cooling_rate_per_s", 0.0),
    ("heating_gain_K_per_J", -4.1), ("derate_start_K", 100.0), ("derate_start_K", -1.0),
    ("temp_limit_K", math.nan), ("max_duty", 0.0), ("max_duty", 1.01),
    ("max_duty_slew_per_s", 0.0), ("stale_after_s", 3e6),
])
def test_limits_reject_bad_values_naming_the_field(field, bad):
    with pytest.raises(ValueError, match=field):
        limits(**{field: bad})


def test_limits_are_keyword_only_and_frozen():
    with pytest.raises(TypeError):
        SupervisorLimits(*BASE.values())
    with pytest.raises(dataclasses.FrozenInstanceError):
        limits().dt_s = 1.0


@given(st.floats(1e-6, 1e-1), st.floats(0, 1.0), st.integers(0, 10**6))
def test_stale_ticks_matches_the_float_definition(dt, stale, age):
    n = limits(dt_s=dt, stale_after_s=stale, e2e_window_s=1.0).stale_ticks
    assert (age * dt > stale) == (age > n)


# -- arming and the state machine ------------------------------------------------------------
def test_no_duty_before_arm_and_first_fresh_step_runs():
    s = Supervisor(limits())
    assert s.state == BOOT and not s.arm()
    assert go(s, pos=0.5) == (0.0, 0.0)
    s.boot_done()
    assert s.state == IDLE
    assert go(s, pos=0.5) == (0.0, 0.0) and s.state == IDLE
    assert s.arm() and s.state == ARMED
    assert not s.arm()
    assert go(s, pos=0.5, age=3) == (0.0, 0.0) and s.state == ARMED   # not new: wait
    assert go(s, pos=0.5, age=0) == (0.5, 0.0) and s.state == RUNNING


def test_armed_waits_for_fresh_data_at_most_the_staleness_limit():
    s = Supervisor(limits())
    s.boot_done()
    s.arm()
    n = s.lim.stale_ticks
    assert n == 5
    for age in (10**6, 1, 5, 2, 3):              # old or merely usable samples: keep waiting
        go(s, pos=0.5, age=age)
        assert s.state == ARMED and s.duty_pos == 0.0
    go(s, pos=0.5, age=1)
    assert (s.state, s.fault, s.fault_tick) == (FAULT, sv.F_ENCODER_TIMEOUT, n + 1)


def test_disarm_returns_to_idle_but_never_clears_a_fault():
    s = running()
    go(s, pos=0.3)
    s.disarm()
    assert (s.state, s.duty_pos) == (IDLE, 0.0)
    assert go(s, pos=0.3) == (0.0, 0.0)
    s = running()
    s.trip(sv.F_RIG_FAULT)
    s.disarm()
    assert (s.state, s.fault) == (FAULT, sv.F_RIG_FAULT)


def test_trip_latches_the_first_reason_and_rejects_unknown_codes():
    s = running()
    go(s, pos=0.3)
    s.trip(sv.F_OVERRUN)
    assert (s.state, s.fault, s.fault_tick, s.duty_pos) == (FAULT, sv.F_OVERRUN, 2, 0.0)
    go(s, pos=0.3, age=99)                       # a second cause does not overwrite it
    s.trip(sv.F_RIG_FAULT)
    assert s.fault == sv.F_OVERRUN
    for bad in (0, max(sv.F) + 1, -1, 2.0):
        with pytest.raises(ValueError, match="fault code"):
            s.trip(bad)


def test_fault_latched_until_cleared_then_idle_and_rearm_needed():
    s = running()
    go(s, pos=0.4, age=6)
    assert (s.state, s.fault) == (FAULT, sv.F_ENCODER_TIMEOUT)
    for _ in range(20):                          # the cause goes away: still latched
        assert go(s, pos=0.4) == (0.0, 0.0)
    assert s.state == FAULT
    assert s.clear_fault()
    assert (s.state, s.fault) == (IDLE, sv.F_NONE)
    assert not s.clear_fault()                   # only in FAULT
    assert go(s, pos=0.4) == (0.0, 0.0)
    assert s.arm()
    assert go(s, pos=0.4) == (0.4, 0.0) and s.state == RUNNING


def test_clear_refused_while_stale_data_persists():
    s = running()
    go(s, age=6)
    go(s, age=7)
    assert not s.clear_fault() and s.state == FAULT
    go(s, age=0)
    assert s.clear_fault()


def test_clear_refused_while_out_of_range():
    s = running()
    go(s, theta=0.6)
    assert s.fault == sv.F_OUT_OF_RANGE
    assert not s.clear_fault()
    go(s, theta=0.1)
    assert s.clear_fault()


def test_clear_refused_while_e2e_window_not_clean():
    s = running()                                # tick 1
    go(s, errs=3)                                # tick 2: 3 > tolerance 2
    assert s.fault == sv.F_E2E_ERRORS
    win = s.lim.e2e_window_ticks
    for _ in range(win - 1):                     # ticks 3 .. 11: error at tick 2 in window
        go(s, errs=3)
        assert not s.clear_fault()
    go(s, errs=3)                                # tick 12: 12 - 2 = window
    assert s.clear_fault()


def test_clear_refused_while_hot_estimate_or_measurement():
    s = running()
    go(s, tp=100.0)
    assert s.fault == sv.F_OVERTEMP
    go(s, tp=79.0)                               # measured below derate_start, estimate not
    assert s.temp_pos_K > 80.0 and not s.clear_fault()
    while s.temp_pos_K >= 80.0:
        go(s)
    go(s, tn=80.0)                               # a measurement at derate_start still counts
    assert not s.clear_fault()
    s = running()
    s.trip(sv.F_RIG_FAULT)
    for _ in range(100):
        go(s, tn=80.0)
    assert s.temp_neg_K < 80.0 and not s.clear_fault()
    go(s, tn=79.9)
    assert s.clear_fault()


def test_clear_refused_while_requests_invalid():
    s = running()
    go(s, pos=0.1, neg=0.1)
    assert s.fault == sv.F_INTERLOCK
    assert not s.clear_fault()
    go(s, pos=math.nan)
    assert not s.clear_fault()
    go(s, neg=0.2)
    assert s.clear_fault()


# -- protections -----------------------------------------------------------------------------
def test_stale_sample_trips_at_the_exact_tick():
    s = running()                                # tick 1 used a fresh sample
    for age in range(1, 6):                      # 5 ticks x 1 ms = stale_after_s: still usable
        assert go(s, pos=0.2, age=age) == (0.2, 0.0)
    assert go(s, pos=0.2, age=6) == (0.0, 0.0)
    assert (s.state, s.fault, s.fault_tick) == (FAULT, sv.F_ENCODER_TIMEOUT, 7)


def test_negative_age_is_never_fresh():
    s = running()
    assert go(s, pos=0.2, age=-1) == (0.0, 0.0) and s.fault == sv.F_ENCODER_TIMEOUT


def test_e2e_tolerance_boundary_within_the_window():
    s = running()                                # tick 1; window 10 ticks, tolerance 2
    go(s, errs=1)                                # tick 2
    go(s, errs=2)                                # tick 3
    for _ in range(7):                           # ticks 4..10
        assert go(s, pos=0.1, errs=2) == (0.1, 0.0)
    assert s.e2e_in_window == 2
    go(s, pos=0.1, errs=3)                       # tick 11: 11 - 2 < 10, three in window
    assert (s.state, s.fault, s.fault_tick) == (FAULT, sv.F_E2E_ERRORS, 11)


def test_e2e_errors_outside_the_window_do_not_accumulate():
    s = running()
    go(s, errs=1)                                # tick 2
    go(s, errs=2)                                # tick 3
    for _ in range(8):                           # ticks 4..11
        go(s, errs=2)
    go(s, pos=0.1, errs=3)                       # tick 12: the error of tick 2 has left
    assert s.state == RUNNING and s.e2e_in_window == 2
    for k in range(200):                         # one error every 5 ticks: 2 per window
        assert go(s, pos=0.1, errs=3 + (k + 1) // 5) == (0.1, 0.0)


def test_e2e_burst_in_one_tick_and_counter_reset():
    s = running(e2e_error_tolerance=0)
    go(s, errs=0)
    go(s, errs=-5)                               # counter went backwards: re-baseline, no error
    assert s.state == RUNNING
    s = running(e2e_error_tolerance=3)
    go(s, errs=1000)                             # many at once: trips, ring stays bounded
    assert s.fault == sv.F_E2E_ERRORS and s.e2e_in_window == 4


@pytest.mark.parametrize("which", ["theta", "omega"])
def test_angle_and_rate_bounds_n1_n2(which):
    bound = BASE["max_angle_rad"] if which == "theta" else BASE["max_rate_rad_s"]
    for v in (bound, -bound):
        s = running()
        assert go(s, pos=0.1, **{which: v}) == (0.1, 0.0)
    for v in (math.nextafter(bound, math.inf), -math.nextafter(bound, math.inf), math.nan,
              math.inf):
        s = running()
        assert go(s, pos=0.1, **{which: v}) == (0.0, 0.0)
        assert (s.state, s.fault) == (FAULT, sv.F_OUT_OF_RANGE)


def test_out_of_range_while_armed_never_runs():
    s = Supervisor(limits())
    s.boot_done()
    s.arm()
    go(s, pos=0.1, theta=-0.7)
    assert (s.state, s.fault) == (FAULT, sv.F_OUT_OF_RANGE)


@given(a=st.floats(0.05, 100.0), b=st.floats(1.0, 500.0), d=st.floats(0.0, 1.0),
       n=st.integers(1, 400))
@settings(max_examples=60, deadline=None)
def test_observer_matches_the_exact_exponential(a, b, d, n):
    """Constant duty from ambient: T(t) = (b P d / a)(1 - exp(-a t)) (reference answer)."""
    s = running(cooling_rate_per_s=a, heating_gain_K_per_J=b, derate_start_K=1e8,
                temp_limit_K=2e8)
    s.temp_pos_K = 0.0                           # the arming step commanded nothing
    for _ in range(n):
        go(s, pos=d)
    exact = b * 5.0 * d / a * -math.expm1(-a * n * 1e-3)
    assert s.temp_pos_K == pytest.approx(exact, rel=1e-9, abs=1e-12)
    assert s.temp_neg_K == 0.0


def test_observer_cools_exactly_after_heating():
    s = running()
    go(s, tp=50.0)                               # measurement raises the estimate
    for _ in range(99):
        go(s)
    assert s.temp_pos_K == pytest.approx(50.0 * math.exp(-15.0 * 0.1), rel=1e-12)


@pytest.mark.parametrize("t", [0.0, 80.0, 85.0, 90.0, 97.5, 99.999])
def test_derate_is_linear_between_start_and_limit(t):
    s = running()
    go(s, pos=0.8, tp=t)
    f = min(1.0, (100.0 - t) / 20.0)
    assert s.derate_pos == pytest.approx(f) and s.derate_neg == 1.0 and s.derate == s.derate_pos
    assert s.duty_pos == pytest.approx(0.8 * f, rel=1e-12)
    s = running()
    go(s, neg=0.8, tn=t)
    assert s.duty_neg == pytest.approx(0.8 * f, rel=1e-12) and s.derate == s.derate_neg


def test_measured_temperature_at_the_limit_cuts_and_latches():
    s = running()
    go(s, pos=0.5, tn=math.nextafter(100.0, 0.0))
    assert s.state == RUNNING
    assert go(s, pos=0.5, tn=100.0) == (0.0, 0.0)
    assert (s.state, s.fault) == (FAULT, sv.F_OVERTEMP)
    for _ in range(3000):                        # long cool-down: still latched
        assert go(s, pos=0.5) == (0.0, 0.0)
    assert s.state == FAULT and s.clear_fault()


def test_observer_alone_trips_overtemp():
    """No sensor: 2 K per tick at full duty, a 1 K derate band: the estimate jumps the
    band and the hard limit cuts at the next tick."""
    s = running(derate_start_K=10.0, temp_limit_K=11.0, cooling_rate_per_s=1e-3)
    k = 0
    while s.state == RUNNING:
        go(s, pos=1.0)
        k += 1
        assert k < 20
    assert s.fault == sv.F_OVERTEMP and s.duty_pos == 0.0
    assert s.temp_pos_K >= 11.0 * math.exp(-1e-3 * 1e-3) - 1e-12


def test_measured_temperature_raises_but_never_lowers_the_estimate():
    s = running()
    e, g = math.exp(-15e-3), 400.0 * -math.expm1(-15e-3) / 15.0
    go(s, pos=0.5, tp=40.0)
    assert s.temp_pos_K == pytest.approx(40.0 * e + g * 2.5, rel=1e-12)
    before = s.temp_pos_K
    go(s, tp=0.0)                                # a cooler reading does not lower it
    assert s.temp_pos_K == pytest.approx(before * e, rel=1e-12)
    go(s, tp=math.nan, tn=math.inf)              # non-finite: no sensor
    assert s.temp_neg_K == 0.0 and s.state == RUNNING


def test_interlock_both_requested_is_a_fault_and_drives_neither():
    s = running()
    assert go(s, pos=0.3, neg=1e-9) == (0.0, 0.0)
    assert (s.state, s.fault) == (FAULT, sv.F_INTERLOCK)


def test_swap_of_wires_is_instant_and_exclusive_under_slew():
    s = running(max_duty_slew_per_s=100.0)
    for _ in range(20):
        go(s, pos=1.0)
    assert s.duty_pos == 1.0
    assert go(s, neg=1.0) == (0.0, pytest.approx(0.1))  # fall instant, rise limited


def test_slew_full_scale_takes_one_over_slew_seconds():
    s = running(max_duty_slew_per_s=100.0)       # 0.1 per 1 ms tick: 10 ticks to 1
    out = [go(s, pos=1.0)[0] for _ in range(12)]
    for n, d in enumerate(out[:9], start=1):
        assert d == pytest.approx(0.1 * n) and d < 1.0
    assert out[9:] == [1.0, 1.0, 1.0]
    assert all(b - a <= 0.1 + 1e-12 for a, b in zip([0.0] + out, out))


def test_saturation_and_nonsense_requests():
    s = running(max_duty=0.8)
    assert go(s, pos=5.0) == (0.8, 0.0)
    assert go(s, pos=math.inf) == (0.8, 0.0)
    assert go(s, pos=-3.0) == (0.0, 0.0)
    assert go(s, neg=math.nan) == (0.0, 0.0)
    assert go(s, neg=-math.inf, pos=0.5) == (0.5, 0.0)
    assert s.state == RUNNING


def test_non_finite_request_off_at_once_fault_after_the_staleness_limit():
    s = running()
    for _ in range(s.lim.stale_ticks):
        assert go(s, pos=math.nan, neg=0.2) == (0.0, 0.2)
        assert s.state == RUNNING
    go(s, neg=0.2)                               # a finite request restarts the count
    for _ in range(s.lim.stale_ticks):
        go(s, pos=math.nan)
    go(s, pos=math.nan)
    assert (s.state, s.fault) == (FAULT, sv.F_INVALID_REQUEST)


# -- properties ------------------------------------------------------------------------------
# Per-tick inputs: mostly nominal, with every kind of nonsense mixed in.  Weights come from
# repeated entries of sampled_from (one_of weights its branches evenly), which also keeps
# generation cheap enough for long sequences.
NAN, INF = math.nan, math.inf
NASTY = [NAN, INF, -INF, 1e300, -1e300, 5e-324, -0.0]
N1, N2 = BASE["max_angle_rad"], BASE["max_rate_rad_s"]
temp = st.sampled_from([NAN] * 100 + [0.0, 39.9, 80.0, 99.9, 100.0, 150.0, -5.0] + NASTY)
angle = st.one_of(st.floats(-0.45, 0.45), st.sampled_from(
    [0.45 * math.sin(k) for k in range(60)] + [N1, -N1, math.nextafter(N1, 1.0), -0.6, N2, 2.0]
    + NASTY))
unit = st.floats(0.0, 1.0)
duties = st.one_of(
    st.tuples(unit, st.just(0.0)), st.tuples(st.just(0.0), unit),
    st.sampled_from([(0.0, 0.0)] * 10 + [(1.0, 0.0), (0.0, 1.0), (0.3, 0.0), (0.0, 0.7)] * 10
                    + [(0.5, 0.5), (1e-300, 1.0), (-1.0, 0.2), (7.0, 0.0), (0.0, -INF)]
                    + [(x, 0.0) for x in NASTY] + [(0.0, x) for x in NASTY] + [(NAN, NAN)]))
age_in = st.sampled_from([0] * 60 + [1, 2, 3, 5, 6, 8, 100, -1, 2**40])
errs_in = st.sampled_from([0] * 100 + [1, 1, 2, 5])
cmd = st.sampled_from(["step"] * 14 + ["arm", "arm", "clear", "clear", "disarm", "boot"])
tick_in = st.builds(lambda c, age, e, th, om, d, tp, tn: (c, age, e, th, om, *d, tp, tn),
                    cmd, age_in, errs_in, angle, angle, duties, temp, temp)
lims = st.builds(limits, stale_after_s=st.sampled_from([0.0, 1e-3, 2.5e-3, 5e-3]),
                 e2e_error_tolerance=st.integers(0, 3),
                 max_duty=st.sampled_from([1.0, 0.7]),
                 max_duty_slew_per_s=st.sampled_from([math.inf, 300.0, 1000.0]),
                 derate_start_K=st.sampled_from([80.0, 80.0, 40.0, 0.0]))


def run(lim, seq, eager=False):
    """Boot and arm, then the sequence: commands between steps, any step inputs.  eager:
    also clear and re-arm whenever allowed (an operator leaning on the button), which keeps
    the supervisor in RUNNING, at the edge of its protections, far more of the time."""
    s = Supervisor(lim)
    s.boot_done()
    s.arm()
    errs = 0
    for cmd, age, new_errs, theta, omega, rp, rn, tp, tn in seq:
        if cmd == "boot":
            s.boot_done()
        elif cmd == "arm":
            s.arm()
        elif cmd == "clear":
            s.clear_fault()
        elif cmd == "disarm":
            s.disarm()
        if eager:
            s.clear_fault()
            s.arm()
        errs += new_errs
        s.step(age, errs, theta, omega, rp, rn, tp, tn)
        yield s, age


@given(lims, st.lists(tick_in, min_size=20, max_size=100), st.booleans())
@settings(max_examples=250, deadline=None)
def test_outputs_always_safe_for_any_frame_sequence(lim, seq, eager):
    for s, age in run(lim, seq, eager):
        dp, dn = s.duty_pos, s.duty_neg
        assert 0.0 <= dp <= 1.0 and 0.0 <= dn <= 1.0
        assert dp <= lim.max_duty and dn <= lim.max_duty
        assert dp == 0.0 or dn == 0.0
        if age * lim.dt_s > lim.stale_after_s or age < 0:
            assert dp == 0.0 and dn == 0.0
        if s.state != RUNNING:
            assert dp == 0.0 and dn == 0.0
        assert s.is_safe_output()
        assert 0.0 <= s.derate <= 1.0
        assert math.isfinite(s.temp_pos_K) and math.isfinite(s.temp_neg_K)


def _snapshot(s):
    return tuple(float(v).hex() if isinstance(v, float) else repr(v)
                 for v in (getattr(s, n) for n in Supervisor.__slots__ if n != "lim"))


@given(lims, st.lists(tick_in, max_size=40))
@settings(max_examples=100, deadline=None)
def test_same_inputs_same_outputs_bit_for_bit(lim, seq):
    a = [_snapshot(s) for s, _ in run(lim, seq)]
    b = [_snapshot(s) for s, _ in run(lim, seq)]
    assert a == b


def test_is_safe_output_detects_violations():
    s = running()
    go(s, pos=0.5)
    assert s.is_safe_output()
    s.duty_neg = 0.1
    assert not s.is_safe_output()
    s.duty_neg, s.state = 0.0, IDLE
    assert not s.is_safe_output()
    s.duty_pos = 0.0
    assert s.is_safe_output()
