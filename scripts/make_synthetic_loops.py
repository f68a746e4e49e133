"""Write bench_configs/data/synthetic_paper_loops.csv: a SYNTHETIC loop record.

Not a measurement.  The paper-scale wire of bench_configs/paper_setpoint.toml (the
Gaussian KP operator (KPHysteresis.gaussian): K = 20 on 30..100 K, heating centre
73 K, cooling centre 47 K, sigma 3 K, m = 2.5e-4 1/K) is driven through a major loop
(10 -> 120 -> 10 K above ambient) and four first-order reversal curves (reversals at
55, 65, 80, 90 K), sampled every 0.5 K, 1 s apart; its output h is written as a
"strain" that falls as the wire contracts (strain = 2 % x (1 - h)/2, the way a strain
gauge sees it) with Gaussian noise of 0.01 % strain (0.5 % of the span), seed 14.
``sma-hil identify`` on it gives the weights of bench_configs/identified_example.toml.
Run:  .venv/bin/python scripts/make_synthetic_loops.py
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hil.physics.hysteresis import KPHysteresis

OUT = Path(__file__).resolve().parent.parent / "bench_configs" / "data" / "synthetic_paper_loops.csv"


def sweep(lo, hi, step=0.5):
    return np.linspace(lo, hi, max(2, int(round(abs(hi - lo) / step)) + 1))


def history() -> np.ndarray:
    parts = [sweep(10.0, 120.0), sweep(120.0, 10.0)[1:]]
    for alpha in (55.0, 65.0, 80.0, 90.0):
        parts += [sweep(10.0, alpha)[1:], sweep(alpha, 10.0)[1:]]
    return np.concatenate(parts)


def main() -> None:
    op = KPHysteresis.gaussian(20, 30.0, 100.0, 73.0, 47.0, 3.0, 2.5e-4)
    temps = history()
    op.reset(0.0)
    h = np.array([op.update(t) for t in temps])
    rng = np.random.default_rng(14)
    strain_pct = 2.0 * (1.0 - h) / 2.0 + 0.01 * rng.standard_normal(len(h))
    with open(OUT, "w") as f:
        f.write("# SYNTHETIC record, not a measurement: written by scripts/make_synthetic_loops.py\n"
                "# from the paper-scale Gaussian KP operator (see that script's docstring).\n"
                "time_s,temp_K_above_ambient,strain_pct\n")
        for k, (t, s) in enumerate(zip(temps, strain_pct)):
            f.write(f"{k:.1f},{t:.4f},{s:.5f}\n")
    print(f"wrote {OUT} ({len(temps)} rows)")


if __name__ == "__main__":
    main()
