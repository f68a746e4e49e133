"""sma-hil identify-thermal: eq. (3)'s a and b from SYNTHETIC heating/cooling records."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from hil.app import cli
from hil.identify import thermal

A, B = 15.0, 400.0          # the paper-scale wire of bench_configs/paper_setpoint.toml


def record(seed, n=400, sigma=0.3):
    """Uneven sampling (2-8 ms), heater pulses of 0.15 W (T_ss = b P / a = 4 K ... 0.2 s on,
    0.4 s off), Gaussian sensor noise sigma K."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.002, 0.008, n - 1))])
    p = np.where((t % 0.6) < 0.2, 0.15, 0.0)
    temp = thermal.simulate(t, p, A, B, 0.0) + sigma * rng.standard_normal(n)
    return t, p, temp


def test_simulate_matches_the_closed_form_for_held_power():
    """Constant P from T0: T(t) = bP/a + (T0 - bP/a) exp(-a t), at uneven times."""
    t = np.array([0.0, 0.001, 0.0035, 0.01, 0.05, 0.2, 0.21])
    p = np.full(len(t), 2.0)
    ss = B * 2.0 / A
    expected = ss + (5.0 - ss) * np.exp(-A * t)
    assert np.allclose(thermal.simulate(t, p, A, B, 5.0), expected, rtol=1e-12, atol=1e-12)


def test_noise_free_record_gives_a_and_b_exactly():
    t, p, temp = record(0, sigma=0.0)
    f = thermal.fit(t, p, temp)
    assert f.a == pytest.approx(A, rel=1e-6) and f.b == pytest.approx(B, rel=1e-6)
    assert f.rms_K < 1e-6


def test_estimates_within_their_standard_errors_over_seeds():
    """If the reported standard errors are right, (a_hat - a)/se_a is ~N(0, 1): every one
    of 20 seeds inside 3.5 (P(any outside) ~ 2 %, fixed seeds so not flaky), and the rms
    of the 20 z values in [0.6, 1.5] (its sampling spread for 20 draws is ~16 %), so
    standard errors too small or too large by half fail."""
    za, zb = [], []
    for seed in range(20):
        f = thermal.fit(*record(seed))
        za.append((f.a - A) / f.se_a)
        zb.append((f.b - B) / f.se_b)
        assert abs(f.rms_K - 0.3) < 0.05       # residual = sensor noise (sd of rms ~0.01 K)
    for z in (np.array(za), np.array(zb)):
        assert np.all(np.abs(z) < 3.5)
        assert 0.6 < math.sqrt(np.mean(z ** 2)) < 1.5


def write(tmp_path, t, p, temp, header="time_s,power_W,T_C"):
    path = tmp_path / "thermal.csv"
    rows = [header] + [f"{float(a)!r},{float(b)!r},{float(c)!r}" for a, b, c in zip(t, p, temp)]
    path.write_text("\n".join(rows) + "\n")
    return path


def run(path, *extra):
    return cli.main(["identify-thermal", str(path), "--time-col", "time_s", "--power-col",
                     "power_W", "--temp-col", "T_C", "--temp-unit", "C", "--ambient-C", "22",
                     *extra])


@pytest.mark.parametrize("case,expect", [
    ("few", "at least 10"),
    ("nan", "NaN"),
    ("time", "time must increase strictly"),
    ("negative", "is negative"),
    ("no-power", "power is zero throughout"),
    ("constant", "the temperature is constant"),
    ("column", "columns found: time_s, P, T_C"),
])
def test_bad_records_rejected(tmp_path, capsys, case, expect):
    t, p, temp = record(1)
    temp = temp + 22.0
    header = "time_s,power_W,T_C"
    if case == "few":
        t, p, temp = t[:5], p[:5], temp[:5]
    elif case == "nan":
        temp[3] = np.nan
    elif case == "time":
        t[10] = t[8]
    elif case == "negative":
        p[4] = -0.1
    elif case == "no-power":
        p[:] = 0.0
    elif case == "constant":
        temp[:] = 30.0
    elif case == "column":
        header = "time_s,P,T_C"
    assert run(write(tmp_path, t, p, temp, header)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sma-hil: configuration error:") and "\n" not in err
    assert expect in err


def test_cli_end_to_end(tmp_path):
    t, p, temp = record(2)
    path = write(tmp_path, t, p, temp + 22.0)
    r = subprocess.run([sys.executable, "-m", "hil", "identify-thermal", str(path),
                        "--time-col", "time_s", "--power-col", "power_W", "--temp-col", "T_C",
                        "--temp-unit", "C", "--ambient-C", "22", "--json", "th.json",
                        "--plot", "th.png"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads((tmp_path / "th.json").read_text())
    assert abs(out["cooling_rate_per_s"] - A) < 4 * out["se_a"]
    assert abs(out["heating_gain_K_per_J"] - B) < 4 * out["se_b"]
    assert "cooling_rate_per_s = " in r.stdout and (tmp_path / "th.png").exists()
    assert r.stdout.splitlines()[0] == out["verdict"]["headline"]
    assert out["verdict"]["headline"].startswith("HELD: eq. (3) identification")
    # a bound the record cannot meet (s.e. of a is ~2 % of a here): not held, still written
    r1 = subprocess.run([sys.executable, "-m", "hil", "identify-thermal", str(path),
                         "--time-col", "time_s", "--power-col", "power_W", "--temp-col", "T_C",
                         "--temp-unit", "C", "--ambient-C", "22", "--json", "th1.json",
                         "--max-rel-se-pct", "0.1"], cwd=tmp_path, capture_output=True,
                        text=True, timeout=120)
    assert r1.returncode == 1 and r1.stdout.startswith("NOT HELD: eq. (3) identification")
    assert "the record does not determine it" in r1.stdout
    assert json.loads((tmp_path / "th1.json").read_text())["verdict"]["held"] is False
    r2 = subprocess.run([sys.executable, "-m", "hil", "identify-thermal", str(path),
                         "--time-col", "time_s", "--power-col", "power_W", "--temp-col", "T_C",
                         "--temp-unit", "C"], cwd=tmp_path, capture_output=True, text=True,
                        timeout=120)
    assert r2.returncode == 2 and "--ambient-C" in r2.stderr and "Traceback" not in r2.stderr
