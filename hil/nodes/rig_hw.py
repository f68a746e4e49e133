"""The virtual rig's hardware: the plant behind two PWM heaters and a main relay, the
encoder, the scenario's aerodynamic force, and the faults injected into them.

Time is the node's: ``advance_to(now_ns, ...)`` runs the plant's fixed sub-steps up to
``now_ns`` with the duties held since the last call (a PWM peripheral switches when the
MCU writes it: the node calls this before changing the duties).  Scenario time starts at
``start(now_ns)``, the first command the rig applies; the disturbance and the injected
faults are scheduled on it.
"""
from __future__ import annotations

import math

from hil.nodes.faults import RigFaults
from hil.physics import aero


class SimulatedRig:
    """``plant``: any registered plant (docs/api.md), stepping ``plant_dt_ns``; ``encoder``
    sampling every ``period_ns``; ``p_max_W``: a heater's power at duty 1;
    ``disturbance``: [(start_s, end_s, force_N), ...] on scenario time; ``heat_per_K_W``:
    the power that holds a wire 1 K hotter (a / b of eq. 3: the over-temperature fault's
    scale); ``faults``: the rig faults injected (``hil.nodes.faults``)."""

    def __init__(self, plant, encoder, period_ns: int, plant_dt_ns: int, p_max_W: float,
                 disturbance, heat_per_K_W: float, faults=()):
        self.plant = plant
        self.plant_dt_ns = plant_dt_ns
        if period_ns % self.plant_dt_ns:        # checks.check_realtime says so to a user
            raise ValueError(f"the rig period {period_ns} ns is not whole plant steps")
        self.period_ns = period_ns
        self.enc = encoder
        self.p_max = p_max_W
        self.dist = aero.table(disturbance)
        self.heat_per_K_W = heat_per_K_W
        self.faults = RigFaults(faults)
        self.plant_ns = None          # time the plant has been advanced to
        self.start_ns = None          # scenario time zero
        self.last_sample_ns = None
        self.f_a = self.p_pos = self.p_neg = 0.0
        self.plant.advance(0.0, 0.0, 0.0, 0)      # load the compiled steps before the loop
        aero.force_N(self.dist, 0.0)

    @property
    def state(self):
        return self.plant.state       # theta, omega, T_pos, T_neg, h_pos, h_neg

    def start(self, now_ns: int) -> None:
        if self.start_ns is None:
            self.start_ns = now_ns

    def t_s(self, now_ns: int) -> float:
        """Scenario time; -1 before it started."""
        return -1.0 if self.start_ns is None else (now_ns - self.start_ns) * 1e-9

    def advance_to(self, now_ns: int, duty_pos: float, duty_neg: float, relay_open: bool) -> None:
        if self.plant_ns is None:
            self.plant_ns = now_ns
            return
        n = (now_ns - self.plant_ns) // self.plant_dt_ns
        if n <= 0:
            return
        t = self.t_s(self.plant_ns)
        f_a = aero.force_N(self.dist, t) if self.start_ns is not None else 0.0
        p_pos, p_neg = duty_pos * self.p_max, duty_neg * self.p_max
        rf = self.faults
        if rf.faults:
            if rf.active("heater_stuck_on", t):
                p_pos = self.p_max
            f = rf.active("over_temperature", t)
            if f is not None:        # extra heat that would raise the wire by f.mag K
                p_pos += self.heat_per_K_W * f.mag
        if relay_open:
            p_pos = p_neg = 0.0
        self.plant.advance(p_pos, p_neg, f_a, int(n))
        self.p_pos, self.p_neg, self.f_a = p_pos, p_neg, f_a
        self.plant_ns += n * self.plant_dt_ns

    def sample(self, now_ns: int) -> tuple[float, float, bool]:
        """The encoder's (angle, rate) now, and whether a report goes out (a sensor dropout
        sends none).  The MCU divides by the time that actually elapsed since the last
        sample: a late tick must not read as a rate spike."""
        dt = self.period_ns if self.last_sample_ns is None else now_ns - self.last_sample_ns
        self.last_sample_ns = now_ns
        self.enc.sample(self.plant.state[0], dt * 1e-9 if dt != self.period_ns else None)
        angle, rate = self.enc.angle, self.enc.rate
        rf = self.faults
        if not rf.faults:
            return angle, rate, True
        t = self.t_s(now_ns)
        return rf.angle(angle, t), rate, not rf.active("sensor_dropout", t)

    def series_row(self, now_ns: int) -> tuple:
        st = self.plant.state
        t = self.t_s(now_ns) if self.start_ns is not None else math.nan
        return (t, st[0], st[1], st[2], st[3], self.p_pos, self.p_neg, st[4], st[5], self.f_a)
