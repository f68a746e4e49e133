"""A pip user's first hour, as a test: the package built as a wheel, installed (not
editable) into a fresh virtual environment, every command run from an empty directory
(tests/helpers/installed.py).

- Every packaged bench (found in the installed package: a bench added later is covered
  without editing this file) runs briefly with ``sim``, with ``run`` in real time with
  every output, and under the pytest plugin in both modes.  A bench that cannot run here
  is refused with exit 2 (the plugin: a one-line setup error) and one line that says why;
  which benches those are is decided here from the bench's own values and this machine
  (``refusal``), not taken from the code under test.
- Nothing is written outside the current directory and the places the user named: with
  the package tree made read-only and snapshotted, every command runs with its default
  outputs; afterwards the tree is byte for byte the same, the current directory holds only
  the documented default outputs, and $HOME (a fresh one) only caches under ~/.cache.

Both take minutes (a wheel build, numba compiling into a new environment, real-time runs):
``slow``, which CI runs like every other test (bash scripts/test runs everything).
"""
from __future__ import annotations

import dataclasses
import json
import os
import shlex
import stat
import subprocess
import sys
import tomllib
import uuid
from pathlib import Path

import numpy as np
import pytest

from conftest import socketcan_skip_reason
from tests.helpers import installed as inst_mod
from tests.helpers.stalls import rerun_on_stall

pytestmark = pytest.mark.slow

RUN_S = "0.3"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    return inst_mod.build_wheel(tmp_path_factory.mktemp("wheel"))


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory):
    """One install for the module, a fresh $HOME of its own (so ~/.cache starts empty).
    The read-only test runs first on it: what it asserts (nothing written into the tree)
    makes sharing the install with the tests after it sound, and they reuse its caches."""
    inst = inst_mod.install(wheel, tmp_path_factory.mktemp("venv") / "venv")
    inst.check(tmp_path_factory.mktemp("probe"))
    return inst, tmp_path_factory.mktemp("home")


def sh(installed, *args, cwd, timeout=180):
    inst, home = installed
    return subprocess.run([str(inst.sma_hil), *map(str, args)], cwd=cwd, env=inst.env(home),
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def no_traceback(r) -> None:
    assert "Traceback" not in r.stdout + r.stderr, r.stdout + r.stderr


def packaged_benches(installed) -> dict[str, dict]:
    """name -> the bench file's tables, from the installed package itself."""
    return {p.stem: tomllib.loads(p.read_text())
            for p in sorted((installed[0].site_packages / "bench_configs").glob("*.toml"))}


def refusal(raw: dict, where: str) -> str | None:
    """Why a bench cannot run here, as a word its one-line refusal must contain; None if it
    must run.  ``where``: "run" (sma-hil run, virtual rig), "realtime" or "lockstep" (the
    plugin).  From the bench's values (the schema's defaults where it has none: 1 kHz, the
    private bus) and this machine: a controller faster than the rig's reports, or faster
    than 2 kHz (a 0.5 ms period: the bridge's round trip at p99, docs/results.md), cannot
    run in real time; a bus other than the private one must be there to be opened."""
    from hil.bench.schema import ControllerSection, RigSection

    def rate(section, cls):
        default = next(f.default for f in dataclasses.fields(cls) if f.name == "rate_Hz")
        return raw.get(section, {}).get("rate_Hz", default)
    if rate("controller", ControllerSection) != rate("rig", RigSection) or \
            (where != "lockstep" and rate("controller", ControllerSection) > 2000):
        return "rate_Hz"
    if where == "lockstep":                 # the bench's processes and bus are simulated
        return None
    bus = raw.get("bus", {})
    iface, channel = bus.get("interface", "sma_local"), bus.get("channel")
    if iface == "sma_local":
        return None
    if iface == "sma_serial":
        if where == "realtime":
            return "point-to-point"         # a bench cannot monitor a serial link
        return None if os.path.exists(str(channel)) else "cannot open"
    if iface == "socketcan":
        return None if socketcan_skip_reason(str(channel)) is None else "cannot open"
    return "cannot open"


def test_the_installed_package_is_the_one_that_runs(installed, tmp_path):
    """The helper's own premise: imports resolve to the install, and the wheel carries
    the files a user looks up by name."""
    inst = installed[0]
    inst.check(tmp_path)
    for argv in (["dbc"], ["bench", "paper_setpoint"], ["data", "flexinol_50MPa_isobaric"],
                 ["spec", "paper_10k"]):
        r = sh(installed, "path", *argv, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        p = Path(r.stdout.strip())
        assert p.is_file() and p.resolve().is_relative_to(inst.site_packages.resolve())


# -- nothing written outside the cwd ----------------------------------------------------
def thermal_record(path: Path) -> None:
    """A heating/cooling record for identify-thermal: dT/dt = -a T + b P, exact steps."""
    a, b, dt = 15.0, 400.0, 0.01
    t = np.arange(0, 3.0, dt)
    p = np.where((t % 1.0) < 0.5, 0.2, 0.0)
    temp = np.zeros_like(t)
    for i in range(1, len(t)):
        e = np.exp(-a * dt)
        temp[i] = temp[i - 1] * e + b * p[i - 1] * (1 - e) / a
    temp += np.random.default_rng(3).normal(0, 0.2, len(t))
    rows = "\n".join(f"{x:.4f},{y:.4f},{z:.5f}" for x, y, z in zip(t, p, temp))
    path.write_text("time_s,power_W,T_K\n" + rows + "\n")


def test_no_command_writes_outside_the_current_directory(installed, tmp_path):
    inst, home = installed
    work = tmp_path / "work"
    work.mkdir()
    inst.check(work)
    tree = inst_mod.package_tree(inst) + [inst.venv / "bin"]
    for root in tree:                          # read-only as a system install is (root: as
        for dirpath, dirnames, filenames in os.walk(root):      # good as the snapshot)
            for p in [dirpath, *(os.path.join(dirpath, f) for f in filenames)]:
                os.chmod(p, os.stat(p).st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    try:
        before, after, problems = _every_command(installed, tree, work)
    finally:
        for root in tree:                      # writable again: pytest removes it, the
            subprocess.run(["chmod", "-R", "u+w", str(root)], check=True)   # tests after use it
    written = inst_mod.changes(before, after)
    assert not problems, "\n".join(problems)
    assert not written, "written into the installed package:\n" + "\n".join(written[:30])
    # the current directory: the documented default outputs and what was given, only
    made = sorted(str(p.relative_to(work)) for p in work.rglob("*") if p.is_file())
    assert made == sorted(["heat.csv", "flexinol_50MPa_isobaric_kp_weights.csv",
                           "flexinol_50MPa_isobaric_kp_weights_hysteresis.toml",
                           "paper_10k.parquet", "mine.toml",
                           "data/flexinol_50MPa_kp_weights.csv"]), made
    # $HOME: caches only
    stray = [str(p.relative_to(home)) for p in home.rglob("*")
             if p.is_file() and not p.relative_to(home).parts[0] == ".cache"]
    assert not stray, stray


def _every_command(installed, tree, work):
    inst, home = installed
    before = inst_mod.snapshot(tree)
    thermal_record(work / "heat.csv")
    data = sh(installed, "path", "data", "flexinol_50MPa_isobaric", cwd=work).stdout.strip()
    channel = f'bus.channel="fh-{uuid.uuid4().hex[:8]}"'
    # (argv, exit statuses allowed): each command with its default outputs; the console
    # needs a terminal (tests/test_console_exits.py: its record directory is "." by default)
    commands = [
        (["sim", "paper_setpoint", "--duration", RUN_S], {0}),
        (["run", "paper_setpoint", "--duration", RUN_S], {0, 1}),   # 1: a stall of the machine
        (["rig", "--duration", RUN_S], {0, 1}),
        (["controller", "--duration", RUN_S, "--rig-wait-s", "0.5"], {1}),   # no rig: not held
        (["latency", "--seconds", "0.4"], {0, 1}),
        (["faults", "--no-processes"], {0}),
        (["compare", "paper_setpoint", "--laws", "paper,pid", "--set", "scenario.duration_s=0.2"], {0}),
        (["bench-plant", "--steps", "1000"], {0}),
        (["identify", data, "--temp-col", "temperature_C", "--output-col", "strain",
          "--temp-unit", "C", "--ambient-C", "20"], {0}),
        (["identify-thermal", "heat.csv", "--time-col", "time_s", "--power-col", "power_W",
          "--temp-col", "T_K", "--temp-unit", "K-above-ambient"], {0}),
        (["campaign", "paper_10k", "--samples", "4", "--workers", "1", "--no-progress"], {0}),
        (["send-reference", "5", "--once", "--set", channel], {1}),  # nobody on the channel
        (["benches"], {0}), (["benches", "--copy", "identified_flexinol", "mine.toml"], {0}),
        (["path", "dbc"], {0}), (["schema"], {0}),
    ]
    problems = []
    for argv, allowed in commands:
        r = sh(installed, *argv, cwd=work, timeout=300)
        text = r.stdout + r.stderr
        if r.returncode not in allowed or "Traceback" in text:
            problems.append(f"sma-hil {shlex.join(argv)}: exit {r.returncode}: {text[-600:]}")
    return before, inst_mod.snapshot(tree), problems


# -- every packaged bench ------------------------------------------------------------
def test_every_packaged_bench_runs_from_the_installed_package(installed, tmp_path):
    benches = packaged_benches(installed)
    assert "paper_setpoint" in benches and len(benches) >= 10
    failures = []
    for name, raw in benches.items():
        work = tmp_path / name
        work.mkdir()
        # offline: every bench
        r = sh(installed, "sim", name, "--duration", RUN_S, cwd=work)
        no_traceback(r)
        if r.returncode != 0 or not r.stdout.startswith("HELD: offline simulation"):
            failures.append(f"sim {name}: exit {r.returncode}: {r.stdout[:300]}{r.stderr[:300]}")
        # real time, every output
        why = refusal(raw, "run")
        out = work / "r.json"
        args = ("run", name, "--duration", RUN_S, "--json", out, "--plot", work / "r.png",
                "--trace", work / "r.blf")
        if why is None:
            r = rerun_on_stall(lambda: sh(installed, *args, cwd=work), out, f"run {name}")
            no_traceback(r)
            if r.returncode != 0 or not r.stdout.startswith("HELD: closed loop in real time"):
                failures.append(f"run {name}: exit {r.returncode}: {r.stdout[:400]}{r.stderr[-400:]}")
            for f in ("r.json", "r.png", "r.blf"):
                if not (work / f).is_file() or (work / f).stat().st_size == 0:
                    failures.append(f"run {name}: {f} not written")
            if out.is_file():
                assert json.loads(out.read_text())["verdict"]["held"] == (r.returncode == 0)
        else:
            r = sh(installed, *args, cwd=work)
            no_traceback(r)
            lines = r.stderr.strip().splitlines()
            if not (r.returncode == 2 and r.stdout == "" and len(lines) == 1 and why in lines[0]):
                failures.append(f"run {name}: expected exit 2 and one line with {why!r}, got "
                                f"exit {r.returncode}: {r.stdout[:200]}{r.stderr[:400]}")
            if any((work / f).exists() for f in ("r.json", "r.png", "r.blf")):
                failures.append(f"run {name}: refused, but wrote an output")
    assert not failures, "\n".join(failures)


PLUGIN_TEST = '''
import pytest

CASES = {cases!r}


@pytest.mark.parametrize("name", sorted(CASES))
def test_packaged_bench(sma_bench_factory, name):
    why = CASES[name]
    if why is not None:                  # refused at setup: one line saying why
        with pytest.raises(pytest.fail.Exception) as e:
            sma_bench_factory(name)
        text = str(e.value).strip()
        assert "\\n" not in text and why in text and text.startswith("sma_bench:"), text
        return
    b = sma_bench_factory(name)
    b.wait_for("ControllerStatus.state", "RUNNING", timeout_s=10.0)
    b.run_for(0.2)
    assert "rise_time_s" in b.metrics()
'''


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_every_packaged_bench_runs_under_the_plugin(installed, tmp_path, mode):
    """A user's test file in an empty directory, the plugin found by its entry point."""
    cases = {name: refusal(raw, mode) for name, raw in packaged_benches(installed).items()}
    (tmp_path / "test_benches.py").write_text(PLUGIN_TEST.format(cases=cases))
    inst, home = installed
    r = subprocess.run([str(inst.python), "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "--sma-mode", mode, "test_benches.py"],
                       cwd=tmp_path, env=inst.env(home), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0 and f"{len(cases)} passed" in r.stdout, r.stdout[-3000:] + r.stderr
    no_traceback(r)


