"""apply_realtime / restore: every path by monkeypatching, so the test process itself is
never put under SCHED_FIFO; the real system calls run once, in a child process."""
from __future__ import annotations

import errno
import gc
import json
import os
import subprocess
import sys

import pytest

from hil.runtime import rtsetup
from hil.runtime.rtsetup import apply_realtime, realtime, restore


@pytest.fixture(autouse=True)
def _process_state_untouched():
    policy, aff, gc_on = os.sched_getscheduler(0), os.sched_getaffinity(0), gc.isenabled()
    yield
    gc.enable() if gc_on else None
    assert os.sched_getscheduler(0) == policy and os.sched_getaffinity(0) == aff
    assert gc.isenabled() == gc_on


@pytest.fixture
def fake_os(monkeypatch):
    """Record the calls instead of making them; the caller may make some fail."""
    calls = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda pid, pol, p: calls.append(("sched", pol, p.sched_priority)))
    monkeypatch.setattr(os, "sched_setaffinity", lambda pid, cpus: calls.append(("aff", set(cpus))))
    monkeypatch.setattr(rtsetup, "_mlockall", lambda: calls.append(("mlock",)))
    monkeypatch.setattr(rtsetup, "_munlockall", lambda: calls.append(("munlock",)))
    monkeypatch.setattr(rtsetup, "release_jit_compiler", lambda: calls.append(("release",)) or 0.0)
    monkeypatch.setattr(gc, "collect", lambda *a: calls.append(("collect",)) or 0)
    return calls


def fail(exc):
    def f(*_a):
        raise exc
    return f


def test_everything_granted_then_restored_in_reverse(fake_os):
    prev_policy = os.sched_getscheduler(0)
    prev_prio = os.sched_getparam(0).sched_priority
    prev_aff = os.sched_getaffinity(0)
    rep = apply_realtime(priority=80, cpu=0)
    assert (rep.sched_fifo, rep.priority, rep.affinity, rep.mlock, rep.gc_disabled) == (True, 80, (0,), True, True)
    assert rep.notes == () and not gc.isenabled()
    assert rep.describe() == "realtime: SCHED_FIFO 80, pinned to CPU 0, mlockall, GC off"
    # the slow steps (~45 ms with numba loaded) before the priority is raised: under
    # SCHED_FIFO they would hold a CPU from every other bench's loop
    assert fake_os == [("release",), ("mlock",), ("collect",), ("aff", {0}),
                       ("sched", os.SCHED_FIFO, 80)]
    restore(rep)
    assert gc.isenabled()
    assert fake_os[5:] == [("munlock",), ("aff", prev_aff), ("sched", prev_policy, prev_prio)]
    restore(rep)  # idempotent
    assert len(fake_os) == 8


def test_each_refusal_falls_back_alone_and_is_explained(fake_os, monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", fail(PermissionError(errno.EPERM, "Operation not permitted")))
    monkeypatch.setattr(os, "sched_setaffinity", fail(OSError(errno.EINVAL, "Invalid argument")))
    monkeypatch.setattr(rtsetup, "_mlockall", fail(OSError(errno.ENOMEM, "Cannot allocate memory")))
    rep = apply_realtime(priority=80, cpu=7)
    assert (rep.sched_fifo, rep.priority, rep.affinity, rep.mlock) == (False, None, None, False)
    assert rep.gc_disabled  # needs no privilege
    assert rep.notes == ("mlockall refused: Cannot allocate memory",      # in the order tried
                         "affinity to CPU 7 refused: Invalid argument",
                         "SCHED_FIFO refused: Operation not permitted")
    assert rep.describe().startswith("realtime: SCHED_OTHER, not pinned, memory not locked, GC off (mlockall refused")
    restore(rep)
    assert [c for c in fake_os if c[0] not in ("release", "collect")] == [] and gc.isenabled()  # nothing was applied, so nothing to undo


def test_partial_grant_undoes_only_what_took(fake_os, monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", fail(PermissionError(errno.EPERM, "Operation not permitted")))
    with realtime(priority=50, cpu=0, lock_memory=True, disable_gc=False) as rep:
        assert (rep.sched_fifo, rep.affinity, rep.mlock, rep.gc_disabled) == (False, (0,), True, False)
    assert [c[0] for c in fake_os] == ["release", "mlock", "aff", "munlock", "aff"]


def test_nothing_requested_touches_nothing(fake_os):
    rep = apply_realtime(priority=None, cpu=None, lock_memory=False, disable_gc=False)
    assert rep.describe() == "realtime: SCHED_OTHER, not pinned, memory not locked, GC on"
    restore(rep)
    assert fake_os == []


def test_context_manager_restores_on_error(fake_os):
    with pytest.raises(KeyError):
        with realtime(priority=80):
            raise KeyError("boom")
    assert fake_os[-1][0] == "sched" and gc.isenabled()


def test_restore_failure_is_logged_not_raised(fake_os, monkeypatch, caplog):
    rep = apply_realtime(priority=80, lock_memory=False, disable_gc=False)
    monkeypatch.setattr(os, "sched_setscheduler", fail(PermissionError(errno.EPERM, "nope")))
    restore(rep)
    assert "restore scheduler failed" in caplog.text


def test_bad_priority_is_a_value_error():
    with pytest.raises(ValueError, match="1..99"):
        apply_realtime(priority=0)


CHILD = """
import json, os
from hil.runtime.rtsetup import apply_realtime, restore
cpu = min(os.sched_getaffinity(0))
rep = apply_realtime(priority=80, cpu=cpu)
during = os.sched_getscheduler(0)
restore(rep)
print(json.dumps({"fifo": rep.sched_fifo, "mlock": rep.mlock, "notes": rep.notes,
                  "during": during, "after": os.sched_getscheduler(0), "FIFO": os.SCHED_FIFO}))
"""


def test_real_system_calls_in_a_child_process():
    # Privileged or not, whatever was reported must match the kernel's view, and
    # restore must leave the child back on its original policy.
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=30, check=True)
    r = json.loads(out.stdout)
    assert (r["during"] == r["FIFO"]) == r["fifo"]
    assert r["after"] == os.sched_getscheduler(0)
    assert r["fifo"] or any("SCHED_FIFO" in n for n in r["notes"])
    assert r["mlock"] or any("mlockall" in n for n in r["notes"])


RELEASE_CHILD = """
import json, numpy as np
from numba import njit
from hil.runtime.rtsetup import release_jit_compiler

@njit
def f(x):
    return x * 2.0 + 1.0

before = f(np.arange(3.0)).tolist()
mb = release_jit_compiler()

@njit
def g(x):                       # a compile after the release: LLVM pages come back
    return x - 1.0

print(json.dumps({"mb": mb, "f": f(np.arange(3.0)).tolist(), "before": before, "g": g(5.0)}))
"""


def test_releasing_the_jit_compiler_keeps_compiled_and_new_code_working():
    """MADV_DONTNEED on the compiler's text pages: compiled functions still run, and a
    later compile still works (the pages are read back from the library file)."""
    r = subprocess.run([sys.executable, "-c", RELEASE_CHILD], capture_output=True, text=True,
                       timeout=120, env={**os.environ, "NUMBA_CACHE_DIR": "/tmp/sma-hil-test-numba"})
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["f"] == out["before"] == [1.0, 3.0, 5.0] and out["g"] == 4.0
    assert out["mb"] > 10.0         # the library's code was resident, and is no longer
