"""The plant against closed-form answers: the heating model (eq. 3) and the flap's
linear response (eq. 2 with the wires' torque absent)."""
import math

import numpy as np
import pytest

from hil.physics.hysteresis import KPHysteresis
from hil.physics.plant import Plant, PlantParams

KP = dict(levels=12, t_min_K=30.0, t_max_K=100.0, heat_center_K=73.0, cool_center_K=47.0,
          sigma_K=3.0, linear_per_K=2.5e-4)


def plant(dt=1e-5, rho=2e-3, F_d=0.0, a=15.0, b=400.0):
    p = PlantParams(0.02, 1e-6, rho, 4545.0, 25.0, F_d, 0.25, a, b)
    return Plant(p, KPHysteresis.gaussian(**KP), dt)


@pytest.mark.parametrize("dt", [1e-5, 1e-4, 3e-4])
def test_heating_and_cooling_follow_the_exact_exponential(dt):
    pl = plant(dt)
    a, b, P = 15.0, 400.0, 3.0
    n = int(round(0.05 / dt))
    pl.advance(P, 0.0, 0.0, n)
    t = n * dt
    T_exact = b * P / a * (1 - math.exp(-a * t))
    assert pl.temps_K[0] == pytest.approx(T_exact, rel=1e-12)
    assert pl.temps_K[1] == 0.0                       # the other wire was never heated
    pl.advance(0.0, 0.0, 0.0, n)                      # power off: pure decay
    assert pl.temps_K[0] == pytest.approx(T_exact * math.exp(-a * t), rel=1e-12)


def step_response(t, J, rho, k, torque):
    """theta(t) of J th'' + rho th' + k th = torque, from rest, closed form."""
    wn = math.sqrt(k / J)
    zeta = rho / (2 * math.sqrt(k * J))
    static = torque / k
    if zeta < 1:
        wd = wn * math.sqrt(1 - zeta ** 2)
        return static * (1 - math.exp(-zeta * wn * t) * (math.cos(wd * t)
                                                          + zeta / math.sqrt(1 - zeta ** 2) * math.sin(wd * t)))
    s1 = -wn * (zeta - math.sqrt(zeta ** 2 - 1))
    s2 = -wn * (zeta + math.sqrt(zeta ** 2 - 1))
    return static * (1 + (s2 * math.exp(s1 * t) - s1 * math.exp(s2 * t)) / (s1 - s2))


@pytest.mark.parametrize("rho", [2e-3, 2e-2])     # under- and over-damped
def test_flap_linear_response_matches_closed_form(rho):
    pl = plant(1e-5, rho=rho)
    f_a = 3.0
    torque = -0.02 * f_a                               # M_a = r f_a enters eq. (2) as -M_a
    k = 4545.0 * 0.02 ** 2
    for t_end in (0.0005, 0.001, 0.003, 0.02):
        n = int(round(t_end / 1e-5)) - int(round(pl.time_s / 1e-5))
        pl.advance(0.0, 0.0, f_a, n)
        assert pl.theta_rad == pytest.approx(step_response(t_end, 1e-6, rho, k, torque),
                                             rel=1e-9, abs=1e-12)


def test_heating_the_positive_wire_turns_the_flap_positive_and_vice_versa():
    for wire in (0, 1):
        pl = plant()
        p = [0.0, 0.0]
        p[wire] = 10.0
        pl.advance(p[0], p[1], 0.0, 5000)              # 50 ms: through the band
        assert (pl.theta_rad > 0.05) if wire == 0 else (pl.theta_rad < -0.05)


def test_cold_wire_resistance_is_bounded_and_restoring():
    pl = plant(F_d=2.0)
    free = plant(F_d=0.0)
    for p in (pl, free):
        p.advance(10.0, 0.0, 0.0, 5000)
    assert 0 < pl.theta_rad < free.theta_rad
    # bounded by F_d: the angle lost is at most F_d/(k_s r)
    assert free.theta_rad - pl.theta_rad <= 2.0 / (4545.0 * 0.02) + 1e-9


def test_power_only_heats():
    with pytest.raises(ValueError, match="only heats"):
        plant().advance(-1.0, 0.0, 0.0, 1)


def test_compiled_and_plain_python_kernels_agree():
    """NUMBA_DISABLE_JIT=1 runs the same functions as Python: the results must match."""
    import os
    import subprocess
    import sys
    code = ("from hil.physics.hysteresis import KPHysteresis\n"
            "from hil.physics.plant import Plant, PlantParams\n"
            "pl = Plant(PlantParams(0.02, 1e-6, 2e-3, 4545.0, 25.0, 2.0, 0.25, 15.0, 400.0),\n"
            "           KPHysteresis.gaussian(12, 30.0, 100.0, 73.0, 47.0, 3.0, 2.5e-4), 1e-4)\n"
            "for i in range(40): pl.advance(6.0 * (i % 3 == 0), 4.0 * (i % 5 == 0), 1.0, 10)\n"
            "print(pl.theta_rad, *pl.temps_K, *pl.h)\n")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    outs = []
    for flag in ("0", "1"):
        env = dict(os.environ, NUMBA_DISABLE_JIT=flag, PYTHONPATH=root)
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, check=True, cwd=root).stdout
        outs.append([float(x) for x in out.split()])
    assert outs[0][0] != 0.0
    assert outs[0] == pytest.approx(outs[1], rel=1e-12, abs=1e-15)


def test_encoder_rate_divides_by_the_time_that_elapsed():
    """A late sample (a stalled real-time tick) must not read as a rate spike."""
    from hil.physics.sensor import Encoder
    a, b = Encoder(1 << 20, 1e-3, 1e9), Encoder(1 << 20, 1e-3, 1e9)   # filter corner far away
    for e in (a, b):
        e.sample(0.0)
    a.sample(0.010, dt_s=5e-3)           # 10 mrad in 5 ms: 2 rad/s, not 10
    assert a.rate == pytest.approx(2.0, rel=1e-3)
    b.sample(0.002)                      # the nominal period
    assert b.rate == pytest.approx(2.0, rel=1e-3)


def test_b1_is_the_plants_own_gain_from_h_to_acceleration():
    """b1 of the design (eq. 18) must be what the simulated pulley applies per unit of
    one wire's h: measured here from a run, not from the formula.  Heat the positive
    wire to a steady temperature (F_d = 0: no cold-wire resistance), let the flap come
    to rest; at rest J th'' = 0 = b1 J dh - k_s r^2 th, so b1 = beta th / dh with dh the
    change of h_pos - h_neg since the cold start."""
    pl = plant(F_d=0.0)
    dh0 = pl.h[0] - pl.h[1]
    pl.advance(2.6, 0.0, 0.0, 200000)                # 2 s = 30/a: T settles at 69 K, in the band
    dh = (pl.h[0] - pl.h[1]) - dh0
    assert 0.2 < dh < 1.8                            # inside the transformation, not saturated
    p = pl.params
    measured = p.beta * pl.theta_rad / dh
    assert abs(pl.omega_rad_s) < 1e-9                # at rest
    assert p.b1 == pytest.approx(measured, rel=1e-6)
    assert p.b1 == pytest.approx(0.5 * 25.0 * 0.02 / 1e-6)
