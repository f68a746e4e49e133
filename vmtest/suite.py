"""The inner suite: the ``socketcan``-marked tests, run inside the VM on the host's own
Python, virtual environment and project (the guest chroots into the host's root).

On the host: list the inner tests (``pytest --collect-only``, cached by the test files'
contents), warm numba's cache for the guest, write the job script into a results
directory, boot the VM (it runs the job and powers off), read ``junit.xml`` and the
figures the tests left there.

numba: the guest's emulated CPU is not the host's, so machine code compiled for the host
would not load there.  ``NUMBA_CPU_NAME=generic`` makes portable code; the host compiles
the plant once into ``<cache>/numba`` and the guest copies that into its tmpfs
(compiling under emulation takes ~30 s per process).  The C rig firmware's host port is
built on the host likewise, into the kit's cache, and found there by the guest.
"""
from __future__ import annotations

import hashlib
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest

from . import VMError, initramfs, machine, packages

ROOT = Path(__file__).resolve().parent.parent
INNER_PATHS = ("tests/socketcan", "tests/test_transport_contract.py")
MARK = "socketcan"
COLLECT_ENV = "SMA_HIL_VM_COLLECT"          # tests/socketcan/conftest.py: collect anyway
TIMEOUT_ENV = "SMA_HIL_VM_TIMEOUT"
DEFAULT_TIMEOUT_S = 1500.0
GUEST_NUMBA = {"NUMBA_CPU_NAME": "generic"}
SUMMARY_KEY = pytest.StashKey[str]()

Log = Callable[[str], None]

JOB = """#!/bin/sh
# Written by vmtest.suite; the VM's /init runs it chrooted into the host's root.
say() {{ echo "SMA_HIL_VM: $* at $(cut -d' ' -f1 /proc/uptime) s" > /dev/console; }}
cd {root} || exit 90
export PATH={can_utils}:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export HOME=/tmp/home MPLCONFIGDIR=/tmp/mpl PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
export NUMBA_CACHE_DIR=/tmp/numba {numba_env}
export SMA_HIL_RIG_CACHE={rig_cache}
export SMA_HIL_IN_VM=1 SMA_HIL_VM_RESULTS={results} SMA_HIL_SOCKETCAN_CHANNEL=vcan0
mkdir -p /tmp/home /tmp/mpl /tmp/numba
[ -d {numba_cache} ] && cp -R {numba_cache}/. /tmp/numba/
say "pytest start"
{pytest} > {results}/pytest.log 2>&1
echo $? > {results}/pytest.rc
say "pytest exit $(cat {results}/pytest.rc)"
"""

WARM = """
import can
from drivers.protocol import load_protocol
from hil.bench import assembly, config
bus = can.Bus(interface="virtual", channel="numba-warm")
assembly.rig_node(config.load("bench_configs/virtual_rig_vcan0.toml"), load_protocol(),
                  assembly.send_port(bus))
bus.shutdown()
"""


@dataclass
class Case:
    nodeid: str
    outcome: str                 # passed | failed | error | skipped
    message: str = ""
    duration_s: float = 0.0


@dataclass
class SuiteRun:
    results: Path
    kit: packages.Kit
    accel: str
    accel_why: str
    boot: machine.Boot
    cases: dict[str, Case] = field(default_factory=dict)
    pytest_rc: int | None = None
    figures: dict[str, dict] = field(default_factory=dict)
    prepare_s: float = 0.0

    @property
    def inner_s(self) -> float | None:
        """Inner pytest's wall time, on the host's clock."""
        m = self.boot.host_marks
        end = next((v for k, v in m.items() if k.startswith("pytest exit")), None)
        return None if end is None or "pytest start" not in m else end - m["pytest start"]

    def pytest_tail(self, n: int = 30) -> str:
        try:
            lines = (self.results / "pytest.log").read_text().splitlines()
        except OSError:
            return "(no pytest.log: the job did not start pytest)"
        return "\n".join(lines[-n:])

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for c in self.cases.values():
            out[c.outcome] = out.get(c.outcome, 0) + 1
        return out

    def summary(self) -> str:
        b = self.boot
        inner = self.inner_s
        lines = [
            f"accelerator {self.accel} ({self.accel_why}); {self.kit.describe()}",
            f"host preparation {self.prepare_s:.1f} s; "
            f"boot to vcan0 up {b.boot_s or float('nan'):.1f} s; "
            f"inner pytest {inner if inner is not None else float('nan'):.1f} s; "
            f"VM wall time {b.wall_s:.1f} s",
            "inner tests: " + ", ".join(f"{n} {k}" for k, n in sorted(self.counts().items()))
            + f"; results in {self.results}",
        ]
        for name, f in sorted(self.figures.items()):
            lines.append(f"{name}: " + ", ".join(f"{k}={_fmt(v)}" for k, v in f.items()))
        return "\n".join(lines)

    def to_json(self) -> dict:
        return {"accel": self.accel, "accel_why": self.accel_why, "kit": self.kit.describe(),
                "prepare_s": self.prepare_s, "boot_s": self.boot.boot_s,
                "inner_pytest_s": self.inner_s, "vm_wall_s": self.boot.wall_s,
                "guest_marks": self.boot.guest_marks, "host_marks": self.boot.host_marks,
                "pytest_rc": self.pytest_rc, "counts": self.counts(),
                "cases": {k: c.__dict__ for k, c in self.cases.items()},
                "figures": self.figures}


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


# -- listing the inner tests ----------------------------------------------------------
def _fingerprint() -> str:
    h = hashlib.sha256(sys.executable.encode())
    files = [ROOT / "pyproject.toml", ROOT / "tests" / "conftest.py"]
    for p in INNER_PATHS:
        q = ROOT / p
        files += sorted(q.rglob("*.py")) if q.is_dir() else [q]
    for f in files:
        h.update(str(f.relative_to(ROOT)).encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:20]


def inner_test_ids() -> list[str]:
    """The node ids pytest will run inside the VM; listed on the host, cached."""
    key = _fingerprint()
    cache = packages.cache_dir() / "inner-tests.json"
    try:
        known = json.loads(cache.read_text())        # {fingerprint: ids}, several checkouts
        if key in known:
            return known[key]
    except (OSError, ValueError, TypeError):
        known = {}
    env = dict(os.environ, **{COLLECT_ENV: "1"})
    cmd = [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
           "-m", MARK, *INNER_PATHS]
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    ids = [ln.strip() for ln in r.stdout.splitlines() if "::" in ln and not ln.startswith(" ")]
    if r.returncode != 0 or not ids:
        raise VMError(f"listing the inner tests failed ({' '.join(cmd)}, exit {r.returncode}):\n"
                      + (r.stdout + r.stderr)[-3000:])
    known = dict(list(known.items())[-19:] if isinstance(known, dict) else [], **{key: ids})
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_name(f"{cache.name}.{os.getpid()}")
        tmp.write_text(json.dumps(known, indent=1) + "\n")
        tmp.replace(cache)
    except OSError:
        pass
    return ids


# -- results ----------------------------------------------------------------------------
def parse_junit(path: Path) -> dict[str, Case]:
    """JUnit XML of ``-o junit_family=xunit1`` (it names the file) to node ids."""
    root = ET.parse(path).getroot()
    out = {}
    for tc in root.iter("testcase"):
        file, cls, name = tc.get("file", ""), tc.get("classname", ""), tc.get("name", "")
        module = file[:-3].replace("/", ".") if file.endswith(".py") else ""
        inner = module and cls.startswith(module + ".")
        classes = cls[len(module) + 1:].split(".") if inner else []
        nodeid = "::".join([file or cls.replace(".", "/") + ".py", *filter(None, classes), name])
        outcome, message = "passed", ""
        for tag in ("failure", "error", "skipped"):
            el = tc.find(tag)
            if el is not None:
                outcome = {"failure": "failed", "error": "error", "skipped": "skipped"}[tag]
                message = ((el.get("message") or "") + "\n" + (el.text or "")).strip()
                break
        out[nodeid] = Case(nodeid, outcome, message, float(tc.get("time") or 0.0))
    return out


def _figures(results: Path) -> dict[str, dict]:
    out = {}
    for f in sorted((results / "figures").glob("*.json")):
        try:
            out[f.stem] = json.loads(f.read_text())
        except ValueError:
            pass
    return out


# -- running ----------------------------------------------------------------------------
def warm_numba(kit: packages.Kit, log: Log) -> Path:
    d = kit.cache / "numba"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(d), **GUEST_NUMBA)
    r = subprocess.run([sys.executable, "-c", WARM], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=600)
    if r.returncode:
        raise VMError(f"compiling the plant for the guest (numba, generic CPU) failed:\n"
                      f"{r.stderr[-2000:]}")
    return d


def warm_firmware(kit: packages.Kit, log: Log) -> Path:
    """The C rig firmware's host port, built on the host into the kit's cache: the guest
    finds it there (``SMA_HIL_RIG_CACHE``) instead of compiling it under emulation."""
    xdg = kit.cache / "xdg"
    env = dict(os.environ, XDG_CACHE_HOME=str(xdg))
    r = subprocess.run([sys.executable, "-c", "from hil.sil import firmware; "
                        "print(firmware.binary(quiet=True))"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    if r.returncode:
        raise VMError(f"building the rig firmware's host port for the guest failed:\n"
                      f"{r.stderr[-2000:]}")
    log(f"vm: rig firmware {r.stdout.strip()}")
    return xdg / "sma-hil"


def write_job(results: Path, kit: packages.Kit, numba_cache: Path, pytest_args=(),
              rig_cache: Path | None = None) -> None:
    # no cache (read-only root), no hypothesis plugin (no inner test uses it; 5 s to import)
    inner = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-p", "no:hypothesispytest",
             "-o", "junit_family=xunit1",
             f"--junitxml={results / 'junit.xml'}", "-q", "-rA", "-m", MARK, *INNER_PATHS,
             *pytest_args]
    q = shlex.quote
    (results / initramfs.JOB).write_text(JOB.format(
        root=q(str(ROOT)), can_utils=q(str(kit.can_utils_bin)), results=q(str(results)),
        numba_env=" ".join(f"{k}={q(v)}" for k, v in GUEST_NUMBA.items()),
        numba_cache=q(str(numba_cache)), pytest=" ".join(q(a) for a in inner),
        rig_cache=q(str(rig_cache or ""))))
    (results / "vm.env").write_text(f"SMA_HIL_VM_RESULTS={q(str(results))}\n"
                                    f"SMA_HIL_VM_ROOT={q(str(ROOT))}\n")
    (results / "keep.list").write_text("".join(f"{p}\n" for p in keep_paths(numba_cache,
                                                                              rig_cache)))


def keep_paths(numba_cache: Path, rig_cache: Path | None = None) -> list[str]:
    """Host paths the guest must still see once it mounts tmpfs on /tmp and /run: the
    checkout, the virtualenv, the interpreter it was made from, the numba cache, the rig
    firmware's build."""
    found = sorted({Path(p).resolve() for p in (ROOT, sys.prefix, sys.base_prefix,
                                                 Path(sys.executable).parent, numba_cache,
                                                 *([rig_cache] if rig_cache else []))
                    if Path(p).is_dir()}, key=lambda p: len(p.parts))
    out: list[Path] = []
    for p in found:                       # a path inside one already kept comes with it
        if not any(p.is_relative_to(k) for k in out):
            out.append(p)
    return [str(p) for p in out]


def run(results: Path | None = None, accel: str | None = None, pytest_args=(),
        log: Log = lambda s: None, timeout_s: float | None = None) -> SuiteRun:
    """Boot the VM once, run the whole inner suite, return what it did.

    Raises :class:`VMError` when the VM cannot be prepared or booted, or dies before the
    inner pytest finished; test failures inside are results, not errors."""
    t0 = time.monotonic()
    results = Path(results or tempfile.mkdtemp(prefix="sma-hil-vm-")).resolve()
    results.mkdir(parents=True, exist_ok=True)
    if timeout_s is None:
        timeout_s = float(os.environ.get(TIMEOUT_ENV) or DEFAULT_TIMEOUT_S)
    kit = packages.ensure_kit(log)
    initrd = initramfs.build(kit)
    chosen, why = machine.choose_accel(kit, initrd, accel, log)
    numba_cache = warm_numba(kit, log)
    write_job(results, kit, numba_cache, pytest_args, warm_firmware(kit, log))
    prepare_s = time.monotonic() - t0
    log(f"vm: booting ({chosen}: {why}); results in {results}")
    boot = machine.run(kit, initrd, results, chosen, timeout_s, log=log,
                       console_path=results / "console.log")
    out = SuiteRun(results, kit, chosen, why, boot, prepare_s=prepare_s)
    try:
        out.pytest_rc = int((results / "pytest.rc").read_text())
    except (OSError, ValueError):
        raise VMError(f"the VM ran but inner pytest left no exit status; console:\n"
                      f"{boot.tail()}\npytest output:\n{out.pytest_tail()}") from None
    if (results / "junit.xml").exists():
        out.cases = parse_junit(results / "junit.xml")
    out.figures = _figures(results)
    (results / "vm-report.json").write_text(json.dumps(out.to_json(), indent=1) + "\n")
    return out
