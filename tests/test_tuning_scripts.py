"""The tuning, step-check and claims-map scripts: they run, decide, and repeat
themselves for a seed (tiny budgets here; the real runs are in docs/model.md)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "bench_configs" / "paper_setpoint.toml"


def script(name, *args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / name), *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.fixture()
def tiny_family(tmp_path):
    p = tmp_path / "fam.toml"
    p.write_text(f'''bench = "{PAPER}"
[[scenario]]
name = "step +5"
kind = "setpoint"
setpoint_deg = 5.0
disturbance = []
duration_s = 0.15
[[scenario]]
name = "sine 5 Hz"
kind = "sine"
amplitude_deg = 5.0
freq_Hz = 5.0
disturbance = []
duration_s = 0.3
''')
    return p


@pytest.mark.slow
@pytest.mark.parametrize("law", ["pid", "relay"])
def test_tuning_is_reproducible_for_a_seed_and_says_its_verdict_first(tmp_path, tiny_family, law):
    outs = []
    for i in range(2):
        out = tmp_path / f"t{i}.json"
        r = script("tune_family.py", "--law", law, "--family", tiny_family, "--samples", 3,
                   "--rounds", 1, "--per-round", 4, "--seed", 5, "--json", out)
        assert r.returncode in (0, 1), r.stderr
        first = r.stdout.splitlines()[0]
        assert first.startswith("HELD" if r.returncode == 0 else "NOT HELD")
        outs.append(json.loads(out.read_text()))
    assert outs[0]["best"] == outs[1]["best"]
    assert len(outs[0]["candidates"]) == 3 + 4
    assert len(outs[0]["best"]["members"]) == 2
    # the best is the ranking's first: fewest violations, then least badness, over all
    rank = min((len(c["violations"]), c["badness"]) for c in outs[0]["candidates"])
    assert (len(outs[0]["best"]["violations"]), outs[0]["best"]["badness"]) == rank


def test_tuning_refuses_a_bad_family(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(f'bench = "{PAPER}"\n[[scenario]]\nname = "x"\nsetpoint_deg = 99.0\n')
    r = script("tune_family.py", "--law", "pid", "--family", bad)
    assert r.returncode == 2 and "scenario[0] (x)" in r.stderr


@pytest.mark.slow
def test_plant_step_check_runs_and_decides():
    r = script("check_plant_step.py", "paper_setpoint", "--steps", "5e-5,2.5e-5",
               "--set", "scenario.duration_s=0.1")
    assert r.returncode in (0, 1), r.stderr
    assert r.stdout.splitlines()[0].startswith("HELD" if r.returncode == 0 else "NOT HELD")
    assert "5e-05:" in r.stdout and "2.5e-05:" in r.stdout
    r = script("check_plant_step.py", "paper_setpoint", "--steps", "3e-4")
    assert r.returncode == 2 and "divide" in r.stderr


TINY = ["--rates", "10000", "--delays-us", "0,50", "--filters", "2000", "--sigmas", "5",
        "--gaps", "4,8", "--coolings", "45", "--powers", "15", "--rig-timings", "10000:0:2000:5",
        "--draws", "3", "--rounds", "1", "--per-round", "2", "--robust-top", "1",
        "--robust-rounds", "1", "--robust-per-round", "1", "--check-top", "1", "--workers", "1"]


@pytest.mark.slow
def test_claims_map_searches_each_cell_resumes_and_writes_its_outputs(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    pytest.importorskip("distributed")
    work, out = tmp_path / "work", tmp_path / "m.parquet"
    args = TINY + ["--work", work, "--parquet", out, "--tables", tmp_path / "t.md",
                   "--plots", tmp_path / "img"]
    r = script("claims_map.py", *args)
    assert r.returncode == 0, r.stdout + r.stderr
    # cells: the timing grid's 2 delays and the rig grid's 2 gaps, one shared (10 kHz,
    # 0 ms, gap 4 K): 3 cells x 2 claims, each a search written to the work directory
    assert r.stdout.startswith("HELD: claims map, 6 searches"), r.stdout
    assert len(list((work / "cells").glob("*/*.json"))) == 6
    # then each cell runs its neighbours' best (two polish passes), each written too
    assert len(list((work / "polish").glob("*/*.json"))) == 6
    assert len(list((work / "polish2").glob("*/*.json"))) == 6
    t = pq.read_table(out).to_pylist()
    assert len(t) == 12 and {x["kind"] for x in t} == {"nominal", "robust"}
    for x in t:
        # every run is counted by its cause; the checked figure is the worst of the checks
        assert sum(x[f"runs_{c}"] for c in ("ok", "invalid", "error", "fault", "hot",
                                            "unsettled", "none")) == x["runs"] > 0
        assert x["checked"] >= max(x["figure"], x["figure_half_step"], x["figure_long"])
        assert x["holds"] == (x["checked"] < x["threshold"])
        assert x["command"].startswith("sma-hil sim paper_setpoint --set ")
        assert x["found_in"] in {y["key"] for y in t}          # its own search or a neighbour's
    shared = [x for x in t if x["grids"] == "rig,timing"]
    assert len(shared) == 4                      # 2 claims x 2 kinds
    assert "| 10 kHz |" in (tmp_path / "t.md").read_text()
    assert len(list((tmp_path / "img").glob("claims_*.png"))) == 8
    # again: every search is read back from disk, and the same figures come out
    r2 = script("claims_map.py", *args)
    assert r2.returncode == 0 and "6 searches (6 on disk)" in r2.stderr, r2.stderr
    assert "6 polish passes (1 of 2) (6 on disk)" in r2.stderr
    assert "6 polish passes (2 of 2) (6 on disk)" in r2.stderr
    t2 = pq.read_table(out).to_pylist()
    assert [x["checked"] for x in t2] == [x["checked"] for x in t]
    # other settings in the same directory: refused, not mixed
    r3 = script("claims_map.py", *args, "--seed", "2")
    assert r3.returncode == 2 and "other settings" in r3.stderr


def test_claims_map_refuses_an_unknown_claim(tmp_path):
    pytest.importorskip("distributed")
    r = script("claims_map.py", "--claims", "speed", "--work", tmp_path, "--parquet", tmp_path / "m.parquet")
    assert r.returncode == 2 and "speed" in r.stderr and "allowed" in r.stderr
