"""The worker side without a cluster: loading a sample like config.load, recording what
a sample did (held, invalid, raised), the bounds cache, the batch-size rule."""
from __future__ import annotations

import dataclasses
import os
import shutil

import pytest

from hil.bench import benches, build, config
from hil.campaign import engine
from hil.measure.metrics import SCALARS

SETS = ["scenario.duration_s=0.12", "thermal.cooling_rate_per_s=14.25", "acceptance.overshoot_pct_max=20.0"]


@pytest.mark.parametrize("name", ["paper_setpoint", "identified_example", "paper_sine_10hz"])
def test_load_sample_is_config_load_without_the_reparse(name):
    bench_file, raw = engine.parse_bench(name)
    sets = SETS if name != "paper_sine_10hz" else SETS[:2]
    assert engine.load_sample(bench_file, raw, sets) == config.load(bench_file, sets)
    assert raw == engine.parse_bench(name)[1]          # the parsed file is not modified


def test_a_refused_value_has_the_same_error_as_config_load():
    bench_file, raw = engine.parse_bench("paper_setpoint")
    with pytest.raises(Exception) as a:
        config.load(bench_file, ["heater.max_power_W=-1.0"])
    with pytest.raises(Exception) as b:
        engine.load_sample(bench_file, raw, ["heater.max_power_W=-1.0"])
    assert str(a.value) == str(b.value)


def test_a_sample_that_ran_carries_its_figures_and_verdict():
    bench_file, raw = engine.parse_bench("paper_setpoint")
    row = engine.run_sample(bench_file, raw, SETS)
    from hil.bench import assembly as sim
    ref = sim.simulate(config.load(bench_file, SETS)).metrics
    assert row["status"] == "ok" and row["error"] is None
    for k in SCALARS:
        assert row[k] == (None if ref[k] is None else float(ref[k])), k
    # a sample shorter than the bench's scenario (0.12 s of 0.3 s) is judged as sma-hil sim
    # judges its reproducing command: faults only, and its reason says the bounds were not
    assert row["held"] is True and row["failed_check"] is None
    assert "acceptance bound" in row["reason"] and "not judged" in row["reason"], row["reason"]
    # at the bench's own length the overshoot bound of 20 % is below this loop's ~30 %:
    # not held, and why
    full = engine.run_sample(bench_file, raw, SETS[1:])
    assert full["held"] is False and full["failed_check"] == "overshoot_pct"
    assert full["reason"].startswith("overshoot_pct ") and "above its bound 20" in full["reason"]
    assert row["supervisor_first_fault"] == "NONE"
    assert all(row[k] > 0 for k in engine.TIMING_COLUMNS)


def test_a_fault_is_recorded_by_name():
    bench_file, raw = engine.parse_bench("paper_setpoint")
    row = engine.run_sample(bench_file, raw, ["scenario.duration_s=0.05", "controller.max_rate_deg_s=100"])
    assert row["status"] == "ok" and row["held"] is False
    assert row["supervisor_first_fault"] == "OUT_OF_RANGE" and row["failed_check"] == "fault"


@pytest.mark.parametrize("override,status,words", [
    ("thermal.cooling_rate_per_s=-2.0", "invalid", ["thermal.cooling_rate_per_s", "out of range"]),
    ("controller.kp_W=1.0", "invalid", ["violates (31)"]),                # the design refuses it
    ("hysteresis.heat_center_K=400.0", "invalid", ["hysteresis.heat_center_K", "gaussian weights vanish"]),
])
def test_a_sample_that_fails_is_recorded_not_raised(override, status, words):
    bench_file, raw = engine.parse_bench("paper_setpoint")
    row = engine.run_sample(bench_file, raw, ["scenario.duration_s=0.05", override])
    assert row["status"] == status and row["held"] is False
    for w in words:
        assert w in row["error"], row["error"]
    assert row["reason"] == f"{status}: {row['error']}"
    assert all(row[k] is None for k in SCALARS) and row["wall_time_s"] > 0


def test_a_batch_whose_bench_is_missing_records_every_sample():
    rows = engine.run_batch("/nonexistent/bench.toml", ((3, ()), (4, ())))
    assert [r["index"] for r in rows] == [3, 4]
    assert all(r["status"] == "error" and "no such file" in r["error"] for r in rows)


def test_the_bounds_cache_returns_the_uncached_bounds_and_follows_its_weights_file(tmp_path):
    cfg = config.load(benches.resolve("paper_setpoint"), [])
    build._FACTS.clear()
    assert build.affine_bounds(cfg) == build.hysteresis(cfg).affine_bounds()
    assert build.affine_bounds(cfg) is build.affine_bounds(
        config.load(benches.resolve("paper_setpoint"), ["thermal.cooling_rate_per_s=12.0"]))
    other = config.load(benches.resolve("paper_setpoint"), ["hysteresis.sigma_K=4.0"])
    assert build.affine_bounds(other) == build.hysteresis(other).affine_bounds() != build.affine_bounds(cfg)

    # a weights file: the cached bounds change when the file does
    src = benches.resolve("identified_example")
    shutil.copytree(os.path.dirname(src) + "/data", tmp_path / "data")
    bench = tmp_path / "b.toml"
    bench.write_text(open(src).read())
    cfg = config.load(str(bench), [])
    before = build.affine_bounds(cfg)
    assert before == build.hysteresis(cfg).affine_bounds()
    w = tmp_path / "data" / "synthetic_paper_kp_weights.csv"
    import numpy as np
    m = np.loadtxt(w, delimiter=",", ndmin=2)
    np.savetxt(w, np.triu(np.ones_like(m)) / np.triu(np.ones_like(m)).sum(), delimiter=",")
    os.utime(w, ns=(os.stat(w).st_atime_ns, os.stat(w).st_mtime_ns + 10 ** 9))
    after = build.affine_bounds(cfg)
    assert after == build.hysteresis(cfg).affine_bounds() and after != before
    assert len(build._FACTS) <= build._FACTS_MAX


def test_the_design_is_the_same_with_the_cache():
    cfg = config.load(benches.resolve("paper_setpoint"), [])
    build._FACTS.clear()
    cold, warm = build.law_design(cfg), build.law_design(cfg)
    assert dataclasses.asdict(cold.design) == dataclasses.asdict(warm.design)


@pytest.mark.parametrize("rows,workers,expected", [
    (10000, 2, 313),      # 16 tasks per worker
    (40, 2, 20),          # the 20-sample floor
    (30, 4, 8),           # ... unless workers would have nothing to do
    (1, 8, 1),
    (10 ** 6, 2, 1000),   # the ceiling
    (10000, 100, 20),
])
def test_the_batch_size_rule(rows, workers, expected):
    assert engine.batch_size(rows, workers) == expected


def test_a_batch_lost_with_its_worker_records_each_of_its_samples():
    from types import SimpleNamespace

    from distributed.scheduler import KilledWorker

    class Lost:                      # what distributed hands back for a task whose worker died
        status = "error"

        def exception(self):
            return KilledWorker("run_batch-1", SimpleNamespace(address="tcp://10.0.0.7:40000"), 3)

    rows = engine._results(Lost(), range(5, 8))
    assert [r["index"] for r in rows] == [5, 6, 7]
    assert all(r["status"] == "error" and r["error"].startswith("batch lost: KilledWorker")
               and "tcp://10.0.0.7:40000" in r["error"] and r["held"] is False for r in rows)
    assert engine.one_line(KilledWorker("k", "no address", 3)) == "KilledWorker"   # str() fails


def test_one_line_is_one_line():
    assert engine.one_line(ValueError("a\n  b\tc")) == "ValueError: a b c"
    assert engine.one_line(KeyError()) == "KeyError"
