"""sma-hil latency's C echo (hil/benchmarks/c_echo.py), beside the raw python-can echo, and the
bridge's blocks against the C rig."""
import json
import subprocess
import sys

from hil.benchmarks import c_echo

BENCH = "bench_configs/virtual_rig.toml"


def test_latency_measures_the_c_echo_and_the_bridge_on_the_c_rig(tmp_path):
    out = tmp_path / "lat.json"
    r = subprocess.run([sys.executable, "-m", "hil", "latency", BENCH, "--seconds", "1",
                        "--blocks", "2", "--set", "rig.implementation=c-sil", "--json", str(out)],
                       capture_output=True, text=True, timeout=300)
    d = json.loads(out.read_text())
    assert r.returncode == (0 if d["verdict"]["held"] else 1), r.stderr[-500:]
    assert r.stdout.splitlines()[0] == d["verdict"]["headline"]
    c = d["c_echo_round_trip_us"]
    # three C echo blocks of 1/3 s each, beside the raw echo's: 1000 round trips expected
    assert c["count"] >= 0.9 * 1000 and 0 < c["p50_us"] < c["p99_us"], c
    assert len(d["c_echo_blocks_us"]) == len(d["raw_echo_blocks_us"]) == 3
    assert d["round_trip_ratio_p50_vs_c_echo"] == d["bridge_round_trip_us"]["p50_us"] / c["p50_us"]
    assert d["bridge_round_trip_us"]["count"] > 0            # measured by the C rig's firmware
    assert d["rig"]["rig_first_fault"] == "NONE", d["rig"]
    assert any(ln.startswith("c echo    round trip") for ln in r.stdout.splitlines())
    assert "against the C echo: round trip p50" in r.stdout


def test_without_a_compiler_the_c_echo_says_why_it_did_not_run(monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    exe, note = c_echo.binary_or_why()
    assert exe is None and note.startswith("not run: ") and "C compiler" in note
