"""hil/measure/runqueue.py: the machine's hold on a run's processes, the evidence that
alone lets a real-time test (or a fault-matrix row) be started again."""
import os
import subprocess
import sys
import time

import pytest

from hil.measure.runqueue import Hold, RunQueueWatch, descendants, machine_late


def watch_of(series, period_s=0.005):
    w = RunQueueWatch(period_s=period_s)
    w.series = series
    return w


def test_the_longest_hold_is_the_largest_growth_within_the_window():
    # a task that waited 12 ms between 0.100 and 0.110 s, 3 ms elsewhere
    s = [(0.000, 0.0), (0.050, 0.001), (0.100, 0.002), (0.105, 0.008), (0.110, 0.014),
         (0.200, 0.015), (0.300, 0.016)]
    w = watch_of({"pid 7 (x) task 7": s, "cpu0 steal": [(0.0, 1.0), (0.3, 1.0)]})
    h = w.longest_hold(0.010)          # window widened to 20 ms by the 5 ms samples
    assert h.who == "pid 7 (x) task 7" and h.seconds == pytest.approx(0.012)
    assert machine_late(w, 0.010, 0.010) == h
    assert machine_late(w, 0.013, 0.010) is None
    assert w.longest_hold(10.0).seconds == pytest.approx(0.016)    # the whole run
    assert watch_of({}).longest_hold(0.01) is None


def test_without_a_real_time_task_the_main_threads_count():
    w = watch_of({})
    w._mains = {"pid 9 (x) main thread (no real-time priority: start-up included)":
                [(0.0, 0.0), (0.01, 0.02)]}
    assert machine_late(w, 0.02, 0.01).who.startswith("pid 9 (x) main thread")
    w.series = {"pid 10 (y) task 10 (SCHED_FIFO)": [(0.0, 0.0), (0.01, 0.001)]}
    assert machine_late(w, 0.02, 0.01) is None     # a real-time task seen: only those


def test_steal_counts_as_a_hold():
    w = watch_of({"cpu1 steal": [(0.0, 5.00), (0.01, 5.00), (0.02, 5.03), (0.5, 5.03)]})
    assert machine_late(w, 0.02, 0.02) == Hold(pytest.approx(0.03), "cpu1 steal")


def test_descendants_finds_grandchildren():
    p = subprocess.Popen([sys.executable, "-c", "import subprocess, sys; "
                          "subprocess.run(['sleep', '2'])"])
    try:
        end = time.monotonic() + 5
        while time.monotonic() < end:
            found = descendants(os.getpid())
            if len(found) >= 2:
                break
            time.sleep(0.02)
        assert p.pid in found and len(found) >= 2, found
    finally:
        p.kill()
        p.wait()


HOG = r"""
import os, sys, time
os.sched_setaffinity(0, {0})
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
start = time.monotonic()
end = start + 0.04
while time.monotonic() < end:        # 40 ms: nothing else of normal priority runs on cpu0
    pass
print(start, end)
"""
SPIN = r"""
import os, time
os.sched_setaffinity(0, {0})
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))    # a bench loop's kind of task
print("ready", flush=True)
# until the test kills it (10 s at most): the hog's interpreter can take most of a second
# to start on a loaded machine, and the victim must still be spinning when it runs
end = time.monotonic() + 10.0
while time.monotonic() < end:
    pass
"""

def _hog_a_real_time_victim():
    """Start the victim, let the watch find it, hog its cpu; (watch, victim pid, hog's
    start and end on CLOCK_MONOTONIC)."""
    with RunQueueWatch() as w:
        victim = subprocess.Popen([sys.executable, "-c", SPIN], stdout=subprocess.PIPE, text=True)
        try:
            assert victim.stdout.readline() == "ready\n"
            time.sleep(0.15)                 # the watch has found it (it looks every 50 ms)
            hog = subprocess.Popen([sys.executable, "-c", HOG], stdout=subprocess.PIPE, text=True)
            out, _ = hog.communicate(timeout=10)
            assert hog.returncode == 0
            time.sleep(0.05)                 # the victim runs again: its wait is counted
        finally:
            victim.kill()
            victim.wait(10)
    start, end = map(float, out.split())
    return w, victim.pid, start, end


@pytest.mark.skipif(os.geteuid() != 0 or len(os.sched_getaffinity(0)) < 2,
                    reason="needs root (a SCHED_FIFO hog; CI runs as root) and two cpus")
def test_a_process_held_off_its_cpu_shows_the_hold_where_it_was_held():
    """The independent oracle: a hog of higher real-time priority on cpu0 for 40 ms keeps
    a busy real-time process pinned there runnable and waiting, whatever else the
    machine does.  Its wait grows by >= 30 ms across the hog's 40 ms (10 ms for the
    samples' edges and the hog's own start), and that is the longest hold found.  (The
    kernel adds a wait to the counter when the task runs again, so a hold shows up to a
    sample later: the window's widening by one sample interval each side covers it.)
    Reading the wrong field of schedstat (time run) gives no growth across the hog."""
    mask = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {1})         # this process and its watch off the hog's cpu
    try:
        w, pid, start, end = _hog_a_real_time_victim()
    finally:
        os.sched_setaffinity(0, mask)
    series = [s for who, s in w.series.items() if who.startswith(f"pid {pid} ")]
    assert len(series) == 1, w.series.keys()
    before = max((v for t, v in series[0] if t <= start), default=None)
    # a wait is added to schedstat when the task runs again: a sample 20 ms after the hog
    after = min((v for t, v in series[0] if t >= end + 0.02), default=None)
    assert before is not None and after is not None, (start, end, series[0][:3], series[0][-3:])
    assert after - before >= 0.030, (after - before)
    h = w.longest_hold(0.04)
    assert h.seconds >= 0.030 and h.who.startswith(f"pid {pid} "), h
