"""Where the installed files are (``sma-hil path``), packaged campaign specs by name, and
``sma-hil benches --copy`` (hil/bench/benches.py)."""
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from drivers.errors import ConfigError
from hil.app import cli
from hil.bench import benches, config

ROOT = Path(__file__).resolve().parent.parent


def test_path_prints_the_installed_file_of_each_kind(capsys):
    for argv, want in ((["dbc"], ROOT / "drivers" / "sma_rig.dbc"),
                       (["bench", "paper_setpoint"], ROOT / "bench_configs" / "paper_setpoint.toml"),
                       (["data", "flexinol_50MPa_isobaric"],
                        ROOT / "bench_configs" / "data" / "flexinol_50MPa_isobaric.csv"),
                       (["spec", "paper_10k"], ROOT / "bench_configs" / "campaigns" / "paper_10k.toml")):
        assert cli.main(["path", *argv]) == 0
        out = capsys.readouterr().out
        assert out == f"{want}\n" and Path(out.strip()).is_file(), argv


@pytest.mark.parametrize("argv,listed", [
    (["bench", "nope"], "paper_setpoint"), (["data", "nope"], "flexinol_50MPa_isobaric"),
    (["spec", "nope"], "paper_10k"), (["data"], "synthetic_paper_loops"), (["dbc", "x"], "one DBC")])
def test_a_bad_name_is_one_line_listing_the_valid_ones(capsys, argv, listed):
    assert cli.main(["path", *argv]) == 2
    r = capsys.readouterr()
    assert r.out == "" and len(r.err.strip().splitlines()) == 1 and listed in r.err


def test_every_packaged_spec_and_data_file_is_in_the_package_data():
    """What `path` lists is what a wheel carries: the package-data globs cover it."""
    pd = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    globs = pd["bench_configs"]
    assert "campaigns/*.toml" in globs and "data/*" in globs
    assert benches.spec_names() == ["grid_example", "paper_10k"]
    for name in benches.spec_names():            # each runs by name: its bench loads
        from hil.campaign import spec
        s = spec.load(benches.resolve_spec(name))
        assert Path(s.bench_file).is_file()


def test_campaign_resolves_a_packaged_spec_by_name_and_files_as_before(tmp_path):
    assert benches.resolve_spec("paper_10k") == str(benches.campaigns_dir() / "paper_10k.toml")
    own = tmp_path / "paper_10k.toml"
    own.write_text("x")
    assert benches.resolve_spec(str(own)) == str(own)         # a file of the user's wins
    with pytest.raises(ConfigError, match="grid_example, paper_10k"):
        benches.resolve_spec("no_such_spec")


def test_copy_makes_a_bench_that_loads_as_the_original_and_never_overwrites(tmp_path, capsys):
    dest = tmp_path / "mine.toml"
    assert cli.main(["benches", "--copy", "identified_flexinol", str(dest)]) == 0
    out = capsys.readouterr().out
    weights = tmp_path / "data" / "flexinol_50MPa_kp_weights.csv"
    assert f"wrote {dest}" in out and f"wrote {weights}" in out
    src = benches.resolve("identified_flexinol")
    assert dest.read_bytes() == Path(src).read_bytes()
    assert weights.read_bytes() == (Path(src).parent / "data" / weights.name).read_bytes()
    mine, orig = config.load(dest), config.load(src)
    assert mine.hysteresis == orig.hysteresis
    from hil.bench import assembly          # the weights are found from the copy: same run
    from hil.measure.metrics import SCALARS
    short = ["scenario.duration_s=0.1"]
    a, b = (assembly.simulate(config.load(f, short)).metrics for f in (dest, src))
    assert [a.get(k) for k in SCALARS] == [b.get(k) for k in SCALARS]
    # never overwrites: the bench file itself, or a data file that differs
    before = dest.read_bytes()
    dest.write_bytes(before + b"# mine\n")
    assert cli.main(["benches", "--copy", "identified_flexinol", str(dest)]) == 2
    assert "exists; not overwritten" in capsys.readouterr().err
    assert dest.read_bytes() == before + b"# mine\n"
    weights.write_text("1,2\n")
    assert cli.main(["benches", "--copy", "identified_flexinol", str(tmp_path / "b.toml")]) == 2
    assert str(weights) in capsys.readouterr().err and not (tmp_path / "b.toml").exists()
    # a directory: NAME.toml in it; bad names and places are one line, exit 2
    (tmp_path / "d").mkdir()
    assert cli.main(["benches", "--copy", "paper_setpoint", str(tmp_path / "d")]) == 0
    assert (tmp_path / "d" / "paper_setpoint.toml").is_file()
    for name, where in (("nope", "x.toml"), ("paper_setpoint", "no/such/dir/x.toml"),
                        ("paper_setpoint", "x.txt")):
        assert cli.main(["benches", "--copy", name, str(tmp_path / where)]) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_benches_help_and_path_help_do_not_import_heavy_modules():
    code = ("import sys; from hil.app import cli; cli.build_parser(); "
            "print(sorted(m for m in ('numpy', 'matplotlib', 'numba') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "[]", r.stderr
