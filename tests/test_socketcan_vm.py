"""The SocketCAN suite, run inside a throwaway qemu VM with Debian's kernel, reported here
one host test per inner test (docs/socketcan.md).

The VM boots once per session (the ``vm`` fixture) and runs every ``socketcan``-marked
test of ``tests/socketcan/`` and ``tests/test_transport_contract.py`` on the real Linux
CAN stack, vcan0 and can-utils.  An inner failure fails its host test with the inner
message; a VM that cannot be fetched, built or booted fails every test here with the
reason: nothing is skipped.  ``pytest -m "not socketcan"`` leaves all of it out.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:       # vmtest is not an installed package: plain `pytest` works too
    sys.path.insert(0, str(ROOT))
from vmtest import VMError, suite  # noqa: E402

pytestmark = pytest.mark.socketcan

MIN_INNER = 20       # 6 contract cases, 5 closed loop, 10 malformed frames, 1 flood

try:
    INNER = suite.inner_test_ids()
    LISTING_ERROR = None
except VMError as err:
    INNER, LISTING_ERROR = [], str(err)


@pytest.fixture(scope="session")
def vm(request, tmp_path_factory):
    if os.environ.get("SMA_HIL_IN_VM") == "1":
        pytest.fail("tests/test_socketcan_vm.py runs on the host, not inside the VM")
    reporter = request.config.pluginmanager.get_plugin("terminalreporter")

    def log(line):
        if reporter is not None:
            reporter.write_line(f"  {line}")

    log("SocketCAN VM: preparing (first time: Debian packages, ~1 min)")
    try:
        run = suite.run(tmp_path_factory.mktemp("socketcan-vm"), log=log)
    except VMError as err:
        return err
    request.config.stash[suite.SUMMARY_KEY] = run.summary()
    return run


def _vm_ran(vm) -> suite.SuiteRun:
    if isinstance(vm, VMError):
        pytest.fail(f"the SocketCAN VM did not run: {vm}", pytrace=False)
    return vm


def test_the_vm_boots_brings_up_vcan0_and_runs_the_inner_suite(vm):
    assert LISTING_ERROR is None, LISTING_ERROR
    run = _vm_ran(vm)
    assert "vcan0 up" in run.boot.host_marks
    assert run.pytest_rc in (0, 1), f"inner pytest exit {run.pytest_rc}:\n{run.pytest_tail()}"
    assert len(INNER) >= MIN_INNER, INNER
    missing = sorted(set(INNER) - set(run.cases))
    assert not missing, f"no result from the VM for {missing}:\n{run.pytest_tail()}"


@pytest.mark.parametrize("nodeid", INNER)
def test_inside_the_vm(vm, nodeid):
    run = _vm_ran(vm)
    case = run.cases.get(nodeid)
    if case is None:
        pytest.fail(f"no result from the VM (inner pytest exit {run.pytest_rc}); its last "
                    f"lines:\n{run.pytest_tail()}", pytrace=False)
    if case.outcome != "passed":
        pytest.fail(f"{case.outcome} inside the VM ({run.results}):\n{case.message}",
                    pytrace=False)
