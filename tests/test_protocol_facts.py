"""The firmware's protocol facts (firmware_model/dbc_facts.py) held against the DBC,
read here with cantools directly: one source, checked both ways."""
import enum

import cantools

from drivers.tools import gen_facts
from drivers.protocol import load_protocol
from firmware_model import dbc_facts

DB = cantools.database.load_file(str(gen_facts.TARGET.parent.parent / "drivers" / "sma_rig.dbc"))


def test_the_checked_in_module_is_what_the_generator_makes_of_the_dbc():
    assert gen_facts.TARGET.read_text() == gen_facts.render(load_protocol()), \
        "firmware_model/dbc_facts.py is out of date: run python -m drivers.tools.gen_facts"


def test_every_value_table_is_an_enum_with_the_same_names_and_values():
    enums = {e.__doc__: e for e in vars(dbc_facts).values()
             if isinstance(e, type) and issubclass(e, enum.IntEnum) and e is not enum.IntEnum}
    tables = {f"{m.name}.{s.name}": s.choices for m in DB.messages for s in m.signals if s.choices}
    assert set(enums) == set(tables)
    for key, choices in tables.items():
        assert {int(v): str(n) for v, n in choices.items()} == \
            {m.value: m.name for m in enums[key]}, key


def test_ranges_and_timeouts_are_the_dbcs():
    for m in DB.messages:
        if m.send_type == "Cyclic":
            assert dbc_facts.CYCLE_S[m.name] == m.cycle_time / 1000.0
            assert dbc_facts.RX_TIMEOUT_S[m.name] == m.dbc.attributes["RxTimeoutMs"].value / 1000.0
        else:                       # the event message (OperatorCommand) has neither
            assert m.name not in dbc_facts.CYCLE_S and m.name not in dbc_facts.RX_TIMEOUT_S
        for s in m.signals:
            if s.name not in ("crc", "counter"):
                assert dbc_facts.RANGE[f"{m.name}.{s.name}"][:2] == (s.minimum, s.maximum)


def test_the_firmware_and_the_nodes_use_these_enums():
    from firmware_model import supervisor as sv
    from hil.nodes import rig
    assert sv.ARMED is dbc_facts.ControllerState.ARMED
    assert sv.F_ENCODER_TIMEOUT is dbc_facts.ControllerFault.ENCODER_TIMEOUT
    assert rig.LATCHED_OFF is dbc_facts.RigState.LATCHED_OFF
    assert rig.F_CMD_TIMEOUT is dbc_facts.RigFault.CMD_TIMEOUT
