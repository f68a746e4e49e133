"""The bus reference alone (firmware_model/bus_reference.py): frames in, theta_d out, the
staleness rule both ways, refusals, the hold.  Expected values are computed here from the
rule as docs/protocol.md states it, tick by tick, not read back from the object."""
import math

import pytest

from firmware_model.bus_reference import ANGLE, ANGLE_RATE, LATCH, RAMP, BusReference

DT = 1e-3
TIMEOUT = 100                      # ticks
EXTRA = 20                         # ticks
DEG = math.pi / 180


def ref(on_stale=RAMP, safe=0.0, ramp=10 * DEG, m1=15 * DEG, m2=500 * DEG, m3=30000 * DEG):
    return BusReference(DT, TIMEOUT, EXTRA, on_stale, safe, ramp, m1, m2, m3)


def test_before_any_frame_it_is_stale_at_the_safe_angle():
    r = ref(safe=2 * DEG)
    for _ in range(3):
        r.tick()
        assert (r.theta_d, r.theta_d_dot, r.theta_d_ddot) == (2 * DEG, 0.0, 0.0)
        assert not r.fresh and not r.timed_out
    latch = ref(on_stale=LATCH)
    latch.tick()
    assert latch.timed_out and latch.theta_d == 0.0


def test_an_angle_frame_holds_for_exactly_the_timeout_then_ramps_to_safe_at_the_rate():
    r = ref()
    assert r.frame(ANGLE, 10 * DEG, 3.0)            # rate ignored in ANGLE mode
    theta = []
    for _ in range(TIMEOUT + 1 + 1200):
        r.tick()
        theta.append((r.theta_d, r.theta_d_dot, r.theta_d_ddot))
    # ages 0..TIMEOUT: the frame's angle, derivatives 0
    assert all(th == (10 * DEG, 0.0, 0.0) for th in theta[:TIMEOUT + 1])
    # then 10 deg/s towards 0: 10 deg take 1000 ticks of 0.01 deg
    ramp = theta[TIMEOUT + 1:]
    n = round(10 * DEG / (10 * DEG * DT))
    for i, (th, dot, ddot) in enumerate(ramp[:n - 1]):
        assert th == pytest.approx(10 * DEG - (i + 1) * 10 * DEG * DT, abs=1e-12)
        assert dot == -10 * DEG and ddot == 0.0
    assert all(th == (0.0, 0.0, 0.0) for th in ramp[n:])
    assert r.timeouts == 1 and not r.timed_out


def test_latch_sets_timed_out_exactly_one_tick_after_the_timeout_and_holds():
    r = ref(on_stale=LATCH)
    r.frame(ANGLE, -5 * DEG, 0.0)
    for age in range(TIMEOUT + 1):
        r.tick()
        assert not r.timed_out and r.fresh, age
    r.tick()
    assert r.timed_out and not r.fresh and r.theta_d == -5 * DEG and r.theta_d_dot == 0.0
    r.frame(ANGLE, 1 * DEG, 0.0)                    # a fresh frame is followed again
    r.tick()
    assert not r.timed_out and r.theta_d == 1 * DEG


def test_frames_beyond_the_design_bounds_are_refused_and_do_not_refresh():
    r = ref()
    r.frame(ANGLE, 4 * DEG, 0.0)
    r.tick()
    bad = [(ANGLE, 15.01 * DEG, 0.0), (ANGLE_RATE, 1 * DEG, 501 * DEG), (ANGLE, math.nan, 0.0),
           (ANGLE_RATE, 0.0, math.inf), (2, 0.0, 0.0)]
    for _ in range(TIMEOUT):
        for m, a, w in bad:
            assert not r.frame(m, a, w)
        r.tick()
    assert r.refused == len(bad) * TIMEOUT and r.frames == 1
    assert r.theta_d == 4 * DEG and r.fresh         # age TIMEOUT: still the good frame
    r.tick()
    assert not r.fresh                              # the refused frames did not refresh it
    assert r.frame(ANGLE, -15 * DEG, 0.0)            # the bound itself is allowed


def test_angle_rate_second_order_hold_is_exact_for_a_constant_acceleration():
    """theta = a t^2 / 2 sent every 10 ticks: the first difference of the rates is exact,
    so from the second frame on the hold reproduces the trajectory at every tick."""
    a = 200.0 * DEG                                 # rad/s^2
    r = ref()
    for k in range(60):
        t = k * DT
        if k % 10 == 0:
            assert r.frame(ANGLE_RATE, 0.5 * a * t * t, a * t)
        r.tick()
        if k >= 10:
            assert r.theta_d == pytest.approx(0.5 * a * t * t, abs=1e-12)
            assert r.theta_d_dot == pytest.approx(a * t, abs=1e-12)
            assert r.theta_d_ddot == pytest.approx(a, rel=1e-9)
        elif k < 10:                                # one frame: no acceleration known yet
            assert r.theta_d_ddot == 0.0


def test_extrapolation_stops_after_its_window_and_holds_the_value_reached():
    r = ref()
    r.frame(ANGLE_RATE, 0.0, 100 * DEG)
    for age in range(TIMEOUT + 1):
        r.tick()
        n = min(age, EXTRA)
        assert r.theta_d == pytest.approx(100 * DEG * n * DT, abs=1e-15)
        assert r.theta_d_dot == (100 * DEG if age < EXTRA else 0.0)


def test_the_acceleration_is_clamped_to_m3_and_zero_after_an_angle_frame_or_a_gap():
    r = ref(m3=10 * DEG)
    r.frame(ANGLE_RATE, 0.0, 0.0)
    r.tick()
    r.frame(ANGLE_RATE, 0.0, 100 * DEG)             # 100 deg/s in 1 tick: 1e5 deg/s^2
    r.tick()
    assert r.theta_d_ddot == 10 * DEG
    r.frame(ANGLE, 1 * DEG, 0.0)
    r.tick()
    r.frame(ANGLE_RATE, 1 * DEG, 50 * DEG)
    r.tick()
    assert r.theta_d_ddot == 0.0                    # the previous frame had no rate
    for _ in range(TIMEOUT + 5):
        r.tick()
    r.frame(ANGLE_RATE, 1 * DEG, 0.0)               # after a stale gap
    r.tick()
    assert r.theta_d_ddot == 0.0 and r.theta_d == 1 * DEG


def test_extrapolation_is_clamped_to_m1():
    r = ref(m1=1 * DEG)
    r.frame(ANGLE_RATE, 0.9 * DEG, 100 * DEG)       # reaches 1 deg after 1 ms
    for _ in range(EXTRA):
        r.tick()
        assert abs(r.theta_d) <= 1 * DEG
    assert r.theta_d == 1 * DEG and r.theta_d_dot == 0.0


def test_the_newest_frame_before_a_tick_wins_and_step_does_nothing():
    r = ref()
    r.frame(ANGLE, 1 * DEG, 0.0)
    r.frame(ANGLE, 2 * DEG, 0.0)
    r.tick()
    r.step()
    r.step()
    assert r.theta_d == 2 * DEG and r.age == 0 and r.frames == 2


def test_reset_forgets_everything_and_bounds_are_the_limits():
    r = ref(safe=1 * DEG)
    r.frame(ANGLE, 3 * DEG, 0.0)
    r.tick()
    r.reset()
    r.tick()
    assert r.theta_d == 1 * DEG and not r.fresh
    assert r.bounds() == (15 * DEG, 500 * DEG, 30000 * DEG)


@pytest.mark.parametrize("kw, match", [
    (dict(dt=0.0), "dt"), (dict(timeout_ticks=-1), "timeout_ticks"),
    (dict(on_stale=2), "on_stale"), (dict(ramp_rad_s=0.0), "ramp_rad_s"),
    (dict(ramp_rad_s=1.0, max_rate_rad_s=0.5), "ramp_rad_s"),
    (dict(safe_rad=0.3, max_angle_rad=0.2), "safe_rad"), (dict(max_accel_rad_s2=-1.0), "max_accel"),
])
def test_bad_construction_is_a_value_error_naming_the_parameter(kw, match):
    args = dict(dt=DT, timeout_ticks=TIMEOUT, extrapolate_ticks=EXTRA, on_stale=RAMP,
                safe_rad=0.0, ramp_rad_s=0.1, max_angle_rad=0.2, max_rate_rad_s=1.0,
                max_accel_rad_s2=10.0)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        BusReference(**args)
