"""Every registered control law and plant honours the contract (hil/bench/contracts.py),
this project's and any installed package's (the example law, examples/example_law)."""
import pytest

from hil.bench import benches, config, contracts, registry

CFG = config.load(benches.resolve("paper_setpoint"))
LAWS = sorted(registry.available(registry.LAWS))
PLANTS = sorted(registry.available(registry.PLANTS))


def test_the_builtins_and_the_example_are_registered():
    assert "paper" in LAWS and "kp_pulley" in PLANTS
    assert "example_pd" in LAWS, ("the example law is not installed: "
                                  "pip install -e examples/example_law (scripts/test does)")


@pytest.mark.parametrize("name", LAWS)
def test_every_law_honours_the_contract(name):
    contracts.check_law(registry.factory(registry.LAWS, name, "test", "controller.law"), CFG)


@pytest.mark.parametrize("name", PLANTS)
def test_every_plant_honours_the_contract(name):
    contracts.check_plant(registry.factory(registry.PLANTS, name, "test", "plant.model"), CFG)


class BothWires:
    TELEMETRY = {}
    duty_pos = duty_neg = 0.0

    def reset(self):
        pass

    def step(self, *x):
        self.duty_pos = self.duty_neg = 0.5

    def telemetry(self):
        return {}


class HeatsOnNaN(BothWires):
    def step(self, *x):
        self.duty_pos, self.duty_neg = 0.3, 0.0


@pytest.mark.parametrize("law,message", [(BothWires, "both wires"),
                                         (HeatsOnNaN, "non-finite input")])
def test_the_contract_catches_a_broken_law(law, message):
    with pytest.raises(AssertionError, match=message):
        contracts.check_law(lambda ctx: law(), CFG)


def test_an_unknown_law_names_the_registered_ones(tmp_path):
    from drivers.errors import ConfigError
    with pytest.raises(ConfigError, match="registered: .*paper"):
        config_with = config.load(benches.resolve("paper_setpoint"), ['controller.law="nope"'])
        from hil.bench import build
        build.firmware(config_with)


def test_the_builtins_need_no_package_metadata(monkeypatch):
    # registered in code: with no entry point installed at all, they are still there,
    # and a package's entry point cannot take one of their names
    monkeypatch.setattr(registry, "_entry_points", lambda group: ())
    assert sorted(registry.available(registry.LAWS)) == ["paper", "pid", "relay"]
    assert sorted(registry.available(registry.PLANTS)) == ["kp_pulley"]
    from importlib.metadata import EntryPoint
    taken = EntryPoint("paper", "tests.test_contracts:BothWires", registry.LAWS)
    monkeypatch.setattr(registry, "_entry_points", lambda group: (taken,))
    assert registry.available(registry.LAWS)["paper"].value == "hil.bench.builtin:paper_law"


def test_a_compiled_form_is_declared_by_the_law_not_inherited():
    from firmware_model.firmware import compiled_tick_of
    from firmware_model.sliding_mode import SlidingModeLaw, firmware_tick
    from hil.bench import build

    class InPython(SlidingModeLaw):          # steps as the paper's, in Python
        __slots__ = ()
    gains = build.law_design(CFG).gains
    assert compiled_tick_of(SlidingModeLaw(gains)) is firmware_tick
    assert compiled_tick_of(InPython(gains)) is None
    assert build.firmware(CFG).compiled and not build.firmware(
        config.load(benches.resolve("paper_setpoint"), ["controller.law=\"pid\""])).compiled
