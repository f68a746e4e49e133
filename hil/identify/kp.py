"""KP weights from measured loops by non-negative least squares.

The operator's output is linear in its weights once the temperature history is given:

    h_k = sum_p theta_p kappa_p(T_0..T_k) + m T_k

where kappa_p is kernel p's value after committing T_k.  Running every kernel of the
K x K triangle over the data's temperatures with the operator's own discrete rule
(hil.physics.hysteresis.kp_update, mirrored here in numpy: heating k <- max(k, r(T - s_hi)),
cooling k <- min(k, r(T - s_lo)), r the ridge of width a_K) gives the regressor matrix
Phi (N x K(K+1)/2); [Phi, T] [theta; m] = y is then solved with theta >= 0, m >= m_floor.
The initial state is the simulator's: every kernel at -1 (cold, martensite), the first
sample committed as heating from below the grid -- a record should start cold.

Regularisation (Tikhonov): a major loop alone fixes only the two marginals of theta
(the ascending branch the sums over s_lo for each s_hi, the descending branch the sums
over s_hi for each s_lo), so many theta fit it equally well and plain NNLS picks a
sparse, spiky one.  The fit minimises

    mean((y - y_hat)^2) + lambda * mean_over_neighbours((n theta_p - n theta_q)^2)

over pairs p, q adjacent in the triangle (one grid step in s_lo or in s_hi), n the
number of kernels, so n theta is the weight relative to a uniform one and lambda is
free of K and of the record's length.  The default was chosen by held-out error on
synthetic data (scripts/choose_kp_smoothing.py, docs/identify.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from drivers.errors import ConfigError
from hil.identify import DEFAULT_SMOOTH

M_FLOOR = 1e-6                 # [1/K] the simulator needs m > 0; 1e-6 x 130 K is 1e-4 of h
M_MAX = 0.1                    # hysteresis.linear_per_K must be < 0.1 (0 < m << 1)
REVERSAL_FRACTION = 0.05       # a turn counts if the temperature comes back this share of its span
MIN_POINTS = 20


@dataclass(frozen=True)
class Grid:
    levels: int
    t_min_K: float
    t_max_K: float

    @property
    def a_K(self) -> float:
        return (self.t_max_K - self.t_min_K) / (self.levels - 1)

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(s_lo, s_hi) of every kernel, in numpy.triu_indices order (the operator's)."""
        g = self.t_min_K + self.a_K * np.arange(self.levels)
        lo, hi = np.triu_indices(self.levels)
        return g[lo], g[hi]


def default_grid(temps: np.ndarray, levels: int) -> Grid:
    """One grid step beyond the data at each end: a = span/(K - 3), so the kernels of the
    top row (s_hi >= T_max) stay cold throughout and serve as the constant offset the
    model has no other term for, and no ridge is cut off at the bottom.  t_min is
    clipped at 0 (ambient; the bench file's lower bound), the step then span/(K - 2)."""
    lo, hi = float(np.min(temps)), float(np.max(temps))
    a = (hi - lo) / (levels - 3)
    if lo - a >= 0.0:
        return Grid(levels, lo - a, hi + a)
    a = hi / (levels - 2)
    return Grid(levels, 0.0, hi + a)


def regressor(temps: np.ndarray, grid: Grid) -> np.ndarray:
    """Kernel values after each committed temperature, shape (N, K(K+1)/2)."""
    s_lo, s_hi = grid.pairs()
    two_over_a = 2.0 / grid.a_K
    k = np.full(s_lo.shape, -1.0)
    out = np.empty((len(temps), len(k)))
    t_prev = min(float(temps[0]), grid.t_min_K - grid.a_K)
    for i, t in enumerate(temps):
        t = float(t)
        if t > t_prev:
            np.maximum(k, np.minimum((t - s_hi) * two_over_a - 1.0, 1.0), out=k)
        elif t < t_prev:
            np.minimum(k, np.maximum((t - s_lo) * two_over_a - 1.0, -1.0), out=k)
        out[i] = k
        t_prev = t
    return out


def smoothing_operator(levels: int) -> np.ndarray:
    """Rows theta_p - theta_q for neighbours in the triangle (one step in s_lo or s_hi)."""
    lo, hi = np.triu_indices(levels)
    index = {(int(i), int(j)): p for p, (i, j) in enumerate(zip(lo, hi))}
    rows = []
    for (i, j), p in index.items():
        for q in (index.get((i + 1, j)), index.get((i, j + 1))):
            if q is not None:
                r = np.zeros(len(lo))
                r[p], r[q] = 1.0, -1.0
                rows.append(r)
    return np.array(rows) if rows else np.zeros((0, len(lo)))


def significant_reversals(temps: np.ndarray, fraction: float = REVERSAL_FRACTION) -> int:
    """Turning points where the temperature comes back at least ``fraction`` of its span
    (smaller wiggles are sensor noise, not a reversal curve)."""
    delta = fraction * float(np.ptp(temps))
    if delta <= 0:
        return 0
    turns, direction = 0, 0
    hi = lo = float(temps[0])
    for t in temps[1:]:
        t = float(t)
        hi, lo = max(hi, t), min(lo, t)
        if direction >= 0 and t <= hi - delta:
            turns += direction > 0
            direction, lo = -1, t
        elif direction <= 0 and t >= lo + delta:
            turns += direction < 0
            direction, hi = 1, t
    return turns


def check_loops(path, temps: np.ndarray, out: np.ndarray) -> None:
    from hil.identify.data import check_points, check_varies
    check_points(path, len(temps), MIN_POINTS, "a loop needs its heating and its cooling branch "
                                               "sampled")
    check_varies(path, temps, "--temp-col", "the temperature")
    check_varies(path, out, "--output-col", "the output")
    if significant_reversals(temps) == 0:
        raise ConfigError(str(path), "--temp-col",
                          "the temperature never reverses (by more than "
                          f"{REVERSAL_FRACTION:.0%} of its span): a monotone sweep says nothing "
                          "about hysteresis; a record that heats through the transformation "
                          "and cools back (a major loop, and reversal curves if any) is needed")


def normalise(out: np.ndarray, temps: np.ndarray, invert: bool | None):
    """Map the output to [-1, 1] with the hot (contracted) end at +1.

    ``invert`` None: detect the sign from the mean output over the hottest 10 % of the
    temperature span against the coldest 10 % (strain falls as a wire contracts, so a
    strain record is inverted; resistance also falls on heating through the
    transformation).  Returns (y, inverted, reason, (out_min, out_max))."""
    lo, hi = float(np.min(out)), float(np.max(out))
    y = 2.0 * (out - lo) / (hi - lo) - 1.0
    if invert is None:
        t_lo, t_hi = float(np.min(temps)), float(np.max(temps))
        band = 0.1 * (t_hi - t_lo)
        hot = float(np.mean(out[temps >= t_hi - band]))
        cold = float(np.mean(out[temps <= t_lo + band]))
        invert = hot < cold
        reason = (f"detected: mean output {hot:.4g} over the hottest 10 % of the span vs "
                  f"{cold:.4g} over the coldest 10 %")
    else:
        reason = "as asked (--invert)" if invert else "as asked (--no-invert)"
    return (-y if invert else y), bool(invert), reason, (lo, hi)


@dataclass
class KPFit:
    grid: Grid
    weights: np.ndarray            # K x K, rows s_lo, columns s_hi, zero below the diagonal
    m: float
    m_fitted: bool
    smooth: float
    y: np.ndarray
    y_hat: np.ndarray
    extras: dict = field(default_factory=dict)

    @property
    def rms_pct(self) -> float:
        """RMS error as % of the output's span (2 in normalised units)."""
        return 100.0 * math.sqrt(float(np.mean((self.y - self.y_hat) ** 2))) / 2.0

    @property
    def max_error_pct(self) -> float:
        return 100.0 * float(np.max(np.abs(self.y - self.y_hat))) / 2.0

    @property
    def flat(self) -> np.ndarray:
        lo, hi = np.triu_indices(self.grid.levels)
        return self.weights[lo, hi]


def _solve_nnls(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from scipy.optimize import nnls
    if a.shape[0] > 2 * a.shape[1]:
        # same minimiser, smaller problem: ||Ax - b||^2 = ||Rx - Q'b||^2 + const
        q, r = np.linalg.qr(a)
        a, b = r, q.T @ b
    x, _ = nnls(a, b, maxiter=50 * a.shape[1])
    return x


def fit(temps: np.ndarray, y: np.ndarray, grid: Grid, smooth: float = DEFAULT_SMOOTH,
        linear_per_K: float | None = None) -> KPFit:
    """Weights theta >= 0 and m (fitted, >= M_FLOOR, unless ``linear_per_K`` fixes it)."""
    temps = np.asarray(temps, float)
    y = np.asarray(y, float)
    phi = regressor(temps, grid)
    n_obs, n = phi.shape
    if linear_per_K is None:
        # m = M_FLOOR + m', m' >= 0; the column is scaled to order 1 for the solver
        t_scale = max(float(np.max(np.abs(temps))), 1e-9)
        cols = np.hstack([phi, (temps / t_scale)[:, None]])
        target = y - M_FLOOR * temps
    else:
        cols, target = phi, y - linear_per_K * temps
    # mean-square form: divide the data rows by sqrt(N) so lambda means the same for any N
    rows, rhs = [cols / math.sqrt(n_obs)], [target / math.sqrt(n_obs)]
    if smooth > 0:
        d = smoothing_operator(grid.levels)
        if len(d):
            pen = math.sqrt(smooth / len(d)) * n * d
            if linear_per_K is None:
                pen = np.hstack([pen, np.zeros((len(d), 1))])
            rows.append(pen)
            rhs.append(np.zeros(len(d)))
    x = _solve_nnls(np.vstack(rows), np.concatenate(rhs))
    theta = x[:n]
    if linear_per_K is None:
        m = M_FLOOR + x[n] / t_scale
        m_fitted = True
    else:
        m, m_fitted = float(linear_per_K), False
    w = np.zeros((grid.levels, grid.levels))
    lo, hi = np.triu_indices(grid.levels)
    w[lo, hi] = theta
    y_hat = phi @ theta + m * temps
    return KPFit(grid, w, float(m), m_fitted, float(smooth), y, y_hat)


def predict(weights: np.ndarray, m: float, temps: np.ndarray, grid: Grid) -> np.ndarray:
    """Model output over a temperature history from the cold state (as ``fit`` assumes)."""
    w = np.asarray(weights, float)
    if w.ndim == 2:
        lo, hi = np.triu_indices(grid.levels)
        w = w[lo, hi]
    return regressor(np.asarray(temps, float), grid) @ w + m * np.asarray(temps, float)


def write_weights(path, weights: np.ndarray) -> None:
    """K x K comma-separated, the layout KPHysteresis.load_weights reads; repr-exact."""
    from hil.outcome.outputs import replacing
    with replacing(str(path)) as f:
        for row in weights:
            f.write(",".join(repr(float(v)) for v in row) + "\n")


def bench_snippet(fit_: KPFit, weights_rel: str, source: str) -> str:
    g = fit_.grid
    how = "fitted" if fit_.m_fitted else "fixed by --linear-per-K"
    return (f"# identified by: {source}\n"
            f"# weights path is relative to the bench file: keep this CSV beside it or adjust\n"
            f"[hysteresis]\n"
            f"levels = {g.levels}\n"
            f"t_min_K = {g.t_min_K!r}\n"
            f"t_max_K = {g.t_max_K!r}\n"
            f"linear_per_K = {fit_.m!r}          # m, {how}\n"
            f"weights = \"{weights_rel}\"\n")


def plot_fit(path: str, temps: np.ndarray, fit_: KPFit, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    ax[0].plot(temps, fit_.y, ".", ms=3, color="0.4", label="data (normalised)")
    ax[0].plot(temps, fit_.y_hat, "C3", lw=1.2, label="KP model")
    ax[0].set_xlabel("temperature [K above ambient]")
    ax[0].set_ylabel("output h (hot end +1)")
    ax[0].legend()
    ax[0].grid(alpha=0.3)
    err = 100.0 * (fit_.y - fit_.y_hat) / 2.0
    ax[1].plot(err, "C0", lw=0.8)
    ax[1].set_xlabel("sample")
    ax[1].set_ylabel("data - model [% of span]")
    ax[1].set_title(f"rms {fit_.rms_pct:.2f} %, max {fit_.max_error_pct:.2f} %")
    ax[1].grid(alpha=0.3)
    g = fit_.grid
    w = np.where(np.triu(np.ones_like(fit_.weights)) > 0, fit_.weights, np.nan)
    ext = (g.t_min_K, g.t_max_K, g.t_min_K, g.t_max_K)
    im = ax[2].imshow(w, origin="lower", extent=ext, cmap="viridis")
    ax[2].set_xlabel("s_hi [K]")
    ax[2].set_ylabel("s_lo [K]")
    ax[2].set_title(f"weights theta (K = {g.levels}, lambda = {fit_.smooth:g})")
    fig.colorbar(im, ax=ax[2])
    fig.suptitle(title)
    from hil.outcome.outputs import savefig
    savefig(fig, str(path), dpi=110)
    plt.close(fig)
