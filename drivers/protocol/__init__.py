"""The rig's protocol, from the DBC (``drivers/sma_rig.dbc``, the one source of truth):
the DBC loaded and checked (``dbc``), each message's codec generated from it (``codec``,
``codegen``) and the E2E profile on top (``e2e``: CRC, alive counter, ranges).  No
transport: frames in, values out."""
from drivers.protocol.dbc import Protocol, load_protocol

__all__ = ["Protocol", "load_protocol"]
