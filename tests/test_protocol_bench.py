"""The benchmark command runs, in bounded time, and reports both comparisons."""
from __future__ import annotations

import argparse
import json
import time

from hil.benchmarks import protocol as bench_protocol


def test_bench_reports_codec_and_round_trip_side_by_side(tmp_path, capsys):
    out = tmp_path / "bench.json"
    parser = argparse.ArgumentParser()
    bench_protocol.add_arguments(parser)
    args = parser.parse_args(["--seconds", "0.6", "--frames", "32", "--repeats", "2",
                              "--json", str(out)])
    t0 = time.monotonic()
    assert bench_protocol.run(args) == 0
    assert time.monotonic() - t0 < 30
    result = json.loads(out.read_text())
    assert set(result["codec"]) == {"EncoderReport", "HeaterCommand", "RigStatus",
                                    "ControllerStatus", "Reference", "OperatorCommand"}
    for row in result["codec"].values():
        # A regression guard, not the 5x claim: CI machines are noisy.
        assert row["encode_speedup"] > 2 and row["decode_speedup"] > 2
    rt = result["roundtrip"]
    for path in ("raw", "codec"):
        assert rt[path]["count"] > 100 and 0 < rt[path]["p50_us"] <= rt[path]["p99_us"]
    text = capsys.readouterr().out
    assert "raw python-can echo" in text and "codec + E2E both sides" in text
