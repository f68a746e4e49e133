"""The paper's scenarios on the shipped presets: what is claimed in docs/model.md."""
import math
from pathlib import Path

import numpy as np
import pytest

from hil.bench import config
from hil.bench import assembly as sim

CONFIGS = Path(__file__).resolve().parent.parent / "bench_configs"


@pytest.fixture(scope="module")
def setpoint():
    return sim.simulate(config.load(CONFIGS / "paper_setpoint.toml"))


def test_setpoint_acceptance(setpoint):
    m = setpoint.metrics
    assert m["rise_time_s"] < 0.050
    assert m["steady_state_error_deg"] < 0.5
    assert m["max_wire_temp_K"] < m["temp_limit_K"]
    assert m["both_wires_driven_ticks"] == 0
    assert m["supervisor_first_fault"] == 0


def test_the_first_window_hits_a_flap_that_has_not_settled(setpoint):
    """The +3 N window starts at 0.05 s, during the rise: it is flagged (it measures the
    rise with the disturbance, docs/model.md), and the scalar figure is the largest of
    both windows, this one's (the figure counts every window: hil/measure/metrics.py)."""
    first, second = setpoint.metrics["disturbance_peaks"]
    assert first["settled_before"] is False and second["settled_before"] is True
    assert setpoint.metrics["disturbance_unsettled_windows"] == 1.0
    assert setpoint.metrics["disturbance_peak_deg"] == max(first["peak_deg"], second["peak_deg"])
    assert first["peak_deg"] > second["peak_deg"]


def test_aiding_disturbance_deflects_the_flap_as_the_physics_says(setpoint):
    """At 0.10 s the force swings by 6 N towards the hot wire.  Undoing it needs the hot
    wire to cool through its hysteresis gap (tens of ms) or the cold one to heat into
    its band (tens of ms), while the flap settles in ~2 ms: so the flap must deflect
    by nearly the open-loop 6 N / (k_s r) (docs/model.md, 'What the physics allows')."""
    cfg = config.load(CONFIGS / "paper_setpoint.toml")
    static_deg = math.degrees(6.0 / (cfg.plant.stiffness_N_per_m * cfg.plant.pulley_radius_m))
    aiding = setpoint.metrics["disturbance_peaks"][1]["peak_deg"]
    assert 0.8 * static_deg < aiding < 1.2 * static_deg


def test_physical_preset_is_slow_and_never_overheats():
    r = sim.simulate(config.load(CONFIGS / "physical_setpoint.toml"), duration_s=25.0)
    m = r.metrics
    assert 1.0 < m["rise_time_s"] < 10.0          # seconds, not the paper's 0.1 s
    assert m["max_wire_temp_K"] < m["temp_limit_K"]


def test_literal_gains_do_nothing_in_si_units():
    m = sim.simulate(config.load(CONFIGS / "paper_literal_gains.toml")).metrics
    assert m["rise_time_s"] is None
    assert m["max_wire_temp_K"] < 0.1


def test_whole_simulation_is_deterministic_bit_for_bit():
    cfg = config.load(CONFIGS / "paper_setpoint.toml")
    a = sim.simulate(cfg, duration_s=0.12).series
    b = sim.simulate(cfg, duration_s=0.12).series
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_every_preset_loads_and_designs():
    from hil.bench import build
    for path in sorted(CONFIGS.glob("*.toml")):
        cfg = config.load(path)
        if cfg.scenario is not None:
            build.law_design(cfg)
