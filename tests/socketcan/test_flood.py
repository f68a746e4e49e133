"""A ``cangen`` flood of unrelated traffic on vcan0 does not stop the closed loop.

The flood: random 29-bit IDs, lengths and data (``cangen -e -I r -L r -D r``) every
``GAP_MS``: frames no node of the protocol uses (it has 11-bit IDs only), so each one
reaches both processes' sockets and is rejected as an unknown ID in Python.  The run is
the same as test_closed_loop's; its figures (overruns, latency, missed reports) are
reported next to the quiet run's.
"""
from __future__ import annotations

import pytest

from ._vcan import Cangen, ClosedLoop, record, workdir, write_bench

pytestmark = pytest.mark.socketcan

GAP_MS = "2"            # ~500 frames/s offered: about 6 % of a 1 Mbit/s bus


@pytest.fixture(scope="module")
def flooded(vcan, tmp_path_factory) -> ClosedLoop:
    work = workdir(tmp_path_factory, "flood")
    bench = write_bench(work / "bench.toml", vcan)
    with Cangen(vcan, "-e", "-I", "r", "-L", "r", "-D", "r", "-g", GAP_MS) as flood:
        loop = ClosedLoop(vcan, work, bench, capture=False).run()
    loop.flood_cmd = " ".join(flood.cmd[1:])
    return loop


def test_the_loop_survives_a_cangen_flood_and_still_reaches_the_setpoint(flooded):
    f = flooded.figures()
    protocol = f["controller_frames_sent"] + f["rig_frames_sent"]
    f.update(flood=f"cangen {flooded.flood_cmd}", flood_frames=f["vcan_frames"] - protocol,
             flood_frames_per_s=(f["vcan_frames"] - protocol) / f["wall_s"])
    record("closed_loop_vcan0_cangen_flood", f)
    c, r, t = flooded.ctl["controller"], flooded.rig, flooded.ctl["tracking"]
    assert f["flood_frames"] > 0
    # the flood reached both nodes and was rejected there, nothing else was
    assert c["rx_counts"]["unknown_id"] > 0 and r["rx_counts"]["unknown_id"] > 0
    for counts in (c["rx_counts"], r["rx_counts"]):
        assert counts["crc"] == counts["wrong_length"] == counts["range"] == 0, counts
    assert c["controller_fault"] == 0 and r["heater_on_while_not_armed"] == 0
    assert r["command_timeouts"] <= 1                 # only the one after the run
    assert t["response_time_s"] is not None and t["response_time_s"] < 1.5, t
    assert t["steady_state_error_deg"] < 0.5, t
    assert c["firmware_steps"] >= 0.5 * flooded.ctl["loop"]["ticks"]
