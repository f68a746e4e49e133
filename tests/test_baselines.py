"""The baseline laws (firmware_model/pid.py, relay_vsc.py) against hand arithmetic and
the plant itself; their factories through the registry."""
import math

import pytest

from firmware_model.pid import PidGains, PidLaw, table_lookup
from firmware_model.relay_vsc import RelayGains, RelayVscLaw
from hil.bench import build, builtin, config
from hil.physics.plant import Plant

DT = 1e-3


def pid(**kw):
    g = dict(dt_s=DT, kp_per_rad=10.0, ki_per_rad_s=0.0, kd_s_per_rad=0.0, deriv_filter_Hz=50.0,
             integral_max=1.0, ff_gain=0.0)
    g.update(kw)
    return PidLaw(PidGains(**g))


def test_pid_proportional_split_picks_the_wire_by_sign():
    law = pid()
    law.step(0.0, 0.0, 0.05, 0.0, 0.0)          # e = +0.05: positive wire, duty kp e
    assert (law.duty_pos, law.duty_neg) == (pytest.approx(0.5), 0.0)
    law.step(0.0, 0.0, -0.02, 0.0, 0.0)
    assert (law.duty_pos, law.duty_neg) == (0.0, pytest.approx(0.2))
    law.step(0.0, 0.0, 1.0, 0.0, 0.0)           # saturates at 1
    assert law.duty_pos == 1.0 and law.v == pytest.approx(10.0)


def test_pid_derivative_acts_on_the_measurement_only():
    law = pid(kp_per_rad=0.0, kd_s_per_rad=0.01)
    law.step(0.0, 0.0, 0.0, 0.0, 0.0)
    law.step(0.0, 0.0, 0.3, 50.0, 0.0)          # a reference step (and rate): no kick
    assert law.d == 0.0
    law = pid(kp_per_rad=0.0, kd_s_per_rad=0.01, deriv_filter_Hz=20.0)
    tau = 1 / (2 * math.pi * 20.0)
    law.step(0.0, 0.0, 0.0, 0.0, 0.0)           # primes the filter at 0
    for n in range(1, 30):
        law.step(0.0, 4.0, 0.0, 0.0, 0.0)       # a rate step of 4 rad/s
        expect = 4.0 * (1 - (tau / (tau + DT)) ** n)          # backward Euler, closed form
        assert law.omega_f == pytest.approx(expect, rel=1e-12)
        assert law.d == pytest.approx(-0.01 * expect, rel=1e-12)


def test_pid_integrates_exactly_and_does_not_wind_up():
    law = pid(kp_per_rad=1.0, ki_per_rad_s=20.0)
    for _ in range(10):
        law.step(0.0, 0.0, 0.01, 0.0, 0.0)      # unsaturated: i grows by ki e dt per step
    assert law.i == pytest.approx(10 * 20.0 * 0.01 * DT, rel=1e-12)
    law = pid(kp_per_rad=100.0, ki_per_rad_s=20.0)
    for _ in range(2000):                        # 2 s saturated by a large error
        law.step(0.0, 0.0, 0.5, 0.0, 0.0)
    assert law.i == 0.0                          # conditional integration: frozen
    law.step(0.0, 0.0, -0.001, 0.0, 0.0)         # the error reverses: out at once
    assert law.duty_neg > 0.0 and law.duty_pos == 0.0


def test_pid_integral_is_bounded():
    law = pid(kp_per_rad=0.0, ki_per_rad_s=1000.0, integral_max=0.3)
    for _ in range(100):
        law.step(0.0, 0.0, 0.1, 0.0, 0.0)
    assert law.i == pytest.approx(0.3)


def test_table_lookup_interpolates_and_holds_the_ends():
    t = ((0.0, 0.0), (1.0, 0.5), (3.0, 0.9))
    assert table_lookup(t, -1.0) == 0.0 and table_lookup(t, 5.0) == 0.9
    assert table_lookup(t, 0.5) == pytest.approx(0.25)
    assert table_lookup(t, 2.0) == pytest.approx(0.7)


@pytest.fixture(scope="module")
def rig():
    from hil.bench import benches
    return config.load(benches.resolve("paper_setpoint"), ["scenario.disturbance=[]"])


@pytest.mark.parametrize("deg", [3.0, 8.0, 13.0])
def test_hold_table_duty_holds_its_angle_on_the_plant(rig, deg):
    """The feed-forward table against the simulated plant: heat the positive wire from
    cold at the table's duty; at rest the flap sits at the table's angle."""
    table = builtin.hold_table(rig)
    duty = table_lookup(table, math.radians(deg))
    plant = Plant(build.plant_params(rig), build.hysteresis(rig), 5e-5)
    plant.advance(duty * rig.heater.max_power_W, 0.0, 0.0, 40000)     # 2 s = 30/a
    assert math.degrees(plant.theta_rad) == pytest.approx(deg, abs=0.05)


def test_pid_feed_forward_follows_the_reference_sign(rig):
    table = builtin.hold_table(rig)
    law = pid(kp_per_rad=0.0, ff_gain=0.5, hold_table=table)
    law.step(0.0, 0.0, math.radians(8.0), 0.0, 0.0)
    assert law.duty_pos == pytest.approx(0.5 * table_lookup(table, math.radians(8.0)))
    law.step(0.0, 0.0, math.radians(-8.0), 0.0, 0.0)
    assert law.duty_neg == pytest.approx(0.5 * table_lookup(table, math.radians(8.0)))


def relay(**kw):
    g = dict(lambda_per_s=50.0, deadband_rad=0.01, on_duty=0.8, hold_duty=0.2)
    g.update(kw)
    return RelayVscLaw(RelayGains(**g))


def test_relay_switches_outside_its_dead_band_and_holds_inside():
    law = relay()
    law.step(0.0, 0.0, 0.005, 0.0, 0.0)         # s = 0.25 < delta = 0.5: nothing driven yet
    assert (law.duty_pos, law.duty_neg) == (0.0, 0.0)
    law.step(0.0, 0.0, 0.011, 0.0, 0.0)         # s = 0.55 > 0.5: positive wire on
    assert (law.duty_pos, law.duty_neg) == (0.8, 0.0)
    law.step(0.0, 0.3, 0.011, 0.0, 0.0)         # moving: s = 0.55 - 0.3, in the band: hold
    assert (law.duty_pos, law.duty_neg) == (0.2, 0.0)
    law.step(0.0, 0.0, -0.011, 0.0, 0.0)        # s = -0.55: negative wire on
    assert (law.duty_pos, law.duty_neg) == (0.0, 0.8)
    law.step(0.0, 0.0, -0.009, 0.0, 0.0)        # back in the band: the negative wire holds
    assert (law.duty_pos, law.duty_neg) == (0.0, 0.2)


def test_relay_dead_band_is_the_stated_position_error_at_rest():
    law = relay(lambda_per_s=200.0, deadband_rad=0.002, hold_duty=0.0)
    law.step(0.0, 0.0, 0.00199, 0.0, 0.0)
    assert law.duty_pos == 0.0
    law.step(0.0, 0.0, 0.00201, 0.0, 0.0)
    assert law.duty_pos == 0.8


@pytest.mark.parametrize("law,params,problem", [
    ("pid", {"kp": 1.0}, "unknown parameter 'kp'"),
    ("pid", {"kp_per_deg": "x"}, "finite number"),
    ("relay", {"on_duty": 1.5}, "duties are in [0, 1]"),
    ("relay", {"lambda_per_s": -1.0}, "lambda_per_s must be"),
])
def test_bad_parameters_are_one_line_errors_naming_the_table(tmp_path, law, params, problem):
    from drivers.errors import ConfigError
    from hil.bench import benches
    sets = [f'controller.law="{law}"'] + [f"controller.params.{k}={v!r}" if not isinstance(v, str)
                                         else f'controller.params.{k}="{v}"' for k, v in params.items()]
    cfg = config.load(benches.resolve("paper_setpoint"), sets)
    with pytest.raises(ConfigError) as err:
        build.firmware(cfg)
    assert err.value.key == "controller.params" and problem in err.value.problem


def test_the_bisection_finds_the_segment_a_linear_scan_finds():
    import random

    def scan(table, x):               # the definition: the first segment that holds x
        if x <= table[0][0]:
            return table[0][1]
        for (x0, y0), (x1, y1) in zip(table, table[1:]):
            if x <= x1:
                return y0 + (y1 - y0) * (x - x0) / (x1 - x0)
        return table[-1][1]

    rng = random.Random(1)
    for _ in range(500):
        xs = sorted(rng.sample(range(1000), rng.randint(2, 50)))
        table = tuple((x / 100, rng.random()) for x in xs)
        col = [p[0] for p in table]
        for x in [rng.uniform(-1, 11) for _ in range(10)] + col:
            assert table_lookup(table, x, col) == scan(table, x)


@pytest.mark.parametrize("bad", [True, False, float("nan"), float("inf"), -1.0, "1", None])
def test_check_gains_refuses_what_is_not_a_finite_number_in_range(bad):
    """The one number check of the laws and the bus reference: a bool is not a gain."""
    from types import SimpleNamespace
    from firmware_model.law import check_gains
    check_gains(SimpleNamespace(kp=1.0, kd=0.0), ("kp",), ("kd",))
    with pytest.raises(ValueError, match="kp must be a finite number > 0"):
        check_gains(SimpleNamespace(kp=bad, kd=0.0), ("kp",), ("kd",))
