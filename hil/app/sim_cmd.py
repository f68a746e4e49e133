"""``sma-hil sim``: the offline closed loop, its verdict and its summary.

Held when the firmware's supervisor latched no fault (or exactly ``--expect-fault``)
and every bound of the bench's ``[acceptance]`` table holds.
"""
from __future__ import annotations

import dataclasses


from firmware_model.dbc_facts import ControllerFault as F, ControllerState as S
from hil.outcome import report, summary, verdict as vd
from hil.outcome.verdict import sim_verdict


def design_rows(b) -> dict:
    d, ab = b.design, b.bounds
    return {
        "Delta (21) [rad/s^2]": d.Delta, "mu [rad/s^2]": d.mu, "U (20)": d.U,
        "U/b1 [unit h]": d.U_over_b1, "U literal (20) as printed": d.U_literal,
        "K_m band / K_m grid / K_M [1/K]": f"{ab.K_m:.4g} / {ab.K_m_grid:.4g} / {ab.K_M:.4g}",
        "xi_m / xi_M": f"{ab.xi_m:.4g} / {ab.xi_M:.4g}",
        "(31) k_d min [W s] / k_p min [W]": f"{d.kd_min_W_s:.4g} / {d.kp_min_W:.4g}",
        "(31) satisfied": not d.violations, "z_eps / z_b [rad/s]": f"{d.z_eps:.4g} / {d.z_b:.4g}",
        "ultimate bound (35)": d.ultimate_bound,
    }


def hold_line(cfg, m: dict) -> str | None:
    """How the flap held over the record's last second (a set-point run of >= 1 s)."""
    pp = m.get("hold_peak_to_peak_deg")
    if pp is None:
        return None
    counts = pp / (360.0 / cfg.sensor.counts_per_rev)
    return (f"hold      last 1 s: angle peak-to-peak {pp:.3g} deg ({counts:.3g} encoder counts); "
            f"heaters {m['energy_J']:.3g} J over the run, max wire {m['max_wire_temp_K']:.1f} K")


def cmd_sim(args, cfg, bench: str) -> int:
    from hil.bench import assembly
    expect = vd.expected_fault(args.expect_fault)
    res = assembly.simulate(cfg)
    m = dict(res.metrics)
    v = sim_verdict(cfg, m, expect)
    d = res.law_design.design
    lines = summary.verdict_lines(v.as_dict())
    lines.append(f"bench     {bench}: {cfg.description}" if cfg.description else f"bench     {bench}")
    if d is not None:                      # the paper's law: its design, eqs. (20)-(35)
        g = res.law_design.gains
        lines.append(f"design    U/b1 {d.U_over_b1:.4g}, eps {g.epsilon_rad_s:.4g} rad/s, (31) "
                     f"{'satisfied' if not d.violations else 'VIOLATED'}, ultimate bound (35) "
                     f"{d.ultimate_bound:.4g}" + (f"; {len(d.violations) + len(d.notes)} notes "
                                                  "(--verbose)" if d.violations or d.notes else ""))
    lines.append(summary.tracking_line(m))
    if (line := hold_line(cfg, m)) is not None:
        lines.append(line)
    lines.append(f"firmware  {cfg.controller.law} law, supervisor {S(m['supervisor_state']).name}, "
                 f"first fault {F(m['supervisor_first_fault']).name}; {m['sim_time_s']:.4g} s simulated "
                 f"at {m['real_time_factor']:.3g}x real time ({m['cpu_time_factor']:.3g}x per CPU "
                 f"second, {'compiled' if m['compiled_loop'] else 'Python'} loop)"
                 + (f"; series every {m['series_stride']} ticks" if m["series_stride"] > 1 else ""))
    if args.verbose and d is not None:
        lines.append(report.table(design_rows(res.bench), f"design for {bench}"))
        lines.extend(f"  note: {n}" for n in d.violations + d.notes)
    if args.verbose:
        lines.append(report.table({k: x for k, x in m.items() if not isinstance(x, (list, dict))},
                                  "closed loop (offline)"))
    for key, enum in (("supervisor_state", S), ("supervisor_first_fault", F),
                      ("supervisor_fault", F)):
        m[key] = enum(m[key]).name
    out = dict(m, bench=bench, verdict=v.as_dict(),
               design=None if d is None else dataclasses.asdict(d),
               affine_bounds=None if d is None else dataclasses.asdict(res.law_design.bounds))

    def plot():
        from hil.outcome import plot
        plot.plot_run(res.series, args.plot, title=cfg.description or bench)
    writers = [w for w in (("--json", args.json, lambda: report.write_json(args.json, out)),
                           ("--csv", args.csv, lambda: report.write_csv(args.csv, res.series)),
                           ("--plot", args.plot, plot)) if w[1]]
    quiet = getattr(args, "quiet", False) and v.held      # --quiet: nothing unless it did not hold
    # the verdict first, then the files; a reader gone (| head) does not cost them
    return report.deliver([] if quiet else lines, writers, vd.exit_status(None, v))



