"""Your own controller drives the rig: the bench starts only the virtual rig
(controller=False) and gives the bus's python-can arguments (``bus_config``) to connect
to it; here the controller is simple_controller.py, a process of its own."""
import json
import math
import subprocess
import sys
from pathlib import Path

CONTROLLER = Path(__file__).with_name("simple_controller.py")
TARGET_DEG = 8.0


def test_an_external_controller_drives_the_rig(sma_bench_factory):
    bench = sma_bench_factory(controller=False, mode="realtime")
    proc = subprocess.Popen([sys.executable, str(CONTROLLER), json.dumps(bench.bus_config),
                             bench.dbc_path, str(TARGET_DEG)])
    try:
        bench.wait_for("RigStatus.rig_state", "ARMED", timeout_s=10.0)
        bench.wait_for("EncoderReport.angle", lambda a: a > math.radians(TARGET_DEG / 2),
                       timeout_s=2.0)
        assert bench.rig_fault() == "NONE"
        assert bench.signal("RigStatus.rejected_cmds") == 0     # every frame passed E2E
    finally:
        proc.terminate()
        proc.wait(10)
