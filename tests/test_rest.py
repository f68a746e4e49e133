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

import numpy as np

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


def test_a_run_shortened_below_its_benchs_scenario_judges_no_acceptance_bound_and_says_so():
    """paper_rest's bounds are on the last second of its 2 s scenario: a run cut to 0.5 s
    (``--duration``) cannot meet or miss them fairly, so they are not judged and the
    headline says so; at the bench's length or longer they are judged, and a figure
    missing there (never settled) fails its bound."""
    from hil.outcome import verdict as vd
    from hil.bench import benches, config
    from hil.measure.metrics import tracking_metrics
    bench = benches.resolve("paper_rest")
    short = config.load(bench, ["scenario.duration_s=0.5"])
    assert short.shortened() == (0.5, 2.0)
    assert config.load(bench).shortened() is None
    assert config.load(bench, ["scenario.duration_s=5"]).shortened() is None
    t = np.arange(0, 0.5, 1e-3)
    m = tracking_metrics(t, np.zeros_like(t), np.zeros_like(t), kind="setpoint")
    v = vd.Verdict("offline simulation")
    vd.check_acceptance(v, short.acceptance, m, short.shortened())
    assert v.checks == [] and "2 acceptance bounds not judged: the record (0.5 s) is " \
        "shorter than the bench's scenario (2 s)" in v.judged()
    v = vd.Verdict("offline simulation")
    vd.check_acceptance(v, {"hold_peak_to_peak_deg_max": 0.0165, "settling_time_s_max": 0.1}, m)
    assert sorted(c.name for c in v.checks if not c.ok) == ["hold_peak_to_peak_deg",
                                                             "settling_time_s"]
