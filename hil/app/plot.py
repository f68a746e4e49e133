"""Figures like the paper's Figs. 5-6: angle against reference, both heater powers,
both wire temperatures, the disturbance.  matplotlib with the Agg backend (no screen)."""
from __future__ import annotations

import math

import numpy as np


def plot_run(series: dict, path: str, title: str = "", latency_us=None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = 5 if latency_us is not None else 4
    fig, ax = plt.subplots(rows, 1, figsize=(9, 2.3 * rows), constrained_layout=True)
    t = series["t_s"]
    ax[0].plot(t, np.degrees(series["theta_d_rad"]), "k--", lw=1, label="reference θd")
    ax[0].plot(t, np.degrees(series["theta_rad"]), "C0", lw=1.2, label="flap angle θ")
    ax[0].set_ylabel("angle [deg]")
    ax[0].legend(loc="lower right")
    ax[0].set_title(title or "closed loop")
    ax[1].plot(t, series["power_pos_W"], "C3", lw=0.8, label="positive wire")
    ax[1].plot(t, -np.asarray(series["power_neg_W"]), "C2", lw=0.8, label="negative wire (drawn < 0)")
    ax[1].set_ylabel("heater power [W]")
    ax[1].legend(loc="upper right")
    ax[2].plot(t, series["temp_pos_K"], "C3", label="positive wire")
    ax[2].plot(t, series["temp_neg_K"], "C2", label="negative wire")
    ax[2].set_ylabel("wire temp. above\nambient [K]")
    ax[2].legend(loc="upper right")
    ax[3].plot(t, series["force_a_N"], "C1")
    ax[3].set_ylabel("aerodynamic\nforce f_a [N]")
    ax[3].set_xlabel("time [s]")
    for a in ax[:4]:
        a.grid(alpha=0.3)
        a.set_xlim(t[0], t[-1])
    if latency_us is not None:
        ax[4].hist(latency_us, bins=60, color="C4")
        ax[4].set_xlabel("end-to-end latency, encoder report sent → heater command received [µs]")
        ax[4].set_ylabel("count")
    from hil.app.outputs import savefig
    try:
        savefig(fig, path, dpi=110)
    finally:
        plt.close(fig)
