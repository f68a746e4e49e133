"""``sma-hil identify`` and ``sma-hil identify-thermal``.

Each says first whether its fit held.  KP: the rms error within ``--max-rms-pct`` of the
output span, 3 % by default (published KP and Preisach fits of measured SMA loops reach
1.3-1.6 %).  Thermal: a and b positive and determined by the record, each standard error
within ``--max-rel-se-pct`` of its value (10 % by default); its rms error is the sensor's
noise on a good record, so it is reported, not judged.  A fit that did not hold is still
written (exit 1): the figures say where it misses.

Only argparse here at import time: the parser is built for every ``sma-hil`` call, so
numpy, scipy and matplotlib are imported inside ``run_*``.  Every user mistake is a
ConfigError (one line, exit 2); the figures go to stdout and, with --json, to a file.
"""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from hil.app import options as o
from hil.identify import DEFAULT_SMOOTH

DEFAULT_MAX_RMS_PCT, DEFAULT_MAX_REL_SE_PCT = 3.0, 10.0
LEVELS_RANGE = (4, 60)   # below 4 the default grid has no room for its margins; above 60
                         # the 1830 weights outnumber any loop record's information


def _temp_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--temp-col", required=True, metavar="NAME", help="temperature column")
    p.add_argument("--temp-unit", required=True, choices=("C", "K-above-ambient"),
                   help="unit of the temperature column: C (degrees Celsius, needs "
                        "--ambient-C; the model uses T_C - ambient_C) or K-above-ambient "
                        "(the model's own)")
    p.add_argument("--ambient-C", type=o.real, metavar="DEGC",
                   help="ambient temperature of the record, with --temp-unit C")
    p.add_argument("--json", metavar="PATH", help="write every figure as JSON")
    p.add_argument("--plot", metavar="PATH", help="figure: data against model (PNG/PDF/SVG)")


def add_parser(sub) -> None:
    """Both commands: the KP weights, and a and b of eq. (3)."""
    for name, main, add_arguments, help_, description in (
            ("identify", run_identify, add_arguments_identify,
             "KP hysteresis weights from measured temperature/strain loops",
             "Fit the KP operator's weights theta_ij >= 0 and linear term m to measured loops "
             "(major loop, reversal curves) by non-negative least squares; write a weights CSV "
             "and the [hysteresis] section that uses it (docs/identify.md)."),
            ("identify-thermal", run_thermal, add_arguments_thermal,
             "a and b of eq. (3) from a heating/cooling record",
             "Fit dT/dt = -a T + b P (exact step, power held between samples) to a record of "
             "time, heater power and wire temperature; standard errors from the least-squares "
             "covariance (docs/identify.md).")):
        add_arguments(o.command(sub, name, main, bench=None, help=help_,
                                description=description))


def add_arguments_identify(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", metavar="DATA.csv",
                   help="measured loops: comma-separated, one header row, '#' lines skipped")
    p.add_argument("--time-col", metavar="NAME",
                   help="time column (optional; checked to increase, not used by the fit: the "
                        "operator is rate-independent)")
    p.add_argument("--output-col", required=True, metavar="NAME",
                   help="strain (or any output: resistance, angle) column")
    _temp_args(p)
    sign = p.add_mutually_exclusive_group()
    sign.add_argument("--invert", dest="invert", action="store_true", default=None,
                      help="the output falls as the wire heats (strain does): flip it")
    sign.add_argument("--no-invert", dest="invert", action="store_false",
                      help="the output rises as the wire heats: keep it")
    p.add_argument("--max-rms-pct", type=o.real, default=DEFAULT_MAX_RMS_PCT, metavar="PCT",
                   help="the fit holds when its rms error is within PCT %% of the output "
                        f"span (default {DEFAULT_MAX_RMS_PCT:g})")
    p.add_argument("--levels", type=int, default=20, metavar="K",
                   help="grid levels K, %d..%d (default: %%(default)s)" % LEVELS_RANGE)
    p.add_argument("--t-min-K", type=o.real, metavar="K",
                   help="grid bottom [K above ambient] (with --t-max-K; default: one grid "
                        "step below the data, at least 0)")
    p.add_argument("--t-max-K", type=o.real, metavar="K",
                   help="grid top [K above ambient] (default: one grid step above the data)")
    p.add_argument("--smooth", type=o.real, metavar="LAMBDA", default=None,
                   help="Tikhonov smoothing of neighbouring weights, >= 0; 0 is plain NNLS "
                        f"(default: {DEFAULT_SMOOTH:g}, chosen by held-out error: docs/identify.md)")
    p.add_argument("--linear-per-K", type=o.real, metavar="M",
                   help="fix the linear term m [1/K] in (0, 0.1) instead of fitting it")
    p.add_argument("-o", "--weights", metavar="PATH",
                   help="weights CSV to write (default: DATA_kp_weights.csv in the current "
                        "directory, DATA the data file's name)")
    p.add_argument("--snippet", metavar="PATH",
                   help="[hysteresis] section to write (default: the weights path with "
                        "_hysteresis.toml)")


def add_arguments_thermal(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", metavar="DATA.csv",
                   help="heating/cooling record: comma-separated, one header row")
    p.add_argument("--time-col", required=True, metavar="NAME", help="time column [s]")
    p.add_argument("--power-col", required=True, metavar="NAME",
                   help="heater power column [W], held from each sample to the next")
    p.add_argument("--max-rel-se-pct", type=o.real, default=DEFAULT_MAX_REL_SE_PCT,
                   metavar="PCT", help="the fit holds when a and b are positive and each "
                   f"standard error is within PCT %% of its value (default "
                   f"{DEFAULT_MAX_REL_SE_PCT:g})")
    _temp_args(p)


def _temperature(args, cols):
    from hil.identify import data
    return data.temperature_above_ambient(args.data, cols["--temp-col"], args.temp_unit,
                                          args.ambient_C)


def _unit_text(args) -> str:
    if args.temp_unit == "C":
        return f"degC, ambient {args.ambient_C:g} degC: T_model = T - {args.ambient_C:g}"
    return "K above ambient (used as is)"


def _options(args):
    from drivers.errors import ConfigError
    from hil.identify.kp import M_MAX
    path = args.data
    lo, hi = LEVELS_RANGE
    if not lo <= args.levels <= hi:
        raise ConfigError(path, "--levels", f"{args.levels}: allowed {lo}..{hi}")
    if (args.t_min_K is None) != (args.t_max_K is None):
        raise ConfigError(path, "--t-min-K", "give both --t-min-K and --t-max-K, or neither "
                                             "(the grid then follows the data)")
    if args.t_min_K is not None:
        if not (math.isfinite(args.t_min_K) and args.t_min_K >= 0):
            raise ConfigError(path, "--t-min-K", f"{args.t_min_K:g}: allowed >= 0 (the bench "
                                                 "file's hysteresis.t_min_K range)")
        if not (math.isfinite(args.t_max_K) and args.t_max_K > args.t_min_K):
            raise ConfigError(path, "--t-max-K", f"{args.t_max_K:g}: must exceed --t-min-K")
    smooth = DEFAULT_SMOOTH if args.smooth is None else args.smooth
    if not (math.isfinite(smooth) and smooth >= 0):
        raise ConfigError(path, "--smooth", f"{smooth:g}: allowed a number >= 0")
    m = args.linear_per_K
    if m is not None and not 0 < m < M_MAX:
        raise ConfigError(path, "--linear-per-K", f"{m:g}: allowed 0 < m < {M_MAX:g}")
    return smooth


def _check_bound(path: str, option: str, b: float) -> None:
    from drivers.errors import ConfigError
    if not (math.isfinite(b) and 0 < b <= 100):
        raise ConfigError(path, option, f"{b:g}: allowed 0 < PCT <= 100")


def _outputs(args) -> tuple[Path, Path]:
    """The weights and snippet paths, checked before any work (exit 2).  By default in the
    current directory: never beside the data, which may be the installed package's."""
    from hil.outcome.outputs import check
    data = Path(args.data)
    w = Path(args.weights) if args.weights else Path(data.stem + "_kp_weights.csv")
    s = Path(args.snippet) if args.snippet else w.with_name(w.stem + "_hysteresis.toml")
    check("--weights", str(w), "csv")
    check("--snippet", str(s), "toml")
    return w, s


def _check_outputs(args) -> None:
    """The figure outputs, before any work (hil.outcome.outputs: exit status 2)."""
    from hil.outcome.outputs import check
    check("--json", args.json, "json")
    check("--plot", args.plot, "plot")


def _write_text(path: Path, text: str) -> None:
    from hil.outcome.outputs import replacing
    with replacing(str(path)) as f:
        f.write(text)


def _command(args, grid, smooth, inverted) -> str:
    """The command that reproduces this fit (written into the snippet)."""
    parts = ["sma-hil identify", args.data]
    if args.time_col:
        parts += ["--time-col", args.time_col]
    parts += ["--temp-col", args.temp_col, "--output-col", args.output_col,
              "--temp-unit", args.temp_unit]
    if args.ambient_C is not None:
        parts += ["--ambient-C", f"{args.ambient_C:g}"]
    parts += ["--invert" if inverted else "--no-invert", "--levels", str(grid.levels)]
    if args.t_min_K is not None:
        parts += ["--t-min-K", f"{args.t_min_K:g}", "--t-max-K", f"{args.t_max_K:g}"]
    parts += ["--smooth", f"{smooth:g}"]
    if args.linear_per_K is not None:
        parts += ["--linear-per-K", f"{args.linear_per_K:g}"]
    return " ".join(parts)


def run_identify(args) -> int:
    import numpy as np

    from hil.outcome import report, verdict as vd
    from hil.identify import data, kp

    _check_bound(args.data, "--max-rms-pct", args.max_rms_pct)
    w_path, s_path = _outputs(args)
    smooth = _options(args)
    _check_outputs(args)
    w_path, s_path = _outputs(args)
    wanted = {"--temp-col": args.temp_col, "--output-col": args.output_col}
    if args.time_col:
        wanted["--time-col"] = args.time_col
    cols = data.read_columns(args.data, wanted)
    if args.time_col:
        data.check_time(args.data, cols["--time-col"])
    temps = _temperature(args, cols)
    out = cols["--output-col"]
    kp.check_loops(args.data, temps, out)
    y, inverted, reason, (o_lo, o_hi) = kp.normalise(out, temps, args.invert)
    if args.t_min_K is None:
        grid, grid_rule = kp.default_grid(temps, args.levels), "from the data (one step beyond)"
    else:
        grid, grid_rule = kp.Grid(args.levels, args.t_min_K, args.t_max_K), "given"
    f = kp.fit(temps, y, grid, smooth, args.linear_per_K)
    if not f.m < kp.M_MAX:
        from drivers.errors import ConfigError
        raise ConfigError(args.data, "--linear-per-K",
                          f"the fitted m = {f.m:.3g} 1/K is not < {kp.M_MAX:g} (the bench "
                          "file's limit): the output keeps rising outside the loop; fix m "
                          "with --linear-per-K")
    rel = os.path.relpath(w_path, s_path.parent)
    source = _command(args, grid, smooth, inverted)
    snippet = kp.bench_snippet(f, rel, source)
    n_rev = kp.significant_reversals(temps)
    rows = {
        "points": len(temps),
        "temperature": f"{args.temp_col!r}, {_unit_text(args)}; "
                       f"{float(np.min(temps)):.4g}..{float(np.max(temps)):.4g} K",
        "temperature reversals": n_rev,
        "output": f"{args.output_col!r}, {o_lo:.4g}..{o_hi:.4g} mapped to -1..+1",
        "output sign": ("inverted" if inverted else "kept") + f" ({reason})",
        "grid": f"K = {grid.levels}, {grid.t_min_K:.4g}..{grid.t_max_K:.4g} K, "
                f"step {grid.a_K:.4g} K ({grid_rule})",
        "regularisation lambda": smooth,
        "m [1/K]": f"{f.m:.4g} ({'fitted, >= %g' % kp.M_FLOOR if f.m_fitted else 'fixed'})",
        "sum of weights": float(f.weights.sum()),
        "rms_pct [% of output span]": f.rms_pct,
        "max_error_pct [% of output span]": f.max_error_pct,
        "weights": str(w_path),
        "bench snippet": str(s_path),
    }
    v, bound = vd.Verdict("KP identification"), args.max_rms_pct
    v.add("rms_pct", bool(f.rms_pct <= bound), round(f.rms_pct, 4), f"<= {bound:g} %",
          f"the fit's rms error is {f.rms_pct:.3g} % of the output span (at most {bound:g} % "
          "allowed)")
    out = {"verdict": v.as_dict(),
           "data": args.data, "points": len(temps), "rms_pct": f.rms_pct,
           "max_error_pct": f.max_error_pct, "levels": grid.levels, "t_min_K": grid.t_min_K,
           "t_max_K": grid.t_max_K, "a_K": grid.a_K, "grid_rule": grid_rule,
           "smooth": smooth, "linear_per_K": f.m, "m_fitted": f.m_fitted,
           "inverted": inverted, "sign_reason": reason, "temp_unit": args.temp_unit,
           "ambient_C": args.ambient_C, "temperature_reversals": n_rev,
           "output_min": o_lo, "output_max": o_hi, "weights": str(w_path),
           "snippet": str(s_path)}
    writers = [("--weights", str(w_path), lambda: kp.write_weights(w_path, f.weights)),
               ("--snippet", str(s_path), lambda: _write_text(s_path, snippet))]
    writers += [w for w in (
        ("--json", args.json, lambda: report.write_json(args.json, out)),
        ("--plot", args.plot, lambda: kp.plot_fit(args.plot, temps, f,
                                                  f"KP fit of {Path(args.data).name}"))) if w[1]]
    lines = [v.headline(), report.table(rows, f"KP identification of {args.data}"),
             f"  use: copy the [hysteresis] section of {s_path} into a bench file beside "
             f"{w_path.name}"]
    # the verdict first, then the files (hil/outcome/report.py, deliver)
    return report.deliver(lines, writers, vd.exit_status(None, v))


def run_thermal(args) -> int:
    from hil.outcome import report, verdict as vd
    from hil.identify import data, thermal

    _check_bound(args.data, "--max-rel-se-pct", args.max_rel_se_pct)
    _check_outputs(args)
    cols = data.read_columns(args.data, {"--time-col": args.time_col,
                                         "--power-col": args.power_col,
                                         "--temp-col": args.temp_col})
    t, p = cols["--time-col"], cols["--power-col"]
    temp = _temperature(args, cols)
    thermal.check_record(args.data, t, p, temp)
    f = thermal.fit(t, p, temp)
    rows = dict(f.rows(), temperature=_unit_text(args),
                uncertainty="standard errors from the least-squares covariance "
                            "(independent noise assumed)")
    v = vd.Verdict("eq. (3) identification")
    bound = args.max_rel_se_pct
    for name, value, se in (("a", f.a, f.se_a), ("b", f.b, f.se_b)):
        rel = 100.0 * se / value if value > 0 and math.isfinite(se) else math.inf
        v.add(f"{name}_determined", bool(rel <= bound), None if math.isinf(rel) else round(rel, 3),
              f"> 0, s.e. <= {bound:g} %", f"{name} = {value:.4g} +/- {se:.2g}: "
              + ("not positive" if value <= 0 else f"s.e. {rel:.3g} % of it (at most "
                 f"{bound:g} %: the record does not determine it)"))
    out = {"verdict": v.as_dict(),
           "data": args.data, "points": f.n, "cooling_rate_per_s": f.a, "se_a": f.se_a,
           "heating_gain_K_per_J": f.b, "se_b": f.se_b, "t0_K": f.t0, "se_t0": f.se_t0,
           "rms_K": f.rms_K, "max_error_K": f.max_error_K,
           "residual_lag1": f.residual_lag1, "initial_guess": list(f.initial_guess),
           "uncertainty": "least-squares covariance standard errors",
           "temp_unit": args.temp_unit, "ambient_C": args.ambient_C}
    writers = [w for w in (
        ("--json", args.json, lambda: report.write_json(args.json, out)),
        ("--plot", args.plot, lambda: thermal.plot_fit(args.plot, t, p, temp, f,
                                                       f"eq. (3) fit of {Path(args.data).name}")))
        if w[1]]
    lines = [v.headline(), report.table(rows, f"eq. (3) identification of {args.data}"),
             f"  bench: [thermal] cooling_rate_per_s = {f.a:.5g}, heating_gain_K_per_J = {f.b:.5g}"]
    return report.deliver(lines, writers, vd.exit_status(None, v))
