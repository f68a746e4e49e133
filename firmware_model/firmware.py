"""The firmware: a control law, the reference it follows and the safety supervisor, behind
one ``update()`` per tick.  The offline simulator, the lock-step runner and the bridge
all drive this object; nothing else wires a law to a supervisor.

Per ``update`` (one fixed-dt tick):
  1. on a sample received this tick (``fresh``) and while ARMED or RUNNING, the law
     steps on it and the reference's current value; its requests are held otherwise
     (a missed sample never re-runs the law on old data);
  2. the supervisor steps on the sample's age, the E2E error count, the sample and the
     requests, and alone sets the duties (``duty_pos``, ``duty_neg``);
  3. if the tick ran the loop (fresh and RUNNING), the reference advances one period.
``theta_d`` (and its derivatives) keep the reference value the law used this tick,
for the run's series.  Faults detected outside the firmware (the rig latched, the loop
overran) are latched with ``trip(code)``.  Like its parts: no clock, no I/O.

Compiled: the tick is one compiled call over the parts' arrays (``arrays()``) when the
law declares a compiled form (``firmware_model/law.py``: its ``COMPILED_TICK``, the
whole tick with its step, as the paper's ``SlidingModeLaw`` does); any other law (a
Python object with the ControlLaw protocol) steps in Python and the rest of the tick,
:func:`firmware_supervise`, is compiled all the same.  ``NUMBA_DISABLE_JIT=1`` runs both
as Python (firmware_model/jit.py).
"""
from __future__ import annotations

import math

import numpy as np

from firmware_model import layout, reference as rf, supervisor as sv
from firmware_model.jit import njit, py
from firmware_model.law import ControlLaw
from firmware_model.reference import Reference
from firmware_model.supervisor import ARMED, FAULT, F_NONE, RUNNING, Supervisor

# the firmware's own array: the held requests, the reference the tick used, first fault
REQ_POS, REQ_NEG, THETA_D, THETA_D_DOT, THETA_D_DDOT, FIRST_FAULT, RAN, SIZE = range(8)
_NO_FAULT = float(F_NONE)      # compiled code compares a real field with a real


@njit
def note_fault(i, w, was):
    """Keep the first fault latched since reset."""
    if i[sv.STATE] == FAULT and was != FAULT and w[FIRST_FAULT] == _NO_FAULT:
        w[FIRST_FAULT] = i[sv.FAULT_CODE]


@njit
def firmware_supervise(r, f, i, w, fresh, age, e2e, theta, omega, temp_pos, temp_neg):
    """Steps 2 and 3 of the tick, on the requests held in ``w``; returns the outputs
    (state, duty_pos, duty_neg), which a caller in Python then need not read back."""
    was = i[sv.STATE]
    sv.supervisor_step(f, i, age, e2e, theta, omega, w[REQ_POS], w[REQ_NEG], temp_pos,
                       temp_neg)
    note_fault(i, w, was)
    ran = fresh and i[sv.STATE] == RUNNING
    w[RAN] = 1.0 if ran else 0.0
    w[THETA_D], w[THETA_D_DOT], w[THETA_D_DDOT] = (r[rf.THETA_D], r[rf.THETA_D_DOT],
                                                   r[rf.THETA_D_DDOT])
    if ran:
        rf.reference_step(r)
    return i[sv.STATE], f[sv.DUTY_POS], f[sv.DUTY_NEG]


def compiled_tick_of(law):
    """The compiled whole tick ``law``'s own class declares (``COMPILED_TICK``), or None:
    not inherited, so a subclass that changes ``step`` in Python steps in Python."""
    return type(law).__dict__.get("COMPILED_TICK")


class Firmware:
    __slots__ = ("law", "supervisor", "reference", "w", "compiled_tick", "compiled",
                 "_telemetry", "telemetry_index")

    def __init__(self, law: ControlLaw, supervisor: Supervisor, reference: Reference):
        self.law, self.supervisor, self.reference = law, supervisor, reference
        self._telemetry = tuple(law.TELEMETRY.items())
        # declared by the law's own class: a subclass may override step() in Python
        self.compiled_tick = compiled_tick_of(law)
        self.compiled = self.compiled_tick is not None
        # the compiled law's telemetry: indices into its state array, in column order (the
        # offline loop copies them per tick; telemetry_values reads them in one go)
        self.telemetry_index = np.array([type(law).STATE_FIELDS[a] for _, a in self._telemetry]
                                        if self.compiled else [], dtype=np.int64)
        self.w = layout.array(SIZE)
        self.reset()
        self._load()

    def _load(self) -> None:
        """Call the compiled tick once on copies of the state: the machine code (from
        numba's cache, or compiled) is loaded now, not in a real-time loop's first tick."""
        s, r, f, i, w = (None if a is None else a.copy() for a in self.arrays())
        if self.compiled:
            self.compiled_tick(s, r, f, i, w, False, 0, 0, 0.0, 0.0, math.nan, math.nan)
        else:
            firmware_supervise(r, f, i, w, False, 0, 0, 0.0, 0.0, math.nan, math.nan)

    def reset(self) -> None:
        """Power-on: the parts reset, the supervisor booted into IDLE."""
        self.law.reset()
        self.supervisor.reset()
        self.reference.reset()
        self.supervisor.boot_done()
        w, r = self.w, self.reference.r
        w[:] = 0.0                         # no requests, no fault, the loop has not run
        w[FIRST_FAULT] = _NO_FAULT
        w[THETA_D], w[THETA_D_DOT], w[THETA_D_DDOT] = (r[rf.THETA_D], r[rf.THETA_D_DOT],
                                                       r[rf.THETA_D_DDOT])

    def arrays(self) -> tuple:
        """(law, reference, supervisor reals, supervisor integers, firmware): the state the
        compiled tick works on (the law's only when ``compiled``)."""
        s = self.law.s if self.compiled else None
        return (s, self.reference.r, self.supervisor.f, self.supervisor.i, self.w)

    req_pos = layout.real("w", REQ_POS)
    req_neg = layout.real("w", REQ_NEG)
    theta_d = layout.real("w", THETA_D)
    theta_d_dot = layout.real("w", THETA_D_DOT)
    theta_d_ddot = layout.real("w", THETA_D_DDOT)
    first_fault = layout.member("w", FIRST_FAULT, tuple(sv.F))
    ran = layout.flag("w", RAN, "the last update ran the loop (fresh, RUNNING)")

    # -- the supervisor's commands -------------------------------------------------------
    # the supervisor's outputs are the firmware's
    state = property(lambda self: self.supervisor.state)
    fault = property(lambda self: self.supervisor.fault)
    duty_pos = property(lambda self: self.supervisor.duty_pos)
    duty_neg = property(lambda self: self.supervisor.duty_neg)

    def arm(self) -> bool:
        return self.supervisor.arm()

    def disarm(self) -> None:
        self.supervisor.disarm()

    def clear_fault(self) -> bool:
        return self.supervisor.clear_fault()

    def trip(self, code: int) -> None:
        was = self.supervisor.i[sv.STATE]
        self.supervisor.trip(code)
        py(note_fault)(self.supervisor.i, self.w, was)

    # -- the tick ---------------------------------------------------------------------
    def update(self, fresh: bool, sample_age_ticks: int, e2e_errors_total: int,
               theta: float, omega: float, temp_pos_K: float = math.nan,
               temp_neg_K: float = math.nan) -> None:
        self.step(bool(fresh), int(sample_age_ticks), int(e2e_errors_total), float(theta),
                  float(omega), float(temp_pos_K), float(temp_neg_K))

    def step(self, fresh: bool, age: int, e2e: int, theta: float, omega: float, tp: float,
             tn: float) -> tuple:
        """``update`` for a caller whose arguments already are bool, int, int and four
        floats (the bridge, per report): no conversion.  Other types are not wrong, but
        the compiled tick would compile a new version for them, once, taking seconds.
        Returns (state, duty_pos, duty_neg) as the tick left them."""
        sup, r, w = self.supervisor, self.reference.r, self.w
        if self.compiled:
            return self.compiled_tick(self.law.s, r, sup.f, sup.i, w, fresh, age, e2e, theta,
                                      omega, tp, tn)
        st = int(sup.i[sv.STATE])         # an int: numpy compares with an IntEnum slowly
        if fresh and (st == ARMED or st == RUNNING):
            law = self.law
            law.step(theta, omega, float(r[rf.THETA_D]), float(r[rf.THETA_D_DOT]),
                     float(r[rf.THETA_D_DDOT]))
            w[REQ_POS], w[REQ_NEG] = law.duty_pos, law.duty_neg
        return firmware_supervise(r, sup.f, sup.i, w, fresh, age, e2e, theta, omega, tp, tn)

    # -- for series and logs ------------------------------------------------------------
    def telemetry_columns(self) -> tuple[str, ...]:
        return tuple(c for c, _ in self._telemetry)

    def telemetry_values(self) -> tuple[float, ...]:
        """The law's telemetry, in ``telemetry_columns()`` order (one tuple per tick)."""
        law = self.law
        if self.compiled:       # one read of the array, not a property per field
            return tuple(law.s[self.telemetry_index].tolist())
        return tuple(getattr(law, a) for _, a in self._telemetry)

    def telemetry(self) -> dict:
        s = self.supervisor
        return {"state": s.state, "fault": s.fault, "first_fault": self.first_fault,
                "req_pos": self.req_pos, "req_neg": self.req_neg,
                "observer_temp_pos_K": s.temp_pos_K, "observer_temp_neg_K": s.temp_neg_K,
                "derate": s.derate, **{f"law.{k}": v for k, v in self.law.telemetry().items()}}
