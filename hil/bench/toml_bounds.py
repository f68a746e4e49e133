"""TOML from users, read within bounds: whatever a file or a ``--set`` holds, the answer
is a table or one ConfigError line, in bounded time and memory.

- a file is read only if it is a regular file (a FIFO would block forever, ``/dev/zero``
  never end), opened without blocking, at most ``MAX_FILE_BYTES``;
- arrays and inline tables nest at most ``MAX_DEPTH`` deep: ``tomllib`` parses them by
  recursion, and a value nested a few hundred deep ends in a RecursionError.  The
  nesting is counted before parsing, by a scan that skips strings and comments;
- the parsed document, tables made by dotted keys included, nests at most ``MAX_DEPTH``
  deep too (measured without recursion).

A bench file is about 6 kB and nests 4 deep (``[[faults]]``, ``scenario.disturbance``).
"""
from __future__ import annotations

import os
import re
import stat
import tomllib

from drivers.errors import ConfigError

MAX_FILE_BYTES = 1 << 20
MAX_VALUE_BYTES = 1 << 16     # one --set value
MAX_DEPTH = 32
# what the scan must see: a bracket, a comment, or the start of a string
_NEXT = re.compile(r"[\[\]{}#\"']")
_STRINGS = (
    ('"""', re.compile(r'"""(?:[^\\]|\\.)*?"{3,5}', re.S)),
    ("'''", re.compile(r"'''.*?'{3,5}", re.S)),
    ('"', re.compile(r'"(?:[^"\\\n]|\\.)*"')),
    ("'", re.compile(r"'[^'\n]*'")),
)
_KINDS = {stat.S_IFIFO: "a FIFO (named pipe)", stat.S_IFCHR: "a character device",
          stat.S_IFBLK: "a block device", stat.S_IFSOCK: "a socket",
          stat.S_IFDIR: "a directory"}


def file_kind(mode: int) -> str:
    """What a file that is not a regular one is, for a message ("a FIFO (named pipe)")."""
    return _KINDS.get(stat.S_IFMT(mode), "not a regular file")


class TooDeep(ConfigError):
    """Nested deeper than MAX_DEPTH (a ConfigError: exit status 2)."""


def read_text(path: str, limit: int = MAX_FILE_BYTES) -> str:
    """A regular file's text (UTF-8), at most ``limit`` bytes; ConfigError otherwise."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise ConfigError(path, "(file)", "no such file") from None
    except OSError as err:
        raise ConfigError(path, "(file)", f"cannot read: {err.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            what = file_kind(st.st_mode)
            raise ConfigError(path, "(file)", f"is {what}; a TOML file must be a regular file")
        if st.st_size > limit:
            raise ConfigError(path, "(file)", f"is {st.st_size} bytes; at most {limit} allowed")
        data = os.read(fd, limit + 1)
        if len(data) > limit:            # grew while being read
            raise ConfigError(path, "(file)", f"is over {limit} bytes; at most {limit} allowed")
    except OSError as err:
        raise ConfigError(path, "(file)", f"cannot read: {err.strerror}") from None
    finally:
        os.close(fd)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(path, "(file)", f"cannot read: not UTF-8 text ({err.reason} at "
                          f"byte {err.start})") from None


def nesting(text: str, limit: int = MAX_DEPTH) -> int | None:
    """Where arrays and inline tables first nest deeper than ``limit`` (the line, from
    1), or None.  Brackets inside strings and comments do not count."""
    depth, i, n = 0, 0, len(text)
    while True:
        m = _NEXT.search(text, i)
        if m is None:
            return None
        i, c = m.start(), m.group()
        if c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        if c in "\"'":
            for opener, pattern in _STRINGS:
                if text.startswith(opener, i):
                    s = pattern.match(text, i)
                    i = n if s is None else s.end()     # unterminated: tomllib says so
                    break
            continue
        if c in "[{":
            depth += 1
            if depth > limit:
                return text.count("\n", 0, i) + 1
        else:
            depth = max(0, depth - 1)
        i += 1


def depth_of(obj) -> int:
    """How deep lists and dicts nest in ``obj`` (a scalar: 0), without recursion."""
    deepest, todo = 0, [(obj, 0)]
    while todo:
        x, d = todo.pop()
        if isinstance(x, dict):
            todo.extend((v, d + 1) for v in x.values())
        elif isinstance(x, list):
            todo.extend((v, d + 1) for v in x)
        else:
            deepest = max(deepest, d)
            continue
        deepest = max(deepest, d + 1)
        if deepest > MAX_DEPTH + 1:
            break
    return deepest


def loads(text: str, where: str, key: str = "(syntax)") -> dict:
    """``tomllib.loads`` within the bounds; ConfigError(where, key, ...) otherwise."""
    line = nesting(text)
    if line is not None:
        raise TooDeep(where, key, f"arrays or inline tables nested more than {MAX_DEPTH} "
                      f"deep (line {line})")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(where, key, f"not valid TOML: {err}") from None
    if depth_of(raw) > MAX_DEPTH:
        raise TooDeep(where, key, f"tables and arrays nested more than {MAX_DEPTH} deep")
    return raw


def load_file(path, limit: int = MAX_FILE_BYTES) -> dict:
    """A TOML file within the bounds (:func:`read_text`, :func:`loads`)."""
    return loads(read_text(str(path), limit), str(path))
