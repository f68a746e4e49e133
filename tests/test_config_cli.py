"""Bad configuration: one clear line naming file, key and what is allowed; exit 2."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.errors import ConfigError
from hil.app import cli
from hil.bench import config

PRESET = Path(__file__).resolve().parent.parent / "bench_configs" / "paper_setpoint.toml"


def variant(tmp_path, old, new):
    p = tmp_path / "bench.toml"
    text = PRESET.read_text()
    assert old in text
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize("old,new,key,allowed", [
    ("lambda_per_s = 2704.0", "lamda_per_s = 2704.0", "controller.lamda_per_s", "allowed: "),
    ("lambda_per_s = 2704.0", 'lambda_per_s = "fast"', "controller.lambda_per_s", "type float"),
    ("lambda_per_s = 2704.0", "lambda_per_s = -1.0", "controller.lambda_per_s", "allowed (0"),
    ('kind = "setpoint"', 'kind = "step"', "scenario.kind", "setpoint, sine"),
    ("levels = 20", "levels = 2.5", "hysteresis.levels", "type int"),
    ("[sim]", "[simulation]", "simulation", "unknown section"),
    ("disturbance = [[0.05, 0.10, 3.0]", "disturbance = [[0.10, 0.05, 3.0]", "scenario.disturbance[0]", "start_s < end_s"),
    ("kd_W_s = 0.4312 ", "kd_W_s = 0.001 ", "controller.kd_W_s", "violates (31)"),
    ("kp_W = 73.10 ", "kp_W = 0.5 ", "controller.kp_W: k_p", "violates (31)"),
    ("heat_center_K = 73.0", "heat_center_K = 400.0", "hysteresis.heat_center_K", "weights vanish"),
    ('max_rate_deg_s = "rig"', "max_rate_deg_s = 40000.0", "controller.max_rate_deg_s", "EncoderReport"),
    ('max_rate_deg_s = "rig"', 'max_rate_deg_s = "fast"', "controller.max_rate_deg_s", 'must be "rig"'),
    ("setpoint_deg = 14.3", "setpoint_deg = 25.0", "scenario.setpoint_deg", "beyond N1"),
    ("heat_center_K = 73.0", "heat_center_K = -5.0", "hysteresis.heat_center_K", "allowed [0"),
])


def test_bad_values_name_file_key_and_allowed(tmp_path, capsys, old, new, key, allowed):
    p = variant(tmp_path, old, new)
    assert cli.main(["sim", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(p) in err and key in err and allowed in err


@pytest.mark.parametrize("old,new,key,allowed", [
    ("watchdog_s = 0.01 ", "watchdog_s = 0.001 ", "runner.watchdog_s", "two controller periods"),
    ("command_timeout_s = 0.02 ", "command_timeout_s = 0.0015 ", "rig.command_timeout_s", "two rig periods"),
    ('interface = "sma_local"', 'interface = "sma_local"\n[bus.kwargs]\nexclusiv = true',
     "bus.kwargs.exclusiv", "allowed"),
    ('interface = "sma_local"', 'interface = "sma_locl"', "bus.interface", "allowed"),
])
def test_bad_real_time_settings_are_caught_at_load(tmp_path, capsys, old, new, key, allowed):
    text = (PRESET.parent / "virtual_rig.toml").read_text()
    assert old in text, old
    p = tmp_path / "rt.toml"
    p.write_text(text.replace(old, new, 1))
    assert cli.main(["run", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err and allowed in err, err


def test_set_overrides_are_validated_like_the_file(capsys):
    base = config.load(PRESET)
    cfg = config.load(PRESET, ["rig.command_timeout_s=0.1", "controller.kp_W=3",
                               "bus.interface=virtual", 'description="soak"'])
    assert (cfg.rig.command_timeout_s, cfg.controller.kp_W) == (0.1, 3.0)
    assert cfg.bus.interface == "virtual" and cfg.description == "soak"
    assert cfg.sim == base.sim                            # nothing else changed
    # the same checks as in a file, and the error names the override
    assert cli.main(["sim", str(PRESET), "--set", "controller.lambda_per_s=-1"]) == 2
    err = capsys.readouterr().err
    assert "--set controller.lambda_per_s=-1" in err and "allowed (0" in err
    assert cli.main(["sim", str(PRESET), "--set", "rig.max_command_age_s=0.0005"]) == 2
    assert "shorter than one rig period" in capsys.readouterr().err
    for bad in ("kp_W=3", "controller.kp_W", "controller..kp_W=3", "controller.nope=1"):
        assert cli.main(["sim", str(PRESET), "--set", bad]) == 2, bad
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and ("SECTION.KEY=VALUE" in err or "allowed" in err), err


def test_a_partial_bus_table_is_merged_over_the_default_bus(tmp_path):
    """A bench without [bus] runs on sma_local; --set bus.channel=... (what sma-hil run
    passes its rig child) or a file's [bus] with a channel alone keeps that interface
    instead of replacing the table; a table naming another interface is taken as it is."""
    assert "[bus]" not in PRESET.read_text()
    cfg = config.load(PRESET, ['bus.channel="bench-x"', "bus.kwargs.exclusive=false"])
    assert (cfg.bus.interface, cfg.bus.channel, dict(cfg.bus.kwargs)) == \
        ("sma_local", "bench-x", {"exclusive": False})
    own = tmp_path / "own.toml"
    own.write_text(PRESET.read_text() + '\n[bus]\nchannel = "mine"\n')
    assert (config.load(own).bus.interface, config.load(own).bus.channel) == ("sma_local", "mine")
    vcan = PRESET.parent / "virtual_rig_vcan0.toml"
    cfg = config.load(vcan, ['bus.channel="vcan1"'])
    assert (cfg.bus.interface, cfg.bus.channel) == ("socketcan", "vcan1")
    cfg = config.load(PRESET, ["bus.interface=virtual", 'bus.channel="v"'])
    assert (cfg.bus.interface, cfg.bus.channel, cfg.bus.kwargs) == ("virtual", "v", ())


def test_missing_file(capsys):
    assert cli.main(["sim", "no/such/bench.toml"]) == 2
    assert "no/such/bench.toml" in capsys.readouterr().err


def test_from_dict_rejects_unknown_key_listing_valid_ones():
    with pytest.raises(ConfigError) as e:
        config.from_dict({"heater": {"max_power": 5}}, "x.toml")
    assert "heater.max_power" in str(e.value) and "max_power_W" in str(e.value)


def test_sim_command_writes_json_csv_plot(tmp_path):
    out = tmp_path / "out.json"
    r = subprocess.run([sys.executable, "-m", "hil", "sim", str(PRESET), "--duration", "0.05",
                        "--json", str(out), "--csv", str(tmp_path / "s.csv"),
                        "--plot", str(tmp_path / "p.png")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    m = json.loads(out.read_text())
    for k in ("scenario", "sim_time_s", "wall_time_s", "rise_time_s", "settling_time_s",
              "overshoot_pct", "steady_state_error_deg", "disturbance_peak_deg",
              "disturbance_peaks", "tracking_error_max_pct", "tracking_error_rms_pct",
              "amplitude_ratio", "phase_lag_deg", "max_wire_temp_K", "ultimate_bound",
              "energy_J", "verdict"):
        assert k in m
    assert (tmp_path / "p.png").stat().st_size > 10_000
    header = (tmp_path / "s.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,theta_rad,theta_d_rad")
