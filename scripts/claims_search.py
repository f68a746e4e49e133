"""The claims map's per-cell search: gains tuned for one rig, one timing and one claim.

A cell is a rig (hysteresis gap and band sigma, cooling rate a, heater power P_max,
spring k_s) with a timing (loop rate, actuation delay, the encoder's rate-filter
corner).  For each cell and claim (hil/measure/claims.py) :func:`search` runs a seeded
search on the claim's own figure (the maximum the claim is judged on):

1. ``draws`` log-uniform draws over the gains (``SPACE``), the packaged presets' gains
   (``library``) and the best of the cell before it in its chain (``warm``);
2. ``rounds`` rounds of ``per_round`` log-normal perturbations of the best four by the
   nominal figure (spread halving each round);
3. the best ``robust_top`` distinct candidates run on every rig variant
   (``VARIANTS``: the rig 5 % faster cooling, 3 % softer, 3 % weaker, and all three;
   the firmware is designed for the nominal rig, ``sim.rig_*_factor``), the robust
   figure being the worst of the nominal and the variants;
4. ``robust_rounds`` rounds of ``robust_per_round`` perturbations of the best two by the
   robust figure, each run nominally and on every variant;
5. the checks, on the best ``check_top`` candidates of each ranking: the plant step
   halved and the longer record (``Claim.long``), on the nominal rig and (for the
   robust ranking) on every variant too.  A candidate's checked figure is the largest
   of its figures over those runs; the cell's is the least checked figure among them.

6. later, after every search (:func:`polish`): the best of the cell's grid neighbours,
   run and checked here, replacing the cell's where its checked figure is lower.

A claim holds in a cell (nominally, or robustly) when that checked figure is below the
claim's threshold.  A run that is refused by the bench (``invalid``), latches a
supervisor fault (``fault``), heats a wire to its limit (``hot``), has a disturbance
window that did not start from the settled flap (``unsettled``: the flap rests off its
set-point or still swings), has no figure (``none``: never settles), or raises
(``error``), scores infinity and is counted by cause in the cell's record: nothing is
dropped.

The gains are searched as (lambda, proportional band, k_p / P_max, k_d / k_p, the
derivative filter's corner): the duty is w / P_max and the phase lead is k_d / k_p, so
these carry from one P_max to another.  The search is a generator: it yields the runs it
needs (lists of ``--set`` texts for the base bench) and receives their result rows (the
campaign engine's, ``hil.campaign.engine.run_sample``); scripts/claims_driver.py runs
many searches at once on a Dask cluster through ``hil.campaign.engine.run_batch``.
"""
from __future__ import annotations

import hashlib
import math
import shlex
from dataclasses import dataclass

import numpy as np

from hil.measure import claims

BENCH = "paper_setpoint"
HEAT_CENTER_K = 73.0
LEVELS = 36                       # 2 K between KP levels on [30, 100] K: a 2 K gap resolved

# (name, low, high) of the searched quantities, all log-uniform
SPACE = (("lambda_per_s", 20.0, 1e5), ("band_deg", 0.001, 30.0), ("kp_per_W", 0.5, 100.0),
         ("lead_s", 1e-4, 0.05), ("deriv_cutoff_Hz", 20.0, 10000.0))
VARIANTS = (("a x1.05", ("sim.rig_cooling_rate_factor=1.05",)),
            ("k_s x0.97", ("sim.rig_stiffness_factor=0.97",)),
            ("P_max x0.97", ("sim.rig_power_factor=0.97",)),
            ("all three", ("sim.rig_cooling_rate_factor=1.05", "sim.rig_stiffness_factor=0.97",
                           "sim.rig_power_factor=0.97")))


@dataclass(frozen=True)
class Claim:
    name: str
    sets: tuple               # the scenario as --set texts
    long: tuple               # the longer record's scenario


WINDOWS = "[[0.2, 0.25, 3.0], [0.35, 0.4, -3.0]]"
WINDOWS_LONG = "[[0.2, 0.25, 3.0], [0.35, 0.4, -3.0], [0.5, 0.55, 3.0], [0.65, 0.7, -3.0]]"
SINE = ('scenario.kind="sine"', "scenario.offset_deg=0.0", "scenario.amplitude_deg=7.0",
        f"scenario.freq_Hz={10.0!r}", "scenario.disturbance=[]")
CLAIMS = {
    # the +/-3 N windows after the flap has had 0.2 s to settle; the longer record has
    # four of them (every window counts: hil/measure/metrics.py)
    "disturbance": Claim("disturbance",
                         ('scenario.kind="setpoint"', "scenario.setpoint_deg=14.3",
                          f"scenario.disturbance={WINDOWS}", "scenario.duration_s=0.5"),
                         ('scenario.kind="setpoint"', "scenario.setpoint_deg=14.3",
                          f"scenario.disturbance={WINDOWS_LONG}", "scenario.duration_s=0.8")),
    # 7 deg about 0 (the wires hand over at every zero crossing): the transient (one
    # period), then 10 periods judged; the longer record 20
    "sine_10hz": Claim("sine_10hz", SINE + ("scenario.duration_s=1.1",),
                       SINE + ("scenario.duration_s=2.1",)),
    "settling": Claim("settling",
                      ('scenario.kind="setpoint"', "scenario.setpoint_deg=14.3",
                       "scenario.disturbance=[]", "scenario.duration_s=0.3"),
                      ('scenario.kind="setpoint"', "scenario.setpoint_deg=14.3",
                       "scenario.disturbance=[]", "scenario.duration_s=0.6")),
}


@dataclass(frozen=True)
class Cell:
    rate_Hz: float
    delay_s: float
    filter_Hz: float
    sigma_K: float
    gap_K: float
    a_per_s: float
    P_W: float
    k_s: float

    @property
    def key(self) -> str:
        return (f"r{self.rate_Hz:g}_d{self.delay_s * 1e6:g}us_f{self.filter_Hz:g}_s{self.sigma_K:g}"
                f"_g{self.gap_K:g}_a{self.a_per_s:g}_P{self.P_W:g}_k{self.k_s:g}")

    @property
    def plant_dt_s(self) -> float:
        """10 us (every delay of the map a whole number of steps), or a tenth of the
        period when that is shorter (20 kHz: 5 us)."""
        return min(1e-5, 0.1 / self.rate_Hz)

    def sets(self, plant_dt_s: float | None = None) -> list[str]:
        r = self.rate_Hz
        return [f"hysteresis.levels={LEVELS}", f"hysteresis.heat_center_K={HEAT_CENTER_K!r}",
                f"hysteresis.cool_center_K={HEAT_CENTER_K - self.gap_K!r}",
                f"hysteresis.sigma_K={self.sigma_K!r}",
                f"thermal.cooling_rate_per_s={self.a_per_s!r}", f"heater.max_power_W={self.P_W!r}",
                f"plant.stiffness_N_per_m={self.k_s!r}", f"sensor.rate_filter_Hz={self.filter_Hz!r}",
                # the duty may move full scale in a tick at any rate (the slew limit is a limiter)
                f"controller.rate_Hz={r!r}", f"rig.rate_Hz={r!r}", f"safety.max_duty_slew_per_s={r!r}",
                f"sim.plant_dt_s={plant_dt_s or self.plant_dt_s!r}",
                f"sim.actuation_delay_s={self.delay_s!r}",
                "controller.allow_condition_31_violation=true"]


def gains(cand: dict, P_W: float) -> dict:
    """A candidate (``SPACE``'s quantities) as the bench's controller keys."""
    kp = cand["kp_per_W"] * P_W
    return {"controller.lambda_per_s": cand["lambda_per_s"],
            "controller.proportional_band_deg": cand["band_deg"],
            "controller.kp_W": kp, "controller.kd_W_s": cand["lead_s"] * kp,
            "controller.deriv_cutoff_Hz": cand["deriv_cutoff_Hz"]}


def gain_sets(cand: dict, P_W: float) -> list[str]:
    return [f"{k}={v!r}" for k, v in gains(cand, P_W).items()]


def command(sets) -> str:
    """The ``sma-hil sim`` command that runs these overrides alone."""
    args = ["sma-hil", "sim", BENCH]
    for s in sets:
        args += ["--set", s]
    return shlex.join(args)


def library(bench_files) -> list[dict]:
    """The gains of packaged presets as candidates (their band from their own design)."""
    from hil.bench import build, config
    from firmware_model.design import saturation_z
    out = []
    for f in bench_files:
        cfg = config.load(f)
        c, b = cfg.controller, build.law_design(config.load(f))
        z = saturation_z(eps=b.gains.epsilon_rad_s, U_over_b1=b.design.U_over_b1, kp=c.kp_W,
                         p_max=cfg.heater.max_power_W)
        out.append({"lambda_per_s": c.lambda_per_s, "band_deg": math.degrees(z / c.lambda_per_s),
                    "kp_per_W": c.kp_W / cfg.heater.max_power_W, "lead_s": c.kd_W_s / c.kp_W,
                    "deriv_cutoff_Hz": c.deriv_cutoff_Hz})
    return out


def _clip(name: str, v: float) -> float:
    lo, hi = next((lo, hi) for n, lo, hi in SPACE if n == name)
    return float(min(max(v, lo), hi))


def draw(rng, n: int) -> list[dict]:
    return [{name: float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
             for name, lo, hi in SPACE} for _ in range(n)]


def perturb(rng, base: dict, spread: float, n: int) -> list[dict]:
    return [{name: _clip(name, base[name] * math.exp(spread * rng.standard_normal()))
             for name, _lo, _hi in SPACE} for _ in range(n)]


def score(claim: str, row: dict, temp_limit_K: float) -> tuple[float, str]:
    """(the claim's figure, or inf; why: ok / invalid / error / fault / hot / unsettled:
    a disturbance window hit a flap off its set-point / none: the run has no such
    figure, a loop that never settles)."""
    if row["status"] != "ok":
        return math.inf, row["status"]
    if row["supervisor_first_fault"] not in (None, "NONE"):
        return math.inf, "fault"
    if row["max_wire_temp_K"] is not None and row["max_wire_temp_K"] >= temp_limit_K:
        return math.inf, "hot"
    m = dict(row, scenario="sine" if claim == "sine_10hz" else "setpoint", disturbance_peaks=None)
    v = claims.figure(claim, m)
    if v is None and claim == "disturbance" and row["disturbance_unsettled_windows"]:
        return math.inf, "unsettled"
    return (math.inf, "none") if v is None else (v, "ok")


def seed_of(seed: int, cell: Cell, claim: str) -> list[int]:
    """The search's generator seed: (seed, the cell, the claim), stable across runs."""
    h = hashlib.sha256(f"{cell.key}/{claim}".encode()).digest()
    return [seed, int.from_bytes(h[:8], "little")]


@dataclass(frozen=True)
class Budget:
    """The search's size (the defaults: ~210 runs a search, scripts/claims_map.py)."""
    draws: int = 64
    rounds: int = 3
    per_round: int = 16
    robust_top: int = 4
    robust_rounds: int = 1
    robust_per_round: int = 8
    check_top: int = 4


def search(cell: Cell, claim: str, budget: Budget, seed: int, lib: list[dict],
           temp_limit_K: float, warm: list[dict] = ()):
    """Generator: yields lists of runs (each a list of --set texts), receives their rows,
    returns the cell's record (see the module docstring).  ``warm``: candidates to run
    beside the library and the draws (the best of a neighbouring cell: ``handover``)."""
    cl = CLAIMS[claim]
    rng = np.random.default_rng(seed_of(seed, cell, claim))
    cands: list[dict] = []          # {"gains": ..., "runs": {tag: (figure, why, row)}}
    causes: dict[str, int] = {}

    def runs_of(c: dict, tags) -> list[list[str]]:
        out = []
        for tag in tags:
            out.append(cell.sets(cell.plant_dt_s / 2 if tag.startswith("half") else None)
                       + gain_sets(c["gains"], cell.P_W)
                       + list(cl.long if tag.startswith("long") else cl.sets)
                       + list(dict(VARIANTS).get(tag.split("|")[-1], ())))
        return out

    def run(pairs):
        """pairs: (candidate, tag); tags: 'nominal', a variant's name, 'half|nominal',
        'long|nominal', 'long|<variant>'."""
        todo = [(c, t) for c, t in pairs if t not in c["runs"]]
        rows = yield [r for c, t in todo for r in runs_of(c, [t])]
        for (c, t), row in zip(todo, rows):
            v, why = score(claim, row, temp_limit_K)
            causes[why] = causes.get(why, 0) + 1
            c["runs"][t] = (v, why, {k: row.get(k) for k in KEEP})

    def nominal(c):
        return c["runs"]["nominal"][0]

    def robust(c):
        return max([nominal(c)] + [c["runs"][v][0] for v, _ in VARIANTS])

    def top(key, n, pool):
        ranked = sorted(pool, key=lambda c: (key(c), c["i"]))
        return ranked[:n]

    def new(gs):
        out = [{"i": len(cands) + j, "gains": g, "runs": {}} for j, g in enumerate(gs)]
        cands.extend(out)
        return out

    first = new(list(lib) + list(warm) + draw(rng, budget.draws))
    yield from run((c, "nominal") for c in first)
    spread = 0.5
    for _ in range(budget.rounds):
        best = top(nominal, 4, cands)
        share = [budget.per_round // len(best) + (j < budget.per_round % len(best))
                 for j in range(len(best))]
        fresh = new([g for b, n in zip(best, share) for g in perturb(rng, b["gains"], spread, n)])
        yield from run((c, "nominal") for c in fresh)
        spread /= 2
    variants = [v for v, _ in VARIANTS]
    yield from run((c, v) for c in top(nominal, budget.robust_top, cands) for v in variants)
    spread = 0.25
    for _ in range(budget.robust_rounds):
        pool = [c for c in cands if all(v in c["runs"] for v in variants)]
        best = top(robust, 2, pool)
        share = [budget.robust_per_round // len(best) + (j < budget.robust_per_round % len(best))
                 for j in range(len(best))]
        fresh = new([g for b, n in zip(best, share) for g in perturb(rng, b["gains"], spread, n)])
        yield from run((c, t) for c in fresh for t in ["nominal"] + variants)
        spread /= 2
    pool = [c for c in cands if all(v in c["runs"] for v in variants)]
    nom_top = top(nominal, budget.check_top, cands)
    rob_top = top(robust, budget.check_top, pool)
    yield from run([(c, t) for c in nom_top for t in ("half|nominal", "long|nominal")]
                   + [(c, t) for c in rob_top for t in ["half|nominal", "long|nominal"]
                      + [f"long|{v}" for v in variants]])

    def checked_nominal(c):
        return max(nominal(c), c["runs"]["half|nominal"][0], c["runs"]["long|nominal"][0])

    def checked_robust(c):
        return max([robust(c), c["runs"]["half|nominal"][0], c["runs"]["long|nominal"][0]]
                   + [c["runs"][f"long|{v}"][0] for v in variants])

    def record(c, checked, kind):
        figs = {t: v for t, (v, _w, _r) in c["runs"].items()}
        worst = max(figs, key=lambda t: (figs[t], t)) if figs else None
        base = [t for t in (["nominal"] if kind == "nominal" else ["nominal"] + variants)]
        return {"candidate": c["i"], "gains": gains(c["gains"], cell.P_W), "search": c["gains"],
                "figure": nominal(c) if kind == "nominal" else robust(c), "checked": checked(c),
                "base_runs": base, "figures": figs, "worst_run": worst,
                "rows": {t: r for t, (_v, _w, r) in c["runs"].items()},
                "command": command(runs_of(c, ["nominal"])[0])}

    best_n = min(nom_top, key=lambda c: (checked_nominal(c), c["i"]))
    best_r = min(rob_top, key=lambda c: (checked_robust(c), c["i"])) if rob_top else None
    handover = ([c["gains"] for c in top(nominal, 4, cands)]
                + [c["gains"] for c in top(robust, 2, pool)])
    return {"cell": cell.__dict__, "key": cell.key, "claim": claim,
            "threshold": claims.THRESHOLD[claim],
            "runs": sum(causes.values()), "causes": causes, "candidates": len(cands),
            "warm": len(warm), "handover": handover,
            "nominal": record(best_n, checked_nominal, "nominal"),
            "robust": None if best_r is None else record(best_r, checked_robust, "robust"),
            "all": [{"i": c["i"], "search": c["gains"],
                     "figures": {t: v for t, (v, _w, _r) in c["runs"].items()},
                     "why": {t: w for t, (_v, w, _r) in c["runs"].items()}} for c in cands]}


def polish(cell: Cell, claim: str, own: dict, foreign: list[tuple[str, dict]],
           temp_limit_K: float):
    """Generator: the best gains of neighbouring cells (``foreign``: (their key, the
    search's quantities)) run in this cell, after every search has finished, so that a
    good gain set found one grid step away is not missed here by the luck of a search.
    Lazy: a candidate's checks run only when its nominal (or robust) figure is below this
    cell's checked one.  Returns ``own`` with its nominal / robust record replaced where
    a foreign candidate's checked figure is lower, and ``polish``: what was tried."""
    cl = CLAIMS[claim]
    variants = [v for v, _ in VARIANTS]
    seen, cands, causes = set(), [], {}
    for src, g in foreign:
        k = tuple(round(g[n], 12) for n, _lo, _hi in SPACE)
        if k not in seen:
            seen.add(k)
            cands.append({"i": len(cands), "gains": g, "runs": {}, "from": src})

    def run(pairs):
        todo = [(c, t) for c, t in pairs if t not in c["runs"]]
        rows = yield [_sets(cell, cl, c, t) for c, t in todo]
        for (c, t), row in zip(todo, rows):
            v, why = score(claim, row, temp_limit_K)
            causes[why] = causes.get(why, 0) + 1
            c["runs"][t] = (v, why, {k: row.get(k) for k in KEEP})

    def fig(c, t):
        return c["runs"][t][0]

    def robust(c):
        return max(fig(c, t) for t in ["nominal"] + variants)

    def checked_nominal(c):
        return max(fig(c, t) for t in ("nominal", "half|nominal", "long|nominal"))

    def checked_robust(c):
        return max([robust(c), fig(c, "half|nominal"), fig(c, "long|nominal")]
                   + [fig(c, f"long|{v}") for v in variants])

    out = dict(own)
    n_best, r_best = own["nominal"]["checked"], own["robust"]["checked"]
    yield from run((c, "nominal") for c in cands)
    hope_n = [c for c in cands if fig(c, "nominal") < n_best]
    hope_r = [c for c in cands if fig(c, "nominal") < r_best]
    yield from run([(c, t) for c in hope_n for t in ("half|nominal", "long|nominal")]
                   + [(c, v) for c in hope_r for v in variants])
    hope_r = [c for c in hope_r if robust(c) < r_best]
    yield from run((c, t) for c in hope_r for t in ["half|nominal", "long|nominal"]
                   + [f"long|{v}" for v in variants])
    improved = {}
    for kind, hope, checked, best in (("nominal", hope_n, checked_nominal, n_best),
                                      ("robust", hope_r, checked_robust, r_best)):
        if hope:
            c = min(hope, key=lambda c: (checked(c), c["i"]))
            if checked(c) < best:
                out[kind] = _record(cell, cl, c, checked(c),
                                    fig(c, "nominal") if kind == "nominal" else robust(c))
                out[kind]["found_in"] = c["from"]
                improved[kind] = c["from"]
    before = own.get("polish", {"tried": 0, "runs": 0, "causes": {}, "improved": []})
    if isinstance(before["improved"], dict):     # a single pass's record
        before = dict(before, improved=[before["improved"]])
    total = dict(before["causes"])
    for k, n in causes.items():
        total[k] = total.get(k, 0) + n
    out["polish"] = {"tried": before["tried"] + len(cands),
                     "runs": before["runs"] + sum(causes.values()), "causes": total,
                     "improved": list(before["improved"]) + [improved]}
    return out


def _sets(cell: Cell, cl: Claim, c: dict, tag: str) -> list[str]:
    """The --set texts of candidate ``c``'s run ``tag`` (as in ``search``)."""
    return (cell.sets(cell.plant_dt_s / 2 if tag.startswith("half") else None)
            + gain_sets(c["gains"], cell.P_W)
            + list(cl.long if tag.startswith("long") else cl.sets)
            + list(dict(VARIANTS).get(tag.split("|")[-1], ())))


def _record(cell: Cell, cl: Claim, c: dict, checked: float, figure: float) -> dict:
    figs = {t: v for t, (v, _w, _r) in c["runs"].items()}
    return {"candidate": c["i"], "gains": gains(c["gains"], cell.P_W), "search": c["gains"],
            "figure": figure, "checked": checked, "figures": figs,
            "worst_run": max(figs, key=lambda t: (figs[t], t)),
            "rows": {t: r for t, (_v, _w, r) in c["runs"].items()},
            "command": command(_sets(cell, cl, c, "nominal"))}


# the columns of a run's row kept in a cell's record (the figures the map reports)
KEEP = ("status", "error", "supervisor_first_fault", "settling_time_s", "overshoot_pct",
        "steady_state_error_deg", "disturbance_peak_deg", "disturbance_unsettled_windows",
        "tracking_error_max_pct", "tracking_error_rms_pct", "sine_periods", "amplitude_ratio",
        "phase_lag_deg", "max_wire_temp_K")
