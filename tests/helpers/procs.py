"""Processes as /proc shows them, for tests that check what a command leaves behind."""
from __future__ import annotations

from pathlib import Path


def _stat(pid) -> list[str]:
    """The fields after the command name: state, ppid, pgrp, ..."""
    return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()


def running(pid: int) -> bool:
    """Alive and not a zombie (a killed parent's children are reaped by whoever adopts
    them, maybe late)."""
    try:
        return _stat(pid)[0] != "Z"
    except (OSError, IndexError):
        return False


def children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (zombies too)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int(_stat(d.name)[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


def tree(pid: int) -> list[int]:
    """``pid`` and its descendants."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children(p))
    return out


def live_in_group(pgid: int) -> list[int]:
    """Processes of the group that are not zombies (an exited child reparented to init
    stays a zombie until init reaps it: gone, though still listed)."""
    live = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = _stat(d.name)
            except (OSError, IndexError):
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":
                live.append(int(d.name))
    return live
