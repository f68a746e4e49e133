"""Generate ``firmware_model/dbc_facts.py`` from the DBC: the protocol's enums (its value
tables), every signal's physical range and the messages' cycle and receive timeouts.

Enums are the DBC's value tables; ``RANGE`` is every signal's physical range
``(minimum, maximum, unit)`` by ``"Message.signal"``; ``CYCLE_S`` and ``RX_TIMEOUT_S``
are each message's GenMsgCycleTime and RxTimeoutMs in seconds (an event message, which
has neither, is in neither).

The DBC is the one source of these facts.  The firmware cannot read a DBC (no files, no
cantools on an MCU), so the facts are generated into a plain module it imports, the way a
firmware build would generate a header; ``tests/test_protocol_facts.py`` fails when the
checked-in module and the DBC disagree.  Regenerate after editing the DBC::

    python -m drivers.tools.gen_facts            # rewrites firmware_model/dbc_facts.py
    python -m drivers.tools.gen_facts --check    # exit 1 if it is out of date
"""
from __future__ import annotations

import sys
from pathlib import Path

from drivers.tools import generate
from drivers.protocol import Protocol

TARGET = Path(__file__).resolve().parents[2] / "firmware_model" / "dbc_facts.py"
# readable class names for the value tables (any other table gets Message + Signal)
ENUM_NAMES = {("ControllerStatus", "state"): "ControllerState",
              ("ControllerStatus", "fault_code"): "ControllerFault",
              ("RigStatus", "rig_state"): "RigState",
              ("RigStatus", "rig_fault"): "RigFault",
              ("Reference", "mode"): "ReferenceMode",
              ("OperatorCommand", "command"): "OperatorAction"}

HEADER = ('"""Generated from drivers/sma_rig.dbc by ``python -m drivers.tools.gen_facts``: do not '
          'edit\n(tests/test_protocol_facts.py fails when the two disagree; what is here: '
          'drivers/tools/gen_facts.py).\n"""\nfrom enum import IntEnum\n')


def _camel(name: str) -> str:
    return "".join(p[:1].upper() + p[1:] for p in name.split("_"))


def render(proto: Protocol) -> str:
    out = [HEADER]
    for name, codec in proto.messages.items():
        for s in codec.layouts:
            if not s.choices:
                continue
            cls = ENUM_NAMES.get((name, s.name), name + _camel(s.name))
            out.append(f"\n\nclass {cls}(IntEnum):\n    \"\"\"{name}.{s.name}\"\"\"\n")
            out += [f"    {label} = {value}\n" for value, label in sorted(s.choices.items())]
    out.append("\n\nRANGE = {\n")
    for name, codec in proto.messages.items():
        for s in codec.layouts:
            if s.name in ("crc", "counter"):
                continue
            out.append(f"    \"{name}.{s.name}\": ({float(s.minimum)!r}, {float(s.maximum)!r}, "
                       f"\"{s.unit}\"),\n")
    out.append("}\n")
    out.append("CYCLE_S = {\n" + "".join(
        f"    \"{n}\": {c.cycle_time_ms / 1000.0!r},\n" for n, c in proto.messages.items()
        if c.cycle_time_ms) + "}\n")
    out.append("RX_TIMEOUT_S = {\n" + "".join(
        f"    \"{n}\": {c.timeout_ms / 1000.0!r},\n" for n, c in proto.messages.items()
        if c.timeout_ms) + "}\n")
    return "".join(out)


def main(argv=None) -> int:
    return generate.main(argv, "drivers.tools.gen_facts", __doc__, TARGET, render)


if __name__ == "__main__":
    sys.exit(main())
