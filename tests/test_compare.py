"""``sma-hil compare`` and scenario families: every law on every scenario, one table,
verdict first; families validated before any run; the baselines run every preset."""
import json
import shlex
import math
from pathlib import Path

import pytest

from drivers.errors import ConfigError
from hil.app import cli
from hil.bench import benches, config, family as fam

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "bench_configs" / "paper_setpoint.toml"


def small_family(tmp_path, extra=""):
    p = tmp_path / "fam.toml"
    p.write_text(f'''description = "two short members"
bench = "{PAPER}"
set = ["scenario.duration_s=0.08"]
[[scenario]]
name = "step 5"
kind = "setpoint"
setpoint_deg = 5.0
disturbance = []
[[scenario]]
name = "sine 5 Hz"
kind = "sine"
amplitude_deg = 4.0
freq_Hz = 5.0
duration_s = 0.3
{extra}''')
    return p


def test_family_members_are_the_bench_with_their_scenario(tmp_path):
    f = fam.load(small_family(tmp_path))
    assert f.names() == ["step 5", "sine 5 Hz"]
    a, b = (m.load() for m in f.members)
    assert (a.scenario.kind, a.scenario.setpoint_deg, a.scenario.duration_s) == ("setpoint", 5.0, 0.08)
    assert (b.scenario.kind, b.scenario.freq_Hz, b.scenario.duration_s) == ("sine", 5.0, 0.3)
    assert a.plant == config.load(PAPER).plant                 # the rig is the bench's
    assert "--set 'scenario.setpoint_deg=5.0'" in f.members[0].command()


@pytest.mark.parametrize("extra,key,problem", [
    ('[[scenario]]\nname = "step 5"\nkind = "setpoint"', "scenario[2].name", "used twice"),
    ('[[scenario]]\nname = "far"\nsetpoint_deg = 40.0', "scenario[2] (far)", "beyond N1"),
    ('[[scenario]]\nname = "typo"\nsetpont_deg = 4.0', "scenario[2] (typo)", "unknown key"),
    ('[[scenario]]\nkind = "sine"', "scenario[2].name", "missing"),
])
def test_a_bad_member_is_named_before_any_run(tmp_path, extra, key, problem):
    with pytest.raises(ConfigError) as err:
        fam.load(small_family(tmp_path, extra))
    assert err.value.key == key and problem in err.value.problem


def test_the_packaged_family_resolves_and_loads():
    path = fam.resolve("families/paper_rig")
    assert path == fam.resolve("paper_rig") and path.endswith("families/paper_rig.toml")
    f = fam.load(path)
    sp = {m.load().scenario.setpoint_deg for m in f.members if m.load().scenario.kind == "setpoint"}
    assert {2.0, -2.0, 5.0, -5.0, 10.0, -10.0, 14.3, -14.3} <= sp
    freqs = {m.load().scenario.freq_Hz for m in f.members if m.load().scenario.kind == "sine"}
    assert freqs == {1.0, 2.0, 5.0, 10.0}
    assert fam.resolve("paper_setpoint") is None           # a bench, not a family


def test_compare_prints_the_verdict_then_one_row_per_law_and_scenario(tmp_path, capsys):
    out = tmp_path / "c.json"
    code = cli.main(["compare", str(small_family(tmp_path)), "--laws", "paper,pid,relay",
                     "--json", str(out), "--plots", str(tmp_path / "plots")])
    text = capsys.readouterr().out.splitlines()
    data = json.loads(out.read_text())
    assert code == (0 if data["verdict"]["held"] else 1)
    assert text[0].startswith("HELD: compare: 6 runs" if data["verdict"]["held"] else "NOT HELD")
    rows = [(r["scenario"], r["law"]) for r in data["rows"]]
    assert rows == [(s, law) for s in ("step 5", "sine 5 Hz") for law in ("paper", "pid", "relay")]
    assert len([ln for ln in text if ln.startswith(("step 5", "sine 5 Hz"))]) == 6
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["sine_5_Hz.png", "step_5.png"]
    sine = data["rows"][3]["figures"]
    assert sine["tracking_error_rms_pct"] is not None and sine["rise_time_s"] is None


def test_compare_rows_are_what_sim_gives_for_the_same_command(tmp_path, capsys):
    """The table is the simulator's figures: a row's own command, run by ``sim``, gives
    the same numbers."""
    out, one = tmp_path / "c.json", tmp_path / "one.json"
    # a value with spaces and quotes: the command must survive a shell (it is quoted)
    cli.main(["compare", "paper_setpoint", "--laws", "pid", "--set", "scenario.duration_s=0.1",
              "--set", "scenario.disturbance=[[0.02, 0.05, 1.5]]",
              "--set", "description='a quoted note'", "--json", str(out)])
    row = json.loads(out.read_text())["rows"][0]
    capsys.readouterr()
    argv = shlex.split(row["command"])
    assert argv[:2] == ["sma-hil", "sim"] and argv[2].endswith("paper_setpoint.toml")
    assert "scenario.disturbance=[[0.02, 0.05, 1.5]]" in argv
    cli.main([*argv[1:], "--json", str(one)])
    sim = json.loads(one.read_text())
    for k, v in row["figures"].items():
        assert sim[k] == v, k
    assert sim["verdict"]["held"] == row["held"]        # judged as `sma-hil sim` judges it


@pytest.mark.parametrize("args,needle", [
    (["paper_setpoint", "--laws", "paper,nope"], "--laws: nope: not a registered law"),
    (["paper_setpoint", "--laws", "pid,pid"], "distinct"),
    (["no_such_bench"], "no such file"),
    (["paper_setpoint", "--set", "controller.params.kp_per_deg=-1"], None),
])
def test_compare_refuses_bad_input_before_any_run(capsys, args, needle):
    code = cli.main(["compare", *args])
    err = capsys.readouterr().err.strip()
    if needle is None:          # pid refuses a negative gain; paper refuses any params
        assert code == 2 and "controller.params" in err
    else:
        assert code == 2 and needle in err
    assert len(err.splitlines()) == 1


@pytest.mark.parametrize("law", ["pid", "relay"])
def test_every_preset_runs_with_each_baseline(law, tmp_path, capsys):
    """The baselines' contract: sma-hil sim with controller.law set to each baseline runs
    every preset (briefly: it must run and keep the wires safe, not perform)."""
    names = benches.names()
    assert len(names) >= 10                          # every packaged bench, not a few
    for name in names:
        out = tmp_path / f"{name}.json"
        rc = cli.main(["sim", name, "--json", str(out), "--set", f'controller.law="{law}"',
                       "--set", "controller.params={}", "--set", "scenario.duration_s=0.05"])
        first = capsys.readouterr().out.splitlines()[0]
        # it ran and decided (a preset's [acceptance] is the paper law's, so 1 is allowed)
        assert rc in (0, 1) and first.startswith("HELD" if rc == 0 else "NOT HELD"), (name, first)
        m = json.loads(out.read_text())
        assert m["supervisor_first_fault"] == "NONE", name
        assert math.isfinite(m["max_wire_temp_K"]) and m["max_wire_temp_K"] < m["temp_limit_K"], name


def test_a_family_may_take_another_familys_scenarios(tmp_path):
    base = small_family(tmp_path)
    other = tmp_path / "other.toml"
    other.write_text(f'bench = "{ROOT / "bench_configs" / "paper_literal_gains.toml"}"\n'
                     f'set = ["controller.kp_W=3.0"]\nscenarios_from = "{base.name}"\n')
    f = fam.load(other)
    assert f.names() == ["step 5", "sine 5 Hz"]
    c = f.members[0].load()
    assert c.controller.kp_W == 3.0 and c.controller.epsilon_rad_s == 0.05
    assert c.scenario.setpoint_deg == 5.0
    assert fam.resolve("paper_rig_old_gains") is not None


@pytest.mark.parametrize("law", ["paper", "pid", "relay"])
def test_the_rig_and_the_laws_are_antisymmetric(law):
    """A set-point and its mirror give mirrored runs, bit for bit: the tuning runs only
    one of each pair (scripts/tune_family.py, mirrors)."""
    from hil.bench import assembly
    runs = []
    for sp in (5.0, -5.0):
        cfg = config.load(PAPER, [f'controller.law="{law}"', "controller.params={}",
                                  f"scenario.setpoint_deg={sp}", "scenario.disturbance=[]",
                                  "scenario.duration_s=0.12"])
        runs.append(assembly.simulate(cfg).series)
    for k in ("theta_rad", "temp_pos_K", "duty_pos"):
        other = {"theta_rad": "theta_rad", "temp_pos_K": "temp_neg_K", "duty_pos": "duty_neg"}[k]
        sign = -1.0 if k == "theta_rad" else 1.0
        assert (runs[0][k] == sign * runs[1][other]).all(), k
