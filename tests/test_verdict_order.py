"""The verdict is printed before any output is written, each reason once, and the headline
says what was judged (hil/outcome/report.py ``deliver``, hil/outcome/verdict.py, hil/outcome/summary.py)."""
import io
import sys

import pytest

from hil.outcome import report, summary, verdict as vd


class Recorder(io.StringIO):
    def __init__(self, events):
        super().__init__()
        self.events = events

    def write(self, text):
        if text.strip():
            self.events.append(("print", text.strip().splitlines()[0]))
        return super().write(text)


def test_the_verdict_is_printed_before_any_file_is_written_and_a_failing_writer_costs_one_line(
        monkeypatch, capsys):
    events = []
    monkeypatch.setattr(sys, "stdout", Recorder(events))

    def fails():
        events.append(("write", "b.png"))
        raise IndexError("index 0 is out of bounds for axis 0 with size 0")
    writers = [("--json", "a.json", lambda: events.append(("write", "a.json"))),
               ("--plot", "b.png", fails),
               ("--csv", "c.csv", lambda: events.append(("write", "c.csv")))]
    rc = report.deliver(["HELD: x (faults only)", "more"], writers, vd.EXIT_HELD)
    assert events == [("print", "HELD: x (faults only)"), ("write", "a.json"),
                      ("write", "b.png"), ("write", "c.csv")]        # the others still written
    assert rc == vd.EXIT_NOT_HELD                                    # not all that was asked for
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["sma-hil: --plot b.png: not written: IndexError: index 0 is out of bounds "
                   "for axis 0 with size 0"]
    # a run that did not hold keeps its status; an interrupted one too
    assert report.deliver([], [("--plot", "b.png", fails)], 130) == 130


def test_a_reader_gone_stops_the_printing_not_the_writing(monkeypatch, tmp_path):
    written = []

    class Gone(io.StringIO):
        def write(self, text):
            raise BrokenPipeError

        def fileno(self):
            return devnull_fd
    devnull_fd = open(tmp_path / "sink", "w").fileno()
    monkeypatch.setattr(sys, "stdout", Gone())
    rc = report.deliver(["HELD: x"], [("--json", "a.json", lambda: written.append(1))], 0)
    assert rc == 141 and written == [1]


def test_each_reason_is_printed_once():
    v = vd.Verdict("closed loop in real time")
    long_reason = "the virtual rig died while starting (exit status 2): " + "x" * 600
    v.add("rig_process", False, "died", "alive until the end", long_reason)
    vd.check_faults(v, "ENCODER_TIMEOUT", None, None)
    lines = summary.verdict_lines(v.as_dict())
    assert lines[0] == f"NOT HELD: closed loop in real time: {long_reason}"
    assert lines[1:] == ["  FAIL fault: controller ENCODER_TIMEOUT (bound none)"]
    assert "\n".join(lines).count("x" * 600) == 1
    # interrupted: the headline's reason is the signal, so every failed check is listed
    v.interrupted = "SIGINT"
    assert len(summary.verdict_lines(v.as_dict())) == 3


@pytest.mark.parametrize("acceptance,expect", [
    ({}, "HELD: offline simulation (faults only; no acceptance bounds set)"),
    ({"overshoot_pct_max": 40.0, "rise_time_s_max": 1.0},
     "HELD: offline simulation (faults and 2 acceptance bounds)"),
])
def test_the_headline_says_what_was_judged(acceptance, expect):
    v = vd.Verdict("offline simulation")
    vd.check_faults(v, "NONE", None, None)
    vd.check_acceptance(v, acceptance, {"overshoot_pct": 31.0, "rise_time_s": 0.02})
    assert v.headline() == expect
    assert v.as_dict()["not_judged"] == ([] if acceptance else ["no acceptance bounds set"])


def test_a_headline_without_groups_keeps_its_count_and_ungrouped_checks_are_counted():
    v = vd.Verdict("fault matrix")
    v.add("a", True, 1, 1)
    v.add("b", True, 1, 1)
    assert v.headline() == "HELD: fault matrix (2 checks passed)"
    v.add("stepped", True, 99.0, ">= 95 %", group="stepping")
    assert v.headline() == "HELD: fault matrix (2 other checks and stepping)"
    assert vd.Verdict("nothing").headline() == "HELD: nothing (0 checks passed)"
    w = vd.Verdict("fault matrix")                   # what was not judged follows the count
    w.add("a", True, 1, 1)
    w.note("19 rows not applicable to this rig")
    assert w.headline() == "HELD: fault matrix (1 check passed; 19 rows not applicable to this rig)"


def test_run_summary_says_once_why_the_run_ended_and_does_not_call_a_dead_rig_external():
    why = "the virtual rig died while starting (killed by SIGKILL)"
    v = vd.Verdict("closed loop in real time")
    v.add("rig_process", False, "died", "alive until the end", why)
    out = {"verdict": v.as_dict(), "bench": "b", "bus": "sma_local bus on 'x'", "ended": why,
           "tracking": {}, "stepped_pct": 0.0, "latency_us": None, "rig": {},
           "rig_process": "died", "memory": {},
           "loop": {"ticks": 0, "overruns": 0, "skipped": 0, "response_us": None},
           "controller": {"frames_sent": 3, "frames_received": 0, "frames_rejected": 0,
                          "missed_reports": 0, "controller_state": "IDLE",
                          "controller_first_fault": "NONE"}}
    text = "\n".join(summary.run_lines(out))
    assert text.count(why) == 1 and "ended: early" in text
    assert "external" not in text and "rig: its process died" in text
    out["rig_process"] = "external"
    assert "rig: external, not seen" in "\n".join(summary.run_lines(out))
