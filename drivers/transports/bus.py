"""One bus abstraction: a validated ``[bus]`` table in, a python-can ``BusABC`` out.

Any python-can interface is configured by the names python-can uses::

    [bus]
    interface = "sma_local"         # or sma_udp_loopback, virtual, socketcan, sma_serial, ...
    channel = "bench"               # sma_local: a channel name (docs/bus.md)
    bitrate = 1000000               # optional; passed on where the backend takes it
    [bus.kwargs]                    # backend options, e.g. exclusive, port, baudrate
    exclusive = false

For backends whose constructors we know consume only named options (``STRICT``), an
unknown key in ``[bus.kwargs]`` is a ``ConfigError`` listing the allowed ones; vendor
backends (pcan, kvaser, ...) take free-form options and get them unchecked.

Errors of python-can, pyserial and the OS become :class:`TransportError` (or
:class:`TransportTimeout`) here, with ``raise ... from err``.  The bus is opened with
``ignore_config=True``: no ``~/can.conf`` or ``CAN_*`` environment variable can change
what the bench file says.
"""
from __future__ import annotations

import errno
import inspect
import struct
from dataclasses import dataclass
from typing import Any, Mapping

import can
import serial

from drivers.errors import ConfigError, TransportError, TransportTimeout
from drivers.transports.local_dir import RefusedDirectory

TOP_KEYS = ("interface", "channel", "bitrate", "kwargs")
# Backends whose **kwargs only reach BusABC (which ignores them): validate strictly.
STRICT = frozenset({"virtual", "udp_multicast", "socketcan", "sma_serial", "slcan", "serial",
                    "sma_local", "sma_udp_loopback"})
UDP_PORTED = frozenset({"udp_multicast", "sma_udp_loopback"})
_NOT_OPTIONS = {"self", "channel", "args", "kwargs"}


def backend_options(interface: str) -> frozenset[str] | None:
    """Named constructor options of a strict backend; ``None`` if not checked."""
    if interface not in STRICT:
        return None
    try:
        cls = can.interface._get_class_for_interface(interface)
    except (can.CanInterfaceNotImplementedError, NotImplementedError):
        return None
    params = inspect.signature(cls.__init__).parameters
    return frozenset(p for p in params if p not in _NOT_OPTIONS) | {"can_filters"}


@dataclass(frozen=True)
class BusConfig:
    interface: str
    channel: str | int | None = None
    bitrate: int | None = None
    kwargs: tuple[tuple[str, Any], ...] = ()  # sorted (key, value) pairs: hashable

    @classmethod
    def from_table(cls, table: Mapping[str, Any], where: str,
                   default: Mapping[str, Any] | None = None) -> "BusConfig":
        """Validate a TOML ``[bus]`` table; ``where`` names the file for the error.
        ``default``: the bus a bench without ``[bus]`` runs on; a partial table (a file's
        ``channel`` alone, or ``--set bus.channel=...``) is merged over it."""
        if not isinstance(table, Mapping):
            raise ConfigError(where, "bus", "expected a table")
        if default is not None:
            table = over_default(table, default)
        for key in table:
            if key not in TOP_KEYS:
                raise ConfigError(where, f"bus.{key}", f"unknown key; allowed: "
                                  f"{', '.join(TOP_KEYS)} (backend options go in [bus.kwargs])")
        iface = table.get("interface")
        if not isinstance(iface, str) or iface not in can.interfaces.VALID_INTERFACES:
            raise ConfigError(where, "bus.interface", f"{iface!r} is not a python-can "
                              f"interface; allowed: {', '.join(sorted(can.interfaces.VALID_INTERFACES))}")
        channel = table.get("channel")
        if channel is not None and (isinstance(channel, bool)
                                    or not isinstance(channel, (str, int))):
            raise ConfigError(where, "bus.channel", f"{channel!r}: expected a string or integer")
        bitrate = table.get("bitrate")
        if bitrate is not None and (isinstance(bitrate, bool) or not isinstance(bitrate, int)
                                    or bitrate <= 0):
            raise ConfigError(where, "bus.bitrate", f"{bitrate!r}: expected a positive integer "
                              "(bit/s)")
        extra = table.get("kwargs", {})
        if not isinstance(extra, Mapping):
            raise ConfigError(where, "bus.kwargs", "expected a table of backend options")
        allowed = backend_options(iface)
        for key in extra:
            if key in TOP_KEYS:
                raise ConfigError(where, f"bus.kwargs.{key}", f"set it as bus.{key}, not here")
            if allowed is not None and key not in allowed:
                raise ConfigError(where, f"bus.kwargs.{key}", f"unknown option for interface "
                                  f"{iface!r}; allowed: {', '.join(sorted(allowed))}")
        _check_backend_values(iface, channel, extra, where)
        return cls(iface, channel, bitrate, tuple(sorted(extra.items())))

    def bus_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``can.Bus`` (without interface and channel)."""
        kw = dict(self.kwargs)
        allowed = backend_options(self.interface)
        if self.bitrate is not None and (allowed is None or "bitrate" in allowed):
            kw["bitrate"] = self.bitrate
        return kw

    def describe(self) -> str:
        return f"{self.interface} bus on {self.channel!r}"

    def replaced(self, channel=None, **kwargs) -> "BusConfig":
        """The same bus with another channel and/or backend options."""
        kw = {**dict(self.kwargs), **kwargs}
        return BusConfig(self.interface, self.channel if channel is None else channel,
                         self.bitrate, tuple(sorted(kw.items())))


def over_default(table: Mapping[str, Any], default: Mapping[str, Any]) -> dict[str, Any]:
    """``table`` merged over ``default`` (its ``kwargs`` too), unless it names another
    interface: the default's channel and options then mean nothing for it."""
    if "interface" in table and table["interface"] != default.get("interface"):
        return dict(table)
    merged = {**default, **table}
    kw_default, kw = default.get("kwargs", {}), table.get("kwargs", {})
    if isinstance(kw, Mapping) and kw_default:
        merged["kwargs"] = {**kw_default, **kw}
    return merged


def claim(cfg: BusConfig, join: bool = False) -> tuple[BusConfig, list[str]]:
    """The bus a bench runs on, and the ``--set`` overrides its own child processes need
    to share it.  On ``sma_local`` a bench without a channel gets a private one of its
    own, and opens it exclusively (a named channel another bench holds is a clear error)
    unless ``join`` (or the file's own ``exclusive``); its children join.  Other
    interfaces are what the file says."""
    if cfg.interface != "sma_local":
        return cfg, []
    from drivers.transports.local_dir import unique_channel
    channel = cfg.channel if cfg.channel is not None else unique_channel("bench")
    exclusive = dict(cfg.kwargs).get("exclusive", not join)
    return (cfg.replaced(channel, exclusive=exclusive),
            [f'bus.channel="{channel}"', "bus.kwargs.exclusive=false"])


def _check_backend_values(iface: str, channel: Any, extra: Mapping[str, Any],
                          where: str) -> None:
    """Values python-can would only reject with a traceback (or not at all)."""
    if iface in UDP_PORTED and "port" in extra:
        port = extra["port"]
        if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
            raise ConfigError(where, "bus.kwargs.port", f"{port!r}: allowed 1..65535")
    if iface == "sma_local":
        from drivers.transports.local_dir import CHANNEL_RULE, check_channel
        try:
            if channel is not None:        # None: a private channel, chosen by the launcher
                check_channel(channel)
        except ValueError:
            raise ConfigError(where, "bus.channel", f"{channel!r}: sma_local needs a channel "
                              f"name: {CHANNEL_RULE}") from None
        for key in ("exclusive", "receive_own_messages"):
            if key in extra and not isinstance(extra[key], bool):
                raise ConfigError(where, f"bus.kwargs.{key}", f"{extra[key]!r}: expected "
                                  "true or false")


def open_bus(cfg: BusConfig) -> can.BusABC:
    """Open the configured bus; any failure is a :class:`TransportError`."""
    try:
        return can.Bus(interface=cfg.interface, channel=cfg.channel, ignore_config=True,
                       **cfg.bus_kwargs())
    except RefusedDirectory as err:     # the environment, not the bus (exit status 2)
        raise ConfigError(cfg.describe(), "runtime directory",
                          str(err).removeprefix("sma_local: ")) from err
    # OverflowError: udp_multicast binds a port > 65535; struct.error and TypeError: a
    # backend packing an option of the wrong type.  All of them mean "cannot open".
    except (can.CanError, OSError, serial.SerialException, ValueError, ImportError,
            NotImplementedError, OverflowError, TypeError, struct.error) as err:
        raise TransportError(f"cannot open {cfg.describe()}: {err}") from err


def _translate(err: Exception, bus: can.BusABC, action: str) -> TransportError:
    where = f"{type(bus).__name__}({bus.channel_info})"
    if isinstance(err, (can.CanTimeoutError, TimeoutError)):
        return TransportTimeout(f"{where}: {action} timed out: {err}")
    hint = ""
    cause = err.__cause__ if err.__cause__ is not None else err
    if isinstance(cause, OSError) and cause.errno == errno.ENOBUFS:
        hint = " (send buffer full)"
    return TransportError(f"{where}: {action} failed{hint}: {err}")


# The errors a bus may raise when its wire fails.  ValueError is among them because a
# closed udp_multicast socket makes select() raise it; callers' own bad values are
# rejected before the bus is touched.
_WIRE_ERRORS = (can.CanError, OSError, serial.SerialException, ValueError)


def queued_probe(bus: can.BusABC):
    """A cheap "is anything queued?" (no argument, a bool) for a loop's per-tick drain,
    or None when the backend has none (then the loop asks recv(0)): sma_local's
    ``queued``, as ``send_frame`` uses its ``send_data``."""
    return getattr(bus, "queued", None)


def send_frame(bus: can.BusABC, frame_id: int, data: bytes | bytearray,
               timeout: float) -> None:
    """Send one classic 11-bit data frame; never blocks longer than ``timeout``."""
    if timeout is None or timeout < 0:
        raise ValueError(f"timeout {timeout!r}: give seconds >= 0 (nothing blocks forever)")
    if not 0 <= frame_id <= 0x7FF or len(data) > 8:
        raise ValueError(f"frame 0x{frame_id:x} with {len(data)} bytes: classic CAN allows "
                         "11-bit IDs and at most 8 data bytes")
    fast = getattr(bus, "send_data", None)        # sma_local: no Message to build
    try:
        if fast is not None:
            fast(frame_id, data)
        else:
            bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False,
                                 check=False), timeout)
    except _WIRE_ERRORS as err:
        raise _translate(err, bus, "send") from err


def frame_sender(bus: can.BusABC, timeout: float):
    """``send_frame`` bound to one bus, for a node's own frames (IDs and lengths from the
    DBC, checked when it was loaded): ``send(frame_id, data)``, with the backend's call
    looked up once and the same errors.  On a 1 kHz path each lookup and check is a
    microsecond when the caches are cold (docs/realtime.md, "The bridge's own cost")."""
    fast = getattr(bus, "send_data", None)
    if fast is None:
        def send(frame_id: int, data: bytes) -> None:
            send_frame(bus, frame_id, data, timeout)
        return send

    def send_data(frame_id: int, data: bytes) -> None:
        try:
            fast(frame_id, data)
        except _WIRE_ERRORS as err:
            raise _translate(err, bus, "send") from err
    return send_data


def recv(bus: can.BusABC, timeout: float) -> can.Message | None:
    """Plain ``bus.recv`` (no Notifier) with a mandatory timeout; ``None`` on timeout."""
    if timeout is None or timeout < 0:
        raise ValueError(f"timeout {timeout!r}: give seconds >= 0 (nothing blocks forever)")
    try:
        return bus.recv(timeout)
    except _WIRE_ERRORS as err:
        raise _translate(err, bus, "receive") from err
