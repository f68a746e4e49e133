"""LatencyRecorder, safe_ratio and the cyclictest output parser."""
from __future__ import annotations

import pathlib
import subprocess

import numpy as np
import pytest

from hil.measure import cyclictest, timing_stats
from hil.measure.timing_stats import LatencyRecorder, safe_ratio

FIXTURE = pathlib.Path(__file__).parent / "fixtures" / "cyclictest_h200.txt"


def test_percentiles_match_numpy():
    data = np.random.default_rng(7).lognormal(11, 1, size=10_000).astype(np.int64)
    r = LatencyRecorder(20_000)
    for v in data.tolist():
        r.record(v)
    s = r.summary()
    want = np.percentile(data, [50, 99, 99.9]) / 1e3
    assert [s["p50_us"], s["p99_us"], s["p99_9_us"]] == pytest.approx(want.tolist(), rel=1e-12)
    assert s["max_us"] == data.max() / 1e3 and s["min_us"] == data.min() / 1e3
    assert s["mean_us"] == pytest.approx(data.mean() / 1e3)
    assert s["count"] == s["retained"] == 10_000


def test_ring_keeps_the_latest_window_but_every_figure_covers_the_whole_run():
    r = LatencyRecorder(4)
    for v in [9000, 1, 2, 3, 4, 5]:
        r.record(v)
    assert r.values_ns().tolist() == [2, 3, 4, 5]
    s = r.summary()
    assert (s["count"], s["retained"]) == (6, 4)
    assert s["max_us"] == 9.0 and s["mean_us"] == pytest.approx(9015 / 6 / 1e3)
    # nearest rank over all six values (below 128 ns the histogram is exact): the 3rd
    # of 1, 2, 3, 4, 5, 9000 for p50, and the 9000 ns the ring no longer holds for p99
    assert s["percentiles"].startswith("histogram")
    assert s["p50_us"] == 0.003 and s["p99_us"] == pytest.approx(9.0, rel=0.008)


def test_histogram_percentiles_agree_with_numpy_within_the_stated_error():
    """A soak's percentiles from fixed memory: against numpy's exact nearest-rank
    percentiles of the same 200 000 values (heavy-tailed, 100 ns to 0.1 s)."""
    from hil.measure.timing_stats import HIST_REL_ERROR
    rng = np.random.default_rng(7)
    values = np.exp(rng.uniform(np.log(100), np.log(1e8), 200_000)).astype(np.int64)
    r = LatencyRecorder(1000)
    for v in values.tolist():
        r.record(v)
    s = r.summary()
    exact = np.percentile(values, [50, 99, 99.9], method="inverted_cdf") / 1e3
    for key, want in zip(("p50_us", "p99_us", "p99_9_us"), exact):
        assert abs(s[key] - want) <= HIST_REL_ERROR * want + 1e-3, (key, s[key], want)


def test_empty_summary_and_histogram():
    r = LatencyRecorder(8)
    s = r.summary()
    assert s["count"] == 0 and s["p99_us"] is None and s["max_us"] is None
    for v in (1000, 2000, 2000, 3000):
        r.record(v)
    counts, edges = r.histogram(bins=[0, 1.5, 2.5, 3.5])
    assert counts.tolist() == [1, 2, 1] and edges[-1] == 3.5
    with pytest.raises(ValueError):
        LatencyRecorder(0)


def test_safe_ratio():
    assert safe_ratio(84.0, 42.0) == 2.0
    assert safe_ratio(84.0, None) is None
    assert safe_ratio(None, 42.0) is None
    assert safe_ratio(84.0, 0) is None


# --- cyclictest -------------------------------------------------------------------------

def _expand(text: str, limit: int) -> np.ndarray:
    """The samples a histogram stands for, overflows at the limit, for np.percentile."""
    vals, ovf = [], 0
    for line in text.splitlines():
        if line.startswith("# Histogram Overflows:"):
            ovf = sum(int(x) for x in line.split(":")[1].split())
        elif line[:1].isdigit():
            b, *cs = line.split()
            vals += [int(b)] * sum(int(c) for c in cs)
    return np.array(vals + [limit] * ovf)


def test_parse_captured_histogram():
    # Captured on this VM: cyclictest -m -p80 -i1000 -a1 --default-system -q -l 2000 -h 200
    text = FIXTURE.read_text()
    res = cyclictest.parse_output(text, histogram_max_us=200)
    assert res["count"] == 2000 and res["overflows"] == 8
    assert (res["min_us"], res["max_us"], res["mean_us"]) == (5.0, 758.0, 31.0)
    want = np.percentile(_expand(text, 200), [50, 99, 99.9])
    assert [res["p50_us"], res["p99_us"], res["p99_9_us"]] == pytest.approx(want.tolist())
    assert res["p99_9_us"] == 200.0  # lands among the overflows: the lower bound


TWO_THREADS = """\
# Histogram
000000 000000\t000000
000001 000002\t000001
000002 000001\t000003
000003 000000\t000000
# Total: 000000003 000000004
# Min Latencies: 00001 00001
# Avg Latencies: 00001 00002
# Max Latencies: 00002 00009
# Histogram Overflows: 00000 00001
# Histogram Overflow at cycle number:
# Thread 0:
# Thread 1: 00003
"""


def test_parse_merges_threads():
    res = cyclictest.parse_output(TWO_THREADS, histogram_max_us=4)
    assert res["count"] == 8 and res["overflows"] == 1 and res["max_us"] == 9.0
    assert res["p50_us"] == np.percentile([1, 1, 1, 2, 2, 2, 2, 4], 50)
    assert res["mean_us"] == pytest.approx((1 * 3 + 2 * 4) / 7)


def test_parse_summary_line_only_and_garbage():
    res = cyclictest.parse_output(
        "T: 0 ( 3677) P:80 I:1000 C:   1000 Min:     10 Act:   42 Avg:   36 Max:     208\n")
    assert (res["count"], res["min_us"], res["max_us"], res["mean_us"]) == (1000, 10.0, 208.0, 36.0)
    assert res["p99_us"] is None
    with pytest.raises(ValueError):
        cyclictest.parse_output("WARN: not setting cpu_dma_latency from cyclictest\n")


def test_not_installed_and_failure_give_none(monkeypatch):
    monkeypatch.setattr(cyclictest.shutil, "which", lambda _name: None)
    assert "rt-tests" in cyclictest.unavailable_reason()
    assert cyclictest.run_cyclictest(0.1) is None

    monkeypatch.setattr(cyclictest.shutil, "which", lambda _name: "/usr/bin/cyclictest")
    failed = subprocess.CompletedProcess([], 1, "", "Unable to change scheduling policy!\n")
    monkeypatch.setattr(cyclictest.subprocess, "run", lambda *a, **k: failed)
    assert cyclictest.run_cyclictest(0.1) is None
    ok = subprocess.CompletedProcess([], 0, FIXTURE.read_text(), "")
    monkeypatch.setattr(cyclictest.subprocess, "run", lambda *a, **k: ok)
    res = cyclictest.run_cyclictest(0.1, cpu=1, histogram_max_us=200)
    assert res["count"] == 2000 and "-a1" in res["command"] and "-l100" in res["command"]


@pytest.mark.skipif(cyclictest.unavailable_reason() is not None, reason="rt-tests not installed")
def test_real_cyclictest_short_run():
    res = cyclictest.run_cyclictest(0.2)  # 200 cycles; None if e.g. not privileged
    if res is not None:
        assert res["count"] == 200 and 0 <= res["p50_us"] <= res["p99_us"] <= res["max_us"]


def _blocks(rng, n, shift):
    """``n`` blocks of 200 round trips, each block's level drawn apart (log sd 0.2), as the
    floor and the bridge vary from one block to the next on a shared machine."""
    return [200.0 * np.exp(rng.normal(shift, 0.2)) * rng.normal(1.0, 0.1, 200) for _ in range(n)]


def test_the_block_interval_agrees_with_scipys_bootstrap():
    """Oracle: scipy.stats.bootstrap resampling the block indices of each side (unpaired,
    percentile method) with the same statistic.  Tolerance: with 4000 resamples a 2.5 %
    quantile is known to +-0.25 % in probability, about 0.04 sd of the bootstrap
    distribution (near normal); two independent estimates differ by ~0.06 sd, and 5 of
    those are allowed, sd taken as the 95 % width / 3.92."""
    from scipy import stats
    rng = np.random.default_rng(3)
    num, den = _blocks(rng, 20, 0.15), _blocks(rng, 21, 0.0)
    lo, hi = timing_stats.pooled_ratio_interval(num, den, resamples=4000)

    def pooled_ratio(i, j):
        return (np.percentile(np.concatenate([num[int(k)] for k in i]), 50)
                / np.percentile(np.concatenate([den[int(k)] for k in j]), 50))
    ref = stats.bootstrap((np.arange(20), np.arange(21)), pooled_ratio, vectorized=False,
                          paired=False, n_resamples=4000, method="percentile",
                          confidence_level=0.95, random_state=1).confidence_interval
    tol = 5 * 0.06 * (hi - lo) / 3.92
    assert abs(lo - ref.low) < tol and abs(hi - ref.high) < tol, (lo, hi, ref)
    point = np.percentile(np.concatenate(num), 50) / np.percentile(np.concatenate(den), 50)
    assert lo < point < hi


def test_identical_blocks_give_no_spread_and_one_block_gives_no_interval():
    block = np.array([100.0, 200.0, 300.0])
    # every resample pools copies of the same block: the same percentiles, the same ratio
    assert timing_stats.pooled_ratio_interval([2 * block] * 3, [block] * 4) == (2.0, 2.0)
    assert timing_stats.pooled_ratio_interval([block], [block, block]) is None
    assert timing_stats.pooled_ratio_interval([block, []], [block, block]) is None  # empty: none
    rng = np.random.default_rng(0)
    num, den = _blocks(rng, 5, 0.1), _blocks(rng, 6, 0.0)
    once = timing_stats.pooled_ratio_interval(num, den, seed=7)
    assert once == timing_stats.pooled_ratio_interval(num, den, seed=7)      # deterministic
    assert once[0] < once[1]


def test_the_interval_is_as_wide_as_the_blocks_spread_says():
    """Closed form: were the pooled median the mean of the blocks' log medians, its 95 %
    interval would be 2 * 1.96 * sqrt(s_num^2 / n_num + s_den^2 / n_den) wide in log (s:
    the spread of the blocks' log medians); were it the median of the block levels,
    sqrt(pi / 2) = 1.25 times that.  A pooled median lies between the two, nearer the
    mean the more each block spreads within itself (here 0.1 within, 0.2 between), so
    the width must be 1 to 1.25 times the first (with 5 % for the resampling's own
    error).  A bootstrap over samples instead of blocks would be ~10 times narrower."""
    rng = np.random.default_rng(11)
    for n_num, n_den in ((20, 21), (40, 41), (80, 81)):
        num, den = _blocks(rng, n_num, 0.1), _blocks(rng, n_den, 0.0)
        lo, hi = timing_stats.pooled_ratio_interval(num, den, resamples=4000)
        s_num, s_den = (np.std([np.log(np.median(b)) for b in x]) for x in (num, den))
        mean_form = 2 * 1.96 * np.sqrt(s_num ** 2 / n_num + s_den ** 2 / n_den)
        assert 0.95 < np.log(hi / lo) / mean_form < 1.25 * 1.05, (n_num, np.log(hi / lo), mean_form)
