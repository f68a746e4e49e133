"""The acceptance of the shipped gains (docs/model.md): ``sma-hil sim`` of the packaged paper-scale
bench at a 5 and a 10 deg set-point (both signs), no disturbance, with the default
offline timing (sim.actuation_delay_s, the bridge's), settles and overshoots at most
10 %.  The command decides through ``[acceptance]`` bounds given with ``--set``, and the
figures are recomputed here from the angle record by the definitions of
hil/measure/metrics.py (2 % band that stays; excursion beyond the target in % of the
step), so neither the metrics code nor the tuning grades itself.  The presets of the
paper-scale rig carry the gains of the committed family tuning (docs/data/tune_paper.json),
and the baselines' defaults theirs (tune_pid.json, tune_relay.json).
"""
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hil.app import cli
from hil.bench import benches, config

ROOT = Path(__file__).resolve().parent.parent
TUNING = ROOT / "docs" / "data" / "tune_paper.json"
PAPER_RIG = ("paper_setpoint", "paper_sine_10hz", "virtual_rig", "virtual_rig_vcan0")
GAINS = ("lambda_per_s", "proportional_band_deg", "kp_W", "kd_W_s", "deriv_cutoff_Hz")
STEP = ["scenario.disturbance=[]", "scenario.duration_s=0.4"]


@pytest.mark.parametrize("deg", [5.0, -5.0, 10.0, -10.0])
def test_setpoint_settles_without_overshoot_beyond_10_pct(tmp_path, capsys, deg):
    out = tmp_path / "r.json"
    sets = STEP + [f"scenario.setpoint_deg={deg!r}"]
    argv = ["sim", "paper_setpoint", "--json", str(out), "--set", "acceptance.overshoot_pct_max=10.0",
            "--set", "acceptance.settling_time_s_max=0.4"]
    for s in sets:
        argv += ["--set", s]
    rc = cli.main(argv)
    first = capsys.readouterr().out.splitlines()[0]
    assert rc == 0 and first.startswith("HELD"), first

    from hil.bench import assembly
    r = assembly.simulate(config.load(benches.resolve("paper_setpoint"), sets))
    t, th = np.asarray(r.series["t_s"]), np.asarray(r.series["theta_rad"])
    target = math.radians(deg)
    frac = th / target                              # 1 at the target, from 0 at rest
    overshoot = max(0.0, frac.max() - 1.0) * 100.0
    outside = np.nonzero(np.abs(th - target) > 0.02 * abs(target))[0]
    assert overshoot <= 10.0
    assert outside[-1] < len(th) - 1                # the record ends inside the band
    assert t[outside[-1] + 1] < 0.4
    # the command's JSON figures are the same run's
    m = json.loads(out.read_text())
    assert m["overshoot_pct"] == pytest.approx(overshoot, abs=1e-9)


def test_paper_rig_presets_carry_the_committed_tuning():
    best = json.loads(TUNING.read_text())["best"]
    # the nominal rig meets the acceptance on every member; the variants' misses (the
    # rig 3-5 % off) are reported in docs/model.md, not hidden
    assert not [v for v in best["violations"] if v.endswith("(nominal)")], best["violations"]
    for name in PAPER_RIG:
        ctl = tomllib.loads(Path(benches.resolve(name)).read_text())["controller"]
        for k in GAINS:           # the bench lines carry 4 significant digits
            assert ctl[k] == pytest.approx(best["params"][f"controller.{k}"], rel=6e-4), (name, k)


@pytest.mark.parametrize("law", ["pid", "relay"])
def test_baseline_defaults_are_the_committed_tuning(law):
    from hil.bench import builtin
    data = json.loads((ROOT / "docs" / "data" / f"tune_{law}.json").read_text())
    assert data["held"] and not data["best"]["violations"]       # every variant, every member
    defaults = builtin.PID_DEFAULTS if law == "pid" else builtin.RELAY_DEFAULTS
    for key, v in data["best"]["params"].items():
        assert defaults[key.removeprefix("controller.params.")] == pytest.approx(v, rel=6e-4), key
