"""Fixtures of the SocketCAN tests, and how they keep out of the way on a host without CAN.

Where the kernel has SocketCAN and ``vcan0`` (inside the VM, or your own Linux machine
with vcan0 up) everything here runs directly.  Where it has not (CI), the files of this
directory are not collected and the ``socketcan``-marked cases of the other test files
(the transport contract's ``[socketcan]`` cases) are deselected: ``tests/test_socketcan_vm.py``
runs all of them inside the VM and reports each one as a host test, so nothing is
reported as skipped.  ``SMA_HIL_VM_COLLECT=1`` collects them anyway: vmtest lists the
inner tests on the host that way.

The hook below sees every collected item, not only this directory's: pytest calls
``pytest_collection_modifyitems`` of every conftest it has loaded.
"""
from __future__ import annotations

import os
import sys

import pytest

from conftest import SOCKETCAN_CHANNEL, socketcan_skip_reason   # tests/conftest.py

COLLECT_ENV = "SMA_HIL_VM_COLLECT"
HOST_ENTRY = "test_socketcan_vm.py"

NATIVE = socketcan_skip_reason() is None
LISTING = os.environ.get(COLLECT_ENV) == "1"
if not (NATIVE or LISTING):
    collect_ignore_glob = ["test_*.py"]


def pytest_collection_modifyitems(config, items):
    if NATIVE or LISTING:
        return
    drop = [i for i in items if i.get_closest_marker("socketcan") and i.path.name != HOST_ENTRY]
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = [i for i in items if i not in drop]


def pytest_terminal_summary(terminalreporter):
    """The VM's figures at the end of a host run that booted it."""
    suite = sys.modules.get("vmtest.suite")      # imported by tests/test_socketcan_vm.py
    text = suite and terminalreporter.config.stash.get(suite.SUMMARY_KEY, None)
    if text:
        terminalreporter.write_sep("-", "SocketCAN VM")
        terminalreporter.write_line(text)


@pytest.fixture(scope="session")
def vcan() -> str:
    """The SocketCAN interface; a failure, not a skip: these tests are only collected
    where it exists."""
    reason = socketcan_skip_reason()
    if reason:
        pytest.fail(reason)
    return SOCKETCAN_CHANNEL
