"""``sma-hil bench-plant``: what one plant step costs, and the whole offline loop.

Measured in one run, in alternating rounds (so a machine that slows down mid-run slows
every figure alike), on the duties of the bench's own closed loop replayed over and
over (so the wires' temperatures sweep the KP grid as in use):
  1. the plant step as the loop runs it: the O(K) KP commit (both wires);
  2. the same step with the full KP update over every kernel, compiled (the reference);
  3. a baseline: the KP update done with numpy, one call per step (the usual Python way);
and then the whole offline loop's real-time factor (``sma-hil sim``'s figure), the median
of several runs.  Held when the two compiled steps end in the same state (the same
kernels bit for bit, the state within 1e-12) and the loop latched no fault; the
figures are printed after the verdict.
"""
from __future__ import annotations

import statistics
import time

import numpy as np

from firmware_model.dbc_facts import ControllerFault
from hil.outcome import report, summary, verdict as vd
from hil.physics.jit import njit
from hil.physics.plant import advance

ROUNDS, LOOP_RUNS = 5, 11


def _numpy_baseline(kp, n: int) -> float:
    """us per step of a per-call numpy KP update for both wires (the baseline)."""
    k = np.full((2, len(kp.weights)), -1.0)
    tmp = np.empty(len(kp.weights))
    t = np.linspace(0, 100, n)
    t0 = time.perf_counter()
    prev = 0.0
    for i in range(n):
        x = t[i]
        for w in range(2):
            s = kp.s_hi if x >= prev else kp.s_lo
            np.subtract(x, s, out=tmp)
            tmp *= kp.two_over_a
            tmp -= 1.0
            np.clip(tmp, -1.0, 1.0, out=tmp)
            (np.maximum if x >= prev else np.minimum)(k[w], tmp, out=k[w])
            float(k[w] @ kp.weights)
        prev = x
    return (time.perf_counter() - t0) / n * 1e6


@njit
def _ticks(state, kernels, aux, s_lo, s_hi, weights, prm, powers, f_a, n_sub, ticks, full):
    """``ticks`` controller ticks of the recorded powers and forces, cyclically: the plant
    as the compiled loop drives it, without the loop."""
    for k in range(ticks):
        j = k % f_a.shape[0]
        advance(state, kernels, aux, s_lo, s_hi, weights, prm, powers[j, 0], powers[j, 1],
                f_a[j], n_sub, full)


def _replay(plant, powers, f_a, n_sub: int, steps: int) -> float:
    """us per plant step over ``steps`` steps of the recorded ticks."""
    ticks = max(1, steps // n_sub)
    t0 = time.perf_counter()
    _ticks(*plant.arrays(), powers, f_a, n_sub, ticks, plant.full_kp)
    return (time.perf_counter() - t0) / (ticks * n_sub) * 1e6


def run(args, cfg, bench: str) -> int:
    from hil.bench import build
    from hil.bench import assembly
    first = assembly.simulate(cfg)                 # its duties drive the plant below
    s = first.series
    powers = np.column_stack([s["power_pos_W"], s["power_neg_W"]]).astype(float)
    f_a = s["force_a_N"].astype(float)
    n_sub = build.plant_substeps(cfg)
    fast, full = build.plant(cfg), build.plant(cfg)
    full.full_kp = True
    for p in (fast, full):                        # compiled code loads outside the timing
        _ticks(*p.arrays(), powers, f_a, n_sub, 0, p.full_kp)
    per_round = max(n_sub, args.steps // ROUNDS)
    t_fast, t_full, t_np = [], [], []
    kp = build.hysteresis(cfg)
    for _ in range(ROUNDS):
        t_fast.append(_replay(fast, powers, f_a, n_sub, per_round))
        t_full.append(_replay(full, powers, f_a, n_sub, per_round))
        t_np.append(_numpy_baseline(kp, max(200, per_round // 10)))
    same = bool(np.array_equal(fast.kernels, full.kernels)
                and np.allclose(fast.state, full.state, rtol=0.0, atol=1e-12))
    loops = [first.metrics] + [assembly.simulate(cfg).metrics for _ in range(LOOP_RUNS - 1)]
    rtf = sorted(m["real_time_factor"] for m in loops)
    step, step_full, base = (statistics.median(x) for x in (t_fast, t_full, t_np))
    v = vd.Verdict("plant benchmark")
    vd.check_faults(v, ControllerFault(loops[-1]["supervisor_first_fault"]).name, None, None)
    v.add("same_state", same, "equal" if same else "differ", "O(K) = full update",
          "the O(K) and the full KP step ended in different states",
          group="the O(K) step's state against the full update's")
    rows = {
        "K levels": cfg.hysteresis.levels, "plant dt [s]": cfg.sim.plant_dt_s,
        "plant steps timed per form": ROUNDS * per_round,
        "plant step, O(K) KP commit, both wires [us]": step,
        "plant step, full KP update compiled, both wires [us]": step_full,
        "KP update, numpy per call, both wires [us] (baseline)": base,
        "speed-up O(K) vs full compiled": step_full / step,
        "speed-up O(K) vs numpy baseline": base / step,
        "plant alone (O(K)), simulated s per wall s": cfg.sim.plant_dt_s / (step * 1e-6),
        "controller rate [Hz]": cfg.controller.rate_Hz,
        "whole offline loop compiled": bool(loops[-1]["compiled_loop"]),
        f"whole offline loop, real-time factor (median of {LOOP_RUNS})": statistics.median(rtf),
        "whole offline loop, real-time factor min / max": f"{rtf[0]:.4g} / {rtf[-1]:.4g}",
        "whole offline loop per tick [us] (median)":
            1e6 / (cfg.controller.rate_Hz * statistics.median(rtf)),
    }
    writers = [("--json", args.json, lambda: report.write_json(
        args.json, dict(rows, bench=bench, verdict=v.as_dict())))] if args.json else []
    # the verdict first, then the file (hil/outcome/report.py, deliver)
    return report.deliver([*summary.verdict_lines(v.as_dict()),
                           report.table(rows, f"plant benchmark ({bench})")], writers,
                          vd.exit_status(None, v))
