"""``sma-hil campaign`` end to end on a LocalCluster: the Parquet rows, the summary against
an independent computation from the file, reproduction by the printed command,
independence from how the work is split, a grid with samples that fail."""
from __future__ import annotations

import json
import math
import shlex
import statistics
import textwrap
from pathlib import Path

import pytest
from scipy import stats

from hil.app import cli
from hil.campaign import engine, results
from hil.measure.metrics import SCALARS
from tests.helpers.procs import live_in_group

SPEC = """
bench = "paper_setpoint"
samples = 40
seed = 3
set = ["scenario.duration_s=0.3"]   # the bench's own length: its bounds are judged
[vary."thermal.cooling_rate_per_s"]
dist = "normal"
mean = 15.0
sd = 1.5
[vary."heater.max_power_W"]
dist = "uniform"
low = 4.0
high = 6.0
[vary."plant.cold_resistance_force_N"]   # a tail below the key's range [0, 1e4]: invalid samples
dist = "normal"
mean = 1.0
sd = 1.0
[acceptance]
overshoot_pct_max = 30.0
"""
KEYS = ["thermal.cooling_rate_per_s", "heater.max_power_W", "plant.cold_resistance_force_N"]


def campaign(tmp: Path, text: str, *extra: str, name: str = "spec") -> tuple[int, dict, dict, str]:
    spec = tmp / f"{name}.toml"
    spec.write_text(textwrap.dedent(text))
    pq, js = tmp / f"{name}.parquet", tmp / f"{name}.json"
    import contextlib
    import io
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = cli.main(["campaign", str(spec), "--parquet", str(pq), "--json", str(js), *extra])
    return rc, results.read(str(pq)), json.loads(js.read_text()), out.getvalue()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("campaign")
    rc, cols, summary, out = campaign(tmp, SPEC, "--workers", "2")
    return tmp, rc, cols, summary, out


def ok_rows(cols):
    return [i for i, s in enumerate(cols["status"]) if s == "ok"]


def test_every_sample_has_its_row_and_invalid_ones_say_why(run):
    _tmp, rc, cols, s, out = run
    assert rc == 0, out
    assert out.startswith("HELD: campaign")
    assert cols["index"] == list(range(40)) and set(cols["seed"]) == {3}
    for i in range(40):
        bad = cols["plant.cold_resistance_force_N"][i] < 0      # the key's allowed range is [0, 1e4]
        assert cols["status"][i] == ("invalid" if bad else "ok"), (i, cols["error"][i])
        if bad:
            assert "plant.cold_resistance_force_N" in cols["error"][i] and cols["held"][i] is False
            assert all(cols[m][i] is None for m in SCALARS)
    assert 0 < s["invalid"] < 40 and s["raised"] == 0
    for k in KEYS + list(SCALARS) + ["status", "error", "held", "reason", "supervisor_first_fault"]:
        assert k in cols


def test_pass_rate_and_failures_against_the_file(run):
    _tmp, _rc, cols, s, _out = run
    held = [i for i in range(40) if cols["held"][i]]
    # held: ran, no fault, overshoot within its bound (an independent reading of the rule)
    assert held == [i for i in ok_rows(cols) if cols["supervisor_first_fault"][i] == "NONE"
                    and cols["overshoot_pct"][i] <= 30.0]
    assert s["pass_rate"] == len(held) / 40 and s["pass_rate_of_ran"] == len(held) / len(ok_rows(cols))
    over = sum(1 for i in ok_rows(cols) if cols["overshoot_pct"][i] > 30.0)
    assert s["failures"].get("overshoot_pct", 0) == over
    assert s["failures"]["invalid plant.cold_resistance_force_N"] == s["invalid"]


def test_figures_worst_samples_and_sensitivity_against_the_file(run):
    _tmp, _rc, cols, s, _out = run
    ok = ok_rows(cols)
    for m in ("overshoot_pct", "max_wire_temp_K", "energy_J", "rise_time_s"):
        vals = [cols[m][i] for i in ok if cols[m][i] is not None]
        f = s["figures"][m]
        assert f["n"] == len(vals) and f["mean"] == pytest.approx(statistics.fmean(vals), rel=1e-12)
        assert f["p50"] == pytest.approx(statistics.median(vals), rel=1e-12)
        assert f["sd"] == pytest.approx(statistics.stdev(vals), rel=1e-9)
        worst = max((cols[m][i], -cols["index"][i]) for i in ok if cols[m][i] is not None)
        assert (s["worst"][m]["samples"][0]["value"], -s["worst"][m]["samples"][0]["index"]) == worst
        for k in KEYS:
            pairs = [(cols[k][i], cols[m][i]) for i in ok if cols[m][i] is not None]
            rho = stats.spearmanr(*zip(*pairs)).statistic
            assert s["sensitivity"]["table"][m][k]["rho"] == pytest.approx(rho, abs=1e-12)
    # heater power drives the energy: the measure sees it
    assert s["sensitivity"]["table"]["energy_J"]["heater.max_power_W"]["rho"] > 0.8


def test_the_worst_sample_s_command_reproduces_it_alone(run, tmp_path):
    _tmp, _rc, cols, s, out = run
    w = s["worst"]["overshoot_pct"]["samples"][0]
    assert w["command"] in out                           # printed, verbatim
    args = shlex.split(w["command"])
    assert args[:3] == ["sma-hil", "sim", "paper_setpoint"]
    import contextlib
    import io
    with contextlib.redirect_stdout(io.StringIO()):
        rc = cli.main(args[1:] + ["--json", str(tmp_path / "one.json")])
    alone = json.loads((tmp_path / "one.json").read_text())
    i = cols["index"].index(w["index"])
    for m in SCALARS:
        assert alone[m] == cols[m][i], m
    assert alone["verdict"]["held"] == cols["held"][i] and rc == (0 if cols["held"][i] else 1)
    assert alone["supervisor_first_fault"] == cols["supervisor_first_fault"][i]


def test_the_rows_do_not_depend_on_how_the_work_is_split(run):
    tmp, _rc, cols, _s, _out = run
    rc, again, _s2, _ = campaign(tmp, SPEC, "--workers", "1", "--batch-size", "7", name="again")
    assert rc == 0
    drop = set(engine.TIMING_COLUMNS)
    assert {k: v for k, v in again.items() if k not in drop} == \
        {k: v for k, v in cols.items() if k not in drop}


def test_min_pass_rate_makes_the_pass_rate_a_verdict(run):
    _tmp, _rc, cols, s, _out = run
    from hil.campaign import spec as sp, summary
    spec = sp.load(str(_tmp / "spec.toml"))
    t = {"wall_s": 1.0, "workers": 2, "batch": 20, "tasks": 2}
    held = summary.compute(spec, cols, {}, str, t, min_pass_rate=s["pass_rate"])
    failed = summary.compute(spec, cols, {}, str, t, min_pass_rate=s["pass_rate"] + 0.01)
    assert held["verdict"]["held"] and not failed["verdict"]["held"]
    assert "below --min-pass-rate" in failed["verdict"]["headline"]


GRID = """
bench = "paper_setpoint"
samples = 2
seed = 9
set = ["scenario.duration_s=0.1", "controller.kd_W_s=0.1"]   # (31): k_p > a k_d ~ 1.5 W
[grid]
"hysteresis.heat_center_K" = [73.0, 400.0]   # 400 K: no Gaussian weight left on the grid: invalid
"controller.kp_W" = [1.0, 2.0]               # 1 W: condition (31) fails, the bench refuses it
[vary."thermal.cooling_rate_per_s"]
dist = "normal"
mean = 15.0
sd = 1.5
"""


def test_a_grid_with_refused_samples_records_them_and_holds(tmp_path):
    rc, cols, s, out = campaign(tmp_path, GRID, "--workers", "2", "--plots", str(tmp_path / "p"))
    assert rc == 0 and out.startswith("HELD: campaign"), out
    assert cols["index"] == list(range(8))
    assert cols["grid_point"] == [0, 0, 1, 1, 2, 2, 3, 3] and cols["draw"] == [0, 1] * 4
    assert cols["hysteresis.heat_center_K"] == [73.0] * 4 + [400.0] * 4
    assert cols["controller.kp_W"] == [1.0, 1.0, 2.0, 2.0] * 2
    c = cols["thermal.cooling_rate_per_s"]
    assert c[0::2] == [c[0]] * 4 and c[1::2] == [c[1]] * 4 and c[0] != c[1]
    assert cols["status"] == ["invalid"] * 2 + ["ok"] * 2 + ["invalid"] * 4
    assert all("violates (31)" in e for e in cols["error"][:2])
    assert all("gaussian weights vanish" in e for e in cols["error"][4:])
    assert (s["ran"], s["invalid"], s["raised"]) == (2, 6, 0)
    names = sorted(p.name for p in (tmp_path / "p").iterdir())
    assert names == ["heatmap.png", "histograms.png", "scatter_controller.kp_W.png",
                     "scatter_hysteresis.heat_center_K.png", "scatter_thermal.cooling_rate_per_s.png"]
    assert all((tmp_path / "p" / n).stat().st_size > 5000 for n in names)
    assert not math.isnan(s["pass_rate"])


def test_a_sample_that_raises_is_recorded_and_the_campaign_exits_1(tmp_path, monkeypatch):
    # No valid bench makes the simulator raise (validation is there for that), so the
    # raise is injected: workers as threads of this process run the patched sample.
    from distributed import LocalCluster
    from hil.bench import assembly
    real = assembly.simulate

    def simulate(cfg, *a, **kw):
        if cfg.controller.kp_W == 2.0:
            raise RuntimeError("injected")
        return real(cfg, *a, **kw)

    monkeypatch.setattr(assembly, "simulate", simulate)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        rc, cols, s, out = campaign(tmp_path, GRID, "--scheduler", cluster.scheduler_address)
    assert rc == 1 and out.startswith("NOT HELD: campaign: 4 of 8 samples raised "
                                      "(first: #2 RuntimeError: injected"), out
    assert cols["status"] == ["invalid"] * 2 + ["error"] * 2 + ["invalid"] * 2 + ["error"] * 2
    assert (s["ran"], s["invalid"], s["raised"]) == (0, 4, 4)


def test_an_interrupted_campaign_writes_what_finished_and_leaves_no_worker(tmp_path):
    import os
    import re
    import signal
    import subprocess
    import sys
    import time
    spec = tmp_path / "long.toml"
    spec.write_text(textwrap.dedent(SPEC).replace("samples = 40", "samples = 5000"))
    err = open(tmp_path / "err.txt", "w")
    p = subprocess.Popen([sys.executable, "-m", "hil", "campaign", str(spec), "--workers", "2",
                          "--batch-size", "20", "--progress", "--parquet", str(tmp_path / "r.parquet")],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=err, text=True,
                         start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not re.search(r"[1-9]\d*/5000", (tmp_path / "err.txt").read_text()):
            assert p.poll() is None and time.monotonic() < deadline, (tmp_path / "err.txt").read_text()
            time.sleep(0.1)
        assert len(live_in_group(p.pid)) >= 3            # the client and its two workers, seen
        p.send_signal(signal.SIGINT)                      # the client alone, as `kill -INT` does
        out, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        err.close()
    assert p.returncode == 130 and out.startswith("INTERRUPTED: campaign: interrupted by SIGINT"), out
    cols = results.read(str(tmp_path / "r.parquet"))
    assert 0 < len(cols["index"]) < 5000 and set(cols["status"]) <= {"ok", "invalid"}
    assert cols["index"] == sorted(cols["index"])
    deadline = time.monotonic() + 10                     # no worker outlives the client
    while live_in_group(p.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not live_in_group(p.pid)


