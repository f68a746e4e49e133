"""KP operator invariants (eqs. 4-10): bounds, rate independence, return-point memory
and wiping out, saturation, and the piecewise-affine form against direct evaluation."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hil.physics.hysteresis import KPHysteresis


def make(levels=12):
    return KPHysteresis.gaussian(levels, 30.0, 100.0, 73.0, 47.0, 3.0, 2.5e-4)


temps = st.lists(st.floats(-10.0, 130.0, allow_nan=False), min_size=1, max_size=40)


def ridge(x, a):
    return np.clip(2 * x / a - 1, -1, 1)


@given(temps)
@settings(max_examples=200, deadline=None)
def test_every_kernel_stays_between_its_ridges_and_output_is_bounded(path):
    kp = make()
    for t in path:
        h = kp.update(t)
        lo = ridge(t - kp.s_hi, kp.a_K)
        hi = ridge(t - kp.s_lo, kp.a_K)
        assert np.all(kp.kernels >= lo - 1e-12) and np.all(kp.kernels <= hi + 1e-12)
        assert -1 + kp.m * t - 1e-12 <= h <= 1 + kp.m * t + 1e-12


@given(st.floats(0, 120), st.floats(0, 120), st.integers(2, 50))
@settings(max_examples=200, deadline=None)
def test_rate_independence_subdividing_a_monotone_segment_changes_nothing(t0, t1, n):
    a, b = make(), make()
    for k in (a, b):
        k.update(60.0)
        k.update(40.0)          # some memory first
        k.update(t0)
    a.update(t1)
    for t in np.linspace(t0, t1, n)[1:]:
        b.update(float(t))
    assert np.array_equal(a.kernels, b.kernels)
    assert a.output() == b.output()


@given(st.floats(60, 110), st.floats(30, 60), st.floats(0, 1), st.floats(0, 1))
@settings(max_examples=200, deadline=None)
def test_return_point_memory_and_wiping_out(t1, t2, f3, f4):
    """0 -> T1 -> T2 -> T3 -> T4 -> T1: back at T1 the state is the one of the first visit,
    and heating further proceeds as if the inner loops never happened."""
    t3 = t2 + f3 * (t1 - t2)
    t4 = t2 + f4 * (t3 - t2)
    a, b = make(), make()
    a.update(t1)
    first = a.kernels.copy()
    for t in (t2, t3, t4, t1):
        a.update(t)
    assert np.allclose(a.kernels, first, atol=1e-12)
    b.update(t1)
    assert a.update(t1 + 15) == pytest.approx(b.update(t1 + 15), abs=1e-12)


def test_saturation_from_any_state():
    kp = make()
    rng = np.random.default_rng(3)
    for t in rng.uniform(0, 120, 30):
        kp.update(float(t))
    t_hot = kp.t_max_K + kp.a_K
    assert kp.update(t_hot) == pytest.approx(1 + kp.m * t_hot, abs=1e-12)
    assert np.allclose(kp.kernels, 1.0, rtol=0, atol=1e-12)
    assert kp.update(kp.t_min_K) == pytest.approx(-1 + kp.m * kp.t_min_K, abs=1e-12)
    assert np.allclose(kp.kernels, -1.0, rtol=0, atol=1e-12)


def test_major_loop_matches_the_documented_transformation_temperatures():
    """docs/parameters.md: heating 10/50/90 % at about 68.7/73.0/77.2 K, cooling 51.2/46.9/42.6 K."""
    kp = KPHysteresis.gaussian(20, 30, 100, 73, 47, 3, 2.5e-4)
    up = np.linspace(0, 110, 2201)
    h_up = np.array([kp.update(float(t)) for t in up]) - kp.m * up
    down = up[::-1]
    h_down = np.array([kp.update(float(t)) for t in down]) - kp.m * down
    frac_up, frac_dn = (h_up + 1) / 2, (h_down + 1) / 2
    for f, t_ref in ((0.1, 68.7), (0.5, 73.0), (0.9, 77.2)):
        assert up[np.argmax(frac_up >= f)] == pytest.approx(t_ref, abs=0.3)
    for f, t_ref in ((0.9, 51.2), (0.5, 46.9), (0.1, 42.6)):
        assert down[np.argmax(frac_dn <= f)] == pytest.approx(t_ref, abs=0.3)


@given(temps, st.booleans())
@settings(max_examples=150, deadline=None)
def test_piecewise_affine_slope_agrees_with_direct_evaluation(path, heating):
    """h = k T + xi: from any state, a small move in one direction changes h by k * dT,
    with k from the kernels sitting on their ridges (eq. 9)."""
    kp = make()
    for t in path:
        kp.update(t)
    t = kp.t_prev
    grid = kp.t_min_K + kp.a_K * np.arange(kp.levels)
    d = 1e-7 if heating else -1e-7
    if np.min(np.abs(grid - t)) < 1e-5 or np.min(np.abs(grid + kp.a_K - t)) < 1e-5:
        return          # on a breakpoint of the ridges: the one-sided slope is ambiguous
    k = kp.slope(heating)
    h0 = kp.output()
    h1 = kp.trial(t + d)
    assert (h1 - h0) / d == pytest.approx(k, rel=1e-4, abs=1e-6)


def test_affine_bounds_contain_every_slope_met_on_random_paths():
    kp = make(20)
    ab = kp.affine_bounds()
    assert 0 < ab.K_m_grid <= ab.K_m <= ab.K_M
    assert ab.K_m_grid == pytest.approx(kp.m)     # gaussian weights vanish at the edges
    rng = np.random.default_rng(5)
    prev = 0.0
    for t in rng.uniform(20, 110, 500):
        kp.update(float(t))
        k = kp.slope(bool(t >= prev))
        prev = t
        assert ab.K_m_grid - 1e-12 <= k <= ab.K_M + 1e-12


def test_weights_are_validated():
    with pytest.raises(ValueError, match=">= 0"):
        KPHysteresis(3, 0, 10, np.array([1, -1, 0, 0, 0, 0.0]), 1e-3)
    with pytest.raises(ValueError, match="below the diagonal"):
        KPHysteresis(2, 0, 10, np.array([[1, 0], [1, 1.0]]), 1e-3)
    with pytest.raises(ValueError, match="0 < m << 1"):
        KPHysteresis(2, 0, 10, np.array([1, 0, 0.0]), 0.0)


def test_weights_file_round_trip(tmp_path):
    kp = make(6)
    full = np.zeros((6, 6))
    full[np.triu_indices(6)] = kp.weights
    path = tmp_path / "w.csv"
    np.savetxt(path, full, delimiter=",")
    w = KPHysteresis.load_weights(path, 6)
    kp2 = KPHysteresis(6, 30, 100, w, 2.5e-4)
    assert np.allclose(kp2.weights, kp.weights)
