"""The kit's generated sources (rig_firmware/generated/) are what rig_firmware/gen.py
makes of the DBC and the default bench today: the cantools codec with the pinned cantools,
the IDs/DataIDs/range checks, and rig_config.h, whose conversions are the Python rig's."""
from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib

import pytest

from hil.bench import config
from tests.helpers import rig_c, rig_oracle

GEN = rig_c.gen()


@pytest.fixture(scope="module")
def files():
    return GEN.render(GEN.DEFAULT_BENCH)


def test_regenerating_gives_the_committed_files_byte_for_byte(files):
    assert sorted(files) == sorted(p.name for p in GEN.OUT.iterdir())
    for name, text in files.items():
        assert (GEN.OUT / name).read_text() == text, f"{name}: run python rig_firmware/gen.py"
    assert "cantools generate_c_source drivers/sma_rig.dbc --node Rig --use-round" in \
        files["sma_rig.c"]


def test_the_check_command_says_so_and_fails_on_a_difference(files, tmp_path, monkeypatch,
                                                             capsys):
    r = subprocess.run([sys.executable, str(rig_c.FW / "gen.py"), "--check"],
                       capture_output=True, text=True)
    assert (r.returncode, r.stdout.splitlines()[0]) == (0, "UP TO DATE: rig_firmware/generated")
    copy = tmp_path / "generated"
    shutil.copytree(GEN.OUT, copy)
    (copy / "sma_rig.c").write_text((copy / "sma_rig.c").read_text().replace("0xffu", "0xfeu", 1))
    monkeypatch.setattr(GEN, "OUT", copy)
    monkeypatch.setattr(GEN, "render", lambda bench: files)      # rendered once above
    assert GEN.main(["--check"]) == 1
    assert capsys.readouterr().out.startswith("OUT OF DATE: sma_rig.c;")


def test_the_cantools_pin_is_the_generators():
    deps = tomllib.loads((rig_c.ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert f"cantools=={GEN.CANTOOLS_VERSION}" in deps


@pytest.mark.parametrize("overrides", [(), ("rig.command_timeout_s=0.0123456",
                                            "rig.ctrl_status_timeout_s=0.0500009",
                                            "rig.max_command_age_s=0.0031415",
                                            "rig.status_period_s=0.0149")])
def test_the_config_is_converted_as_the_python_rig_converts_it(overrides):
    cfg = config.load(str(GEN.DEFAULT_BENCH), overrides)
    v = GEN.config_values(cfg)
    node = rig_oracle.PyRig(cfg).node
    lim = node.mcu.lim
    for key, ns in (("command_timeout_us", lim.command_timeout_ns),
                    ("ctrl_status_timeout_us", lim.ctrl_status_timeout_ns),
                    ("max_command_age_us", lim.max_command_age_ns)):
        # the Python rig trips at elapsed_ns > ns; on a µs clock the same at d > limit
        assert all((d * 1000 > ns) == (d > v[key]) for d in range(ns // 1000 - 3, ns // 1000 + 4))
    assert (v["period_us"] * 1000, v["status_every"]) == (node.period_ns, node.status_every)
    assert v["temp_limit_mK"] / 1000.0 >= cfg.thermal.temp_limit_K > (v["temp_limit_mK"] - 1) / 1000


def test_a_bench_the_firmware_cannot_take_is_one_line_and_exit_2(tmp_path):
    bench = tmp_path / "b.toml"
    text = GEN.DEFAULT_BENCH.read_text().replace("rate_Hz = 1000.0                       # encoder",
                                                 "rate_Hz = 3000.0                       # encoder")
    bench.write_text(text.replace("[controller]\nrate_Hz = 1000.0", "[controller]\nrate_Hz = 3000.0"))
    r = subprocess.run([sys.executable, str(rig_c.FW / "gen.py"), "--bench", str(bench), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1, r.stderr
    assert "rig.rate_Hz" in r.stderr and "not a whole number of µs" in r.stderr
