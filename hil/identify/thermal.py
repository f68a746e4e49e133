"""a and b of eq. (3), dT/dt = -a T + b P, from a heating/cooling record.

With the power held between samples (how a heater driven by a controller behaves, and
how the plant integrates it) eq. (3) has the exact step

    T_{k+1} = e^{-a dt_k} T_k + (1 - e^{-a dt_k}) b P_k / a,   dt_k = t_{k+1} - t_k,

so uneven sampling needs no resampling.  The fit is output error: the model is run
from a fitted initial temperature T_0 through the measured powers and compared with
every measured temperature (scipy.optimize.least_squares over a, b, T_0).  Feeding the
measured T_k back instead (equation error) would put the sensor noise into the
regressor and bias a low.  The initial guess is the linear regression of the finite
differences dT/dt on (-T, P).

Uncertainty: standard errors from the least-squares covariance s^2 (J'J)^-1 with
s^2 = SSR/(N - 3).  They assume independent measurement noise; the residuals' lag-1
autocorrelation is reported so a user can see when that does not hold (then the
errors are optimistic: unmodelled dynamics, a filtered sensor).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.errors import ConfigError

MIN_POINTS = 10


def simulate(t: np.ndarray, p: np.ndarray, a: float, b: float, t0: float) -> np.ndarray:
    """Temperatures at the sample times from T(t_0) = t0, power P_k held on [t_k, t_k+1)."""
    e = np.exp(-a * np.diff(t))
    g = (1.0 - e) * b / a * p[:-1]
    out = np.empty(len(t))
    x = float(t0)
    out[0] = x
    # a linear recursion; a plain loop over floats is fast enough for 1e5 samples
    for k, (ek, gk) in enumerate(zip(e.tolist(), g.tolist()), start=1):
        x = ek * x + gk
        out[k] = x
    return out


@dataclass
class ThermalFit:
    a: float
    b: float
    t0: float
    se_a: float
    se_b: float
    se_t0: float
    rms_K: float
    max_error_K: float
    n: int
    residual_lag1: float
    initial_guess: tuple[float, float]
    t_hat: np.ndarray

    def rows(self) -> dict:
        return {
            "cooling_rate_per_s (a)": f"{self.a:.5g} +/- {self.se_a:.2g} (1 s.e.)",
            "heating_gain_K_per_J (b)": f"{self.b:.5g} +/- {self.se_b:.2g} (1 s.e.)",
            "time constant 1/a [s]": 1.0 / self.a,
            "initial temperature [K above ambient]": f"{self.t0:.4g} +/- {self.se_t0:.2g}",
            "rms error [K]": self.rms_K,
            "max error [K]": self.max_error_K,
            "points": self.n,
            "residual lag-1 autocorrelation": self.residual_lag1,
            "initial guess a, b (linear regression)": f"{self.initial_guess[0]:.4g}, "
                                                      f"{self.initial_guess[1]:.4g}",
        }


def check_record(path, t: np.ndarray, p: np.ndarray, temp: np.ndarray) -> None:
    from hil.identify.data import check_points, check_time, check_varies
    check_points(path, len(t), MIN_POINTS, "three parameters and a transient to fit them on")
    check_time(path, t)
    if np.any(p < 0):
        k = int(np.flatnonzero(p < 0)[0])
        raise ConfigError(str(path), "--power-col", f"data row {k + 1}: power {p[k]:g} W is negative; "
                                                    "eq. (3)'s heater only heats (P >= 0)")
    if not np.any(p > 0):
        raise ConfigError(str(path), "--power-col", "the power is zero throughout: the heating "
                                                    "gain b cannot be identified; a record with "
                                                    "the heater on (and off) is needed")
    check_varies(path, temp, "--temp-col", "the temperature")


def initial_guess(t: np.ndarray, p: np.ndarray, temp: np.ndarray) -> tuple[float, float]:
    """Least squares on dT/dt = -a T + b P, differences at the interval midpoints."""
    dt = np.diff(t)
    rate = np.diff(temp) / dt
    x = np.column_stack([-(temp[1:] + temp[:-1]) / 2.0, p[:-1]])
    (a0, b0), *_ = np.linalg.lstsq(x, rate, rcond=None)
    span = float(t[-1] - t[0])
    # a guess outside the physical range would start the solver nowhere near: fall back
    # to a time constant of a tenth of the record and the gain that explains the peak
    if not (a0 > 0 and math.isfinite(a0)):
        a0 = 10.0 / span
    if not (b0 > 0 and math.isfinite(b0)):
        b0 = a0 * float(np.ptp(temp)) / max(float(np.max(p)), 1e-12)
    return float(a0), float(b0)


def fit(t: np.ndarray, p: np.ndarray, temp: np.ndarray) -> ThermalFit:
    from scipy.optimize import least_squares
    t, p, temp = (np.asarray(v, float) for v in (t, p, temp))
    a0, b0 = initial_guess(t, p, temp)
    # solve in log a, log b: both are positive and may be far from 1 (b ~ 1e2-1e3 K/J)
    x0 = np.array([math.log(a0), math.log(b0), float(temp[0])])

    def resid(x):
        return simulate(t, p, math.exp(x[0]), math.exp(x[1]), x[2]) - temp

    sol = least_squares(resid, x0, method="lm", x_scale="jac")
    a, b, t0 = math.exp(sol.x[0]), math.exp(sol.x[1]), float(sol.x[2])
    r = sol.fun
    n = len(temp)
    dof = max(n - 3, 1)
    s2 = float(r @ r) / dof
    jac = sol.jac * np.array([a, b, 1.0])[None, :] ** -1   # d r / d(a, b, t0), chain rule
    try:
        cov = s2 * np.linalg.inv(jac.T @ jac)
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        se = np.full(3, math.inf)
    lag1 = float(np.corrcoef(r[:-1], r[1:])[0, 1]) if n > 2 and np.std(r) > 0 else 0.0
    return ThermalFit(a, b, t0, float(se[0]), float(se[1]), float(se[2]),
                      math.sqrt(float(np.mean(r ** 2))), float(np.max(np.abs(r))), n, lag1,
                      (a0, b0), temp + r)


def plot_fit(path: str, t, p, temp, f: ThermalFit, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True, constrained_layout=True)
    ax[0].plot(t, temp, ".", ms=3, color="0.4", label="data")
    ax[0].plot(t, f.t_hat, "C3", lw=1.2,
               label=f"eq. (3): a = {f.a:.4g} 1/s, b = {f.b:.4g} K/J")
    ax[0].set_ylabel("T [K above ambient]")
    ax[0].legend()
    ax[1].plot(t, temp - f.t_hat, "C0", lw=0.8)
    ax[1].set_ylabel("data - model [K]")
    ax[1].set_title(f"rms {f.rms_K:.3g} K, max {f.max_error_K:.3g} K")
    ax[2].step(t, p, where="post", color="C1")
    ax[2].set_ylabel("power [W]")
    ax[2].set_xlabel("time [s]")
    for a_ in ax:
        a_.grid(alpha=0.3)
    fig.suptitle(title)
    from hil.outcome.outputs import savefig
    savefig(fig, str(path), dpi=110)
    plt.close(fig)
