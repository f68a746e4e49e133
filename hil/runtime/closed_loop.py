"""The offline closed loop's ticks, one source for both forms.

:func:`run_ticks` is compiled (numba, firmware_model/jit.py) when the law and the plant
are the built-in ones (``paper``, ``kp_pulley``): the firmware is then its state arrays
(``Firmware.arrays()``), the plant its arrays (``Plant.arrays()``), and a whole block of
ticks runs without Python.  Any other law or plant runs the very same function as Python
(``py(run_ticks)``) on the objects themselves.  The three places where the two differ,
the firmware's tick and the plant's step and state, are the functions below: Python
bodies for the objects, compiled ``overload`` bodies for the arrays.  Everything else
(encoder, disturbance, series, the actuation delay) is one compiled function of arrays
called from both.

Per tick ``k`` (t = k dt): the encoder samples the plant, the firmware updates (the
sample is always fresh, the rig's temperatures always measured), the series offers the
row (hil.measure.series' rule), and the plant runs ``n_sub`` steps with the disturbance
held over the tick; the duties computed at the tick apply ``n_delay`` plant steps later,
as a rig applies a command when it arrives.  ``n_delay`` may span several periods: the
commands in flight wait in a queue (``held``, one slot per command that can be in
flight), so a delay of q whole periods and r steps (0 < r <= n_sub) runs each period as
r steps of the command from q + 1 ticks before, then n_sub - r of the one from q ticks
before.  With q = 0 that is the previous tick's duties for r steps, then the new ones:
the loop as it was when the delay could not exceed one period, step for step.
"""
from __future__ import annotations

from firmware_model import firmware as fwm, sliding_mode as sm, supervisor as sv
from hil.measure.series import series_offer
from hil.physics import aero, plant as pl, sensor
from hil.physics.jit import njit, overload, py

# the compiled tick of the compiled form: a firmware whose law declares it
# (``Firmware.compiled_tick``) runs as its arrays
FIRMWARE_TICK = sm.firmware_tick
# the firmware's outputs per tick, in ``out``: duties, the reference used, telemetry
OUT_DUTY_POS, OUT_DUTY_NEG, OUT_THETA_D, OUT_TELEMETRY = range(4)
# a series row: these columns, written below in this order, then the law's telemetry
COLUMNS = ("t_s", "theta_rad", "theta_d_rad", "omega_meas_rad_s", "duty_pos", "duty_neg",
           "power_pos_W", "power_neg_W", "temp_pos_K", "temp_neg_K", "h_pos", "h_neg",
           "force_a_N")
ROW_FIXED = len(COLUMNS)


def fw_tick(fw, theta, omega, temp_pos, temp_neg, out, tele):
    """Python form: ``fw`` is a Firmware (any law)."""
    fw.update(True, 0, 0, theta, omega, temp_pos, temp_neg)
    out[OUT_DUTY_POS], out[OUT_DUTY_NEG], out[OUT_THETA_D] = fw.duty_pos, fw.duty_neg, fw.theta_d
    out[OUT_TELEMETRY:] = fw.telemetry_values()


@overload(fw_tick)
def _fw_tick_arrays(fw, theta, omega, temp_pos, temp_neg, out, tele):
    """Compiled form: ``fw`` is ``Firmware.arrays()`` of a law whose compiled tick is
    ``FIRMWARE_TICK`` (the paper's), ``tele`` the indices of its telemetry fields."""
    def impl(fw, theta, omega, temp_pos, temp_neg, out, tele):
        s, r, f, i, w = fw
        FIRMWARE_TICK(s, r, f, i, w, True, 0, 0, theta, omega, temp_pos, temp_neg)
        out[OUT_DUTY_POS], out[OUT_DUTY_NEG] = f[sv.DUTY_POS], f[sv.DUTY_NEG]
        out[OUT_THETA_D] = w[fwm.THETA_D]
        for c in range(tele.shape[0]):
            out[OUT_TELEMETRY + c] = s[tele[c]]
    return impl


def plant_values(plant):
    """(theta, omega, T_pos, T_neg, h_pos, h_neg) of a plant object."""
    th, om, tp, tn, hp, hn = plant.state
    return th, om, tp, tn, hp, hn


@overload(plant_values)
def _plant_values_arrays(plant):
    def impl(plant):
        st = plant[0]
        return st[pl.TH], st[pl.OM], st[pl.T_POS], st[pl.T_NEG], st[pl.H_POS], st[pl.H_NEG]
    return impl


def plant_advance(plant, p_pos, p_neg, f_a, n):
    plant.advance(p_pos, p_neg, f_a, n)


@overload(plant_advance)
def _plant_advance_arrays(plant, p_pos, p_neg, f_a, n):
    def impl(plant, p_pos, p_neg, f_a, n):
        state, kernels, aux, s_lo, s_hi, weights, prm = plant
        pl.advance(state, kernels, aux, s_lo, s_hi, weights, prm, p_pos, p_neg, f_a, n, False)
    return impl


@njit
def delay_split(n_delay, n_sub):
    """(q, r): a delay of ``n_delay`` plant steps is q whole periods and r steps, with
    0 < r <= n_sub when there is a delay (r = n_sub: the previous tick's command for the
    whole period, as the one-period delay always ran), q = r = 0 without one."""
    if n_delay <= 0:
        return 0, 0
    q = (n_delay - 1) // n_sub
    return q, n_delay - q * n_sub


def delay_slots(n_delay: int, n_sub: int) -> int:
    """Rows of the queue of commands in flight (``held`` of :func:`run_ticks`)."""
    return int(py(delay_split)(n_delay, n_sub)[0]) + 1


@njit
def run_ticks(k0, n, dt, n_sub, n_delay, p_max, noise, windows, enc, fw, plant, out, tele,
              held, rows, meta):
    """Ticks k0 .. k0 + n - 1.  ``noise``: the encoder's draws for them; ``held``: the
    commands in flight, ``delay_slots(n_delay, n_sub)`` rows of (p_pos, p_neg), the
    command of tick j in row j mod that (zeros before the first tick); ``rows``,
    ``meta``: the series (rows of ROW_FIXED columns, then the telemetry)."""
    capacity = rows.shape[0]
    n_tele = out.shape[0] - OUT_TELEMETRY
    q, early = delay_split(n_delay, n_sub)      # early: steps of the older command
    slots = q + 1
    for k in range(k0, k0 + n):
        t = k * dt
        th, _om, temp_pos, temp_neg, h_pos, h_neg = plant_values(plant)
        sensor.encoder_sample(enc, th, noise[k - k0], enc[sensor.DT])
        fw_tick(fw, enc[sensor.ANGLE], enc[sensor.RATE], temp_pos, temp_neg, out, tele)
        f_a = aero.force_N(windows, t)
        dp, dn = out[OUT_DUTY_POS], out[OUT_DUTY_NEG]
        p_pos, p_neg = dp * p_max, dn * p_max
        row, full = series_offer(meta, capacity)
        if full:                                   # every other row dropped: 2r -> r
            for r in range(capacity // 2):
                for c in range(rows.shape[1]):
                    rows[r, c] = rows[2 * r, c]
        if row >= 0:
            x = rows[row]
            x[0], x[1], x[2], x[3] = t, th, out[OUT_THETA_D], enc[sensor.RATE]
            x[4], x[5], x[6], x[7] = dp, dn, p_pos, p_neg
            x[8], x[9], x[10], x[11], x[12] = temp_pos, temp_neg, h_pos, h_neg, f_a
            for c in range(n_tele):
                x[ROW_FIXED + c] = out[OUT_TELEMETRY + c]
        # the slot of tick k holds tick k - q - 1's command (the one leaving the queue,
        # on for the first r = early steps); it takes tick k's; the next slot holds
        # tick k - q's (tick k's own when q = 0), on for the rest of the period
        s = k % slots
        if early > 0:
            plant_advance(plant, held[s, 0], held[s, 1], f_a, early)
        held[s, 0], held[s, 1] = p_pos, p_neg
        s = (k + 1) % slots
        plant_advance(plant, held[s, 0], held[s, 1], f_a, n_sub - early)
