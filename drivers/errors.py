"""The project's exception tree, shared by every layer.

    SmaHilError
     +-- ConfigError            bad bench file: names file, key and what is allowed
     +-- ProtocolError          a received frame that must not become a command
     |    +-- UnknownIdError
     |    +-- WrongLengthError
     |    +-- CrcError
     |    +-- CounterError       repeated or skipped alive counter
     |    +-- RangeError         value outside its physical range
     |    +-- FramingError       serial stream: bad COBS/CRC-16 frame
     +-- TransportError         the wire itself failed (bus down, unplugged, buffer full)
     |    +-- TransportTimeout(TransportError, TimeoutError)

Library errors (python-can, pyserial, OSError) are translated at the boundary with
``raise ... from err`` so callers catch only these.  Bad argument values in code stay
``ValueError``.

Why here, at the root of ``drivers``: every layer that raises or catches these stands on
this package already (the protocol and the transports raise them, ``hil`` imports
``drivers`` and never the reverse), and the module imports nothing, so any layer can
reach it without pulling in a transport.  ``firmware_model`` raises none of them: it is
pure firmware (no I/O; a bad argument is a ``ValueError``).
"""
from __future__ import annotations


class SmaHilError(Exception):
    """Root of every error this project raises on purpose."""


class ConfigError(SmaHilError):
    """A bench configuration is wrong; the message is one line for the user."""

    def __init__(self, path: str, key: str, problem: str):
        self.path, self.key, self.problem = path, key, problem
        super().__init__(f"{path}: {key}: {problem}")


class ProtocolError(SmaHilError):
    pass


class UnknownIdError(ProtocolError):
    pass


class WrongLengthError(ProtocolError):
    pass


class CrcError(ProtocolError):
    pass


class CounterError(ProtocolError):
    pass


class RangeError(ProtocolError):
    pass


class FramingError(ProtocolError):
    pass


class TransportError(SmaHilError):
    pass


class TransportTimeout(TransportError, TimeoutError):
    pass
