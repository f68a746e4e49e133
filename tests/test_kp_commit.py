"""The O(K) KP commit against the full update it replaces (kept as the reference): the
same kernels bit for bit and the incrementally kept output within 1e-12, over long random
sequences with small steps, big jumps, reversals and excursions beyond the grid; the
fast path is the one taken (the order bound holds along commits), a memory that breaks
the bound is updated in full until it holds again, and the plant is the same either way."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hil.physics import hysteresis as hy
from hil.physics.hysteresis import KPHysteresis
from hil.physics.plant import Plant, PlantParams

TOL = 1e-12      # the module's bound: a few 1e-13 between exact recomputations


def operator(levels, seed=None, t_min=30.0, t_max=100.0):
    if seed is None:
        return KPHysteresis.gaussian(levels, t_min, t_max, 73.0, 47.0, 3.0, 2.5e-4)
    w = np.random.default_rng(seed).random(levels * (levels + 1) // 2)
    return KPHysteresis(levels, t_min, t_max, w / w.sum(), 2.5e-4)


class Pair:
    """The reference (full update, output summed in full) and the fast commit, side by side."""

    def __init__(self, kp: KPHysteresis, t0: float = 0.0):
        self.kp, self.t = kp, t0
        self.ref = np.full_like(kp.weights, -1.0)
        self.fast = self.ref.copy()
        self.aux = np.zeros(hy.AUX_SIZE)
        hy.kp_reset(self.fast, self.aux, kp.weights)
        self.worst, self.resyncs = 0.0, 0

    def commit(self, t: float) -> None:
        kp = self.kp
        hy.kp_update_full(self.ref, kp.s_lo, kp.s_hi, kp.two_over_a, t, self.t)
        changes = self.aux[hy.CHANGES]
        hy.kp_commit(self.fast, self.aux, kp.s_lo, kp.s_hi, kp.weights, kp.two_over_a,
                     kp.levels, t, self.t)
        self.t = t
        assert np.array_equal(self.fast, self.ref), f"kernels differ after T = {t!r}"
        # the output is this sum + m T for both (m T is finite or not alike)
        sum_ref = hy.kp_output(self.ref, kp.weights, 0.0, 0.0)
        if self.aux[hy.CHANGES] < changes:          # recomputed: exactly the full sum
            self.resyncs += 1
            assert self.aux[hy.ACC] == sum_ref
        assert self.aux[hy.CHANGES] < hy.RESYNC_CHANGES
        err = abs(self.aux[hy.ACC] - sum_ref)
        self.worst = max(self.worst, err)
        assert err <= TOL, (t, self.aux[hy.ACC], sum_ref)


def walk(rng, n, lo=-20.0, hi=140.0):
    """Mostly small steps (a plant's), with jumps and reversals mixed in."""
    t, out = 0.0, []
    for _ in range(n):
        r = rng.random()
        if r < 0.02:
            t = rng.uniform(lo, hi)                     # a big jump, either way
        elif r < 0.05:
            t = -t if rng.random() < 0.5 else t        # across ambient (negative: below it)
        else:
            t = min(hi, max(lo, t + rng.normal(0.0, 0.4)))
        out.append(t)
    return out


@pytest.mark.parametrize("levels, seed", [(2, None), (3, 5), (7, 1), (20, None), (20, 2),
                                          (41, 3)])
def test_long_random_sequences_equal_the_full_update(levels, seed):
    pair = Pair(operator(levels, seed))
    for t in walk(np.random.default_rng(levels), 30_000):
        pair.commit(t)
    assert pair.aux[hy.CONSISTENT] == 1.0, "the fast path was not the one tested"


@given(st.lists(st.one_of(st.floats(-50.0, 150.0), st.sampled_from([30.0, 100.0, 65.0])),
                min_size=1, max_size=80), st.integers(2, 25))
@settings(max_examples=300, deadline=None)
def test_any_sequence_equals_the_full_update(temps, levels):
    """Grid points exactly, ties, jumps and reversals: whatever Hypothesis finds."""
    pair = Pair(operator(levels))
    for t in temps:
        pair.commit(t)


def test_many_small_steps_between_exact_sums_stay_within_the_bound():
    """Slow oscillations across the band: thousands of changes between two exact sums."""
    pair = Pair(operator(20))
    for t in 65.0 + 40.0 * np.sin(np.linspace(0.0, 60.0 * np.pi, 200_000)):
        pair.commit(float(t))
    assert 0.0 < pair.worst <= TOL
    assert pair.resyncs > 100


def test_a_memory_outside_the_bound_is_updated_in_full_until_it_holds():
    """A cold memory "reset" at 70 K (inside the grid) breaks the order bound: the commit
    must not trust it, and switches to the fast path once commits restore it."""
    kp = operator(20)
    pair = Pair(kp, t0=70.0)
    pair.commit(60.0)            # cooling from an inconsistent state
    assert pair.aux[hy.CONSISTENT] == 0.0
    for t in (65.0, 110.0, 20.0, 50.0):
        pair.commit(t)
    assert pair.aux[hy.CONSISTENT] == 1.0


def test_non_finite_temperatures_go_the_full_way_and_come_back():
    pair = Pair(operator(12))
    for t in (50.0, float("nan"), 60.0, float("inf"), 40.0, float("-inf"), 55.0, 70.0):
        pair.commit(t)
    assert pair.aux[hy.CONSISTENT] == 1.0


def test_the_operator_class_returns_the_exact_output():
    kp, ref = operator(20), operator(20)
    t_prev = 0.0
    for t in walk(np.random.default_rng(7), 2000):
        h = kp.update(t)
        hy.kp_update_full(ref.kernels, ref.s_lo, ref.s_hi, ref.two_over_a, t, t_prev)
        t_prev = t
        assert h == hy.kp_output(ref.kernels, ref.weights, ref.m, t)


def test_the_plant_is_the_same_with_either_commit():
    def plant(full):
        p = Plant(PlantParams(0.02, 1e-6, 2e-3, 3850.0, 25.0, 2.0, 0.25, 15.0, 400.0),
                  operator(20), 5e-5)
        p.full_kp = full
        return p
    fast, full = plant(False), plant(True)
    rng, peak = np.random.default_rng(3), 0.0
    for k in range(1500):                  # 1.5 s of 1 kHz ticks: a wire at a time for
        if k % 150 == 0:                   # 150 ms (through the band and back), random
            wire, duty = rng.integers(2), rng.uniform(0.6, 1.0)    # duty and force
        p_w = 5.0 * duty * rng.uniform(0.8, 1.0)
        f_a = 3.0 * rng.normal()
        for p in (fast, full):
            p.advance(p_w * (wire == 0), p_w * (wire == 1), f_a, 20)
        assert np.array_equal(fast.kernels, full.kernels)
        assert np.allclose(fast.state, full.state, rtol=0.0, atol=1e-12)
        peak = max(peak, *fast.temps_K)
    assert np.all(fast.aux[:, hy.CONSISTENT] == 1.0)
    assert peak > 100.0                    # the run went through the whole grid
