"""Small things a new user trips over: counts said in the singular when there is one,
a figure that is missing says why, the fault table aligned whatever its rows, help text
without printf escapes, sim --quiet, the DBC's temperature unit."""
import pytest

from drivers.protocol import load_protocol
from hil.app import cli
from hil.outcome import report, summary
from hil.app.fault_matrix import Row
from hil.app.faults_cmd import table_lines


def test_one_is_singular():
    assert [report.plural(n, "run") for n in (0, 1, 2)] == ["0 runs", "1 run", "2 runs"]


def test_compare_of_one_says_one_run(capsys):
    assert cli.main(["compare", "paper_setpoint", "--laws", "paper",
                     "--set", "scenario.duration_s=0.05"]) == 0
    assert capsys.readouterr().out.splitlines()[0].startswith(
        "HELD: compare: 1 run (1 law x 1 scenario; faults only")


def test_a_missing_disturbance_peak_says_why():
    """Every window is measured (settled or not), so only a scenario without one has no
    peak; an unsettled window is said beside the figure it counts in."""
    line = summary.tracking_line({"scenario": "setpoint", "disturbance_peak_deg": None,
                                  "disturbance_peaks": None})
    assert "disturbance peak - (no disturbance)," in line
    rows = [{"peak_deg": 13.7, "settled_before": False}, {"peak_deg": 2.0, "settled_before": True}]
    line = summary.tracking_line({"scenario": "setpoint", "disturbance_peak_deg": 13.7,
                                  "disturbance_peaks": rows, "disturbance_unsettled_windows": 1})
    assert "disturbance peak 13.7 deg (1 of 2 windows unsettled)," in line
    assert "(" not in summary.tracking_line({"scenario": "setpoint", "disturbance_peak_deg": 4.5,
                                             "disturbance_peaks": rows[1:],
                                             "disturbance_unsettled_windows": 0})


def test_the_fault_table_is_aligned_on_its_clock_skew_rows():
    rows = [Row("sensor_dropout", "to_controller", "", "ENCODER_TIMEOUT", "ENCODER_TIMEOUT",
                "CTRL_FAULT", "latched in 10 ms", 0.0101, 0.0102, 70.0, True, 10, 10, True),
            Row("clock_skew +50 ppm", "-", "", "", "NONE", "NONE", "no fault", None, None,
                float("nan"), None, None, 3000, True)]
    lines = table_lines(rows)
    col = lines[0].index("observed")
    assert [ln.rindex(x) for ln, x in zip(lines, ("observed", "latched", "no fault"))] == [col] * 3
    assert lines[2].index("-/3000") + len("-/3000") == lines[1].index("10/10") + len("10/10")


def test_help_has_no_printf_escapes(capsys):
    with pytest.raises(SystemExit):
        cli.main(["latency", "--help"])
    out = capsys.readouterr().out
    assert "95 % interval" in out and "%%" not in out


def test_sim_quiet_prints_only_what_did_not_hold(capsys):
    assert cli.main(["sim", "paper_setpoint", "--quiet", "--duration", "0.05"]) == 0
    assert capsys.readouterr().out == ""
    # at the bench's own length (a shorter run judges no acceptance bound): heats at rest
    assert cli.main(["sim", "paper_rest", "--quiet", "--set", 'controller.law="relay"']) == 1
    assert capsys.readouterr().out.startswith("NOT HELD: offline simulation")


def test_the_rigs_temperatures_are_said_above_ambient():
    codec = load_protocol().codec("RigStatus")
    for sig in ("temp_pos", "temp_neg"):
        assert codec.layouts[codec.index[sig]].unit == "K above ambient"
