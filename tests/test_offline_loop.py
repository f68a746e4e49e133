"""The compiled offline loop's own parts, against oracles that do not use it: the
series' decimation rule (which ticks a fixed-size buffer keeps), the actuation delay
(replayed on a bare plant), and the delay's validation."""
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.bench import build, config
from hil.measure.series import SeriesBuffer
from hil.physics import aero
from hil.bench import assembly

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench_configs" / "paper_setpoint.toml"


def kept_ticks(n: int, capacity: int) -> np.ndarray:
    """The rule of hil/measure/series.py, stated directly: the smallest power-of-two
    stride s with ceil(n / s) <= capacity, and ticks 0, s, 2s, ... kept."""
    s = 1
    while math.ceil(n / s) > capacity:
        s *= 2
    return np.arange(0, n, s)


@pytest.mark.parametrize("n, capacity", [(1, 2), (7, 8), (8, 8), (9, 8), (17, 8), (1000, 64),
                                         (1024, 64), (1025, 64), (5000, 10)])
def test_series_buffer_keeps_the_ticks_of_the_rule(n, capacity):
    buf = SeriesBuffer(("tick",), capacity)
    for k in range(n):
        buf.append((float(k),))
    want = kept_ticks(n, capacity)
    assert np.array_equal(buf.column("tick"), want) and buf.stride == (want[1] if len(want) > 1 else 1)
    assert buf.ticks == n


@pytest.mark.parametrize("capacity", [8, 64, 300])
def test_the_compiled_loop_decimates_by_the_same_rule(capacity):
    cfg = config.load(BENCH)
    full = assembly.simulate(cfg)
    small = assembly.simulate(cfg, series_capacity=capacity)
    n = len(full.series["t_s"])
    idx = kept_ticks(n, capacity)
    assert small.metrics["series_stride"] == (idx[1] if len(idx) > 1 else 1)
    for col, values in small.series.items():
        assert np.array_equal(values, full.series[col][idx]), col


def _replay(cfg, series, n_delay: int) -> np.ndarray:
    """The angle at each tick, from a bare plant stepped one plant step at a time, each
    step under the newest command whose delay has run out: tick j's commanded powers
    apply from plant step j n_sub + n_delay on (none before tick 0's).  A schedule
    written per step, with no queue and no split of the period: what the loop claims."""
    plant, n_sub = build.plant(cfg), build.plant_substeps(cfg)
    windows = aero.table(cfg.scenario.disturbance)
    powers = np.column_stack((series["power_pos_W"], series["power_neg_W"]))
    theta = []
    for k, t in enumerate(series["t_s"]):
        theta.append(plant.theta_rad)
        f_a = aero.force_N(windows, float(t))
        for i in range(k * n_sub, (k + 1) * n_sub):
            j = (i - n_delay) // n_sub            # the newest tick whose command has arrived
            plant.advance(*(powers[j] if j >= 0 else (0.0, 0.0)), f_a, 1)
    return np.array(theta)


# within one period (what the loop always did), exactly one period, and several periods
# with and without a remainder: 2 periods + 7 plant steps, 5 periods
@pytest.mark.parametrize("delay_s", [0.0, 2e-4, 1e-3, 2.35e-3, 5e-3])
def test_actuation_delay_holds_the_previous_duties_that_long(delay_s):
    cfg = config.load(BENCH, [f"sim.actuation_delay_s={delay_s!r}"])
    res = assembly.simulate(cfg)
    assert np.array_equal(_replay(cfg, res.series, round(delay_s / cfg.sim.plant_dt_s)),
                          res.series["theta_rad"])
    if delay_s:      # and it is not the undelayed loop
        undelayed = assembly.simulate(config.load(BENCH, ["sim.actuation_delay_s=0.0"])).series["theta_rad"]
        assert np.abs(undelayed - res.series["theta_rad"]).max() > 1e-4


@pytest.mark.parametrize("bench, periods", [("paper_setpoint", (1, 3, 10)),
                                            ("paper_sine_10hz_fast_wire", (4, 10))])
def test_a_delay_of_whole_periods_shifts_the_wires_heat_by_that_many_ticks(bench, periods):
    """A reference answer that needs no plant model: each wire's heat equation is linear
    and starts at rest, so while the law asks for the same powers in both runs (the flap
    has not yet moved by a count: the same angle, the same commands), a delay of k whole
    periods gives the undelayed run's temperatures k ticks later, exactly (zero power
    keeps T at 0 for the first k ticks, then the same steps with the same powers)."""
    path = ROOT / "bench_configs" / f"{bench}.toml"
    sets = ["scenario.duration_s=0.06"]
    dt = build.controller_dt(config.load(path))
    base = assembly.simulate(config.load(path, sets + ["sim.actuation_delay_s=0.0"])).series
    for k in periods:
        d = assembly.simulate(config.load(path, sets + [f"sim.actuation_delay_s={k * dt!r}"])).series
        same = (d["power_pos_W"] == base["power_pos_W"]) & (d["power_neg_W"] == base["power_neg_W"])
        m = min(int(np.argmin(same)) if not same.all() else len(same), len(same) - k - 1)
        assert m >= 20, f"only {m} ticks of equal commands: the check would say little"
        assert d["temp_pos_K"][:k + 1].max() == 0.0 and base["temp_pos_K"][1] > 0.0
        for col in ("temp_pos_K", "temp_neg_K"):
            assert np.array_equal(d[col][k:k + m + 1], base[col][:m + 1]), (k, col)


def test_a_rig_off_its_model_is_simulated_with_the_firmware_of_the_model():
    """sim.rig_*_factor: the plant and the heater's watts per duty are the rig's, the
    firmware the bench's.  Oracle: the per-step replay on a bare plant built from the
    rig's own values, fed the rig's watts for the duties the firmware commanded."""
    sets = ["sim.rig_cooling_rate_factor=1.05", "sim.rig_stiffness_factor=0.97",
            "sim.rig_power_factor=0.97"]
    cfg = config.load(BENCH, sets)
    nominal = assembly.simulate(config.load(BENCH))
    res = assembly.simulate(cfg)
    rig = assembly.rig_of(cfg)
    assert rig.thermal.cooling_rate_per_s == 1.05 * cfg.thermal.cooling_rate_per_s
    assert rig.plant.stiffness_N_per_m == 0.97 * cfg.plant.stiffness_N_per_m
    assert res.law_design.gains == nominal.law_design.gains         # designed for the bench's rig
    assert rig.heater.max_power_W == 0.97 * cfg.heater.max_power_W
    assert np.array_equal(res.series["power_pos_W"], res.series["duty_pos"] * rig.heater.max_power_W)
    n_delay = round(cfg.sim.actuation_delay_s / cfg.sim.plant_dt_s)
    assert np.array_equal(_replay(rig, res.series, n_delay), res.series["theta_rad"])
    assert np.abs(res.series["theta_rad"] - nominal.series["theta_rad"]).max() > 1e-4
    same = config.load(BENCH, ["sim.rig_power_factor=1.0"])
    assert assembly.rig_of(same) is same


@pytest.mark.parametrize("value, why", [("3e-5", "whole number of plant steps"),
                                        ("1.23e-3", "whole number of plant steps"),
                                        ("-1e-4", "sim.actuation_delay_s")])
def test_a_bad_actuation_delay_is_one_line_and_exit_2(value, why):
    r = subprocess.run([sys.executable, "-m", "hil", "sim", str(BENCH), "--set",
                        f"sim.actuation_delay_s={value}"], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 2 and why in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_compiled_laws_telemetry_read_at_once_is_its_fields_one_by_one():
    from hil.bench import benches
    fw = build.firmware(config.load(benches.resolve("paper_setpoint")))
    assert fw.compiled and len(fw.telemetry_index) == len(fw.telemetry_columns())
    fw.arm()
    for k in range(50):                    # the law moves its state: z, u, w change
        fw.update(True, 0, 0, 0.001 * k, 0.01, 30.0, 30.0)
    by_field = tuple(getattr(fw.law, a) for _, a in fw._telemetry)
    assert fw.telemetry_values() == by_field and any(v != 0.0 for v in by_field)

