"""sma-hil identify: the regressor is the simulator's operator, weights come back from
synthetic loops, a held-out reversal curve is predicted, bad data are refused, and the
CLI writes files that reproduce its fit.  All data here are SYNTHETIC except the
Flexinol record (bench_configs/data/README.md)."""
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hil.app import cli
from hil.physics.hysteresis import KPHysteresis
from hil.identify import kp

ROOT = Path(__file__).resolve().parent.parent
FLEXINOL = ROOT / "bench_configs" / "data" / "flexinol_50MPa_isobaric.csv"

# the truths' grid; the designs below reverse at every level (and between levels), so
# every kernel of this grid is excited and the regressor has full column rank
K, LO, HI = 10, 30.0, 100.0
GRID = kp.Grid(K, LO, HI)


def sweep(a, b, step=0.5):
    return np.linspace(a, b, max(2, int(round(abs(b - a) / step)) + 1))


def record(alphas, lo=20.0, hi=110.0):
    """Major loop lo -> hi -> lo, then a first-order reversal curve to each alpha."""
    parts = [sweep(lo, hi), sweep(hi, lo)[1:]]
    for a in alphas:
        parts += [sweep(lo, a)[1:], sweep(a, lo)[1:]]
    return np.concatenate(parts)


ALPHAS = list(np.linspace(LO, HI, K)[1:] + 1.3) + [47.0, 58.0, 66.0]


def simulate(op, temps):
    """The simulator's own operator from its cold reset (all kernels -1)."""
    op.reset(0.0)
    return np.array([op.update(float(t)) for t in temps])


def gaussian():
    return KPHysteresis.gaussian(K, LO, HI, 73.0, 47.0, 8.0, 2.5e-4)


def random_op(seed=3):
    w = np.random.default_rng(seed).exponential(size=K * (K + 1) // 2)
    return KPHysteresis(K, LO, HI, w / w.sum(), 4e-4)


# -- the regressor ---------------------------------------------------------------------
def test_regressor_by_hand_on_a_two_level_grid():
    """Grid {0, 10} K (a = 10 K): kernels (0,0), (0,10), (10,10); ridge r(x) = clip(2x/a-1).
    Worked by hand from the rule in hil/hysteresis.py's docstring, not from the code."""
    g = kp.Grid(2, 0.0, 10.0)
    phi = kp.regressor(np.array([-5.0, 5.0, 15.0, 5.0, -5.0]), g)
    expected = [[-1, -1, -1],   # cold start, -5 K: every ridge below -1
                [0, -1, -1],    # heat to 5: (0,0) r(5) = 0; s_hi = 10 not reached
                [1, 0, 0],      # heat to 15: r(15) = 1, r(5) = 0
                [0, 0, -1],     # cool to 5: min(k, r(5 - s_lo)): 0, 0, r(-5) = -1
                [-1, -1, -1]]   # cool to -5: all wiped
    assert np.array_equal(phi, np.array(expected, float))


@pytest.mark.parametrize("seed", range(5))
def test_model_is_exactly_the_simulators_operator(seed):
    """Phi theta + m T equals KPHysteresis.update over a random history, so identified
    weights mean what the plant will do with them."""
    rng = np.random.default_rng(seed)
    temps = np.concatenate([[5.0], rng.uniform(-10.0, 130.0, 300)])
    op = random_op(seed)
    got = kp.predict(op.weights, op.m, temps, GRID)
    assert np.max(np.abs(got - simulate(op, temps))) < 1e-12


def test_default_grid_rule():
    g = kp.default_grid(np.array([20.0, 54.0, 105.0]), 20)
    step = (105.0 - 20.0) / 17
    assert g.t_min_K == pytest.approx(20.0 - step) and g.t_max_K == pytest.approx(105.0 + step)
    g0 = kp.default_grid(np.array([1.0, 90.0]), 20)     # would go below ambient: clipped
    assert g0.t_min_K == 0.0 and g0.t_max_K == pytest.approx(90.0 + 90.0 / 18)


# -- recovery ----------------------------------------------------------------------------
@pytest.mark.parametrize("make", [gaussian, random_op], ids=["gaussian", "random"])
def test_noise_free_weights_recovered_near_exactly(make):
    """Full column rank (asserted) and exact data: the least-squares solution is unique and
    is the truth, so only rounding separates them.  cond(Phi) is ~1e3 here, so 1e-9 of the
    largest weight is a margin of ~1e4 over double rounding."""
    op = make()
    temps = record(ALPHAS)
    h = simulate(op, temps)
    phi = kp.regressor(temps, GRID)
    assert np.linalg.matrix_rank(np.hstack([phi, temps[:, None]])) == phi.shape[1] + 1
    f = kp.fit(temps, h, GRID, smooth=0.0)
    assert np.max(np.abs(f.flat - op.weights)) < 1e-9 * op.weights.max()
    assert f.m == pytest.approx(op.m, rel=1e-6)
    assert f.rms_pct < 1e-8


@pytest.mark.parametrize("seed", range(4))
def test_with_noise_the_residual_is_the_noise_and_the_model_the_truth(seed):
    """Output noise sigma: the residual rms of a correct model is sigma sqrt((N-p)/N)
    (here 0.98 sigma; its own scatter is 1/sqrt(2N) = 2 %), so [0.9, 1.05] sigma is ~4
    standard deviations wide.  The fitted model's distance from the noise-free truth has
    rms ~ sigma sqrt(p/N) = 0.2 sigma for unconstrained least squares; 0.4 sigma bounds
    it with room, while a wrong kernel rule misses by several sigma."""
    sigma = 0.01
    op = random_op(seed)
    temps = record(ALPHAS)
    truth = simulate(op, temps)
    y = truth + sigma * np.random.default_rng(100 + seed).standard_normal(len(temps))
    f = kp.fit(temps, y, GRID, smooth=0.0)
    resid = np.sqrt(np.mean((y - f.y_hat) ** 2))
    assert 0.9 * sigma < resid < 1.05 * sigma
    assert np.sqrt(np.mean((f.y_hat - truth) ** 2)) < 0.4 * sigma


@pytest.mark.parametrize("seed", range(4))
def test_held_out_reversal_curve_predicted_within_its_statistical_error(seed):
    """Fit without the reversal curve to 66 K, predict it (after a major loop, which wipes
    the memory).  Noise-free, the rest of the record still fixes every weight, so the
    prediction is exact (1e-9).  With noise sigma, least-squares theory gives each
    predicted point the variance sigma^2 x (Phi'Phi)^-1 x'; the rms prediction error
    must stay within 3x its rms standard deviation (a chi-type statistic near 1)."""
    held = 66.0
    fit_alphas = [a for a in ALPHAS if a != held]
    op = random_op(seed)
    t_fit = record(fit_alphas)
    t_test = np.concatenate([record([]), sweep(20.0, held)[1:], sweep(held, 20.0)[1:]])
    n0 = len(record([]))
    truth = simulate(op, t_test)[n0:]
    exact = kp.fit(t_fit, simulate(op, t_fit), GRID, smooth=0.0)
    pred = kp.predict(exact.weights, exact.m, t_test, GRID)[n0:]
    assert np.max(np.abs(pred - truth)) < 1e-9

    sigma = 0.01
    y = simulate(op, t_fit) + sigma * np.random.default_rng(seed).standard_normal(len(t_fit))
    f = kp.fit(t_fit, y, GRID, smooth=0.0)
    err = kp.predict(f.weights, f.m, t_test, GRID)[n0:] - truth
    a = np.hstack([kp.regressor(t_fit, GRID), t_fit[:, None]])
    x = np.hstack([kp.regressor(t_test, GRID), t_test[:, None]])[n0:]
    var = sigma ** 2 * np.einsum("ij,jk,ik->i", x, np.linalg.inv(a.T @ a), x)
    assert np.sqrt(np.mean(err ** 2)) < 3.0 * np.sqrt(np.mean(var))


def test_defaults_predict_a_held_out_curve_of_a_smooth_wire_on_a_mismatched_grid():
    """As with a real wire: the fit's grid follows the data (not the truth's grid), the
    default smoothing, noise 0.5 % of the span, a major loop and four reversal curves.
    scripts/choose_kp_smoothing.py measures 0.50-0.58 % held-out rms for this case over
    seeds; the bound 1.5 % is the acceptance's 3 % halved, 2.5x the measured figure."""
    op = KPHysteresis.gaussian(20, 30.0, 100.0, 70.0, 50.0, 8.0, 2.5e-4)
    t_fit = record([55.0, 65.0, 80.0, 90.0], 10.0, 120.0)
    y = simulate(op, t_fit) + 0.01 * np.random.default_rng(7).standard_normal(len(t_fit))
    grid = kp.default_grid(t_fit, 20)
    f = kp.fit(t_fit, y, grid)
    t_test = np.concatenate([record([], 10.0, 120.0), sweep(10.0, 70.0)[1:], sweep(70.0, 10.0)[1:]])
    n0 = len(record([], 10.0, 120.0))
    err = kp.predict(f.weights, f.m, t_test, grid)[n0:] - simulate(op, t_test)[n0:]
    assert 100 * np.sqrt(np.mean(err ** 2)) / 2 < 1.5


def test_sign_detected_and_overridable():
    temps = record([60.0])
    h = simulate(gaussian(), temps)
    strain = 0.04 * (1 - h) / 2           # falls as the wire contracts
    y, inverted, _, _ = kp.normalise(strain, temps, None)
    assert inverted and np.allclose(y, h * 2 / np.ptp(h) - (h.max() + h.min()) / np.ptp(h))
    y2, inv2, _, _ = kp.normalise(strain, temps, False)
    assert not inv2 and np.allclose(y2, -y)


def test_significant_reversals_ignores_sensor_wiggles():
    mono = np.linspace(0, 100, 200) + 0.5 * np.sin(np.arange(200))  # 1 % wiggles only
    assert kp.significant_reversals(mono) == 0
    # 20 -> 110 -> 20 -> 50 -> 20 -> 70 -> 20: turns at 110, 20, 50, 20, 70
    assert kp.significant_reversals(record([50.0, 70.0])) == 5


# -- the measured record -------------------------------------------------------------------
@pytest.mark.skipif(not FLEXINOL.exists(), reason="measured Flexinol record not shipped")
def test_measured_flexinol_major_loop_fits_within_the_acceptance(tmp_path):
    """The identification's acceptance: one isobaric major loop of a commercial NiTi wire, ~500
    points, K = 20: rms_pct <= 3 (published KP/Preisach fits reach 1.3-1.6 %)."""
    js = tmp_path / "fit.json"
    rc = cli.main(["identify", str(FLEXINOL), "--temp-col", "temperature_C", "--output-col",
                   "strain", "--temp-unit", "C", "--ambient-C", "20", "--levels", "20",
                   "-o", str(tmp_path / "w.csv"), "--json", str(js)])
    assert rc == 0
    out = json.loads(js.read_text())
    assert out["points"] == 499 and out["inverted"] is True
    assert out["rms_pct"] <= 3.0


# -- bad data ----------------------------------------------------------------------------
GOOD = record([60.0], 10.0, 110.0)


def write(tmp_path, temps, out, time=None, header="t_s,T_K,strain"):
    p = tmp_path / "loops.csv"
    time = np.arange(len(temps), dtype=float) if time is None else time
    rows = [header] + [f"{float(a)!r},{float(b)!r},{float(c)!r}"
                       for a, b, c in zip(time, temps, out)]
    p.write_text("\n".join(rows) + "\n")
    return p


def identify(p, tmp_path, *extra):
    return cli.main(["identify", str(p), "--time-col", "t_s", "--temp-col", "T_K",
                     "--output-col", "strain", "--temp-unit", "K-above-ambient",
                     "-o", str(tmp_path / "w.csv"), *extra])


def strain_of(temps):
    return 0.04 * (1 - simulate(gaussian(), temps)) / 2


@pytest.mark.parametrize("case,expect", [
    ("few", ["3 data rows", "at least 20"]),
    ("monotone", ["never reverses", "major loop"]),
    ("nan", ["NaN", "column 'strain'"]),
    ("time", ["time must increase strictly", "data rows 5 (4) and 6 (4)"]),
    ("column", ["--output-col", "no column 'strain'", "columns found: t_s, T_K, eps"]),
    ("constant", ["the output is constant"]),
    ("text", ["'abc' is not a number"]),
])
def test_bad_data_rejected_with_one_line_and_status_2(tmp_path, capsys, case, expect):
    temps, out, time, header = GOOD.copy(), strain_of(GOOD), None, "t_s,T_K,strain"
    if case == "few":
        temps, out = temps[:3], out[:3]
    elif case == "monotone":
        temps = np.linspace(10.0, 110.0, 200)
        out = strain_of(temps)
    elif case == "nan":
        out[10] = np.nan
    elif case == "time":
        time = np.arange(len(temps), dtype=float)
        time[5] = time[4]
    elif case == "column":
        header = "t_s,T_K,eps"
    elif case == "constant":
        out = np.full(len(temps), 0.02)
    p = write(tmp_path, temps, out, time, header)
    if case == "text":
        p.write_text(p.read_text().replace(repr(float(out[7])), "abc", 1))
    assert identify(p, tmp_path) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sma-hil: configuration error:") and "\n" not in err
    for e in expect:
        assert e in err


@pytest.mark.parametrize("args,expect", [
    (["--temp-unit", "C"], "--ambient-C: needed with --temp-unit C"),
    (["--levels", "3"], "--levels: 3: allowed 4..60"),
    (["--t-min-K", "10"], "give both --t-min-K and --t-max-K"),
    (["--t-min-K", "50", "--t-max-K", "40"], "must exceed --t-min-K"),
    (["--smooth", "-1"], "--smooth: -1: allowed a number >= 0"),
    (["--linear-per-K", "0"], "allowed 0 < m < 0.1"),
])
def test_bad_options_rejected(tmp_path, capsys, args, expect):
    p = write(tmp_path, GOOD, strain_of(GOOD))
    assert identify(p, tmp_path, *args) == 2
    assert expect in capsys.readouterr().err


# -- end to end ----------------------------------------------------------------------------
def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "hil", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_cli_end_to_end_files_reproduce_the_fit(tmp_path):
    """Subprocess run; the snippet and weights it writes, loaded the way a bench file is
    (KPHysteresis.load_weights), reproduce the rms it reported."""
    temps = record([50.0, 65.0, 80.0], 10.0, 110.0)
    strain = strain_of(temps) + 2e-4 * np.random.default_rng(1).standard_normal(len(temps))
    p = write(tmp_path, temps, strain)
    r = run_cli("identify", str(p), "--time-col", "t_s", "--temp-col", "T_K", "--output-col",
                "strain", "--temp-unit", "K-above-ambient", "--json", "fit.json",
                "--plot", "fit.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "output sign                       inverted" in r.stdout
    fit = json.loads((tmp_path / "fit.json").read_text())
    snippet = tmp_path / "loops_kp_weights_hysteresis.toml"
    h = tomllib.loads(snippet.read_text())["hysteresis"]
    assert h["t_min_K"] == fit["t_min_K"] and h["linear_per_K"] == fit["linear_per_K"]
    w = KPHysteresis.load_weights(tmp_path / h["weights"], h["levels"])
    op = KPHysteresis(h["levels"], h["t_min_K"], h["t_max_K"], w, h["linear_per_K"])
    y = -(2 * (strain - strain.min()) / np.ptp(strain) - 1)
    model = simulate(op, temps)
    assert 100 * np.sqrt(np.mean((y - model) ** 2)) / 2 == pytest.approx(fit["rms_pct"], rel=1e-9)
    assert fit["rms_pct"] < 1.0 and (tmp_path / "fit.png").stat().st_size > 10_000
    assert r.stdout.splitlines()[0] == fit["verdict"]["headline"]
    assert fit["verdict"]["headline"].startswith("HELD: KP identification")


def test_cli_default_outputs_go_to_the_current_directory_not_beside_the_data(tmp_path):
    """The data may be the installed package's (sma-hil path data ...): the weights and the
    snippet go where the command runs, and an output that cannot be written is refused
    before the fit (exit 2, one line)."""
    temps = record([50.0, 65.0, 80.0], 10.0, 110.0)
    data_dir, here = tmp_path / "data", tmp_path / "here"
    data_dir.mkdir(), here.mkdir()
    p = write(data_dir, temps, strain_of(temps))
    args = ("identify", str(p), "--temp-col", "T_K", "--output-col", "strain", "--temp-unit",
            "K-above-ambient")
    r = run_cli(*args, cwd=here)
    assert r.returncode == 0, r.stderr
    assert sorted(x.name for x in data_dir.iterdir()) == [p.name]
    assert sorted(x.name for x in here.iterdir()) == ["loops_kp_weights.csv",
                                                      "loops_kp_weights_hysteresis.toml"]
    for extra, option in ((("-o", "no/such/dir/w.csv"), "--weights"),
                          (("--snippet", "h.txt"), "--snippet"), (("--plot", "f.xyz"), "--plot")):
        r = run_cli(*args, *extra, cwd=here)
        assert r.returncode == 2 and option in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and r.stdout == ""


def test_cli_a_fit_outside_its_bound_is_not_held_and_still_written(tmp_path):
    temps = record([50.0, 65.0, 80.0], 10.0, 110.0)
    strain = strain_of(temps) + 2e-4 * np.random.default_rng(1).standard_normal(len(temps))
    p = write(tmp_path, temps, strain)
    args = ("identify", str(p), "--temp-col", "T_K", "--output-col", "strain", "--temp-unit",
            "K-above-ambient", "--json", "fit.json")
    r = run_cli(*args, "--max-rms-pct", "0.01", cwd=tmp_path)
    fit = json.loads((tmp_path / "fit.json").read_text())
    assert r.returncode == 1 and fit["rms_pct"] > 0.01
    assert r.stdout.startswith("NOT HELD: KP identification: the fit's rms error is")
    assert (tmp_path / "loops_kp_weights.csv").exists()
    for bad in ("0", "-1", "nan", "101"):
        r = run_cli(*args, "--max-rms-pct", bad, cwd=tmp_path)
        assert r.returncode == 2 and "--max-rms-pct" in r.stderr and "Traceback" not in r.stderr


def test_cli_bad_data_exit_2_without_traceback(tmp_path):
    p = write(tmp_path, np.linspace(10, 100, 50), np.linspace(0.04, 0.0, 50))
    r = run_cli("identify", str(p), "--temp-col", "T_K", "--output-col", "strain",
                "--temp-unit", "K-above-ambient", cwd=tmp_path)
    assert r.returncode == 2
    assert "never reverses" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "loops_kp_weights.csv").exists()
