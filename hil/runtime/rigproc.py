"""The virtual rig as a child process of ``sma-hil run`` (and ``latency``), and the run's
working directory: neither outlives the run.

Lifecycle rules:
- the child asks the kernel to send it SIGHUP when its parent dies
  (``PR_SET_PDEATHSIG``, :func:`die_with_parent`; SIGHUP, not SIGTERM, because the
  parent's own orderly stop is a SIGTERM, and at the moment of the death signal
  ``getppid()`` may still name the dying parent), then checks that the parent it was
  told about is still its parent (the parent may have died before the call) and checks
  again once a second (``orphaned``): a ``kill -9`` of ``sma-hil run`` ends the rig
  within about a second, which then removes the run's directory, since nobody will read
  its results;
- the parent polls the child (:meth:`RigProcess.exit_reason`, a waitpid, cheap) every
  ~100 ms of its loop: a dead rig ends the run at once, with the controller's own
  results written and exit status 1;
- a run directory (``sma-hil-run-*`` in the temp dir) holds an ``owner.pid``; a later
  run removes directories whose owner is dead (:func:`sweep_stale`).
"""
from __future__ import annotations

import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from drivers.errors import TransportError, TransportTimeout
from drivers.local_dir import pid_alive
from hil.runtime.libc import libc

PREFIX = "sma-hil-run-"
_PR_SET_PDEATHSIG = 1


PARENT_DIED = signal.SIGHUP


def die_with_parent(parent_pid: int, sig: int = PARENT_DIED) -> bool:
    """Ask for ``sig`` when the parent dies; False if it is already gone."""
    try:
        libc().prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except (OSError, AttributeError):
        pass                 # not Linux: the once-a-second getppid() check remains
    return os.getppid() == parent_pid


def orphaned(parent_pid: int | None) -> bool:
    return parent_pid is not None and os.getppid() != parent_pid


def sweep_stale(tmp: str | None = None) -> int:
    """Remove run directories whose owner process is dead; returns how many."""
    n = 0
    root = Path(tmp or tempfile.gettempdir())
    for d in root.glob(PREFIX + "*"):
        try:
            pid = int((d / "owner.pid").read_text())
        except (OSError, ValueError):
            continue                # not ours, or being created right now
        if not pid_alive(pid):
            shutil.rmtree(d, ignore_errors=True)
            n += 1
    return n


class RunDir:
    """A temporary directory owned by this process (context manager)."""

    def __init__(self):
        sweep_stale()
        self.path = tempfile.mkdtemp(prefix=PREFIX)
        Path(self.path, "owner.pid").write_text(str(os.getpid()))

    def __enter__(self) -> str:
        return self.path

    def __exit__(self, *exc) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


class RigProcess:
    """``sma-hil rig`` as a child, tied to this process; results in ``workdir``.
    ``control``: with the control channel on its stdin (:meth:`command`,
    ``hil.nodes.rig_control``)."""

    def __init__(self, bench: str, workdir: str, duration_s: float, extra=(),
                 silence_exit_s: float = 5.0, control: bool = False):
        self.workdir = workdir
        cmd = [sys.executable, "-m", "hil", "rig", bench, "--quiet",
               "--json", os.path.join(workdir, "rig.json"),
               "--series", os.path.join(workdir, "rig.npz"), "--duration", repr(duration_s),
               "--parent-pid", str(os.getpid()), "--workdir", workdir,
               "--exit-when-silent", repr(silence_exit_s), *extra,
               *(("--control-stdin",) if control else ())]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     stdin=subprocess.PIPE if control else None, text=True)
        self.died: str | None = None                # set once, when seen dead before stop()
        line = self.proc.stdout.readline()          # the rig prints READY once its loop runs
        if not line.startswith("READY"):
            # killed or failed while starting: a death like any other, for the loop's watch
            # to end the run with (the verdict and --json say why), not an exception
            try:            # end of output: it is ending, let it say how
                self.proc.wait(10 if not line else 0)
                ran = False
            except subprocess.TimeoutExpired:
                ran = True
                self.proc.kill()
                self.proc.wait()
            rc = self.proc.returncode
            how = (f"printed {line.strip()[:80]!r} instead of READY" if ran else
                   f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exit status {rc}")
            err = self.proc.stderr.read().strip().splitlines()
            self.died = (f"the virtual rig died while starting ({how})"
                         + (f": {err[-1]}" if err else ""))

    def exit_reason(self) -> str | None:
        """None while the child runs; else why it ended (checked by the parent's loop)."""
        if self.died is None and self.proc.poll() is not None:
            rc = self.proc.returncode
            how = f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exit status {rc}"
            tail = (self.proc.stderr.read() or "").strip().splitlines() if rc else []
            self.died = f"the virtual rig died ({how})" + (f": {tail[-1]}" if tail else "")
        return self.died

    def command(self, line: str, timeout_s: float = 10.0) -> str:
        """One command on the control channel, its one-line answer (``OK ...``/``ERR ...``).
        The rig answers within its control period; it writes nothing else on stdout."""
        gone = "the virtual rig's control channel is closed"
        try:
            self.proc.stdin.write(line + "\n")
            self.proc.stdin.flush()
        except (AttributeError, OSError, ValueError) as err:
            raise TransportError(f"{gone} ({self.exit_reason() or err})") from err
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        if not ready:
            raise TransportTimeout(f"the virtual rig did not answer {line!r} within {timeout_s:g} s")
        answer = self.proc.stdout.readline()
        if not answer:
            raise TransportError(f"{gone} ({self.exit_reason() or 'end of file'})")
        return answer.strip()

    def stop(self, timeout_s: float = 10.0) -> None:
        self.exit_reason()
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass            # stdin: the rig is gone, the pipe broken
