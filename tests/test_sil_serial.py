"""The closed loop against the C rig over serial: a pty pair joined like a null-modem cable
(tests/helpers/pty_link.py), the bridge on one end (sma_serial), the C firmware's serial
link on the other (COBS + CRC-16, src/serial_frame.c)."""
import json
import signal
import subprocess
import sys

from tests.helpers.pty_link import PtyLink

BENCH = "bench_configs/virtual_rig.toml"


def _on(path):
    return ["--set", 'bus.interface="sma_serial"', "--set", f'bus.channel="{path}"']


def test_the_closed_loop_over_a_pty_pair_against_the_c_rig(tmp_path):
    link = PtyLink()
    ctl_end, rig_end = link.paths
    rig = subprocess.Popen([sys.executable, "-m", "hil", "rig", BENCH, "--set",
                            "rig.implementation=c-sil", *_on(rig_end), "--json",
                            str(tmp_path / "rig.json"), "--duration", "60", "--quiet"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert rig.stdout.readline().startswith("READY"), rig.stderr.read()
        run = subprocess.run([sys.executable, "-m", "hil", "run", BENCH, "--external-rig",
                              *_on(ctl_end), "--quiet", "--json", str(tmp_path / "ctl.json")],
                             capture_output=True, text=True, timeout=120)
        rig.send_signal(signal.SIGTERM)
        assert rig.wait(30) == 128 + signal.SIGTERM, rig.stderr.read()
    finally:
        if rig.poll() is None:
            rig.kill()
            rig.wait()
        link.close()
    c, r = json.loads((tmp_path / "ctl.json").read_text()), json.loads((tmp_path / "rig.json").read_text())
    assert run.returncode == 0, run.stdout + run.stderr
    assert c["controller"]["controller_first_fault"] == "NONE"
    assert c["controller"]["frames_rejected"] == 0 and r["frames_rejected"] == 0
    assert r["rig_implementation"] == "c-sil" and r["rig_first_fault"] == "NONE"
    # every command the controller sent reached the firmware, deframed from the bytes
    assert r["frames_received"] == c["controller"]["frames_sent"]
    assert r["commands_applied"] >= 0.9 * c["controller"]["firmware_steps"]
    assert r["latency_us"]["count"] >= 0.9 * c["controller"]["firmware_steps"]
