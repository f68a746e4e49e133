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


@pytest.mark.slow
def test_claims_map_writes_its_parquet_and_heatmaps(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    gains = tmp_path / "g.json"
    best = {"params": {"controller.lambda_per_s": 200.0, "controller.proportional_band_deg": 0.3,
                       "controller.kp_W": 20.0, "controller.kd_W_s": 0.07,
                       "controller.deriv_cutoff_Hz": 5.0}, "violations": [], "badness": 1.0}
    gains.write_text(json.dumps({"law": "paper", "candidates": [best]}))
    out = tmp_path / "m.parquet"
    pytest.importorskip("distributed")
    r = script("claims_map.py", "--gains", gains, "--gaps", "4,26", "--rates", "15", "--powers", "5",
               "--candidates", 2, "--controller-rates", 1000, "--work", tmp_path / "work",
               "--parquet", out, "--plots", tmp_path / "img", "--workers", 1)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith("HELD: claims map, 12 runs over 2 points")
    specs = sorted((tmp_path / "work").glob("*.toml"))
    assert len(specs) == 6            # 2 gain sets x 3 scenarios, each a campaign spec
    from hil.campaign import spec as spec_mod
    assert spec_mod.load(str(specs[0])).rows == 2           # the grid: 2 gaps
    t = pq.read_table(out).to_pylist()
    assert len(t) == 12 and {x["scenario"] for x in t} == {"settling", "disturbance", "sine_10hz"}
    assert all(x["status"] == "ok" for x in t)
    gap = {x["gap_K"]: x["gap_measured_K"] for x in t}
    assert abs(gap[26.0] - 26.0) < 2.0 and gap[4.0] < 8.0       # the operator's own loop
    assert sorted(p.name for p in (tmp_path / "img").iterdir()) == sorted(
        f"claims_{c}.png" for c in ("settling", "disturbance", "sine_10hz", "joint"))
