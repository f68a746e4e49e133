"""Output files: checked before any work, written whole or not at all, and never through
a link another user controls.

:func:`check` runs before any work (a ConfigError: exit status 2, one line).  A path is
accepted when it names a regular file it may replace, or a new name in a directory it
may write, with a suffix this command can write.  Refused:

- anything but a regular file: a directory, a FIFO (it would block the run), a device,
  a socket;
- a symbolic link anywhere in the path that another user could have planted or could
  swap: one not owned by you (or root), or one lying in a directory that someone else
  can change (not yours or root's, or writable by group or others without the sticky
  bit).  That is what ``fs.protected_symlinks`` enforces on most hosts, checked here
  whatever the sysctl says;
- a directory on a pseudo file system (``/proc``, ``/sys``, ``/dev``, cgroups, ...: the
  mount table's type), read-only, or not writable;
- a name longer than the file system allows (``NAME_MAX``, ``PATH_MAX``);
- an existing file another user owns in a sticky directory (it could not be replaced).

Every writer goes through :class:`AtomicFile` (or :func:`replacing`, :func:`savefig`):
the data goes to a new temporary file in the same directory (``O_EXCL``, never
following a link), is flushed to disk, and is renamed over the name at the end.  A run
killed while writing leaves the old file or the new one, never half of one (and at
worst a ``.sma-hil-*.tmp`` beside it).  The path is resolved again at write time, by
descriptors from the root down, so a link planted after the check is never followed
either: the write is then refused (:class:`OutputError`, exit status 1).
"""
from __future__ import annotations

import collections
import contextlib
import io
import os
import secrets
import stat

from drivers.errors import ConfigError, SmaHilError
from hil.bench.toml_bounds import file_kind

# matplotlib's savefig formats with the Agg backend (no screen); checked without
# importing matplotlib (slow, and memory a real-time process does not need until the end)
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg",
                 ".tif", ".tiff", ".webp")
TEXT_SUFFIXES = {"json": (".json",), "csv": (".csv",), "series": (".npz",),
                 "parquet": (".parquet",), "toml": (".toml",)}
MAX_LINKS = 40              # symbolic links followed in one path: the kernel's own limit
PSEUDO_FS = frozenset({
    "proc", "sysfs", "devtmpfs", "devpts", "debugfs", "tracefs", "securityfs", "cgroup",
    "cgroup2", "pstore", "bpf", "configfs", "fusectl", "mqueue", "hugetlbfs", "efivarfs",
    "binfmt_misc", "autofs", "rpc_pipefs", "nsfs", "selinuxfs", "nfsd"})
_DIR = os.O_PATH | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC   # search permission only


class OutputError(SmaHilError):
    """An output that could not be written after its check (the file system changed)."""


class _Refused(Exception):
    """Why a path is refused: one line, for a ConfigError or an OutputError."""


def trace_suffixes() -> tuple[str, ...]:
    """python-can's writers by suffix (.log candump, .asc, .blf, ...), .gz allowed on top."""
    from can.io.logger import MESSAGE_WRITERS
    return tuple(sorted(MESSAGE_WRITERS))


def _suffix(path: str, kind: str) -> str:
    suffixes = [s.lower() for s in os.path.basename(path).split(".")[1:]]
    suffixes = ["." + s for s in suffixes]
    if kind == "trace" and suffixes[-1:] == [".gz"] and len(suffixes) > 1:
        return suffixes[-2]
    return suffixes[-1] if suffixes else ""


def shown(path: str) -> str:
    """A path for a one-line message: a very long one shortened in the middle."""
    return path if len(path) <= 160 else f"{path[:100]}...{path[-40:]} ({len(path)} characters)"


def check(option: str, path: str | None, kind: str) -> str | None:
    """``kind``: json, csv, series, parquet, toml, plot or trace.  Returns the path (or
    None); ConfigError naming the option, the path and what is allowed."""
    if path is None:
        return None
    allowed = (PLOT_SUFFIXES if kind == "plot" else trace_suffixes() if kind == "trace"
               else TEXT_SUFFIXES[kind])
    suffix = _suffix(path, kind)
    try:
        fd, _name, _st = _target(path)
        os.close(fd)
    except _Refused as err:
        raise ConfigError(option, shown(path), str(err)) from None
    except OSError as err:
        raise ConfigError(option, shown(path), err.strerror or str(err)) from None
    if suffix not in allowed:
        raise ConfigError(option, shown(path), f"suffix {suffix or '(none)'!r} not allowed; "
                          "allowed: " + ", ".join(allowed)
                          + (" (optionally .gz)" if kind == "trace" else ""))
    if kind == "trace" and suffix in (".blf", ".db") and path.lower().endswith(".gz"):
        raise ConfigError(option, shown(path), f"python-can cannot compress {suffix} (a .gz of "
                          "another format is allowed)")
    return path


def check_dir(option: str, path: str | None, create: bool = True) -> str | None:
    """A directory outputs go into (``--plots``, ``--record-dir``): the same rules for
    the links on the way; it must exist, or (``create``) be a new name in a writable
    directory."""
    if path is None:
        return None
    try:
        fd, name, st = _walk(path, final_dir=True)
        try:
            if st is None and not create:
                raise _Refused("does not exist")
            if st is not None and not stat.S_ISDIR(st.st_mode):
                raise _Refused("exists and is not a directory")
            where = fd if st is None else os.open(name, _DIR, dir_fd=fd)
            try:
                _writable_dir(where)
            finally:
                if where != fd:
                    os.close(where)
        finally:
            os.close(fd)
    except _Refused as err:
        raise ConfigError(option, shown(path), str(err)) from None
    except OSError as err:
        raise ConfigError(option, shown(path), err.strerror or str(err)) from None
    return path


def make_dir(path: str) -> str:
    """Create the directory :func:`check_dir` accepted (if missing); returns ``path``."""
    try:
        fd, name, st = _walk(path, final_dir=True)
    except _Refused as err:
        raise OutputError(f"{shown(path)}: not created: {err}") from None
    try:
        if st is None:
            os.mkdir(name, 0o777, dir_fd=fd)
        elif not stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{shown(path)}: not created: exists and is not a directory")
    except OSError as err:
        raise OutputError(f"{shown(path)}: not created: {err.strerror}") from None
    finally:
        os.close(fd)
    return path


# -- resolution, by descriptors -----------------------------------------------------------
def _others_cannot_change(st: os.stat_result) -> bool:
    """Only you (or root) can add, remove or rename entries of this directory."""
    mode = stat.S_IMODE(st.st_mode)
    return st.st_uid in (os.geteuid(), 0) and (not mode & 0o022 or bool(mode & stat.S_ISVTX))


def _link_problem(link: os.stat_result, parent: os.stat_result) -> str | None:
    if link.st_uid not in (os.geteuid(), 0):
        return f"is a symbolic link owned by uid {link.st_uid} (not you or root): not followed"
    if not _others_cannot_change(parent):
        return ("is a symbolic link in a directory another user can change "
                f"(owner uid {parent.st_uid}, mode {stat.S_IMODE(parent.st_mode):04o}): not followed")
    return None


def _walk(path: str, final_dir: bool = False) -> tuple[int, str, os.stat_result | None]:
    """``(descriptor of the directory, name in it, lstat of the name or None if new)``,
    resolved one component at a time from ``/`` (or the working directory), following
    only trusted links.  The descriptor (O_PATH) is the caller's to close."""
    text = os.path.expanduser(path)
    if not text:
        raise _Refused("is empty")
    if "\0" in text:
        raise _Refused("contains a NUL character")
    try:
        if len(os.fsencode(text)) >= os.pathconf("/", "PC_PATH_MAX"):
            raise _Refused(f"is {len(os.fsencode(text))} bytes long; the longest path "
                           f"allowed is {os.pathconf('/', 'PC_PATH_MAX') - 1}")
    except UnicodeEncodeError:
        raise _Refused("cannot be encoded for the file system") from None
    rest = collections.deque(text.split("/"))
    fd = os.open("/" if text.startswith("/") else ".", _DIR)
    links = 0
    try:
        while True:
            comp = rest.popleft()
            last = not rest
            if comp in ("", ".", ".."):
                if comp == "..":
                    fd = _step(fd, os.open("..", _DIR, dir_fd=fd))
                if last:
                    if final_dir:        # "dir/", "dir/.": the directory itself
                        return fd, ".", os.fstat(fd)
                    raise _Refused("is a directory; give a file name")
                continue
            name_max = os.pathconf(f"/proc/self/fd/{fd}", "PC_NAME_MAX")
            if len(os.fsencode(comp)) > name_max:
                raise _Refused(f"a name on it is {len(os.fsencode(comp))} bytes; this file "
                               f"system allows at most {name_max}")
            try:
                st = os.stat(comp, dir_fd=fd, follow_symlinks=False)
            except FileNotFoundError:
                if last:
                    return fd, comp, None
                raise _Refused(f"directory {comp!r} on the way does not exist") from None
            except OSError as err:
                raise _Refused(f"{comp[:40]!r}: {err.strerror}") from None
            if stat.S_ISLNK(st.st_mode):
                links += 1
                if links > MAX_LINKS:
                    raise _Refused(f"more than {MAX_LINKS} symbolic links on the way")
                problem = _link_problem(st, os.fstat(fd))
                if problem:
                    raise _Refused(f"{comp!r} {problem}")
                target = os.readlink(comp, dir_fd=fd)
                if target.startswith("/"):
                    fd = _step(fd, os.open("/", _DIR))
                rest.extendleft(reversed(target.split("/")))
                continue
            if last:
                return fd, comp, st
            if not stat.S_ISDIR(st.st_mode):
                raise _Refused(f"{comp!r} on the way is not a directory")
            try:
                fd = _step(fd, os.open(comp, _DIR, dir_fd=fd))
            except OSError as err:     # ELOOP: replaced by a link since the stat
                raise _Refused(f"{comp!r}: {err.strerror}") from None
    except BaseException:
        os.close(fd)
        raise


def _step(old: int, new: int) -> int:
    os.close(old)
    return new


def fs_type(fd: int) -> str | None:
    """The mount table's type of the file system holding ``fd`` (None if unknown)."""
    dev = os.fstat(fd).st_dev
    key = f"{os.major(dev)}:{os.minor(dev)}"
    try:
        with open("/proc/self/mountinfo", "rb") as f:
            text = f.read(1 << 20).decode(errors="replace")
    except OSError:
        return None
    found = None
    for line in text.splitlines():
        fields = line.split()
        if len(fields) > 2 and fields[2] == key and "-" in fields:
            found = fields[fields.index("-") + 1]
    return found


def _writable_dir(fd: int) -> None:
    kind = fs_type(fd)
    if kind in PSEUDO_FS:
        raise _Refused(f"is on a {kind} pseudo file system, which holds no files of yours")
    if not os.access(f"/proc/self/fd/{fd}", os.W_OK | os.X_OK, effective_ids=True):
        raise _Refused("is in a directory you cannot write (or on a read-only file system)")


def _target(path: str) -> tuple[int, str, os.stat_result | None]:
    """The checked place of an output file: ``(directory O_PATH descriptor, name, lstat
    of an existing regular file or None)``; _Refused with the reason otherwise."""
    fd, name, st = _walk(path)
    try:
        _writable_dir(fd)
        proc = f"/proc/self/fd/{fd}"
        if st is not None:
            if stat.S_ISDIR(st.st_mode):
                raise _Refused("is a directory; give a file name")
            if not stat.S_ISREG(st.st_mode):
                raise _Refused(f"is {file_kind(st.st_mode)}"
                               ", not a regular file")
            if not os.access(f"{proc}/{name}", os.W_OK, effective_ids=True):
                raise _Refused("exists and is not writable")
            d = os.fstat(fd)
            me = os.geteuid()
            if d.st_mode & stat.S_ISVTX and me not in (0, st.st_uid, d.st_uid):
                raise _Refused(f"is owned by uid {st.st_uid} in a sticky directory: you "
                               "cannot replace it")
        return fd, name, st
    except BaseException:
        os.close(fd)
        raise


# -- writing -----------------------------------------------------------------------------
class AtomicFile:
    """A new temporary file beside ``path``, renamed over it by :meth:`commit`.

    ``file``: the open file (binary, or text in UTF-8); ``temp_path``: a path to the
    temporary file for writers that only take a path (it goes through the checked
    directory's descriptor, not the path).  :meth:`abort` removes it."""

    def __init__(self, path: str, binary: bool = True):
        self.path = path
        try:
            self._dir, self._name, st = _target(path)
        except _Refused as err:
            raise OutputError(f"{shown(path)}: not written: {err}") from None
        except OSError as err:
            raise OutputError(f"{shown(path)}: not written: {err.strerror}") from None
        self._tmp = f".sma-hil-{secrets.token_hex(6)}.tmp"
        try:
            self._fd = os.open(self._tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
                               | os.O_CLOEXEC, 0o666, dir_fd=self._dir)
        except OSError as err:
            os.close(self._dir)
            raise OutputError(f"{shown(path)}: not written: {err.strerror}") from None
        if st is not None:     # the replaced file's permissions (not its owner, no set-id)
            os.fchmod(self._fd, stat.S_IMODE(st.st_mode) & 0o777)
        raw = io.FileIO(os.dup(self._fd), "wb")    # writers may close theirs; ours stays
        raw.name = os.path.abspath(os.path.expanduser(path))   # what a writer may record
        self.file = io.BufferedWriter(raw) if binary else _text(io.BufferedWriter(raw))
        self.temp_path = f"/proc/self/fd/{self._dir}/{self._tmp}"
        self.done = False

    def commit(self) -> None:
        if self.done:
            return
        self.done = True
        try:
            if not self.file.closed:
                self.file.close()
            os.fsync(self._fd)
            os.rename(self._tmp, self._name, src_dir_fd=self._dir, dst_dir_fd=self._dir)
        except OSError as err:
            self._remove()
            raise OutputError(f"{shown(self.path)}: not written: {err.strerror}") from None
        finally:
            os.close(self._fd)
        try:                                # the rename itself on disk: best effort
            d = os.open(f"/proc/self/fd/{self._dir}", os.O_RDONLY | os.O_CLOEXEC)
            try:
                os.fsync(d)
            finally:
                os.close(d)
        except OSError:
            pass
        finally:
            os.close(self._dir)

    def _remove(self) -> None:
        try:
            os.unlink(self._tmp, dir_fd=self._dir)
        except OSError:
            pass

    def abort(self) -> None:
        if self.done:
            return
        self.done = True
        with contextlib.suppress(OSError, ValueError):
            self.file.close()
        self._remove()
        os.close(self._fd)
        os.close(self._dir)


def _text(raw):
    return io.TextIOWrapper(raw, encoding="utf-8", newline="")


@contextlib.contextmanager
def replacing(path: str, binary: bool = False):
    """``with replacing(path) as f: f.write(...)``: the file appears whole at the end,
    or (an exception, a signal) the old one stays."""
    out = AtomicFile(path, binary)
    try:
        yield out.file
    except BaseException:
        out.abort()
        raise
    out.commit()


def savefig(fig, path: str, **kw) -> str:
    """``fig.savefig`` into ``path`` atomically, the format from the suffix."""
    fmt = _suffix(path, "plot").lstrip(".") or "png"
    with replacing(path, binary=True) as f:
        fig.savefig(f, format=fmt, **kw)
    return path
