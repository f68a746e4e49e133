"""The claims map's presets: each is a cell of the committed map where its claim holds
nominally, and gives the map's own figure (docs/data/claims_map.parquet)."""
from pathlib import Path

import pytest

from hil.bench import benches, config
from hil.measure import claims
from hil.bench import assembly as offline     # assembly.simulate(cfg): the bench offline

ROOT = Path(__file__).resolve().parent.parent
PRESETS = {"claims_disturbance_20khz": ("disturbance", "r20000_d10us_f2000_s3_g4_a45_P15_k3850"),
           "claims_sine_10hz_20khz": ("sine_10hz", "r20000_d20us_f2000_s5_g8_a15_P15_k3850")}


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_a_claims_preset_holds_its_claim_and_is_the_maps_cell(name):
    claim, key = PRESETS[name]
    cfg = config.load(benches.resolve(name))
    assert "offline only" in cfg.description       # 20 kHz: not over the bridge
    m = offline.simulate(cfg).metrics
    assert claims.holds(claim, m) is True
    pq = pytest.importorskip("pyarrow.parquet")
    row = next(r for r in pq.read_table(ROOT / "docs" / "data" / "claims_map.parquet").to_pylist()
               if r["claim"] == claim and r["key"] == key and r["kind"] == "nominal")
    assert row["holds"] and m[claims.FIGURE[claim]] == row["figure"]


def test_the_disturbance_preset_fails_on_a_rig_5_percent_faster_cooling():
    """Its robust figure, as its file and docs/model.md state: the claim holds nominally
    only (the wires 5 % faster cooling than the firmware was designed for)."""
    cfg = config.load(benches.resolve("claims_disturbance_20khz"), ["sim.rig_cooling_rate_factor=1.05"])
    assert claims.holds("disturbance", offline.simulate(cfg).metrics) is False
