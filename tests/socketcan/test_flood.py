"""A ``cangen`` flood of unrelated traffic on vcan0 does not stop the closed loop.

Two cangen processes during the whole run (both nodes' start-up included):

* the flood: random 29-bit IDs, lengths and data every 1 ms (``cangen -e -I r -L r
  -D r -g 1``), frames no node of the protocol uses (its IDs are 11-bit), 4-7x the
  protocol's own 150 frames/s on the VM bench (was 0.5 ms: under host contention, ~17 %
  steal, the emulated guest could not carry that and the loop starved twice in a row);
* background: one unrelated 11-bit ID (0x0A5) every 20 ms.

The bench keeps 29-bit frames out of the nodes' sockets with a kernel filter
(``[bus.kwargs] can_filters``: standard frames only), the configuration for a shared
bus: the flood then costs the guest's kernel, never the loop's Python.  The background
frames do reach both nodes and are rejected there as unknown IDs.  Without the filter the
same flood starves the controller in the VM: see docs/socketcan.md ("Findings").
"""
from __future__ import annotations

import pytest

from ._vcan import Cangen, ClosedLoop, record, workdir, write_bench

pytestmark = pytest.mark.socketcan

FLOOD = ("-e", "-I", "r", "-L", "r", "-D", "r", "-g", "1")
BACKGROUND = ("-I", "0A5", "-L", "8", "-D", "i", "-g", "20")
STANDARD_FRAMES_ONLY = [{"can_id": 0, "can_mask": 0, "extended": False}]


@pytest.fixture(scope="module")
def flooded(vcan, tmp_path_factory) -> ClosedLoop:
    work = workdir(tmp_path_factory, "flood")
    bench = write_bench(work / "bench.toml", vcan,
                        {"bus.kwargs.can_filters": STANDARD_FRAMES_ONLY})
    with Cangen(vcan, *FLOOD), Cangen(vcan, *BACKGROUND):
        return ClosedLoop(vcan, work, bench, capture=False).run()


def test_the_loop_survives_a_cangen_flood_and_still_reaches_the_setpoint(flooded):
    f = flooded.figures()
    c, r, t = flooded.ctl["controller"], flooded.rig, flooded.ctl["tracking"]
    others = f["vcan_frames"] - f["controller_frames_sent"] - f["rig_frames_sent"]
    f.update(flood=f"cangen {' '.join(FLOOD)} + cangen {' '.join(BACKGROUND)}",
             unrelated_frames=others, unrelated_frames_per_s=others / f["wall_s"],
             controller_unknown_ids=c["rx_counts"]["unknown_id"],
             rig_unknown_ids=r["rx_counts"]["unknown_id"])
    record("closed_loop_vcan0_cangen_flood", f)
    background_max = 60 * f["wall_s"]                 # 50/s offered
    # cangen under emulation sends 40-60 % of what it is asked for; 5x the background
    # (300/s) is still twice the protocol's own 150 frames/s
    assert others > 5 * background_max, f"no flood: {others} unrelated frames"
    # the background reached both nodes and was rejected there; the flood never did
    for counts in (c["rx_counts"], r["rx_counts"]):
        assert 0 < counts["unknown_id"] <= background_max, counts
        assert counts["crc"] == counts["wrong_length"] == counts["range"] == 0, counts
    assert c["controller_first_fault"] == "NONE" and r["heater_on_while_not_armed"] == 0
    assert r["command_timeouts"] == 0                 # the controller's shutdown disarms it
    assert t["rise_time_s"] is not None and t["rise_time_s"] < 2.5, flooded.health()
    assert t["steady_state_error_deg"] < 1.0, flooded.health()  # 7 % of the step
    assert c["firmware_steps"] >= 0.8 * flooded.ctl["loop"]["ticks"]
