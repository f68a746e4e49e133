"""examples/tests, what a user writes, run as a user runs them (pytester: a directory
outside the repository, pytest in a process of its own) in both modes; and the three
benches of test_benches_in_parallel.py on two pytest-xdist workers at once."""
import shutil
from pathlib import Path

import pytest

from hil.app.fault_process import DRIFT_SETTINGS
from hil.measure.runqueue import RunQueueWatch
from tests.helpers.stalls import ATTEMPTS, Stall, again, trace_stall

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples" / "tests"
# this shared machine's stalls would latch the default 20 ms timeouts (docs/realtime.md);
# the examples bound their detection times by whatever the bench configures
SHARED_MACHINE = [a for o in DRIFT_SETTINGS for a in ("--sma-set", o)]
EXAMPLE_TESTS = 4 + 3                     # four files of one test, three parametrized


def copy_examples(pytester) -> None:
    for f in EXAMPLES.glob("*.py"):
        shutil.copy(f, pytester.path / f.name)


# the examples that bound a figure of the run (not a detection time the bench configures):
# in real time, a stall of this machine moves that figure (0.66 deg steady-state error
# once in CI, against 0.04-0.05 deg in six runs on a quiet machine)
FIGURE_TESTS = {"test_setpoint.py::test_flap_reaches_the_setpoint"}


def stalled_figures(r, attempt_dir) -> Stall | None:
    """Why a real-time run's failures read as this machine's stall: every failed test is
    one of FIGURE_TESTS and its bench's trace shows a stall; None otherwise."""
    failed = {line.split()[1] for line in r.outlines if line.startswith("FAILED ")}
    if not failed or not failed <= FIGURE_TESTS:
        return None
    whys, names = [], []
    for test in failed:
        name = test.split("::")[1][:30]          # pytest cuts a tmp_path's name there
        traces = sorted(attempt_dir.glob(f"{name}*/sma_bench-*.log"))
        why = next((w for w in map(trace_stall, traces) if w), None)
        if why is None:
            return None
        whys.append(why)
        names.append(f"{test}: ")
    return Stall.all_of(whys, names)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_examples_pass(pytester, mode):
    copy_examples(pytester)
    for attempt in range(1, ATTEMPTS + 1):
        basetemp = pytester.path / f"attempt-{attempt}"
        with RunQueueWatch() as watch:
            r = pytester.runpytest_subprocess("--sma-mode", mode, "-p", "no:xdist",
                                              f"--basetemp={basetemp}",
                                              *(SHARED_MACHINE if mode == "realtime" else ()))
        if r.ret == 0 or mode != "realtime":
            break
        why = stalled_figures(r, basetemp)
        if why is None or not again(f"the examples in {mode}", attempt, why, watch):
            break
    r.assert_outcomes(passed=EXAMPLE_TESTS)


def test_three_benches_in_parallel_do_not_disturb_each_other(pytester):
    copy_examples(pytester)
    r = pytester.runpytest_subprocess("-n", "2", "-v", "test_benches_in_parallel.py",
                                      *SHARED_MACHINE)
    r.assert_outcomes(passed=3)
    r.stdout.fnmatch_lines_random(["*[[]gw0[]]*PASSED*", "*[[]gw1[]]*PASSED*"])   # both workers
    # each bench's trace names the channel it was on (candump: "(time) channel ID#data")
    traces = {t.resolve() for t in pytester.path.glob("runpytest-*/**/sma_bench-1.log")}
    channels = {t.read_text().split("\n", 1)[0].split()[1] for t in traces}
    assert len(traces) == 3 and len(channels) == 3           # a channel of its own each


def test_a_figures_failure_reads_as_a_stall_only_with_one_in_that_tests_trace(tmp_path):
    from tests.helpers.stalls import candump

    class R:
        def __init__(self, *failed):
            self.outlines = ["x", *(f"FAILED {t} - assert 0.658 <= 0.5" for t in failed)]
    run = tmp_path / "test_flap_reaches_the_setpoint0"      # its tmp_path
    run.mkdir()
    setpoint = "test_setpoint.py::test_flap_reaches_the_setpoint"
    candump(run / "sma_bench-1.log")
    assert stalled_figures(R(setpoint), tmp_path) is None               # no stall: its failure
    candump(run / "sma_bench-1.log", gap_at=10, gap_s=0.02)
    assert "ms gap" in str(stalled_figures(R(setpoint), tmp_path))
    assert stalled_figures(R(setpoint, "test_sensor_dropout.py::test_x"), tmp_path) is None
    assert stalled_figures(R(), tmp_path) is None
