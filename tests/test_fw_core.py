"""The rig firmware's core (rig_firmware/src/rig_core.c) equal to the Python rig, step by
step: the same frames, times, encoder counts and temperatures into both, the same frames
out (one LSB allowed in the signals rig_oracle.LSB_SIGNALS names, only next to a rounding
boundary), the same duties, relay, state, fault, first fault and counters at every step.

The Python side is the real rig node and its RigMcu (tests/helpers/rig_oracle.py); the
scripted scenarios check first that the Python rig does what docs/protocol.md says in
them, so that each exercises its rules; the random sequences mix every kind of trouble
(tests/helpers/rig_scripts.py) over benches with other timeouts, tolerances, encoders and
limits, none of them whole microseconds where the bench allows it."""
from __future__ import annotations

from pathlib import Path

import pytest

from hil.bench import config
from tests.helpers import rig_c, rig_oracle, rig_scenarios, rig_scripts

ROOT = Path(__file__).resolve().parent.parent
BENCH = str(ROOT / "bench_configs" / "physical_can0.toml")
# the random sequences' benches (the seed picks one)
BENCHES = (
    (),
    ("rig.command_timeout_s=0.0123456", "rig.max_command_age_s=0.0031415",
     "rig.counter_tolerance=0", "rig.status_period_s=0.005", "sensor.rate_filter_Hz=120",
     "sensor.counts_per_rev=4096", "thermal.temp_limit_K=95.5", "safety.derate_start_K=80"),
    ("rig.counter_tolerance=3", "rig.ctrl_status_timeout_s=0.0333333",
     "sensor.counts_per_rev=1048576", "sensor.rate_filter_Hz=900", "rig.status_period_s=0.02",
     "thermal.temp_limit_K=110.0125"),
    ("rig.rate_Hz=500", "controller.rate_Hz=500", "rig.command_timeout_s=0.03",
     "rig.max_command_age_s=0.0075", "runner.watchdog_s=0.02", "sensor.counts_per_rev=16384"),
)
RANDOM_SEEDS = range(24)
STEPS = 1000


@pytest.fixture(scope="module")
def kit(tmp_path_factory):
    return rig_c.build(tmp_path_factory)


def bench(overrides=()):
    cfg = config.load(BENCH, overrides)
    return cfg, rig_c.gen().config_values(cfg)


def random_case(seed: int):
    cfg, values = bench(BENCHES[seed % len(BENCHES)])
    steps = rig_scripts.random_script(seed, STEPS, values["period_us"],
                                      cfg.sensor.counts_per_rev, values["temp_limit_mK"])
    return cfg, values, steps


def test_the_kit_compiles_with_the_system_compiler(tmp_path_factory):
    ffi, lib = rig_c.build(tmp_path_factory)          # a compile error fails here
    assert lib.e2e_crc8h2f(b"123456789", 9) == 0xDF


@pytest.mark.parametrize("name", rig_scenarios.SCENARIOS)
def test_a_scenario_does_what_the_docs_say_in_python_and_in_c(kit, name):
    overrides, builder = rig_scenarios.SCENARIOS[name]
    cfg, values = bench(overrides)
    steps, expect = builder()
    outcomes, _ = rig_oracle.run_both(cfg, values, *kit, steps)
    expect(outcomes)


@pytest.mark.parametrize("seed", RANDOM_SEEDS)
def test_random_sequences_give_the_same_outputs_at_every_step(kit, seed):
    cfg, values, steps = random_case(seed)
    outcomes, lsb = rig_oracle.run_both(cfg, values, *kit, steps)
    reports = sum(len(o.frames) for o in outcomes)
    assert reports > STEPS                      # every step reported, some statuses too
    # each difference lies next to a rounding boundary (checked in compare); the temperatures'
    # ties are in the script on purpose, the others are rare
    assert sum(v for k, v in lsb.items() if k in {("EncoderReport", "angle"),
                                                   ("EncoderReport", "rate")}) < STEPS / 100


def test_the_random_sequences_reach_every_state_and_fault(kit):
    """Not a test of the C core: of the sequences, that they are worth comparing on."""
    seen, counts = set(), {}
    for seed in RANDOM_SEEDS:
        cfg, values, steps = random_case(seed)
        py = rig_oracle.PyRig(cfg)
        for st in steps:
            o = py.step(st)
            seen.add((o.state, o.fault))
        for k, v in o.counts.items():
            counts[k] = counts.get(k, 0) + v
    assert {f for _, f in seen} == {0, 1, 2, 4, 6, 7}          # NONE and every RigFault
    assert {s for s, _ in seen} == {0, 1, 2}
    for k in ("stale_commands", "rejected_cmds", "own_echoes", "unknown_id", "ignored",
              "cmd.crc", "cmd.repeated", "cmd.skipped", "cmd.wrong_length", "cmd.range",
              "cmd.lost", "status.crc", "status.range", "status.skipped", "timeouts"):
        assert counts[k] > 0, k
    assert counts["commands_applied"] > 5000
