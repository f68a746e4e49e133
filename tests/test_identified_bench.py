"""Bench files whose KP weights come from ``sma-hil identify``: the closed loop runs on
them.  Bounds: the same 0.5 deg steady-state bound test_paper_presets.py holds the
Gaussian paper bench to (the controller and the plant are unchanged; only the wire's
loop is the identified one), the 10-90 % rise completed (rise_time_s set) within the
0.3 s scenario, and no supervisor fault."""
from pathlib import Path

import numpy as np
import pytest

from hil.bench import build, config
from hil.bench import assembly as sim
from hil.physics.hysteresis import KPHysteresis

BENCH = Path(__file__).resolve().parent.parent / "bench_configs"


@pytest.mark.parametrize("name", ["identified_example", "identified_flexinol"])
def test_identified_weights_close_the_loop(name):
    path = BENCH / f"{name}.toml"
    if name == "identified_flexinol" and not path.exists():
        pytest.skip("measured Flexinol record not shipped (bench_configs/data/README.md)")
    cfg = config.load(path)
    assert cfg.hysteresis.weights.startswith("data/")      # not the Gaussian default
    m = sim.simulate(cfg).metrics
    assert m["supervisor_fault"] == 0
    assert m["rise_time_s"] is not None and m["rise_time_s"] < 0.3
    assert m["steady_state_error_deg"] < 0.5
    assert m["max_wire_temp_K"] < cfg.thermal.temp_limit_K


def test_example_weights_are_the_synthetic_wires_loop():
    """The identified operator reproduces the Gaussian wire the synthetic record came
    from over its major loop (a check on the weights, independent of the controller).
    The fit's grid step (6.5 K) is twice the truth's transformation width (sigma 3 K),
    so the operators cannot agree exactly: measured 2.3 % of the span rms (the fit on the
    noisy record reported 1.69 %); 4 % is that with a margin of 1.7x for the noise in
    the record the weights were fitted to."""
    cfg = config.load(BENCH / "identified_example.toml")
    ident = build.hysteresis(cfg)
    truth = KPHysteresis.gaussian(20, 30.0, 100.0, 73.0, 47.0, 3.0, 2.5e-4)
    temps = np.concatenate([np.linspace(10, 120, 221), np.linspace(120, 10, 221)[1:]])
    out = []
    for op in (ident, truth):
        op.reset(0.0)
        out.append(np.array([op.update(t) for t in temps]))
    assert 100 * np.sqrt(np.mean((out[0] - out[1]) ** 2)) / 2 < 4.0
