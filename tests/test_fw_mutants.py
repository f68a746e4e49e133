"""Each rule of the C core matters: removed (rig_firmware/src/rig_rules.h, the build with
-DRIG_MUTATION_TESTING), the equality test of tests/test_fw_core.py fails on the same
scenarios and random sequences.  The Python rig's outcomes are computed once; each
mutant runs until its first difference."""
from __future__ import annotations

import re

import pytest

from tests.helpers import rig_c, rig_oracle, rig_scenarios
from tests.test_fw_core import RANDOM_SEEDS, bench, random_case

RULES = re.findall(r"^\s+X\((\w+)\)", (rig_c.FW / "src" / "rig_rules.h").read_text(), re.M)
# Rules no input can reach while every other rule is in place: removing one changes nothing
# the rig does, by design.  Each says why; the test checks it survives, so that this list
# cannot go stale.
SAFETY_NETS = {
    "NOT_ARMED_HEATERS_OFF": "every path that leaves ARMED already turns the heaters off "
                             "(the Python rig counts heater_on_while_not_armed for the same net)",
}


@pytest.fixture(scope="module")
def mutants(tmp_path_factory):
    return rig_c.build(tmp_path_factory, mutants=True)


@pytest.fixture(scope="module")
def cases():
    """(name, config values, steps, the Python rig's outcomes): scenarios first."""
    out = []
    for name, (overrides, builder) in rig_scenarios.SCENARIOS.items():
        cfg, values = bench(overrides)
        steps, _ = builder()
        py = rig_oracle.PyRig(cfg)
        out.append((name, cfg, values, steps, [py.step(s) for s in steps]))
    for seed in RANDOM_SEEDS:
        cfg, values, steps = random_case(seed)
        py = rig_oracle.PyRig(cfg)
        out.append((f"random seed {seed}", cfg, values, steps, [py.step(s) for s in steps]))
    return out


def first_difference(ffi, lib, cases) -> str | None:
    for name, cfg, values, steps, expected in cases:
        try:
            rig_oracle.run_both(cfg, values, ffi, lib, steps, expected)
        except AssertionError as err:
            return f"{name}: {str(err).splitlines()[0]}"
    return None


def test_the_rule_list_is_the_compiled_one(mutants):
    ffi, lib = mutants
    compiled = [ffi.string(lib.rig_rule_names[i]).decode() for i in range(lib.RIG_RULE_COUNT)]
    assert compiled == ["NONE", *RULES] and len(RULES) >= 30


def test_with_no_rule_removed_the_mutation_build_is_equal(mutants, cases):
    ffi, lib = mutants
    lib.rig_mutant = 0
    assert first_difference(ffi, lib, cases) is None


@pytest.mark.parametrize("rule", RULES)
def test_removing_a_rule_breaks_the_equality(mutants, cases, rule):
    ffi, lib = mutants
    lib.rig_mutant = RULES.index(rule) + 1
    try:
        found = first_difference(ffi, lib, cases)
    finally:
        lib.rig_mutant = 0
    if rule in SAFETY_NETS:
        assert found is None, f"{rule} is reachable now ({found}): take it off SAFETY_NETS"
    else:
        assert found is not None, f"removing {rule} changed nothing the tests see"
