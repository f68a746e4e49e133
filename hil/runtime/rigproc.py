"""The virtual rig as a child process of ``sma-hil run`` (and ``latency``), and the run's
working directory: neither outlives the run.

Lifecycle rules:
- the child asks the kernel to send it ``PARENT_DIED`` (SIGUSR1) when its parent dies
  (``PR_SET_PDEATHSIG``, :func:`die_with_parent`; a signal of its own, not SIGTERM or
  SIGHUP, because those are an orderly stop, which a terminal hanging up sends to the
  whole process group, and at the moment of the death signal ``getppid()`` may still
  name the dying parent), then checks that the parent it was told about is still its
  parent (the parent may have died before the call) and checks again once a second
  (``orphaned``): a ``kill -9`` of ``sma-hil run`` ends the rig within about a second,
  which then removes the run's directory, since nobody will read its results;
- the parent polls the child (:meth:`RigProcess.exit_reason`, a waitpid, cheap) every
  ~100 ms of its loop: a dead rig ends the run at once, with the controller's own
  results written and exit status 1; a rig that dies while it is being stopped (while
  writing its results) is said so too (:meth:`RigProcess.stop`).

Run directories (``sma-hil-run-*``) live in a parent of the user's own, never in a
directory other users can write: ``$XDG_RUNTIME_DIR/sma-hil-runs`` when that is the
user's, else ``<temp dir>/sma-hil-runs-<uid>``, created 0700 and checked like the bus's
directory (``drivers.transports.local_dir``: a real directory, the user's, no group or other
bits).  Each holds an ``owner.pid``; a later run removes those whose owner is dead
(:func:`sweep_stale`), reading nothing but a short regular file of the user's own
(``O_NOFOLLOW | O_NONBLOCK``, at most ``PID_FILE_MAX`` bytes, a pid in 1..``PID_MAX``)
and removing without recursion, at most ``MAX_DEPTH`` levels deep.  When the parent is
refused (another user made ``/tmp/sma-hil-runs-<uid>`` first), the run gets a fresh
private directory of its own in the temp dir and sweeps nothing: another user can delay
the cleanup of a killed run, never stop or change one.
"""
from __future__ import annotations

import json
import os
import re
import select
import signal
import stat
import subprocess
import sys
import tempfile
import time

from drivers.errors import SmaHilError, TransportError, TransportTimeout
from drivers.transports.local_dir import pid_alive, private_dir_problem, users_runtime_dir
from hil.runtime.libc import libc

PREFIX = "sma-hil-run-"
_PR_SET_PDEATHSIG = 1
PARENT_DIED = signal.SIGUSR1
PID_FILE_MAX = 16            # "4194304\n" is 8 bytes
PID_MAX = 1 << 22            # the kernel's PID_MAX_LIMIT
_PID = re.compile(rb"[1-9][0-9]{0,6}\n?\Z")
MAX_DEPTH = 8                # a run directory is flat: deeper is not one of ours
MAX_ENTRIES = 10_000         # entries removed in one directory tree at most
SWEEP_MAX = 256              # run directories looked at per sweep
YOUNG_S = 60.0               # a directory without a valid owner.pid yet: being made
_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC


def die_with_parent(parent_pid: int, sig: int = PARENT_DIED) -> bool:
    """Ask for ``sig`` when the parent dies; False if it is already gone."""
    try:
        libc().prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except (OSError, AttributeError):
        pass                 # not Linux: the once-a-second getppid() check remains
    return os.getppid() == parent_pid


def orphaned(parent_pid: int | None) -> bool:
    return parent_pid is not None and os.getppid() != parent_pid


def runs_parent() -> str:
    """Where this user's run directories go (not created here)."""
    xdg = users_runtime_dir()
    if xdg is not None:
        return os.path.join(xdg, "sma-hil-runs")
    return os.path.join(tempfile.gettempdir(), f"sma-hil-runs-{os.geteuid()}")


def _open_parent(path: str) -> int | None:
    """The private parent, created 0700 if missing, as a descriptor; None if refused."""
    try:
        os.mkdir(path, 0o700)
        created = True
    except FileExistsError:
        created = False
    except OSError:
        return None
    try:
        fd = os.open(path, _DIR_FLAGS)
    except OSError:
        return None                     # a symlink (ELOOP), a file, vanished
    if created:
        os.fchmod(fd, 0o700)            # undo what a strict umask took away
    if private_dir_problem(os.fstat(fd)):
        os.close(fd)
        return None
    return fd


def read_owner(dir_fd: int) -> int | None:
    """The pid in ``owner.pid`` of a run directory, or None: only a regular file of this
    user's, opened without following a link or blocking, read at most PID_FILE_MAX
    bytes, holding a pid in 1..PID_MAX."""
    try:
        fd = os.open("owner.pid", os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC,
                     dir_fd=dir_fd)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.geteuid() or st.st_size > PID_FILE_MAX:
            return None
        data = os.read(fd, PID_FILE_MAX + 1)
    except OSError:
        return None
    finally:
        os.close(fd)
    if not _PID.match(data):
        return None
    pid = int(data)
    return pid if pid <= PID_MAX else None


def remove_tree(parent_fd: int, name: str, max_depth: int = MAX_DEPTH) -> bool:
    """Remove ``name`` (a directory in ``parent_fd``) and what it holds, through
    descriptors, never following a link, without recursion; False (and the rest left in
    place) if it is deeper than ``max_depth`` or holds more than MAX_ENTRIES entries."""
    try:
        top = os.open(name, _DIR_FLAGS, dir_fd=parent_fd)
    except FileNotFoundError:
        return True
    except OSError:
        return False
    path = [(parent_fd, name, top)]     # (parent's descriptor, name, own descriptor)
    seen = 0
    try:
        while path:
            pfd, nm, fd = path[-1]
            child = None
            with os.scandir(fd) as it:
                for entry in it:
                    seen += 1
                    if seen > MAX_ENTRIES:
                        return False
                    if entry.is_dir(follow_symlinks=False):
                        child = entry.name
                        break
                    os.unlink(entry.name, dir_fd=fd)
            if child is not None:
                if len(path) >= max_depth:
                    return False
                path.append((fd, child, os.open(child, _DIR_FLAGS, dir_fd=fd)))
                continue
            path.pop()
            os.close(fd)
            os.rmdir(nm, dir_fd=pfd)
        return True
    except OSError:
        return False
    finally:
        for _, _, fd in path:
            os.close(fd)


def sweep_stale(parent: str | None = None) -> int:
    """Remove this user's run directories whose owner process is dead; returns how many.
    Only in the user's own private parent (:func:`runs_parent`): nothing another user
    made is ever read or removed."""
    pfd = _open_parent(parent or runs_parent())
    if pfd is None:
        return 0
    n = 0
    try:
        with os.scandir(pfd) as it:
            names = [e.name for _, e in zip(range(SWEEP_MAX), it) if e.name.startswith(PREFIX)]
        for name in names:
            try:
                st = os.stat(name, dir_fd=pfd, follow_symlinks=False)
                if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.geteuid():
                    continue
                dfd = os.open(name, _DIR_FLAGS, dir_fd=pfd)
            except OSError:
                continue
            try:
                pid = read_owner(dfd)
            finally:
                os.close(dfd)
            if pid is None and time.time() - st.st_mtime < YOUNG_S:
                continue                  # being created right now
            if pid is not None and pid_alive(pid):
                continue
            n += remove_tree(pfd, name)
    finally:
        os.close(pfd)
    return n


def remove_run_dir(path: str) -> bool:
    """Remove a run directory (this run's own), bounded like the sweep."""
    head, name = os.path.split(os.path.normpath(path))
    try:
        pfd = os.open(head or ".", _DIR_FLAGS)
    except OSError:
        return False
    try:
        return remove_tree(pfd, name)
    finally:
        os.close(pfd)


class RunDir:
    """A temporary directory owned by this process (context manager), in the user's
    private parent (or, if that is refused, a private directory of its own)."""

    def __init__(self):
        parent = runs_parent()
        pfd = _open_parent(parent)
        if pfd is None:
            self.path = tempfile.mkdtemp(prefix=PREFIX)
        else:
            os.close(pfd)
            sweep_stale(parent)
            self.path = tempfile.mkdtemp(prefix=PREFIX, dir=parent)
        tmp = os.path.join(self.path, ".owner.pid")
        with open(tmp, "w") as f:           # whole or absent: a sweep never reads half
            f.write(f"{os.getpid()}\n")
        os.rename(tmp, os.path.join(self.path, "owner.pid"))

    def __enter__(self) -> str:
        return self.path

    def __exit__(self, *exc) -> None:
        remove_run_dir(self.path)


# how a rig told to stop ends, its results written: 143 (SIGTERM), 129/130 (stopped by
# a SIGHUP/SIGINT sent to it alone), 0/1 (it ended on its own, held or not)
STOPPED_RC = (0, 1, 128 + signal.SIGHUP, 128 + signal.SIGINT, 128 + signal.SIGTERM)


class RigProcess:
    """``sma-hil rig`` as a child, tied to this process; results in ``workdir``.
    ``control``: with the control channel on its stdin (:meth:`command`,
    ``hil.nodes.rig_control``).

    The rig process's interface, which a session relies on (``hil.runtime.session``:
    ``RigLauncher``) and another rig's launcher provides alike: started by the
    constructor (it returns once the rig runs, or with ``died`` set), ``exit_reason()``
    (None while it runs), ``died``, ``stop()``, ``results()`` (figures, series)."""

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
        self._stopped = False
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
        if self.died is None and not self._stopped and self.proc.poll() is not None:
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

    def results(self) -> tuple[dict, dict]:
        """The rig's figures (``rig.json``) and series (``rig.npz``), once it stopped;
        SmaHilError if it left none."""
        import numpy as np
        try:
            with open(os.path.join(self.workdir, "rig.json")) as f:
                stats = json.load(f)
            with np.load(os.path.join(self.workdir, "rig.npz")) as z:
                series = {k: z[k] for k in z.files}
        except (OSError, ValueError) as err:
            raise SmaHilError(f"the virtual rig left no results ({err}); did it crash?") from err
        return stats, series

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGTERM, then wait: the rig writes its results and exits 143.  Any other end
        (killed while writing them, a crash) is recorded in ``died``: the results are then
        not whole, and the run's verdict says why.  Idempotent."""
        if self._stopped:
            return
        self.exit_reason()
        terminated = self.died is None and self.proc.poll() is None
        if terminated:
            self.proc.terminate()
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        rc = self.proc.returncode
        if terminated and self.died is None and rc not in STOPPED_RC:
            how = f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exit status {rc}"
            self.died = f"the virtual rig died while stopping ({how}): its results are lost"
        self._stopped = True
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass            # stdin: the rig is gone, the pipe broken
