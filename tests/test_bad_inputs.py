"""Every bad input is exit status 2 with one line on stderr, no traceback, nothing touched.

One row per input: output paths that are not regular files or new names in a writable
directory (FIFOs, devices, pseudo file systems, names too long, links another user could
swap), files nested too deep or too large, fault specs outside their ranges, a CPU the
process may not use, a bus directory open to others.  Each row calls the command line's
``main(argv)`` in this process (no process boundary matters before any work: that is the
point), under an alarm so that a row that would block fails instead of hanging, and
compares the whole test directory before and after.  The rows need no privilege; what
only another uid can plant is in tests/test_outsider.py.
"""
from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from hil.app import cli
from tests.localbus_util import deadline

ROOT = Path(__file__).resolve().parent.parent
ROW_TIMEOUT_S = 60           # the first row of a command imports it (numba loads: seconds)
DEEP = 3000                  # the issue's 3000-5000: tomllib's recursion ends far sooner
LONG_NAME = "n" * 300 + ".json"
IDENT = ["--time-col", "time_s", "--temp-col", "temp_K_above_ambient", "--output-col",
         "strain_pct", "--temp-unit", "K-above-ambient"]
IDENT_OUT = ["-o", "{tmp}/w.csv", "--snippet", "{tmp}/s.toml"]
THERMAL = ["--time-col", "t", "--power-col", "p", "--temp-col", "T",
           "--temp-unit", "K-above-ambient"]
SPEC = """bench = "paper_setpoint"
samples = 2
seed = 1
[vary."thermal.cooling_rate_per_s"]
dist = "uniform"
low = 14.0
high = 16.0
"""
FIFO = "is a FIFO (named pipe), not a regular file"
PSEUDO = "pseudo file system"
OTHERS = "a symbolic link in a directory another user can change"
DEEPER = "nested more than 32 deep"
FAULT = "allowed a finite number in"


def row(name: str, argv: list, expect: str, **env) -> tuple:
    """One bad input: its id, the argv ({placeholders} for the fixture's files), what the
    one line must say (the option, key or problem it names), the environment."""
    return name, argv, expect, env


ROWS = [
    # outputs that are no regular file, or on no file system of files
    row("run --json FIFO", ["run", "--json", "{fifo}.json"], FIFO),
    row("run --trace FIFO (blocked before the run)", ["run", "--trace", "{fifo}.log"], FIFO),
    row("run --plot FIFO", ["run", "--plot", "{fifo}.png"], FIFO),
    row("run --json a socket", ["run", "--json", "{tmp}/sock.json"], "is a socket"),
    row("run --json /proc", ["run", "--json", "/proc/x.json"], "proc " + PSEUDO),
    row("run --json /sys", ["run", "--json", "/sys/x.json"], "sysfs " + PSEUDO),
    row("run --json devtmpfs /dev", ["run", "--json", "/dev/x.json"], "devtmpfs " + PSEUDO),
    row("run --trace a link of ours to /dev/null", ["run", "--trace", "{tmp}/null.log"],
        "devtmpfs " + PSEUDO),
    row("run --json 300-character name", ["run", "--json", "{tmp}/" + LONG_NAME],
        "this file system allows at most"),
    row("run --json path over PATH_MAX", ["run", "--json", "{tmp}/" + "d/" * 2100 + "x.json"],
        "the longest path allowed is"),
    row("run --json a directory", ["run", "--json", "{tmp}/outdir"], "is a directory"),
    row("run --json in a missing directory", ["run", "--json", "{tmp}/missing/x.json"],
        "'missing' on the way does not exist"),
    row("run --json a link in a directory others can change",
        ["run", "--json", "{open}/link.json"], OTHERS),
    row("run --trace a link in a directory others can change",
        ["run", "--trace", "{open}/link.log"], OTHERS),
    row("run --json a link on the way in a directory others can change",
        ["run", "--json", "{open}/dirlink/x.json"], OTHERS),
    row("run --json suffix", ["run", "--json", "{tmp}/x.txt"], "'.txt' not allowed"),
    row("run --trace .blf.gz (python-can cannot)", ["run", "--trace", "{tmp}/x.blf.gz"],
        "cannot compress .blf"),
    row("sim --csv FIFO", ["sim", "--csv", "{fifo}.csv"], "--csv: "),
    row("sim --json FIFO", ["sim", "--json", "{fifo}.json"], FIFO),
    row("sim --plot /proc", ["sim", "--plot", "/proc/x.png"], PSEUDO),
    row("rig --series FIFO", ["rig", "--series", "{fifo}.npz"], "--series: "),
    row("rig --json /sys", ["rig", "--json", "/sys/x.json"], PSEUDO),
    row("controller --json FIFO", ["controller", "--json", "{fifo}.json"], FIFO),
    row("latency --json FIFO", ["latency", "--json", "{fifo}.json"], FIFO),
    row("latency --plot 300-character name", ["latency", "--plot", "{tmp}/" + "n" * 300 + ".png"],
        "this file system allows at most"),
    row("faults --json /proc", ["faults", "--json", "/proc/x.json"], PSEUDO),
    row("compare --json FIFO", ["compare", "paper_setpoint", "--json", "{fifo}.json"], FIFO),
    row("compare --plots /proc", ["compare", "paper_setpoint", "--plots", "/proc/plots"], PSEUDO),
    row("compare --plots FIFO", ["compare", "paper_setpoint", "--plots", "{fifo}.json"],
        "exists and is not a directory"),
    row("bench-plant --json FIFO", ["bench-plant", "--json", "{fifo}.json"], FIFO),
    row("campaign --json FIFO", ["campaign", "{spec}", "--json", "{fifo}.json"], FIFO),
    row("campaign --parquet FIFO", ["campaign", "{spec}", "--parquet", "{fifo}.parquet"], FIFO),
    row("campaign --plots /proc", ["campaign", "{spec}", "--plots", "/proc/plots"], PSEUDO),
    row("identify --json FIFO", ["identify", "{loops}", *IDENT, *IDENT_OUT, "--json",
                                 "{fifo}.json"], "--json: "),
    row("identify --weights /proc", ["identify", "{loops}", *IDENT, "-o", "/proc/w.csv"],
        "--weights: /proc/w.csv: "),
    row("identify --snippet FIFO", ["identify", "{loops}", *IDENT, "-o", "{tmp}/w.csv",
                                    "--snippet", "{fifo}.toml"], "--snippet: "),
    row("identify-thermal --plot FIFO", ["identify-thermal", "{tmp}/d.csv", *THERMAL, "--plot",
                                         "{fifo}.png"], "--plot: "),
    row("console --record-dir /proc", ["console", "--record-dir", "/proc"], PSEUDO),
    row("console --record-dir a link in a directory others can change",
        ["console", "--record-dir", "{open}/dirlink"], OTHERS),
    # files and values nested too deep, too large, not files
    row("run: a bench with arrays 3000 deep", ["run", "{tmp}/deep_arrays.toml"], DEEPER),
    row("run: a bench with inline tables 3000 deep", ["run", "{tmp}/deep_tables.toml"], DEEPER),
    row("sim: a bench with a table header 3000 deep", ["sim", "{tmp}/deep_header.toml"], DEEPER),
    row("run --set a value 3000 deep", ["run", "--set", "scenario.disturbance=" + "[" * DEEP
                                        + "]" * DEEP], DEEPER),
    row("run --set a key 3000 deep", ["run", "--set", "scenario" + ".a" * DEEP + "=1"], DEEPER),
    row("run --set a value over 64 KiB", ["run", "--set", "description=\"" + "x" * 70_000 + "\""],
        "at most 65536 allowed"),
    row("run: a bench that is a FIFO", ["run", "{fifo}.toml"], FIFO),
    row("run: a 20 kHz bench (offline only)", ["run", "claims_sine_10hz_20khz"],
        "at most 2000 Hz in real time"),
    row("sim: a bench that is a device", ["sim", "/dev/zero"], "is a character device, not a regular file"),
    row("sim: a bench over 1 MiB", ["sim", "{tmp}/huge.toml"], "at most 1048576 allowed"),
    row("sim: a bench that is not UTF-8", ["sim", "{tmp}/latin1.toml"], "not UTF-8"),
    row("sim: hysteresis weights that are a FIFO", ["sim", "{tmp}/fifo_weights.toml"],
        "must be a regular file"),
    row("campaign: a spec that is a FIFO", ["campaign", "{fifo}.toml"], FIFO.split(",")[0]),
    row("campaign: a spec nested 3000 deep", ["campaign", "{tmp}/deep_arrays.toml"], DEEPER),
    row("compare: a family whose scenarios_from is a FIFO", ["compare", "{tmp}/family.toml"],
        "scenarios_from"),
    row("identify: data that is a FIFO", ["identify", "{fifo}.csv", *IDENT, *IDENT_OUT],
        "is not a regular file"),
    row("identify-thermal: data that is a device", ["identify-thermal", "/dev/zero", *THERMAL],
        "is not a regular file"),
    # fault specs: finite, in range per kind, a magnitude only where one means something
    *[row(f"run --fault {spec}", ["run", "--fault", spec], expect) for spec, expect in (
        ("delay@0.1+0.1=inf", FAULT), ("delay@0.1+0.1=1e308", FAULT),
        ("delay@0.1+0.1=nan", FAULT), ("delay@0.1+0.1=-1", FAULT), ("jitter@0.1+0.1=11", FAULT),
        ("delay@0.1+inf", FAULT), ("delay@0.1+1e308", FAULT), ("delay@0.1+nan", "duration"),
        ("delay@1e9+0.1", FAULT), ("delay@-1+0.1", "start"), ("delay@0.1+0", "duration"),
        ("encoder_glitch@0.1+0.1=1e308", FAULT), ("noise_burst@0.1+0.1=-2", FAULT),
        ("over_temperature@0.1+0.1=inf", FAULT), ("drop@0.1+0.1=3", "takes no magnitude"),
        ("burst_drop@0.1+0.1:sideways", "direction"))],
    row("rig --fault delay@0.1+0.1=inf", ["rig", "--fault", "delay@0.1+0.1=inf"], FAULT),
    row("sim: [[faults]] magnitude = inf", ["sim", "{tmp}/fault_inf.toml"], FAULT),
    row("sim: [[faults]] start_s a string", ["sim", "{tmp}/fault_str.toml"], FAULT),
    row("sim: [[faults]] start_s a boolean", ["sim", "{tmp}/fault_bool.toml"], FAULT),
    row("run --set runner.cpu=999", ["run", "--set", "runner.cpu=999"],
        "runner.cpu: CPU 999 is not one this process may run on"),
    row("rig --set runner.rig_cpu=999", ["rig", "--set", "runner.rig_cpu=999"],
        "runner.rig_cpu: CPU 999"),
    # a refused environment: the bus's runtime directory
    row("run: bus directory open to others", ["run"], "has mode 0777",
        SMA_HIL_BUS_DIR="{tmp}/open_bus"),
    row("rig: bus directory a symbolic link", ["rig"], "is a symbolic link",
        SMA_HIL_BUS_DIR="{tmp}/bus_link"),
    row("controller: bus directory a file", ["controller"], "is not a directory",
        SMA_HIL_BUS_DIR="{tmp}/bus_file"),
    # values the options already checked, kept as rows of the matrix
    row("run --duration nan", ["run", "--duration", "nan"], "--duration"),
    row("run --rig-wait-s -1", ["run", "--rig-wait-s", "-1"], "--rig-wait-s"),
    row("latency --seconds inf", ["latency", "--seconds", "inf"], "--seconds"),
    row("run --expect-fault NOPE", ["run", "--expect-fault", "NOPE"], "unknown fault"),
    row("run: no such bench", ["run", "{tmp}/nope.toml"], "no such file"),
]


class _Alarm(BaseException):
    """Not an Exception: a blocked row must not be caught by an ``except Exception``."""


def tree(root: Path) -> dict:
    """Every entry under ``root``: type, size, mtime, inode (links not followed)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            st = os.lstat(p)
            out[p] = (st.st_mode, st.st_size, st.st_mtime_ns, st.st_ino)
    return out


@pytest.fixture
def files(tmp_path, monkeypatch):
    """The fixture's files: a FIFO (under every suffix), a directory others can write
    holding links of ours, benches nested too deep, and a few more."""
    monkeypatch.chdir(tmp_path)
    for suffix in (".json", ".log", ".png", ".csv", ".npz", ".toml", ".parquet"):
        os.mkfifo(tmp_path / f"fifo{suffix}")
    (tmp_path / "outdir").mkdir()
    victim = tmp_path / "victim.json"
    victim.write_text('{"kept": true}\n')
    opened = tmp_path / "open"                 # 0777, not sticky: anyone may swap a link
    opened.mkdir()
    os.chmod(opened, 0o777)
    for name in ("link.json", "link.log"):
        (opened / name).symlink_to(victim)
    (opened / "dirlink").symlink_to(tmp_path / "outdir")
    w = lambda name, text: (tmp_path / name).write_text(text)      # noqa: E731
    w("deep_arrays.toml", "description = " + "[" * DEEP + "]" * DEEP + "\n")
    w("deep_tables.toml", "description = " + "{a = " * DEEP + "1" + "}" * DEEP + "\n")
    w("deep_header.toml", "[" + "a." * DEEP + "a]\nx = 1\n")
    w("huge.toml", "# " + "x" * (1 << 20) + "\n")
    (tmp_path / "latin1.toml").write_bytes('description = "caf\xe9"\n'.encode("latin-1"))
    ident = (ROOT / "bench_configs" / "identified_example.toml").read_text()
    assert 'weights = "data/synthetic_paper_kp_weights.csv"' in ident
    w("fifo_weights.toml", ident.replace('weights = "data/synthetic_paper_kp_weights.csv"',
                                         'weights = "fifo.csv"'))
    base = (ROOT / "bench_configs" / "paper_setpoint.toml").read_text()
    for name, row in (("fault_inf", 'start_s = 0.1\nduration_s = 0.1\nmagnitude = inf'),
                      ("fault_str", 'start_s = "0.1"\nduration_s = 0.1'),
                      ("fault_bool", "start_s = true\nduration_s = 0.1")):
        kind = "delay" if "magnitude" in row else "drop"
        w(f"{name}.toml", base + f'\n[[faults]]\nkind = "{kind}"\n{row}\n')
    w("spec.toml", SPEC)
    w("family.toml", 'bench = "paper_setpoint"\nscenarios_from = "fifo.toml"\n')
    (tmp_path / "open_bus").mkdir(mode=0o700)
    os.chmod(tmp_path / "open_bus", 0o777)
    (tmp_path / "bus_target").mkdir(mode=0o700)
    (tmp_path / "bus_link").symlink_to(tmp_path / "bus_target")
    w("bus_file", "")
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(tmp_path / "sock.json"))
    (tmp_path / "null.log").symlink_to("/dev/null")
    yield {"tmp": str(tmp_path), "fifo": str(tmp_path / "fifo"), "open": str(opened),
           "spec": str(tmp_path / "spec.toml"),
           "loops": str(ROOT / "bench_configs" / "data" / "synthetic_paper_loops.csv")}
    sock.close()


def test_the_matrix_has_every_row_of_the_issue_and_states_its_count():
    assert len({r[0] for r in ROWS}) == len(ROWS) == 86


@pytest.mark.parametrize("row", ROWS, ids=[r[0] for r in ROWS])
def test_a_bad_input_is_exit_2_with_one_line_and_touches_nothing(row, files, capsys,
                                                                   monkeypatch, tmp_path):
    _, argv, expect, env = row
    argv = [a.format(**files) for a in argv]
    for k, v in env.items():
        monkeypatch.setenv(k, v.format(**files))
    before = tree(tmp_path)
    capsys.readouterr()
    try:
        with deadline(ROW_TIMEOUT_S, error=_Alarm):   # a row that blocks fails, not hangs
            rc = cli.main(argv)
    except SystemExit as exc:               # argparse's own errors
        rc = exc.code
    except BaseException as exc:            # a traceback, as the user would see it
        pytest.fail(f"{type(exc).__name__} escaped main(): {str(exc)[:300]}")
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert rc == 2, (rc, out[-500:], err[-500:])
    assert len(lines) == 1 and lines[0].startswith("sma-hil"), err[:600]
    assert expect in lines[0], (expect, lines[0][:600])
    assert "Traceback" not in err and out == ""
    assert tree(tmp_path) == before                   # nothing created, changed or removed
    assert (tmp_path / "victim.json").read_text() == '{"kept": true}\n'
