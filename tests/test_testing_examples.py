"""examples/tests, what a user writes, run as a user runs them (pytester: a directory
outside the repository, pytest in a process of its own) in both modes; and the three
benches of test_benches_in_parallel.py on two pytest-xdist workers at once."""
import shutil
from pathlib import Path

import pytest

from hil.app.fault_process import DRIFT_SETTINGS

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples" / "tests"
# this shared machine's stalls would latch the default 20 ms timeouts (docs/realtime.md);
# the examples bound their detection times by whatever the bench configures
SHARED_MACHINE = [a for o in DRIFT_SETTINGS for a in ("--sma-set", o)]
EXAMPLE_TESTS = 4 + 3                     # four files of one test, three parametrized


def copy_examples(pytester) -> None:
    for f in EXAMPLES.glob("*.py"):
        shutil.copy(f, pytester.path / f.name)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_examples_pass(pytester, mode):
    copy_examples(pytester)
    r = pytester.runpytest_subprocess("--sma-mode", mode, "-p", "no:xdist",
                                      *(SHARED_MACHINE if mode == "realtime" else ()))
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
