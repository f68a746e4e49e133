"""Run the compiled code's inputs and write every output to an .npz, so the same run
with ``NUMBA_DISABLE_JIT=1`` (the Python form of the same source) can be compared with it
(tests/test_compiled_forms.py):

    python -m tests.helpers.forms OUT.npz

- every packaged preset and the example law's bench through the offline loop (at most
  ``MAX_S`` simulated: the start, the disturbance, the settling);
- the firmware on random inputs: fresh or stale samples, NaN and out-of-range angles,
  E2E error bursts, measured temperatures up to the limits, arm/disarm/trip/clear;
- the supervisor alone on requests no law of ours makes (both wires, NaN, beyond 1);
- the encoder on random angles, late samples and noise;
- the KP commit on a random temperature walk.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
MAX_S = 0.4
EXAMPLE = ROOT / "examples" / "example_law" / "example_pd.toml"


def presets(out: dict) -> None:
    from hil.bench import benches, config
    from hil.bench import assembly
    for name in [*benches.names(), str(EXAMPLE)]:
        cfg = config.load(benches.resolve(name))
        res = assembly.simulate(cfg, duration_s=min(MAX_S, cfg.scenario.duration_s))
        for col, values in res.series.items():
            out[f"sim/{Path(name).stem}/{col}"] = values


def firmware_random(out: dict, seed: int = 11, steps: int = 6000) -> None:
    """Mostly a sane loop (so it runs, heats and tracks), with every kind of bad input
    now and then; a fault is cleared and the firmware re-armed as soon as it allows."""
    from firmware_model.dbc_facts import ControllerFault, ControllerState as S
    from hil.bench import build, config
    cfg = config.load(ROOT / "bench_configs" / "paper_setpoint.toml")
    fw = build.firmware(cfg)
    rng = np.random.default_rng(seed)
    e2e, rows = 0, []
    for _ in range(steps):
        if fw.state == S.FAULT:
            fw.clear_fault()
        if fw.state == S.IDLE:
            fw.arm()
        r = rng.random()
        if r < 0.002:
            fw.disarm()
        elif r < 0.004:
            fw.trip(int(rng.choice([ControllerFault.RIG_FAULT, ControllerFault.OVERRUN])))
        if rng.random() < 0.004:
            e2e += int(rng.integers(0, 6))           # bursts past the tolerance too
        bad = rng.random()
        theta = rng.normal(0.2, 0.05) if bad > 0.005 else (math.nan if bad < 0.002 else 0.9)
        omega = rng.normal(0.0, 2.0) if bad > 0.003 or bad < 0.002 else math.inf
        tp = rng.uniform(0.0, 70.0) if rng.random() < 0.995 else rng.uniform(100.0, 125.0)
        tn = rng.uniform(0.0, 70.0) if rng.random() < 0.5 else math.nan
        fresh = rng.random() < 0.97
        age = 0 if fresh else int(rng.integers(-1, 14))
        fw.update(fresh, age, e2e, theta, omega, tp, tn)
        s = fw.supervisor
        rows.append([fw.duty_pos, fw.duty_neg, fw.state, fw.fault, fw.first_fault, fw.ran,
                     fw.theta_d, fw.req_pos, fw.req_neg, s.temp_pos_K, s.temp_neg_K, s.derate,
                     s.e2e_in_window, s.sample_ok, s.request_ok, *fw.telemetry_values(),
                     fw.law.z_dot, fw.law.u_dot, fw.law.accel_f])
    out["firmware/random"] = np.array(rows, dtype=float)


def supervisor_random(out: dict, seed: int = 13, steps: int = 4000) -> None:
    """The supervisor alone, on requests no law of ours makes: both wires, NaN, > 1."""
    from firmware_model.dbc_facts import ControllerState as S
    from firmware_model.supervisor import Supervisor, SupervisorLimits
    sup = Supervisor(SupervisorLimits(
        dt_s=1e-3, stale_after_s=5e-3, e2e_error_tolerance=2, e2e_window_s=10e-3,
        max_angle_rad=0.5, max_rate_rad_s=40.0, p_max_W=5.0, cooling_rate_per_s=15.0,
        heating_gain_K_per_J=400.0, derate_start_K=80.0, temp_limit_K=100.0,
        max_duty_slew_per_s=200.0))
    sup.boot_done()
    rng = np.random.default_rng(seed)
    e2e, nan_left, rows = 0, 0, []
    for _ in range(steps):
        if sup.state == S.FAULT:
            sup.clear_fault()
        if sup.state == S.IDLE:
            sup.arm()
        if rng.random() < 0.003:
            e2e += int(rng.integers(0, 5))
        if rng.random() < 0.01:
            nan_left = int(rng.integers(1, 9))         # non-finite requests for a while
        nan_left -= 1
        pos = rng.uniform(-0.2, 1.3) if nan_left < 0 else math.nan
        neg = 0.0 if rng.random() < 0.995 else rng.uniform(0.0, 1.0)      # interlock now and then
        if rng.random() < 0.5:
            pos, neg = neg, pos
        age = 0 if rng.random() < 0.98 else int(rng.integers(0, 8))
        sup.step(age, e2e, rng.normal(0.0, 0.15), rng.normal(0.0, 8.0), pos, neg,
                 rng.uniform(0.0, 95.0) if rng.random() < 0.3 else math.nan, math.nan)
        rows.append([sup.duty_pos, sup.duty_neg, sup.state, sup.fault, sup.fault_tick,
                     sup.temp_pos_K, sup.temp_neg_K, sup.derate, sup.e2e_in_window,
                     sup.sample_ok, sup.request_ok])
    out["supervisor/random"] = np.array(rows, dtype=float)


def encoder_random(out: dict, seed: int = 5, steps: int = 2000) -> None:
    from hil.physics.sensor import Encoder
    rng = np.random.default_rng(seed)
    enc = Encoder(4096, 1e-3, 300.0, angle_noise_deg=0.05, seed=seed)
    rows = []
    for _ in range(steps):
        late = rng.random() < 0.1
        enc.sample(rng.normal(0.0, 0.3), float(rng.uniform(1e-4, 5e-3)) if late else None)
        rows.append([enc.angle, enc.rate])
    out["encoder/random"] = np.array(rows)


def kp_random(out: dict, seed: int = 3, steps: int = 20_000) -> None:
    from hil.physics.hysteresis import KPHysteresis
    rng = np.random.default_rng(seed)
    kp = KPHysteresis.gaussian(20, 30.0, 100.0, 73.0, 47.0, 3.0, 2.5e-4)
    t, hs = 0.0, []
    for _ in range(steps):
        t = rng.uniform(-10.0, 130.0) if rng.random() < 0.02 else t + rng.normal(0.0, 0.5)
        hs.append(kp.update(t))
    out["kp/random"] = np.array(hs)
    out["kp/kernels"] = kp.kernels.copy()


def main(path: str) -> None:
    out: dict = {}
    for part in (presets, firmware_random, supervisor_random, encoder_random, kp_random):
        part(out)
    np.savez(path, **out)


if __name__ == "__main__":
    main(sys.argv[1])
