"""What the firmware needs of a control law: the ``ControlLaw`` protocol.

A law is a fixed-step object, like firmware: constants at construction, no clock, no
I/O.  Each step it reads the measured angle and rate and the reference with its first
two derivatives, and writes the duties it requests for the two wires.  The safety
supervisor alone decides what reaches the heaters (saturation, interlock, derate,
slew), so a law may ask for anything: NaN, both wires, more than 1 is the supervisor's
to refuse.  ``TELEMETRY`` maps series columns to the attributes recorded each step
(numbers, read with ``getattr``; put the unit in the column's name); ``telemetry()``
returns a mapping of whatever the law wants to show in logs (not called per tick).

The paper's law (``firmware_model.sliding_mode.SlidingModeLaw``) is one; a user's law
is any class with these members, registered through the ``sma_hil.control_laws`` entry
point (docs/api.md).

A compiled form is a capability a law declares, on its own class (a subclass that
changes ``step`` in Python does not inherit it): ``COMPILED_TICK``, a compiled function
``(s, r, f, i, w, fresh, age, e2e, theta, omega, temp_pos, temp_neg) -> (state,
duty_pos, duty_neg)`` that runs the firmware's whole tick with the law's step on its
state array ``s`` (then ``firmware_model.firmware.firmware_supervise``), and
``STATE_FIELDS``, each telemetry attribute's index in ``s``.  The firmware then ticks
in one compiled call, and the paths compiled around that very tick (the bridge's
frames, ``firmware_model.frames.TICK``; the offline loop) take it.
"""
from __future__ import annotations

import math
from typing import Mapping, Protocol, runtime_checkable


@runtime_checkable
class ControlLaw(Protocol):
    TELEMETRY: Mapping[str, str]      # series column -> attribute, e.g. {"z_rad_s": "z"}
    duty_pos: float            # requested duty of the positive wire, in [0, 1]
    duty_neg: float            # ... of the negative wire

    def reset(self) -> None:
        """Back to the state after construction."""

    def step(self, theta: float, omega: float, theta_d: float, theta_d_dot: float,
             theta_d_ddot: float) -> None:
        """One fixed-dt step [rad, rad/s, rad, rad/s, rad/s^2]; results in duty_pos/neg."""

    def telemetry(self) -> Mapping[str, float]:
        """Internal terms by name, for logs."""


def refuse_non_finite(law, *inputs: float) -> bool:
    """The rule every law here follows: a non-finite input drives neither wire and sets
    ``law.input_fault`` (True returned: skip the step); finite inputs clear it."""
    if math.isfinite(sum(inputs)):              # NaN or inf anywhere makes the sum so
        law.input_fault = False
        return False
    law.duty_pos = law.duty_neg = 0.0
    law.input_fault = True
    return True


def check_number(name: str, v, lo: float = 0.0, strict: bool = False) -> None:
    """``v`` a finite number (not a bool) > ``lo`` (``strict``) or >= ``lo``; a ValueError
    naming ``name`` otherwise."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or (v <= lo if strict else v < lo):
        raise ValueError(f"{name} must be a finite number {'>' if strict else '>='} {lo:g}, "
                         f"got {v!r}")


def check_gains(gains, positive=(), non_negative=()) -> None:
    """Each named field of ``gains`` a finite number, > 0 or >= 0 (ValueError naming it)."""
    for name in positive:
        check_number(name, getattr(gains, name), strict=True)
    for name in non_negative:
        check_number(name, getattr(gains, name))
