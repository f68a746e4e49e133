"""The rig protocol: load the DBC once, validate it, hand out codecs, senders, receivers.

``drivers/sma_rig.dbc`` is the single source of truth (docs/protocol.md explains it for
firmware authors).  :func:`load_protocol` reads it with cantools and checks what the rest
of the code relies on: every message is E2E profile-2 protected (``crc`` at byte 0,
``counter`` in bits 8..11, a unique ``E2EDataID``), has a cycle time if it is cyclic
(the one event message, OperatorCommand, has none), a standard 11-bit ID, and value
tables that lie inside the signal's range.

Each :class:`Protocol` is independent (no module-level state): the rig and the
controller in one test process each load their own and keep their own counters.
"""
from __future__ import annotations

import importlib.resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterable, Mapping

import can
import cantools

from drivers.protocol.codec import Codec
from drivers.protocol.e2e import DEFAULT_COUNTER_TOLERANCE, E2EReceiver, E2ESender, E2ESpec, RxCounts
from drivers.errors import ConfigError, UnknownIdError

DEFAULT_DBC = "sma_rig.dbc"


def _attr(msg: Any, name: str) -> Any:
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    return attrs[name].value if name in attrs else None


def _check_e2e(msg: Any, where: str) -> E2ESpec:
    key = f"BO_ {msg.name}"
    if _attr(msg, "E2EProfile") != "P02":
        raise ConfigError(where, key, 'every message must be E2E protected: E2EProfile "P02"')
    sigs = msg.signals
    layout = [(s.name, s.start, s.length, s.byte_order, s.is_signed) for s in sigs[:2]]
    want = [("crc", 0, 8, "little_endian", False), ("counter", 8, 4, "little_endian", False)]
    if layout != want or any(s.scale != 1 or s.offset != 0 for s in sigs[:2]):
        raise ConfigError(where, key, "P02 needs crc (bits 0..7) then counter (bits 8..11) "
                          "as the first two signals, unsigned, Intel, scale 1")
    data_id = _attr(msg, "E2EDataID")
    if not isinstance(data_id, int) or not 0 <= data_id <= 255:
        raise ConfigError(where, key, f"E2EDataID {data_id!r}: allowed 0..255")
    return E2ESpec(data_id=data_id)


def _check_message(msg: Any, codec: Codec, where: str) -> None:
    key = f"BO_ {msg.name}"
    if msg.is_extended_frame or msg.frame_id > 0x7FF or msg.length > 8:
        raise ConfigError(where, key, "classic CAN only: 11-bit ID, at most 8 data bytes")
    # cyclic messages need their period (receivers derive timeouts from it); an event
    # message (GenMsgSendType NoMsgSendType: the operator's commands) must not claim one
    if msg.send_type == "Cyclic" and not msg.cycle_time:
        raise ConfigError(where, key, "GenMsgCycleTime missing: a cyclic message needs one")
    if msg.send_type != "Cyclic" and msg.cycle_time:
        raise ConfigError(where, key, f"GenMsgCycleTime {msg.cycle_time} on an event message: "
                          "set GenMsgSendType Cyclic, or no cycle time")
    for s in codec.layouts:
        outside = [k for k in s.choices if not s.lo <= k * s.scale + s.offset <= s.hi]
        if outside:
            raise ConfigError(where, f"{key}.{s.name}", f"value table entries {outside} lie "
                              f"outside the range [{s.minimum}, {s.maximum}]")


class Dispatcher:
    """Maps received frames to checked values: ``dispatch(msg) -> (name, Values) | None``.

    One :class:`E2EReceiver` per accepted message, so counters are tracked per message.
    Frames of protocol messages not in ``accept`` return ``None`` (counted ``ignored``);
    frames outside the protocol raise :class:`UnknownIdError`.
    """

    def __init__(self, protocol: "Protocol", accept: Iterable[str] | None = None,
                 counter_tolerance: int = DEFAULT_COUNTER_TOLERANCE):
        names = list(protocol.messages) if accept is None else [protocol.codec(n).name
                                                                 for n in accept]
        self.receivers = {n: protocol.receiver(n, counter_tolerance) for n in names}
        self._entries = {rx.codec.frame_id: (n, rx.check) for n, rx in self.receivers.items()}
        self._known = frozenset(c.frame_id for c in protocol.messages.values())
        self._known_text = ", ".join(f"0x{i:03x}" for i in sorted(self._known))
        self._own = RxCounts()

    def dispatch(self, msg: can.Message) -> tuple[str, Any] | None:
        return self.decode(msg.arbitration_id, msg.data, msg.is_extended_id)

    def decode(self, frame_id: int, data: bytes | bytearray,
               is_extended_id: bool = False) -> tuple[str, Any] | None:
        entry = None if is_extended_id else self._entries.get(frame_id)
        if entry is None:
            if not is_extended_id and frame_id in self._known:
                self._own.ignored += 1
                return None
            self._own.unknown_id += 1
            kind = "extended" if is_extended_id else "standard"
            raise UnknownIdError(f"{kind} frame 0x{frame_id:03x} is not in the protocol; "
                                 f"known standard IDs: {self._known_text}")
        return entry[0], entry[1](data)

    @property
    def counts(self) -> RxCounts:
        """Totals over all messages (a fresh object: read it, don't keep it)."""
        return RxCounts.total([self._own, *(r.counts for r in self.receivers.values())])

    def reset(self) -> None:
        for r in self.receivers.values():
            r.reset()


class Protocol:
    """A loaded, validated DBC: ``messages`` by name, ``codec``, ``sender``, ``receiver``."""

    def __init__(self, db: Any, path: str):
        self.db = db
        self.path = path
        codecs: dict[str, Codec] = {}
        data_ids: dict[int, str] = {}
        for msg in db.messages:
            codec = Codec(msg, path, e2e=_check_e2e(msg, path))
            _check_message(msg, codec, path)
            codec.timeout_ms = _attr(msg, "RxTimeoutMs") or None
            other = data_ids.setdefault(codec.e2e.data_id, msg.name)
            if other != msg.name:
                raise ConfigError(path, f"BO_ {msg.name}", f"E2EDataID "
                                  f"0x{codec.e2e.data_id:02x} already used by {other}")
            codecs[msg.name] = codec
        self.messages: Mapping[str, Codec] = MappingProxyType(codecs)
        self._by_id = {c.frame_id: c for c in codecs.values()}
        self._dispatcher: Dispatcher | None = None

    def codec(self, name: str) -> Codec:
        try:
            return self.messages[name]
        except KeyError:
            raise KeyError(f"no message {name!r}; known: {', '.join(self.messages)}") from None

    def by_id(self, frame_id: int) -> Codec:
        try:
            return self._by_id[frame_id]
        except KeyError:
            raise UnknownIdError(f"frame 0x{frame_id:03x} is not in the protocol") from None

    def sender(self, name: str, start_counter: int = 0) -> E2ESender:
        return E2ESender(self.codec(name), start_counter)

    def receiver(self, name: str,
                 counter_tolerance: int = DEFAULT_COUNTER_TOLERANCE) -> E2EReceiver:
        return E2EReceiver(self.codec(name), counter_tolerance)

    def dispatcher(self, accept: Iterable[str] | None = None,
                   counter_tolerance: int = DEFAULT_COUNTER_TOLERANCE) -> Dispatcher:
        return Dispatcher(self, accept, counter_tolerance)

    def dispatch(self, msg: can.Message) -> tuple[str, Any] | None:
        """Check a frame with this protocol's own dispatcher (all messages, default tolerance)."""
        if self._dispatcher is None:
            self._dispatcher = Dispatcher(self)
        return self._dispatcher.dispatch(msg)

    def __repr__(self) -> str:
        return f"<Protocol {self.path}: {', '.join(self.messages)}>"


def load_protocol(dbc_path: str | Path | None = None) -> Protocol:
    """Load and validate a DBC; default: the packaged ``drivers/sma_rig.dbc``."""
    if dbc_path is None:
        with importlib.resources.as_file(
                importlib.resources.files("drivers") / DEFAULT_DBC) as path:
            return _load(path)
    return _load(Path(dbc_path))


def _load(path: Path) -> Protocol:
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except (OSError, cantools.database.Error) as err:
        raise ConfigError(str(path), "dbc", f"cannot load: {err}") from err
    return Protocol(db, str(path))
