"""The scenario's aerodynamic force on the flap: windows ``[start_s, end_s, force_N]``
(``scenario.disturbance``), as a table the compiled loop and the virtual rig both read."""
from __future__ import annotations

import numpy as np

from hil.physics.jit import njit


def table(rows) -> np.ndarray:
    """The windows as a (n, 3) float array (n = 0 without a disturbance)."""
    return np.array(rows, dtype=float).reshape(-1, 3)


@njit
def force_N(windows, t_s):
    """The force at ``t_s``: the first window holding it, else 0."""
    for i in range(windows.shape[0]):
        if windows[i, 0] <= t_s < windows[i, 1]:
            return windows[i, 2]
    return 0.0
