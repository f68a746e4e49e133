"""rig.implementation = "c-sil" everywhere a rig is started: the pytest plugin (the
examples, as a user runs them), the console, the refusals (lock-step, bus faults), and the
live control channel of the C rig."""
import argparse
import asyncio
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drivers.errors import ConfigError
from hil.bench import benches, config
from hil.testing.plugin import open_bench
from hil.testing.spec import BenchSpec
from hil.measure.runqueue import RunQueueWatch
from tests.helpers.stalls import rearm_on_stall
from tests.test_testing_examples import EXAMPLE_TESTS, SHARED_MACHINE, copy_examples

ROOT = Path(__file__).resolve().parent.parent
BENCH = str(ROOT / "bench_configs" / "virtual_rig.toml")
C_SIL = ["--sma-set", "rig.implementation=c-sil"]


def test_the_examples_pass_with_the_c_rig(pytester):
    """examples/tests unchanged, the plugin told to take the C rig (a plugin option)."""
    copy_examples(pytester)
    r = pytester.runpytest_subprocess("--sma-mode", "realtime", "-p", "no:xdist", *C_SIL,
                                      *SHARED_MACHINE)
    r.assert_outcomes(passed=EXAMPLE_TESTS)


def test_lock_step_refuses_the_c_rig_and_says_why():
    spec = BenchSpec(bench=BENCH, mode="lockstep", overrides=("rig.implementation=c-sil",))
    with pytest.raises(ConfigError, match='mode="realtime"'):
        open_bench(spec)


def test_a_bus_fault_for_the_c_rig_is_exit_2_with_one_line():
    r = subprocess.run([sys.executable, "-m", "hil", "run", BENCH, "--set",
                        "rig.implementation=c-sil", "--fault", "bitflip@0.1+0.05:to_rig"],
                       capture_output=True, text=True, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "bus faults" in lines[0] and "sensor_dropout" in lines[0]


def test_the_c_rig_takes_hardware_faults_on_its_control_channel(tmp_path):
    """The plugin's channel to a running rig (fault / clear / stats), on the C rig: a
    hardware fault goes into the plant; a bus fault is refused with the reason."""
    from hil.runtime.rigproc import RigProcess, RunDir
    with RunDir() as work:
        rig = RigProcess(BENCH, work, 30.0, ["--set", "rig.implementation=c-sil"],
                         silence_exit_s=30.0, control=True)
        try:
            assert rig.died is None, rig.died
            ok, n, start = rig.command("fault heater_stuck_on@0+0.1").split()
            assert ok == "OK" and start == "-1"            # pending: no command applied yet
            assert rig.command(f"clear {n}").startswith(f"OK {n} ")
            refused = rig.command("fault bitflip@0+0.1")
            assert refused.startswith("ERR") and "bus faults" in refused
            stats = json.loads(rig.command("stats")[3:])
            assert stats["rig_ticks"] > 0 and stats["frames_sent"] > 0
        finally:
            rig.stop()
        assert rig.died is None, rig.died


def test_the_console_runs_the_c_rig(tmp_path):
    """The console with the C rig: armed, a set-point typed, reached, quit: held, heaters
    off last, no process left, the rig's live figures shown."""
    pytest.importorskip("textual")
    from hil.console import command
    from tests.test_console import Sniffer, children_of_this_process, until
    sets = ["runner.cpu=-1", "runner.rig_cpu=-1", "rig.implementation=c-sil"]
    bench = benches.resolve("virtual_rig")
    args = argparse.Namespace(set=sets, external_rig=False, record_dir=str(tmp_path))
    session, app = command.build(args, config.load(bench, sets), bench)
    seen = {}

    async def drive():
        async with app.run_test(size=(150, 48)) as pilot:
            await until(pilot, lambda: app.ready or app.start_error, 90, "started")
            assert app.start_error is None, app.start_error
            sniff = Sniffer(session.channel)
            try:
                for attempt in range(1, 4):
                    with RunQueueWatch() as watch:
                        await pilot.press("a")
                        if attempt == 1:
                            await pilot.press("s", "1", "0", "enter")
                        end = time.monotonic() + 20
                        while time.monotonic() < end:
                            a = sniff.angles_since(time.monotonic() - 0.3)
                            if a and all(abs(x - 10) <= 1.0 for x in a):
                                break
                            await pilot.pause(0.1)
                    st = app.snap["controller"]
                    if st["state"] == "RUNNING":
                        break
                    # again only on the machine's evidence (tests/helpers/stalls.py)
                    assert rearm_on_stall("the console's arming (C rig)", attempt, st["fault"],
                                          watch, sets), (attempt, st)
                    await pilot.press("c")
                    await pilot.pause(0.5)
                seen["angles"] = sniff.angles_since(time.monotonic() - 0.3)
                # the C rig's own live line, written once a second: the first one after
                # arming (the flap reaches 10 deg within a second of it)
                end = time.monotonic() + 3.0
                while (app.rig_live or {}).get("state") != "ARMED" and time.monotonic() < end:
                    await pilot.pause(0.1)
                seen["rig"] = app.rig_live
            finally:
                sniff.close()
            await pilot.press("q")
        seen["result"] = app.return_value

    try:
        asyncio.run(drive())
    finally:
        end = session.stop()
    status, lines = command.conclude(session, app, end, seen.get("result"), None, 0.0)
    a = seen["angles"]
    assert a and all(abs(x - 10) <= 1.0 for x in a), (min(a), max(a))
    assert seen["rig"] and seen["rig"].get("state") == "ARMED", seen["rig"]
    assert status == 0 and lines[0].startswith("HELD"), lines
    assert end["final"]["duties"] == [0.0, 0.0]
    assert end["left"] == [] and children_of_this_process() == []
