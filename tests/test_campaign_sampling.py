"""Sampling: values from (seed, index) only, the stated distributions, the grid layout, and
commands that load the very bench a sample ran."""
from __future__ import annotations

import argparse
import itertools
import math
import shlex
import textwrap

import numpy as np
import pytest
from scipy import stats

from hil.bench import benches, config
from hil.campaign import engine, sampling, spec as sp


def load(tmp_path, text: str, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return sp.load(str(p))


THREE = """
bench = "paper_setpoint"
samples = 3000
seed = {seed}
[vary."thermal.cooling_rate_per_s"]
dist = "normal"
mean = 15.0
sd = 1.5
[vary."heater.max_power_W"]
dist = "uniform"
low = 4.0
high = 6.0
[vary."plant.contraction_force_N"]
dist = "lognormal"
median = 25.0
sigma = 0.1
[vary."hysteresis.levels"]
dist = "choice"
values = [10, 20, 30]
weights = [1.0, 2.0, 1.0]
"""


def test_same_seed_same_values_other_seed_other_values(tmp_path):
    a = load(tmp_path, THREE.format(seed=7), "a.toml")
    b = load(tmp_path, THREE.format(seed=7), "b.toml")
    c = load(tmp_path, THREE.format(seed=8), "c.toml")
    va, vb, vc = (sampling.all_values(s, range(s.rows)) for s in (a, b, c))
    assert va == vb
    assert sum(x["thermal.cooling_rate_per_s"] == y["thermal.cooling_rate_per_s"]
               for x, y in zip(va, vc)) == 0


def test_a_sample_alone_equals_it_within_the_campaign_however_split(tmp_path):
    s = load(tmp_path, THREE.format(seed=3))
    whole = sampling.all_values(s, range(s.rows))
    for i in (0, 1, 1234, s.rows - 1):
        assert sampling.values(s, i) == whole[i]
    pieces = [v for a in range(0, s.rows, 17) for v in sampling.all_values(s, range(a, min(a + 17, s.rows)))]
    assert pieces == whole


def test_a_key_s_draws_do_not_depend_on_the_other_keys(tmp_path):
    full = load(tmp_path, THREE.format(seed=3), "full.toml")
    only = load(tmp_path, THREE.format(seed=3).split('[vary."heater')[0], "only.toml")
    k = "thermal.cooling_rate_per_s"
    assert [sampling.values(full, i)[k] for i in range(50)] == [sampling.values(only, i)[k] for i in range(50)]


def test_draws_follow_the_stated_distributions(tmp_path):
    """Kolmogorov-Smirnov against scipy's own distributions (3000 draws: a wrong
    parameterisation, e.g. sigma of x instead of ln x, is far beyond p = 1e-3)."""
    s = load(tmp_path, THREE.format(seed=11))
    v = sampling.all_values(s, range(s.rows))
    col = {k: np.array([x[k] for x in v]) for k in s.keys}
    assert stats.kstest(col["thermal.cooling_rate_per_s"], stats.norm(15.0, 1.5).cdf).pvalue > 1e-3
    assert stats.kstest(col["heater.max_power_W"], stats.uniform(4.0, 2.0).cdf).pvalue > 1e-3
    assert stats.kstest(col["plant.contraction_force_N"],
                        stats.lognorm(s=0.1, scale=25.0).cdf).pvalue > 1e-3
    counts = [int((col["hysteresis.levels"] == x).sum()) for x in (10, 20, 30)]
    assert stats.chisquare(counts, [750, 1500, 750]).pvalue > 1e-3
    assert all(isinstance(x["hysteresis.levels"], int) for x in v[:20])


GRID = """
bench = "paper_setpoint"
samples = {samples}
seed = 5
[grid]
"hysteresis.heat_center_K" = [70.0, 73.0]
"controller.kp_W" = [2.0, 2.5, 3.0]
"""


def test_grid_alone_is_the_full_factorial_in_row_major_order(tmp_path):
    s = load(tmp_path, GRID.format(samples=0))
    assert (s.points, s.draws, s.rows) == (6, 1, 6)
    got = [tuple(sampling.values(s, i).values()) for i in range(s.rows)]
    assert got == list(itertools.product([70.0, 73.0], [2.0, 2.5, 3.0]))


def test_grid_times_samples_every_point_gets_the_same_draws(tmp_path):
    s = load(tmp_path, GRID.format(samples=4) + '[vary."thermal.cooling_rate_per_s"]\n'
             'dist = "normal"\nmean = 15.0\nsd = 1.5\n')
    assert (s.points, s.draws, s.rows) == (6, 4, 24)
    v = [sampling.values(s, i) for i in range(s.rows)]
    for i, x in enumerate(v):
        g, d = divmod(i, 4)
        assert (x["hysteresis.heat_center_K"], x["controller.kp_W"]) == \
            list(itertools.product([70.0, 73.0], [2.0, 2.5, 3.0]))[g]
        # common random numbers: draw d is the same at every grid point
        assert x["thermal.cooling_rate_per_s"] == v[d]["thermal.cooling_rate_per_s"]
    assert len({x["thermal.cooling_rate_per_s"] for x in v}) == 4
    with pytest.raises(IndexError):
        sampling.position(s, 24)


def _parse_command(cmd: str):
    """The command's arguments as ``sma-hil sim`` parses them."""
    from hil.app.cli import build_parser
    args = shlex.split(cmd)
    assert args[:2] == ["sma-hil", "sim"]
    return build_parser().parse_args(args[1:])


def test_the_command_loads_the_bench_the_sample_ran(tmp_path):
    s = load(tmp_path, THREE.format(seed=2) + "[acceptance]\novershoot_pct_max = 30.0\n")
    bench_file, raw = engine.parse_bench(s.bench)
    for i in (0, 17, 2999):
        vals = sampling.values(s, i)
        a: argparse.Namespace = _parse_command(sampling.command(s, vals))
        from_command = config.load(benches.resolve(a.bench), a.set)
        ran = engine.load_sample(bench_file, raw, sampling.overrides(s, vals))
        assert from_command == ran
        assert from_command.thermal.cooling_rate_per_s == vals["thermal.cooling_rate_per_s"]
        assert from_command.acceptance == {"overshoot_pct_max": 30.0}


def test_toml_values_round_trip_exactly():
    import tomllib
    for v in (0.1, 1e-300, 15.23456789012345, -0.0, 3, True, "it's \"q\" \\ é", math.pi * 1e12):
        got = tomllib.loads(f"v = {sp.toml_value(v)}")["v"]
        assert got == v and type(got) is type(v)
