"""The plugin as a user meets it: a test file in a directory outside the repository,
run by pytest in a process of its own, with only the installed package (pytester).
Oracles: pytest's own outcomes, its JUnit XML, and the files it names."""
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from hil.app.fault_process import DRIFT_SETTINGS

ROOT = Path(__file__).resolve().parent.parent
# this shared machine's stalls would latch the default 20 ms timeouts (docs/realtime.md)
SHARED_MACHINE = [a for o in DRIFT_SETTINGS for a in ("--sma-set", o)]

USER_TESTS = """
import math

def test_reaches_the_setpoint(sma_bench):
    target = math.radians(sma_bench.config.scenario.setpoint_deg)
    sma_bench.wait_for("ControllerStatus.state", "RUNNING", timeout_s=10)
    sma_bench.wait_for("EncoderReport.angle", lambda a: abs(a - target) < math.radians(1),
                       timeout_s=1)
    assert sma_bench.rig_state() == "ARMED"

def test_wrong_expectation_in_an_assert(sma_bench):
    sma_bench.wait_for("ControllerStatus.state", "RUNNING", timeout_s=10)
    sma_bench.run_for(0.3)
    assert sma_bench.signal("EncoderReport.angle") > math.radians(30)

def test_wrong_expectation_in_a_wait(sma_bench):
    sma_bench.wait_for("ControllerStatus.state", "RUNNING", timeout_s=10)
    sma_bench.wait_for("RigStatus.temp_pos", lambda k: k > 200.0, timeout_s=0.3)
"""


def test_a_users_test_file_passes_and_a_wrong_expectation_shows_the_history(pytester):
    assert ROOT not in pytester.path.parents
    pytester.makepyfile(test_user=USER_TESTS)
    r = pytester.runpytest_subprocess("--junitxml=junit.xml", *SHARED_MACHINE)
    r.assert_outcomes(passed=1, failed=2)
    out = r.stdout.str()
    # the plain assert: the report's section carries what the test read
    r.stdout.fnmatch_lines(["*sma_bench: signals the test used*",
                            "*EncoderReport.angle [[]rad[]]: * values held*last 10: *",
                            "*ControllerStatus.state: * changes: ARMED * -> RUNNING *"])
    # the wait: its own message shows the signal's history
    r.stdout.fnmatch_lines(["*AssertionError: sma_bench: RigStatus.temp_pos never satisfied "
                            "*lambda k: k > 200.0* within 0.3 s*",
                            "*RigStatus.temp_pos [[]K above ambient[]]: * values held*max *; last 10: *"])
    assert "Traceback" not in out
    cases = {c.get("name"): c for c in ET.parse(pytester.path / "junit.xml").iter("testcase")}
    assert cases["test_reaches_the_setpoint"].find("properties") is None
    for name in ("test_wrong_expectation_in_an_assert", "test_wrong_expectation_in_a_wait"):
        props = {p.get("name"): p.get("value") for p in cases[name].iter("property")}
        plot, trace = Path(props["sma_bench_plot"]), Path(props["sma_bench_trace"])
        assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        lines = trace.read_text().splitlines()          # candump: (time) channel ID#DATA
        assert sum(" 110#" in ln for ln in lines) > 300 and any(" 120#" in ln for ln in lines)


def test_the_plugin_is_registered_and_cheap_to_load(pytester):
    r = pytester.runpytest_subprocess("--help")
    r.stdout.fnmatch_lines(["*--sma-bench=NAME|FILE*", "*--sma-mode=realtime|lockstep*",
                            "*sma_bench (string)*"])
    heavy = subprocess.run(
        [sys.executable, "-c", "import sys, hil.testing.plugin; print(sorted(m for m in "
         "('numpy', 'numba', 'can', 'cantools', 'matplotlib', 'hil.bench') if m in sys.modules))"],
        capture_output=True, text=True, check=True).stdout.strip()
    assert heavy == "[]"


def test_ini_keys_the_marker_and_the_factory(pytester):
    bench = (ROOT / "bench_configs" / "virtual_rig.toml").read_text()
    (pytester.path / "benches").mkdir()
    (pytester.path / "benches" / "mine.toml").write_text(bench)
    pytester.makeini("[pytest]\nsma_mode = lockstep\nsma_bench = benches/mine.toml\n"
                     "sma_set =\n    scenario.setpoint_deg=10.0\n")
    pytester.makepyfile(test_opts="""
import pytest

def test_ini(sma_bench):
    assert sma_bench.mode == "lockstep" and sma_bench.bench_path.endswith("mine.toml")
    assert sma_bench.config.scenario.setpoint_deg == 10.0

@pytest.mark.sma_bench(controller=False, overrides={"scenario.setpoint_deg": 5.0})
def test_marker(sma_bench):
    assert not sma_bench.controller and sma_bench.config.scenario.setpoint_deg == 5.0

def test_factory(sma_bench_factory):
    a = sma_bench_factory()
    b = sma_bench_factory("virtual_rig", overrides=["scenario.setpoint_deg=3.0"], trace=False)
    assert a.bus_config["channel"] != b.bus_config["channel"]
    assert b.config.scenario.setpoint_deg == 3.0 and b.trace_path is None
    b.run_for(0.01)
    assert a.time() == 0.0 and b.time() > 0.0            # each on its own simulated time
""")
    r = pytester.runpytest_subprocess()
    r.assert_outcomes(passed=3)


def test_bad_options_are_one_line_errors(pytester):
    pytester.makepyfile(test_x="def test_x(sma_bench):\n    pass\n")
    r = pytester.runpytest_subprocess("--sma-bench", "no_such_bench")
    r.assert_outcomes(errors=1)
    r.stdout.fnmatch_lines(["*sma_bench: configuration error: no_such_bench: (file): no such "
                            "file, and not a packaged bench; packaged: *virtual_rig*"])
    out = r.stdout.str()
    assert "Traceback" not in out and "raise " not in out and "During handling" not in out
    r = pytester.runpytest_subprocess("--sma-mode", "fast")
    r.assert_outcomes(errors=1)
    r.stdout.fnmatch_lines(["*sma_bench: configuration error: sma_bench: mode: 'fast'; "
                            "allowed: realtime, lockstep*"])
    r = pytester.runpytest_subprocess("--sma-set", "rig.rate_Hz=-1", "--sma-mode", "lockstep")
    r.assert_outcomes(errors=1)
    r.stdout.fnmatch_lines(["*configuration error: *--set rig.rate_Hz=-1: rig.rate_Hz: -1 out "
                            "of range*"])
