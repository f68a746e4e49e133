"""The [reference] section: its checks (one line, exit 2), what it builds, and the commands
that play the scenario refusing a reference from the bus."""
import math
from pathlib import Path

import pytest

from drivers.errors import ConfigError

from firmware_model.bus_reference import LATCH, RAMP, BusReference
from firmware_model.reference import Reference
from hil.app import cli
from hil.bench import build, config
from hil.bench.schema import json_schema

BENCH = Path(__file__).resolve().parent.parent / "bench_configs" / "virtual_rig.toml"


@pytest.mark.parametrize("sets, key, says", [
    (['reference.source="can"'], "reference.source", "allowed: scenario, bus"),
    (['reference.on_stale="hold"'], "reference.on_stale", "allowed: ramp, latch"),
    (["reference.safe_angle_deg=16.0"], "reference.safe_angle_deg", "beyond reference.max_angle_deg"),
    (["reference.ramp_deg_s=600.0"], "reference.ramp_deg_s", "exceeds reference.max_rate_deg_s"),
    (["reference.timeout_s=0.001"], "reference.timeout_s", "two controller periods"),
    (["reference.max_angle_deg=0"], "reference.max_angle_deg", "allowed (0"),
    (["reference.nope=1"], "reference.nope", "allowed: max_accel_deg_s2"),
])
def test_bad_reference_values_are_one_line_naming_the_key(capsys, sets, key, says):
    assert cli.main(["controller", str(BENCH), *[a for s in sets for a in ("--set", s)]]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err and says in err, err


def test_a_bus_reference_beyond_n1_is_refused_at_load():
    with pytest.raises(ConfigError, match="reference bound M1 = 25"):
        config.load(BENCH, ['reference.source="bus"', "reference.max_angle_deg=25.0"])


def test_the_section_builds_the_reference_the_source_says():
    assert isinstance(build.reference(config.load(BENCH)), Reference)
    cfg = config.load(BENCH, ['reference.source="bus"', 'reference.on_stale="latch"',
                              "reference.timeout_s=0.05", "reference.safe_angle_deg=-2.0"])
    r = build.reference(cfg)
    assert isinstance(r, BusReference) and r.on_stale == LATCH
    assert r.timeout_ticks == 50 and r.extrapolate_ticks == 20     # 50 ms, 2 x 10 ms at 1 kHz
    assert r.safe == math.radians(-2.0) and r.bounds()[0] == math.radians(15.0)
    assert build.reference(config.load(BENCH, ['reference.source="bus"'])).on_stale == RAMP
    # the design takes the bus reference's bounds: the firmware gets the same object kind
    assert isinstance(build.firmware(cfg).reference, BusReference)


def test_ticks_within_a_time_are_the_float_definition():
    for seconds, dt in ((0.1, 1e-3), (0.3, 0.1), (0.05, 1 / 3000), (0.02, 1e-3)):
        n = build._ticks_within(seconds, dt)
        assert n * dt <= seconds < (n + 1) * dt, (seconds, dt, n)


@pytest.mark.parametrize("command", ["sim", "run"])
def test_the_commands_that_judge_the_scenario_refuse_a_bus_reference(capsys, command):
    assert cli.main([command, str(BENCH), "--set", 'reference.source="bus"']) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "reference.source" in err and "console" in err


def test_the_json_schema_has_the_section():
    ref = json_schema()["properties"]["reference"]["properties"]
    assert ref["source"]["enum"] == ["scenario", "bus"] and ref["timeout_s"]["default"] == 0.1
