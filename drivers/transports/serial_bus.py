"""``sma_serial``: a python-can bus carrying CAN frames over any pyserial URL.

Registered as the ``can.interface`` entry point ``sma_serial`` (pyproject.toml), so
``can.Bus(interface="sma_serial", channel="/dev/ttyACM0", baudrate=1_000_000)`` works
like any other backend and the controller and rig never know which wire they are on.
``channel`` is anything ``serial.serial_for_url`` opens: a device path, a pty path,
``loop://``, ``socket://host:port``.  Framing is in :mod:`drivers.transports.cobs`.

Like every python-can backend this raises python-can's errors
(``CanInitializationError``, ``CanOperationError``, ``CanTimeoutError``);
:mod:`drivers.transports.bus` translates all backends' errors into the project's own at one place.
Bad packets on the wire are never raised: they are dropped, counted in
``bus.deframer.counts`` and the stream resynchronises at the next 0x00.

Nothing blocks forever: ``send(msg, timeout=None)`` uses the bus's ``write_timeout``.
"""
from __future__ import annotations

import queue
import select
import time
from typing import Any

import can
import serial

from drivers.transports.cobs import Deframer, encode_frame
from drivers.errors import FramingError

DEFAULT_BAUDRATE = 1_000_000  # 115200 baud cannot carry one 15-byte frame per ms
DEFAULT_WRITE_TIMEOUT = 0.1


class SerialFrameBus(can.BusABC):
    """CAN frames as COBS + CRC-16 packets on a serial link (11-bit IDs, 0..8 bytes)."""

    def __init__(self, channel: str, baudrate: int = DEFAULT_BAUDRATE,
                 write_timeout: float = DEFAULT_WRITE_TIMEOUT, rtscts: bool = False,
                 can_filters: Any = None, **kwargs: Any):
        if not isinstance(channel, str) or not channel:
            raise can.CanInitializationError(f"sma_serial: channel {channel!r}: give a "
                                             "device path or pyserial URL (loop://, socket://)")
        try:
            self._ser = serial.serial_for_url(channel, baudrate=baudrate, timeout=0,
                                              write_timeout=write_timeout, rtscts=rtscts)
        except (serial.SerialException, ValueError, OSError) as err:
            raise can.CanInitializationError(f"sma_serial: cannot open {channel!r}: {err}") \
                from err
        self.channel = channel
        self.channel_info = f"sma_serial {channel} @ {baudrate} baud"
        self.write_timeout = write_timeout
        self.deframer = Deframer()
        self._timeout: float | None = 0.0
        self._write_timeout = write_timeout
        try:  # select() on the descriptor where there is one: no port reconfiguration
            self._fd: int | None = self._ser.fileno()
        except (AttributeError, NotImplementedError, serial.SerialException, OSError):
            self._fd = None
        # A leading delimiter ends any partial frame the peer holds from before.
        self._sync_needed = True
        super().__init__(channel, can_filters=can_filters, **kwargs)

    # -- receive -------------------------------------------------------------------
    def _pop_frame(self) -> can.Message | None:
        while True:
            try:
                frame = self.deframer.next_frame()
            except FramingError:
                continue  # counted by the deframer; resynchronised at the next 0x00
            if frame is None:
                return None
            return can.Message(timestamp=time.time(), arbitration_id=frame[0],
                               is_extended_id=False, data=frame[1], channel=self.channel,
                               check=False)

    def _read_some(self, wait: float | None) -> bytes:
        ser = self._ser
        if self._fd is not None:
            if not ser.in_waiting:
                ready, _, _ = select.select([self._fd], [], [], wait)
                if not ready:
                    return b""
            return ser.read(max(1, ser.in_waiting))
        if wait != self._timeout:
            ser.timeout = self._timeout = wait
        return ser.read(max(1, ser.in_waiting))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            msg = self._pop_frame()
            if msg is not None:
                return msg, False
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                chunk = self._read_some(wait)
            except (serial.SerialException, OSError, ValueError, TypeError) as err:
                # pyserial reports an unplugged device as "ready to read but no data";
                # a closed port raises ValueError/TypeError from select on fd -1/None.
                raise can.CanOperationError(f"{self.channel_info}: read failed: {err}") \
                    from err
            if chunk:
                self.deframer.feed(chunk)
            elif wait == 0.0:
                return None, False

    # -- send ----------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            raise ValueError("sma_serial carries classic data frames with 11-bit IDs only")
        wire = encode_frame(msg.arbitration_id, msg.data[:msg.dlc] if msg.dlc < len(msg.data)
                            else msg.data)
        if self._sync_needed:
            wire = b"\x00" + wire
        wt = self.write_timeout if timeout is None else timeout
        try:
            if wt != self._write_timeout:
                self._ser.write_timeout = self._write_timeout = wt
            self._ser.write(wire)
        except (serial.SerialTimeoutException, queue.Full) as err:
            self._sync_needed = True  # a partial frame may be on the wire
            raise can.CanTimeoutError(f"{self.channel_info}: write timed out after {wt} s "
                                      "(send buffer full?)") from err
        except (serial.SerialException, OSError, ValueError, TypeError) as err:
            self._sync_needed = True
            raise can.CanOperationError(f"{self.channel_info}: write failed: {err}") from err
        self._sync_needed = False

    def flush_tx_buffer(self) -> None:
        self._ser.reset_output_buffer()

    def fileno(self) -> int:
        return -1 if self._fd is None else self._fd

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        try:
            self._ser.close()
        except (serial.SerialException, OSError):
            pass  # closing an unplugged device: nothing left to release
