"""Campaign spec validation: every rule refuses what it must, names the key, allows the rest."""
from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from drivers.errors import ConfigError
from hil.campaign import spec as sp

GOOD = """
bench = "paper_setpoint"
samples = 10
seed = 1
[vary."thermal.cooling_rate_per_s"]
dist = "normal"
mean = 15.0
sd = 1.5
"""


def write(tmp_path, text: str, name: str = "s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return str(p)


def refused(tmp_path, text: str, key: str, *words, cli_sets=()):
    with pytest.raises(ConfigError) as e:
        sp.load(write(tmp_path, text), cli_sets)
    assert e.value.key == key, str(e.value)
    for w in words:
        assert w in str(e.value), str(e.value)
    return e.value


def test_a_good_spec_loads_with_its_fields(tmp_path):
    s = sp.load(write(tmp_path, GOOD))
    assert (s.bench, s.samples, s.seed, s.rows, s.points) == ("paper_setpoint", 10, 1, 10, 1)
    assert s.keys == ["thermal.cooling_rate_per_s"]
    assert s.vary[0].params == (("mean", 15.0), ("sd", 1.5))


@pytest.mark.parametrize("text,key,words", [
    ("samples = 1\nseed = 1\n", "bench", ["missing"]),
    ('bench = "no_such_bench"\nsamples = 1\nseed = 1\n', "bench", ["no_such_bench", "packaged"]),
    ('bench = 3\nsamples = 1\nseed = 1\n', "bench", ["3 is not a name"]),
    ('bench = "paper_setpoint"\nseed = 1\n', "samples", ["missing"]),
    ('bench = "paper_setpoint"\nsamples = 1\n', "seed", ["missing"]),
    ('bench = "paper_setpoint"\nsamples = -1\nseed = 1\n', "samples", ["integer in [0, 1000000]"]),
    ('bench = "paper_setpoint"\nsamples = 2.5\nseed = 1\n', "samples", ["integer"]),
    ('bench = "paper_setpoint"\nsamples = 1\nseed = -3\n', "seed", ["integer in [0,"]),
    ('bench = "paper_setpoint"\nsamples = 1\nseed = 1\nsampels = 3\n', "sampels",
     ["unknown key", "allowed: bench, samples"]),
    ('bench = "paper_setpoint"\nsamples = 1\nseed = 1\nset = "x=1"\n', "set", ["array"]),
])
def test_top_level_rules(tmp_path, text, key, words):
    refused(tmp_path, text, key, *words)


def test_bad_toml_is_one_error(tmp_path):
    refused(tmp_path, "bench = ", "(syntax)", "not valid TOML")
    with pytest.raises(ConfigError, match="no such file"):
        sp.load(str(tmp_path / "absent.toml"))


HEAD = 'bench = "paper_setpoint"\nsamples = 4\nseed = 1\n'


@pytest.mark.parametrize("table,key,words", [
    ('dist = "gauss"\nmean = 1.0\nsd = 1.0', "vary.thermal.cooling_rate_per_s.dist",
     ["'gauss' not allowed", "normal, uniform, lognormal, choice"]),
    ('dist = "normal"\nmean = 15.0', "vary.thermal.cooling_rate_per_s.sd", ["missing", "mean, sd"]),
    ('dist = "normal"\nmean = 15.0\nsd = 1.0\nlow = 2.0', "vary.thermal.cooling_rate_per_s.low",
     ["unknown parameter of normal", "allowed: mean, sd"]),
    ('dist = "normal"\nmean = 15.0\nsd = 0.0', "vary.thermal.cooling_rate_per_s.sd", ["> 0"]),
    ('dist = "normal"\nmean = "x"\nsd = 1.0', "vary.thermal.cooling_rate_per_s.mean", ["finite number"]),
    ('dist = "normal"\nmean = nan\nsd = 1.0', "vary.thermal.cooling_rate_per_s.mean", ["finite number"]),
    ('dist = "uniform"\nlow = 5.0\nhigh = 5.0', "vary.thermal.cooling_rate_per_s.high", ["exceed low"]),
    ('dist = "lognormal"\nmedian = -1.0\nsigma = 0.1', "vary.thermal.cooling_rate_per_s.median", ["> 0"]),
    ('dist = "lognormal"\nmedian = 15.0\nsigma = 0', "vary.thermal.cooling_rate_per_s.sigma", ["> 0"]),
    ('dist = "choice"\nvalues = []', "vary.thermal.cooling_rate_per_s.values", ["non-empty"]),
    ('dist = "choice"\nvalues = [1.0, "a"]', "vary.thermal.cooling_rate_per_s.values", ["all strings"]),
    ('dist = "choice"\nvalues = [1.0, 1.0]', "vary.thermal.cooling_rate_per_s.values", ["repeat"]),
    ('dist = "choice"\nvalues = [14.0, 15.0]\nweights = [1.0]', "vary.thermal.cooling_rate_per_s.weights",
     ["2 numbers"]),
    ('dist = "choice"\nvalues = [14.0, 15.0]\nweights = [1.0, -1.0]',
     "vary.thermal.cooling_rate_per_s.weights", [">= 0"]),
])
def test_distribution_parameters(tmp_path, table, key, words):
    refused(tmp_path, HEAD + '[vary."thermal.cooling_rate_per_s"]\n' + table + "\n", key, *words)


def test_every_distribution_with_good_parameters_loads(tmp_path):
    s = sp.load(write(tmp_path, HEAD + """
        [vary."thermal.cooling_rate_per_s"]
        dist = "lognormal"
        median = 15.0
        sigma = 0.1
        [vary."heater.max_power_W"]
        dist = "uniform"
        low = 4.0
        high = 6.0
        [vary."hysteresis.levels"]
        dist = "choice"
        values = [10, 20]
        weights = [1.0, 3.0]
        """))
    assert [d.kind for d in s.vary] == ["lognormal", "uniform", "choice"]


@pytest.mark.parametrize("key,words", [
    ("thermal.cooling_rate", ["the bench refuses it", "unknown key", "cooling_rate_per_s"]),
    ("thermals.cooling_rate_per_s", ["the bench refuses it", "unknown section"]),
    ("cooling_rate_per_s", ['"section.key"']),
    ("acceptance.overshoot_pct_max", ["[acceptance]"]),
])
def test_a_key_the_bench_does_not_have_is_refused(tmp_path, key, words):
    refused(tmp_path, HEAD + f'[vary."{key}"]\ndist = "normal"\nmean = 15.0\nsd = 1.0\n',
            f"vary.{key}", *words)


def test_a_central_value_the_bench_refuses_is_refused_but_tails_are_not(tmp_path):
    # an int key drawn as floats: the central value itself is refused
    refused(tmp_path, HEAD + '[vary."hysteresis.levels"]\ndist = "normal"\nmean = 20.0\nsd = 1.0\n',
            "vary.hysteresis.levels", "must be of type int")
    # a normal whose tail crosses the key's lower bound (0, open): allowed, recorded per sample
    sp.load(write(tmp_path, HEAD + '[vary."thermal.cooling_rate_per_s"]\ndist = "normal"\n'
                  'mean = 1.0\nsd = 5.0\n'))


def test_grid_rules(tmp_path):
    grid_only = 'bench = "paper_setpoint"\nsamples = 0\nseed = 1\n[grid]\n'
    refused(tmp_path, grid_only + '"controller.kp_W" = []\n', "grid.controller.kp_W", "non-empty")
    refused(tmp_path, grid_only + '"controller.kpW" = [2.0]\n', "grid.controller.kpW",
            "unknown key")
    refused(tmp_path, GOOD + '[grid]\n"thermal.cooling_rate_per_s" = [14.0]\n',
            "grid.thermal.cooling_rate_per_s", "also in [vary]")
    refused(tmp_path, 'bench = "paper_setpoint"\nsamples = 0\nseed = 1\n', "samples", "nothing to run")
    refused(tmp_path, GOOD.replace("samples = 10", "samples = 0") + '[grid]\n"controller.kp_W" = [2.0]\n',
            "samples", "samples = 0 means the grid alone")
    refused(tmp_path, 'bench = "paper_setpoint"\nsamples = 5\nseed = 1\n[grid]\n"controller.kp_W" = [2.0]\n',
            "samples", "[vary] is empty")
    big = 'bench = "paper_setpoint"\nsamples = 0\nseed = 1\n[grid]\n' + "\n".join(
        f'"{k}" = [{", ".join(str(float(v)) for v in range(1, 102))}]'
        for k in ("controller.kp_W", "heater.max_power_W", "thermal.cooling_rate_per_s"))
    refused(tmp_path, big, "samples", "at most 1000000")


def test_set_and_acceptance_rules(tmp_path):
    refused(tmp_path, GOOD.replace("seed = 1", 'seed = 1\nset = ["thermal.cooling_rate_per_s=14.0"]'),
            "thermal.cooling_rate_per_s", "also set by set/--set")
    refused(tmp_path, GOOD, "thermal.cooling_rate_per_s", "also set",
            cli_sets=["thermal.cooling_rate_per_s=14"])
    refused(tmp_path, GOOD, "set/--set/[acceptance]", "heater.max_power_W", cli_sets=["heater.max_power_W=-1"])
    refused(tmp_path, GOOD + "[acceptance]\novershoot_pct = 3.0\n", "set/--set/[acceptance]",
            "acceptance.overshoot_pct", "unknown bound")
    refused(tmp_path, GOOD + '[acceptance]\novershoot_pct_max = "a"\n', "acceptance.overshoot_pct_max",
            "finite number")
    s = sp.load(write(tmp_path, GOOD + "[acceptance]\novershoot_pct_max = 30\n"),
                ["scenario.duration_s=0.2"])
    assert s.sets == ("scenario.duration_s=0.2", "acceptance.overshoot_pct_max=30")


def test_an_unquoted_key_is_told_to_be_quoted(tmp_path):
    refused(tmp_path, HEAD + '[vary.thermal.cooling_rate_per_s]\ndist = "normal"\nmean = 1.0\nsd = 1.0\n',
            "vary.thermal", '[vary."thermal.cooling_rate_per_s"]')


def test_a_bench_that_is_itself_invalid_is_named_as_such(tmp_path):
    (tmp_path / "b.toml").write_text("[plant]\npulley_radius_m = 0.02\n")
    refused(tmp_path, GOOD.replace('"paper_setpoint"', '"b.toml"'), "bench",
            "the bench refuses it", "missing")


def test_a_bench_path_is_taken_relative_to_the_spec(tmp_path):
    from hil.bench import benches
    (tmp_path / "b.toml").write_text(open(benches.resolve("paper_setpoint")).read())
    s = sp.load(write(tmp_path, GOOD.replace('"paper_setpoint"', '"b.toml"')))
    assert s.bench == str((tmp_path / "b.toml").resolve()) == s.bench_file


def test_the_cli_prints_one_line_and_exits_2_before_any_work(tmp_path):
    spec = write(tmp_path, HEAD + '[vary."thermal.cooling_rate"]\ndist = "normal"\nmean = 1.0\nsd = 1.0\n')
    r = subprocess.run([sys.executable, "-m", "hil", "campaign", spec], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "vary.thermal.cooling_rate" in r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]       # nothing written
    for opt in (["--workers", "0"], ["--min-pass-rate", "95"], ["--parquet", "x.csv"],
                ["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]):
        r = subprocess.run([sys.executable, "-m", "hil", "campaign", write(tmp_path, GOOD), *opt],
                           cwd=tmp_path, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, (opt, r.stderr)


def test_missing_dependencies_say_what_to_install(tmp_path):
    code = ("import sys; sys.modules['pyarrow'] = None; from hil.app.cli import main; "
            f"sys.exit(main(['campaign', {write(tmp_path, GOOD)!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "pyarrow" in r.stderr and "pip install 'sma-hil[campaign]'" in r.stderr


def test_the_parser_imports_no_campaign_dependency():
    code = ("import sys; from hil.app import cli; cli.build_parser(); print(sorted(m for m in "
            "('dask', 'distributed', 'pyarrow', 'tqdm', 'numpy') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "[]", r.stdout + r.stderr
