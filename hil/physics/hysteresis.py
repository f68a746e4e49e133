"""Krasnoselskii-Pokrovskii (KP) hysteresis operator, eqs. (4)-(10) of the paper.

Grid: K levels ``s_m = T_min + m*a_K`` (m = 0..K-1), ``a_K = (T_max - T_min)/(K-1)``.
One kernel per pair ``s_lo <= s_hi`` (K(K+1)/2 kernels), stored flat in
``numpy.triu_indices`` order.  In discrete time the kernel rule of eq. (6) is exactly

    heating (T >= T_prev):  k <- max(k, r(T - s_hi))
    cooling (T <  T_prev):  k <- min(k, r(T - s_lo))

with the ridge r of eq. (7): -1 below 0, 2x/a_K - 1 on [0, a_K], +1 above.  The memory
term xi of eq. (6) is the kernel value itself, so no reversal detection is needed.
Output ``h = sum(theta * k) + m*T``, theta >= 0, 0 < m << 1.

Temperatures are wire temperatures above ambient (K).  The operator is
rate-independent: only the sequence of committed temperatures matters, so the plant
commits once per accepted step (never inside a solver's trial stages).

Two forms of the same update.  :func:`kp_update_full` is the rule above over all
K(K+1)/2 kernels, the reference.  :func:`kp_commit` gives the very same kernels in O(K)
per step.  The ridge of column j (s_hi = s_j) is x_j(T) = min(r'(T - s_j), 1), the same
for all its kernels, and of row i (s_lo = s_i) y_i(T) = max(r'(T - s_i), -1), with
r'(x) = 2x/a_K - 1 as the update computes it.  After any commit at T every kernel lies
between them, x_j(T) <= k_ij <= y_i(T) (the update keeps this, in floating point too:
every operation is monotone in T), so heating from T_prev to T changes only columns
with x_j(T) > x_j(T_prev) and x_j(T) > -1, i.e. s_j in (T_prev - a_K, T); cooling only
rows with s_i in (T - a_K, T_prev).  A step smaller than a grid spacing crosses one or
two of them: K kernels each, found by index arithmetic (with a slack of a grid index
each side) and checked exactly before any kernel is touched.  The output's sum
``sum(theta k)`` is kept incrementally and recomputed exactly every ``RESYNC_CHANGES``
kernel changes, so rounding cannot drift: between two recomputations at most 1024
additions of |sum| <= 2 each round by <= 2.2e-16, plus the error of each difference, a
few 1e-13 in all, under the 1e-12 the tests allow against :func:`kp_output`.  The
order bound holds only from a state that satisfies it: a memory not reached by commits
(a reset inside the grid, kernels set by hand) is updated in full until it does again
(``aux[CONSISTENT]``, checked exactly).
"""
from __future__ import annotations

import math
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hil.physics.jit import njit, py

WEIGHTS_MAX_BYTES = 1 << 24     # 200 x 200 weights as text: ~5 MB
WEIGHT_SUM_MAX = 2.0
# the incremental state beside each wire's kernels: the weighted sum, the kernel changes
# since it was last recomputed exactly, whether the memory satisfies the order bound
ACC, CHANGES, CONSISTENT, AUX_SIZE = range(4)
RESYNC_CHANGES = 1024


@njit
def kp_update_full(kernels, s_lo, s_hi, two_over_a, t, t_prev):
    """Commit temperature ``t`` (previous committed ``t_prev``) into ``kernels``: the rule
    of the module docstring over every kernel (the reference of :func:`kp_commit`)."""
    n = kernels.shape[0]
    if t == t_prev:
        return  # every kernel already lies between r(t - s_hi) and r(t - s_lo)
    if t > t_prev:
        for i in range(n):
            x = (t - s_hi[i]) * two_over_a - 1.0
            if x > 1.0:
                x = 1.0
            if x > kernels[i]:
                kernels[i] = x
    else:
        for i in range(n):
            x = (t - s_lo[i]) * two_over_a - 1.0
            if x < -1.0:
                x = -1.0
            if x < kernels[i]:
                kernels[i] = x


@njit
def kp_output(kernels, weights, m, t):
    acc = 0.0
    for i in range(kernels.shape[0]):
        acc += weights[i] * kernels[i]
    return acc + m * t


@njit
def kp_consistent(kernels, s_lo, s_hi, two_over_a, t):
    """Every kernel between its column's and its row's ridge at ``t`` (exactly)."""
    for i in range(kernels.shape[0]):
        x = (t - s_hi[i]) * two_over_a - 1.0
        y = (t - s_lo[i]) * two_over_a - 1.0
        if (x if x < 1.0 else 1.0) > kernels[i] or kernels[i] > (y if y > -1.0 else -1.0):
            return False
    return True


@njit
def kp_resync(kernels, weights, aux):
    aux[ACC] = kp_output(kernels, weights, 0.0, 0.0)
    aux[CHANGES] = 0.0


@njit
def _index_span(lo_t, hi_t, t0, inv_a, levels):
    """Grid indices j that may hold a ridge crossed between lo_t < hi_t: those with
    f(lo_t) - 1 < j < f(hi_t), f(T) = (T - t0)/a_K, widened to floor(f(lo_t)) - 1 and
    ceil(f(hi_t)), which hold them while f is computed within one index (it is, to a few
    ulp, for any temperature whose index fits a float); each is then checked exactly."""
    lo = math.floor((lo_t - t0) * inv_a) - 1.0
    hi = math.ceil((hi_t - t0) * inv_a)
    return int(max(lo, 0.0)), int(min(hi, levels - 1.0))


@njit
def kp_commit(kernels, aux, s_lo, s_hi, weights, two_over_a, levels, t, t_prev):
    """The kernels of :func:`kp_update_full`, in O(K) per small step, and the weighted sum
    ``aux[ACC]`` kept with them (the output is ``aux[ACC] + m t``)."""
    if t == t_prev:
        return
    if aux[CONSISTENT] == 0.0 or not (math.isfinite(t) and math.isfinite(t_prev)):
        kp_update_full(kernels, s_lo, s_hi, two_over_a, t, t_prev)
        kp_resync(kernels, weights, aux)
        aux[CONSISTENT] = 1.0 if kp_consistent(kernels, s_lo, s_hi, two_over_a, t) else 0.0
        return
    t0, inv_a, acc, changes = s_hi[0], 0.5 * two_over_a, aux[ACC], 0
    if t > t_prev:
        # columns: kernel (i, j) sits at row i's start + (j - i); row i + 1 starts K - i
        # further on; s_hi[j] (row 0) is the grid's s_j
        j0, j1 = _index_span(t_prev, t, t0, inv_a, levels)
        for j in range(j0, j1 + 1):
            x = (t - s_hi[j]) * two_over_a - 1.0
            xp = (t_prev - s_hi[j]) * two_over_a - 1.0
            if x > 1.0:
                x = 1.0
            if x <= -1.0 or (xp if xp < 1.0 else 1.0) >= x:
                continue               # every kernel of the column already >= x
            idx = j
            for i in range(j + 1):
                k = kernels[idx]
                if x > k:
                    acc += weights[idx] * (x - k)
                    kernels[idx] = x
                    changes += 1
                idx += levels - 1 - i
    else:
        i0, i1 = _index_span(t, t_prev, t0, inv_a, levels)
        for i in range(i0, i1 + 1):
            y = (t - s_hi[i]) * two_over_a - 1.0
            yp = (t_prev - s_hi[i]) * two_over_a - 1.0
            if y < -1.0:
                y = -1.0
            if y >= 1.0 or (yp if yp > -1.0 else -1.0) <= y:
                continue               # every kernel of the row already <= y
            start = i * levels - (i * (i - 1)) // 2
            for idx in range(start, start + levels - i):
                k = kernels[idx]
                if y < k:
                    acc += weights[idx] * (y - k)
                    kernels[idx] = y
                    changes += 1
    aux[CHANGES] += changes
    if aux[CHANGES] >= RESYNC_CHANGES:
        kp_resync(kernels, weights, aux)
    else:
        aux[ACC] = acc


@njit
def kp_slope(kernels, s, weights, two_over_a, a_K, m, t, heating):
    """KPHysteresis.slope: ``s`` is s_hi for heating, s_lo for cooling."""
    acc = 0.0
    for i in range(kernels.shape[0]):
        x = t - s[i]
        ridge = x * two_over_a - 1.0
        on = kernels[i] <= ridge + 1e-12 if heating else kernels[i] >= ridge - 1e-12
        if 0.0 <= x < a_K and on:
            acc += weights[i]
    return m + two_over_a * acc


def kp_reset(kernels, aux, weights) -> None:
    """A cold memory (every kernel -1, for one wire or a row per wire); the first commit
    checks the order bound."""
    kernels.fill(-1.0)
    aux[..., ACC] = py(kp_output)(kernels.reshape(-1, kernels.shape[-1])[0], weights, 0.0, 0.0)
    aux[..., CHANGES] = 0.0
    aux[..., CONSISTENT] = 0.0


@dataclass(frozen=True)
class AffineBounds:
    """Bounds of the piecewise-affine form h = k(T) T + xi(T), eqs. (8)-(10).

    ``K_m`` is the smallest slope over the transformation band (between the 10 % and
    90 % points of the major loop), the one the gain condition (31) is designed with;
    ``K_m_grid`` is the smallest over the whole grid, which is just m for weights that
    vanish at the grid's edges, and would make (31) demand absurd gains.
    """

    K_m: float
    K_M: float
    xi_m: float
    xi_M: float
    K_m_grid: float
    band_K: tuple[float, float]


class KPHysteresis:
    """One wire's KP operator with its memory.  Not thread-safe; one per wire."""

    def __init__(self, levels: int, t_min_K: float, t_max_K: float,
                 weights: np.ndarray, linear_per_K: float):
        if levels < 2:
            raise ValueError(f"levels must be >= 2, got {levels}")
        if not t_max_K > t_min_K:
            raise ValueError(f"t_max_K ({t_max_K}) must exceed t_min_K ({t_min_K})")
        self.levels = levels
        self.t_min_K, self.t_max_K = float(t_min_K), float(t_max_K)
        self.a_K = (self.t_max_K - self.t_min_K) / (levels - 1)
        grid = self.t_min_K + self.a_K * np.arange(levels)
        lo, hi = np.triu_indices(levels)
        self.s_lo, self.s_hi = grid[lo].copy(), grid[hi].copy()
        w = np.asarray(weights, dtype=float)
        if w.shape == (levels, levels):
            if np.any(np.tril(w, -1) != 0.0):
                raise ValueError("weights below the diagonal (s_lo > s_hi) must be zero")
            w = w[lo, hi]
        if w.shape != self.s_lo.shape:
            raise ValueError(f"weights must be {levels}x{levels} or length {len(lo)}, got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("weights must be finite and >= 0 (theta_ij >= 0 keeps the operator monotone)")
        if not 0.0 < w.sum() <= WEIGHT_SUM_MAX:
            raise ValueError(f"weights sum to {w.sum():.6g}: allowed (0, {WEIGHT_SUM_MAX:g}] (the "
                             "output h spans [-sum, sum]; a wire's phase fraction maps to [-1, 1], "
                             "so a sum far from 1 is a units error)")
        if not 0.0 < linear_per_K < 0.1:
            raise ValueError(f"linear_per_K must be in (0, 0.1) (0 < m << 1), got {linear_per_K}")
        self.weights = w.copy()
        self.m = float(linear_per_K)
        self.two_over_a = 2.0 / self.a_K
        self.kernels = np.empty_like(self.weights)
        self.aux = np.zeros(AUX_SIZE)
        self.reset()

    # -- construction -------------------------------------------------------------
    @classmethod
    def gaussian(cls, levels, t_min_K, t_max_K, heat_center_K, cool_center_K, sigma_K,
                 linear_per_K):
        """Gaussian weights over the triangle, centred on (heat_center_K, cool_center_K) with
        width sigma_K, normalised to sum 1.  With 73 / 47 / 3 K on K = 20 over 30..100 K they
        put heating 10/50/90 % near 68.7/73.0/77.2 K and cooling near 51.2/46.9/42.6 K: the
        LT Flexinol transformation temperatures (As/Af 68/78, Ms/Mf 52/42 degC)."""
        a_K = (t_max_K - t_min_K) / (levels - 1)
        grid = t_min_K + a_K * np.arange(levels)
        lo, hi = np.triu_indices(levels)
        d2 = (grid[hi] + a_K / 2 - heat_center_K) ** 2 + (grid[lo] + a_K / 2 - cool_center_K) ** 2
        w = np.exp(-d2 / (2 * sigma_K ** 2))
        if w.sum() <= 0:
            raise ValueError("gaussian weights vanish on this grid; move the centres inside it")
        return cls(levels, t_min_K, t_max_K, w / w.sum(), linear_per_K)

    @staticmethod
    def load_weights(path: Path, levels: int) -> np.ndarray:
        """A KxK matrix (rows s_lo, columns s_hi) in .npy or comma-separated text; a
        regular file of at most WEIGHTS_MAX_BYTES (a FIFO would block the reading)."""
        try:
            st = path.stat()
            if not stat.S_ISREG(st.st_mode) or st.st_size > WEIGHTS_MAX_BYTES:
                raise ValueError(f"{path}: must be a regular file of at most "
                                 f"{WEIGHTS_MAX_BYTES} bytes")
            w = np.load(path) if path.suffix == ".npy" else np.loadtxt(path, delimiter=",", ndmin=2)
        except (OSError, ValueError) as err:
            raise ValueError(f"cannot read weights from {path}: {err}") from err
        if w.shape != (levels, levels):
            raise ValueError(f"{path}: expected a {levels}x{levels} matrix (hysteresis.levels), "
                             f"got {w.shape}")
        return w

    # -- state --------------------------------------------------------------------
    def reset(self, t_K: float = 0.0) -> None:
        """Cold, fully martensitic wire at ``t_K`` (below the grid)."""
        kp_reset(self.kernels, self.aux, self.weights)
        self.t_prev = float(t_K)

    def update(self, t_K: float) -> float:
        """Commit a temperature and return the output h (summed exactly)."""
        t_K = float(t_K)
        kp_commit(self.kernels, self.aux, self.s_lo, self.s_hi, self.weights, self.two_over_a,
                  self.levels, t_K, self.t_prev)
        self.t_prev = t_K
        return kp_output(self.kernels, self.weights, self.m, t_K)

    def output(self) -> float:
        return kp_output(self.kernels, self.weights, self.m, self.t_prev)

    def trial(self, t_K: float) -> float:
        """Output at ``t_K`` from the committed state, without committing."""
        k = self.kernels.copy()
        kp_update_full(k, self.s_lo, self.s_hi, self.two_over_a, float(t_K), self.t_prev)
        return kp_output(k, self.weights, self.m, t_K)

    def slope(self, heating: bool) -> float:
        """k(T) of eq. (9) at the committed state, for motion in the given direction.

        A kernel contributes 2/a_K when its ridge is inside [0, a_K) and it sits on the
        ridge (not held by its memory); the result is m plus those contributions.
        """
        return kp_slope(self.kernels, self.s_hi if heating else self.s_lo, self.weights,
                        self.two_over_a, self.a_K, self.m, self.t_prev, bool(heating))

    # -- bounds of eqs. (8)-(10) --------------------------------------------------
    def affine_bounds(self, points: int = 400) -> AffineBounds:
        """Sweep the major loop and first-order reversal curves; the state is restored."""
        saved_k, saved_a, saved_t = self.kernels.copy(), self.aux.copy(), self.t_prev
        lo_T, hi_T = self.t_min_K - self.a_K, self.t_max_K + self.a_K
        temps = np.linspace(lo_T, hi_T, points)
        ks, xis, asc = [], [], []
        self.reset(lo_T)
        for t in temps:                      # ascending major branch
            h = self.update(t)
            k = self.slope(True)
            ks.append((t, k)); xis.append(h - k * t); asc.append((t, h))
        for t_rev in temps[::max(1, points // 20)]:   # first-order reversal curves
            self.reset(lo_T)
            self.update(t_rev)
            for t in temps[temps < t_rev][::-1]:
                h = self.update(t)
                k = self.slope(False)
                ks.append((t, k)); xis.append(h - k * t)
        self.kernels[:], self.aux[:], self.t_prev = saved_k, saved_a, saved_t
        t_arr = np.array([p[0] for p in ks]); k_arr = np.array([p[1] for p in ks])
        asc = np.array(asc)
        h_lo, h_hi = asc[0, 1], asc[-1, 1]
        frac = (asc[:, 1] - h_lo) / (h_hi - h_lo)
        band = (float(asc[np.argmax(frac >= 0.1), 0]), float(asc[np.argmax(frac >= 0.9), 0]))
        in_grid = (t_arr >= self.t_min_K) & (t_arr <= self.t_max_K)
        asc_t = asc[:, 0]
        asc_k = k_arr[:points]
        in_band = (asc_t >= band[0]) & (asc_t <= band[1])
        return AffineBounds(
            K_m=float(asc_k[in_band].min()), K_M=float(k_arr.max()),
            xi_m=float(min(xis)), xi_M=float(max(xis)),
            K_m_grid=float(k_arr[in_grid].min()), band_K=band)
