"""The fault matrix's rig-side rows (hil/app/fault_rig_rows.py): every row against the C rig,
the same rows' oracles against the Python rig, each oracle failing when what it checks is
not so, and `sma-hil faults` with the C rig saying which lock-step rows cannot apply."""
import math

import numpy as np
import pytest

from hil.app import faults_cmd, fault_matrix as fm
from hil.bench import config
from hil.app import fault_rig_rows as rr

BENCH = "bench_configs/virtual_rig.toml"
PY_ROWS = ("controller_silent", "both_duties", "heater_stuck_on", "corrupted")


def _run(impl, names=None):
    cfg = config.load(BENCH, [f"rig.implementation={impl}"])
    rows = [r for r in rr.ROWS if names is None or r.name in names]
    return rr.run_rows(BENCH, cfg, ["--set", f"rig.implementation={impl}"], rows=rows)


def _check(rows):
    bad = [(r.fault, r.problems, r.observed) for r in rows if not r.passed]
    assert not bad, bad


def test_every_rig_side_row_latches_what_it_names_on_the_c_rig():
    rows = _run("c-sil")
    assert [r.fault for r in rows] == [r.name for r in rr.ROWS]
    _check(rows)
    assert all("c-sil rig" in r.observed for r in rows)


def test_the_same_rows_hold_on_the_python_rig():
    rows = _run("python", PY_ROWS)
    assert [r.fault for r in rows] == list(PY_ROWS)
    _check(rows)
    assert all("python rig" in r.observed for r in rows)


class _Ctl:
    def __init__(self, statuses, bad_sent=0):
        self.rig_statuses, self.bad_sent, self.error = statuses, bad_sent, None


def _status(fault=0, heat=0, state=1):
    # crc, counter, heater_pos_on, heater_neg_on, rig_state, valid, valid, temp, temp, fault, rej
    return (0, 0, heat, 0, state, 1, 1, 20.0, 20.0, fault, 0)


def _stats(**kw):
    s = {"rig_first_fault": "NONE", "heater_on_while_not_armed": 0, "relay_open": False,
         "timeout_heaters_off_after_s": None, "frames_rejected": 0, "stale_commands_refused": 0,
         "frames_sent": 10, "frames_received": 10, "rig_implementation": "c-sil",
         "rx_counts": {"crc": 0, "repeated": 0, "unknown_id": 0}}
    s.update(kw)
    return s


def _series(power=1.0, temp=20.0):
    n = 10
    return {"t_s": np.linspace(0, 1, n), "temp_pos_K": np.full(n, temp),
            "temp_neg_K": np.zeros(n), "power_pos_W": np.full(n, power)}


CFG = config.load(BENCH)
SILENT = next(r for r in rr.ROWS if r.name == "controller_silent")
CORRUPTED = next(r for r in rr.ROWS if r.name == "corrupted")


def test_each_oracle_fails_when_what_it_checks_is_not_so():
    t = rr.WARM_S + 0.03
    latched = [(t - 0.01, _status(heat=1)), (t, _status(fault=1, state=2)),
               (t + 0.02, _status(fault=1, state=2))]
    ok = rr.judge(CFG, SILENT, _Ctl(latched), _stats(rig_first_fault="CMD_TIMEOUT",
                                                    timeout_heaters_off_after_s=0.0205), _series())
    assert ok.passed, ok.problems
    late = rr.judge(CFG, SILENT, _Ctl(latched), _stats(rig_first_fault="CMD_TIMEOUT",
                                                      timeout_heaters_off_after_s=0.0225), _series())
    assert not late.passed and "heaters off" in late.problems[0]
    early = rr.judge(CFG, SILENT, _Ctl(latched), _stats(rig_first_fault="CMD_TIMEOUT",
                                                       timeout_heaters_off_after_s=0.019), _series())
    assert not early.passed
    still_on = [(t, _status(fault=1, state=2)), (t + 0.02, _status(fault=1, state=2, heat=1))]
    on = rr.judge(CFG, SILENT, _Ctl(still_on), _stats(rig_first_fault="CMD_TIMEOUT",
                                                     timeout_heaters_off_after_s=0.0205), _series())
    assert not on.passed and "heater bit" in on.problems[0]
    other = rr.judge(CFG, SILENT, _Ctl([(t, _status(fault=7, state=2))]),
                     _stats(rig_first_fault="CTRL_FAULT"), _series())
    assert not other.passed
    quiet = [(t, _status(heat=1))]
    fine = rr.judge(CFG, CORRUPTED, _Ctl(quiet, bad_sent=5),
                    _stats(rx_counts={"crc": 5, "repeated": 0, "unknown_id": 0}), _series())
    assert fine.passed, fine.problems
    uncounted = rr.judge(CFG, CORRUPTED, _Ctl(quiet, bad_sent=5),
                         _stats(rx_counts={"crc": 4, "repeated": 0, "unknown_id": 0}), _series())
    assert not uncounted.passed
    driven = rr.judge(CFG, CORRUPTED, _Ctl(quiet, bad_sent=5),
                      _stats(rx_counts={"crc": 5, "repeated": 0, "unknown_id": 0}),
                      _series(power=rr.BAD_DUTY * CFG.heater.max_power_W))
    assert not driven.passed and "driven" in driven.problems[0]


def test_the_table_says_which_rows_cannot_apply_and_they_are_not_judged():
    f, e, x = fm.ROWS[0]
    na = rr.not_applicable(f, e, x, faults_cmd.C_SIL_LOCKSTEP[True])
    lines = faults_cmd.table_lines([na])
    assert " n/a " in lines[1] and "bus wrapper" in lines[1]
    assert not na.applies and math.isnan(na.peak_wire_temp_K)


@pytest.mark.parametrize("kind, bus", [("bitflip", True), ("heater_stuck_on", False)])
def test_a_lock_step_rows_reason_names_its_kind(kind, bus):
    from hil.nodes.faults import BUS_KINDS
    assert (kind in BUS_KINDS) is bus
    assert ("bus wrapper" in faults_cmd.C_SIL_LOCKSTEP[bus]) is bus
