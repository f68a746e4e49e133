"""Record every frame a node sees or sends, in a python-can log format chosen by the
file's suffix (.log candump, .asc, .blf, .csv, .trc ...), readable by ``can.LogReader``
and ``cantools decode``.

The loop only writes a 22-byte record to a pipe (one ``os.write``, ~1-2 µs); a writer
*process* (``python -m hil.outcome.trace``, at the ordinary priority) formats the frames
and does the disk I/O.  A writer thread in the loop's own process did that before, and
it held the GIL while it formatted: with a trace, the bridge's report -> command time
doubled (p50 50-60 -> 100-200 µs, max 0.3-0.5 -> 1-4 ms over 2 s runs) and the rig
refused stale commands.  The pipe holds ~20 s of the bench's traffic; a writer that
falls further behind makes the writes fail, which are counted (``dropped``), never waited
for: the recorded count then falls short of the nodes' and the run says so.

``recorded`` is the writer's own count once :meth:`close` returned (the frames in the
file), the frames handed to it before.
"""
from __future__ import annotations

import fcntl
import os
import struct
import subprocess
import sys
import time

import can

_RECORD = struct.Struct("<dI??B8s")      # timestamp, id, extended, rx, dlc, data
PIPE_BYTES = 1 << 20                     # ~2 200 frames/s x 22 bytes: ~20 s of slack
CLOSE_TIMEOUT_S = 30.0


class Trace:
    def __init__(self, path: str, channel: str = "can0", wait: bool = True):
        """``wait``: until the writer has opened the file (~0.3 s: it imports python-can),
        so that a path it cannot write is an OSError here.  A loop that must not pause
        (the console's agent records on demand) passes False: frames queue in the pipe
        meanwhile, and a writer that could not open the file is ``error`` at close."""
        self.path, self.channel = path, channel
        self.handed = self.dropped = 0
        self.error: str | None = None      # why the writer failed, once closed
        self._recorded = None
        r, self._fd = os.pipe()
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "hil.outcome.trace", path, channel],
                stdin=r, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        except BaseException:
            os.close(self._fd)
            raise
        finally:
            os.close(r)                              # the writer's end is the writer's
        try:
            fcntl.fcntl(self._fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        except (OSError, AttributeError):
            pass                                     # the default 64 KiB: ~1.5 s of slack
        os.set_blocking(self._fd, False)             # a full pipe drops, never stalls a tick
        self._pack = _RECORD.pack
        if not wait:
            return
        # the writer opens the file first: a path it cannot write fails here, not at close
        ready = self._proc.stdout.readline()
        if not ready.startswith(b"READY"):
            err = self._proc.stderr.read().decode(errors="replace").strip().splitlines()
            self._proc.wait()
            os.close(self._fd)
            raise OSError(err[-1] if err else f"the trace writer for {path} did not start")

    def _put(self, rec: bytes) -> None:
        try:
            os.write(self._fd, rec)
            self.handed += 1
        except OSError:                    # full (EAGAIN), or the writer died (EPIPE): counted;
            self.dropped += 1              # close() says why if it died

    def __call__(self, msg: can.Message) -> None:
        """A received frame."""
        self._put(self._pack(msg.timestamp, msg.arbitration_id, msg.is_extended_id, True,
                             msg.dlc, msg.data))       # struct takes the bytearray as is

    def sent(self, frame_id: int, data: bytes) -> None:
        self._put(self._pack(time.time(), frame_id, False, False, len(data), data))

    @property
    def recorded(self) -> int:
        return self.handed if self._recorded is None else self._recorded

    def close(self) -> None:
        """End of the trace: the writer writes what is queued, closes the file, says how
        many frames it wrote.  Idempotent; never raises (it runs in the loop's ``finally``):
        a writer that failed leaves ``error`` and a short ``recorded``."""
        if self._recorded is not None:
            return
        os.close(self._fd)                           # EOF: the writer finishes
        try:
            out, err = self._proc.communicate(timeout=CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            out, err = self._proc.communicate()
        words = out.split()
        self._recorded = int(words[-1]) if words and words[-1].isdigit() else 0
        if self._proc.returncode != 0:
            lines = err.decode(errors="replace").strip().splitlines()
            self.error = (f"the trace writer exited {self._proc.returncode}"
                          + (f": {lines[-1]}" if lines else ""))


def _open_logger(path: str, out):
    """python-can's writer for ``path``'s suffix (as ``can.Logger`` picks it, .gz on top),
    writing into ``out`` (an ``hil.outcome.outputs.AtomicFile``): the trace appears under its
    name only when it is complete."""
    import gzip
    import io
    import locale
    from can.io.generic import BinaryIOMessageWriter, TextIOMessageWriter
    from can.io.logger import MESSAGE_WRITERS, _update_writer_plugins
    _update_writer_plugins()
    parts = [s.lower() for s in os.path.basename(path).split(".")[1:]]
    gz = parts[-1:] == ["gz"]
    suffix = "." + (parts[-2] if gz and len(parts) > 1 else parts[-1] if parts else "")
    cls = MESSAGE_WRITERS.get(suffix)
    if cls is None or (gz and suffix in (".blf", ".db")):
        raise ValueError(f"no write support for {path!r}")
    raw = gzip.GzipFile(fileobj=out.file, mode="wb") if gz else out.file
    if issubclass(cls, BinaryIOMessageWriter):
        return cls(file=raw)
    if issubclass(cls, TextIOMessageWriter):
        return cls(file=io.TextIOWrapper(raw, encoding=locale.getpreferredencoding(False)))
    return cls(file=out.temp_path)          # a writer that takes only a path (sqlite)


def _writer(path: str, channel: str) -> int:
    """The writer process: records from stdin until EOF (the loop closed the pipe, or its
    process died), then the file completed, renamed into place, and the count printed.
    Signals to its process group (Ctrl-C, a terminal hanging up) are for the loop, which
    then closes the pipe: the writer finishes what it was given.  SIGTERM ends it early,
    with what it has written renamed into place all the same."""
    import signal
    from hil.outcome.outputs import AtomicFile, OutputError
    # started by a real-time process (the console's agent records on demand), it would
    # inherit SCHED_FIFO: formatting is ordinary work, below every loop and beside the rest
    if os.sched_getscheduler(0) != os.SCHED_OTHER:
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass
    for sig in (signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _terminated)
    try:
        out = AtomicFile(path)
    except OutputError as err:             # one line for the parent to pass on
        print(err, file=sys.stderr, flush=True)
        return 1
    try:
        logger = _open_logger(path, out)
    except ValueError as err:
        out.abort()
        print(err, file=sys.stderr, flush=True)
        return 1
    except BaseException:
        out.abort()
        raise
    # BLF stores a channel as a 16-bit number, which python-can reads from the name's
    # trailing digits: a channel named "bench-30064-12345678" broke the writer (struct
    # error), so a .blf trace leaves it to the writer's default channel
    if path.lower().endswith((".blf", ".blf.gz")):
        channel = None
    print("READY", flush=True)
    n, size, inp = 0, _RECORD.size, sys.stdin.buffer
    buf = b""
    try:
        while True:
            chunk = inp.read1(1 << 16)
            if not chunk:
                break
            buf += chunk
            whole = len(buf) - len(buf) % size
            for ts, fid, ext, rx, dlc, data in _RECORD.iter_unpack(buf[:whole]):
                logger(can.Message(timestamp=ts, arbitration_id=fid, is_extended_id=ext,
                                   is_rx=rx, dlc=dlc, data=data[:dlc], channel=channel,
                                   check=False))
                n += 1
            buf = buf[whole:]
    except _Terminated:
        pass
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)   # the file is finished first
        logger.stop()
        out.commit()
        print(n, flush=True)
    return 0


class _Terminated(Exception):
    pass


def _terminated(_signum, _frame):
    raise _Terminated


if __name__ == "__main__":
    sys.exit(_writer(sys.argv[1], sys.argv[2]))
