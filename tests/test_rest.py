"""At rest means at rest: the paper's law at the rest reference (theta_d = 0, stationary)
heats neither wire, and the rest bench (``paper_rest``: reference 0, kicked by +-3 N)
holds within its acceptance over the actuation delays where the old law's limit cycle
lived (docs/model.md, "At rest").

Oracles: the law's own output stage (duties); the bench's ``[acceptance]`` through the
verdict ``sma-hil sim`` gives; and the passive flap's closed form: with no heat, a step
of force f on J theta'' + rho theta' + k theta = -r f (k = k_s r^2 + r F_d / stroke, the
spring and the cold wire's resistance) deflects the flap between the static f r / k and
the underdamped peak (1 + exp(-pi zeta / sqrt(1 - zeta^2))) f r / k."""
import math

import pytest

from firmware_model.sliding_mode import SlidingModeLaw
from hil.outcome.verdict import sim_verdict
from hil.bench import benches, build, config
from hil.bench import assembly as sim

REST = config.load(benches.resolve("paper_rest"))
COUNT_RAD = 2 * math.pi / REST.sensor.counts_per_rev


def law():
    return SlidingModeLaw(build.law_design(REST).gains)


@pytest.mark.parametrize("theta, omega", [(0.05, 0.0), (-0.05, 0.0), (0.0, 30.0),
                                          (-0.2, -100.0), (COUNT_RAD, 0.0)])
def test_at_the_rest_reference_no_wire_is_heated_whatever_the_error(theta, omega):
    c = law()
    for _ in range(5):
        c.step(theta, omega, 0.0, 0.0, 0.0)
        assert c.duty_pos == 0.0 and c.duty_neg == 0.0 and c.w == 0.0


@pytest.mark.parametrize("theta_d, theta_d_dot", [(COUNT_RAD, 0.0), (-COUNT_RAD, 0.0),
                                                  (0.0, 0.5)])
def test_a_reference_off_rest_or_moving_is_the_paper_law_again(theta_d, theta_d_dot):
    """The rule is the rest reference, not a dead band: one encoder count off it (or a
    reference passing through 0, as a sine does) and the law heats as before."""
    c = law()
    c.step(0.0, 0.0, theta_d, theta_d_dot, 0.0)
    assert (c.duty_pos > 0.0) != (c.duty_neg > 0.0)


@pytest.mark.parametrize("delay_s", [1e-4, 2e-4, 3e-4, 5e-4])
def test_the_rest_bench_holds_cold_at_every_delay(delay_s):
    """Without the rule, the same runs heated both wires to 68-78 K, and at 0.3 ms the
    flap still swung 5.4 deg peak-to-peak over the last second."""
    cfg = config.load(benches.resolve("paper_rest"), [f"sim.actuation_delay_s={delay_s}"])
    m = sim.simulate(cfg).metrics
    v = sim_verdict(cfg, m, None)
    assert v.held, v.reasons
    assert m["energy_J"] == 0.0 and m["max_wire_temp_K"] == 0.0
    assert m["hold_peak_to_peak_deg"] <= math.degrees(COUNT_RAD)
    p = cfg.plant
    r = p.pulley_radius_m
    k = p.stiffness_N_per_m * r * r + r * p.cold_resistance_force_N / p.stroke_rad
    zeta = p.viscous_friction_Nms_per_rad / (2 * math.sqrt(k * p.inertia_kg_m2))
    static = math.degrees(3.0 * r / k)
    peak = static * (1 + math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta)))
    first = m["disturbance_peaks"][0]["peak_deg"]
    assert static <= first <= peak + math.degrees(COUNT_RAD), (static, first, peak)
