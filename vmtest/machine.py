"""Boot the VM once, watch its serial console, power off; never hang the caller.

Two 9p shares: the host's ``/`` read-only (tag ``host``; the guest chroots into it and
runs the host's Python, venv and project unchanged) and one host directory read-write
(tag ``results``: the job script in, JUnit XML and logs out).

Accelerator: ``tcg`` always works; ``kvm`` is ~10x faster but needs a CPU with
virtualisation extensions visible to this machine (``vmx``/``svm`` in /proc/cpuinfo) and
an accessible ``/dev/kvm``; where those exist but KVM still hangs at boot (seen on nested
hypervisors), a short probe boot finds out once and the verdict is cached per host kernel
and qemu binary.  ``auto`` (the default) uses KVM only when the probe passed.

The console lines starting ``SMA_HIL_VM:`` (from ``/init``) are the boot milestones; the
host times them on its own clock.  No milestone in ``boot_timeout_s`` or no power-off in
``timeout_s``: the VM is killed and :class:`VMError` carries the console's tail.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from . import VMError
from .initramfs import JOB, MARK

ACCEL_ENV = "SMA_HIL_VM_ACCEL"          # auto | tcg | kvm
ACCELS = ("auto", "tcg", "kvm")
KVM_PROBE = "kvm-probe.json"
MEM_MB = 2048
SMP = 2
APPEND = "console=ttyS0 panic=-1 quiet loglevel=3 tsc=reliable clocksource=tsc"

Log = Callable[[str], None]


@dataclass
class Boot:
    """What one VM run did: milestones on the host's clock (s since qemu started) and the
    guest's (uptime), the console text, qemu's exit status."""

    accel: str
    host_marks: dict[str, float] = field(default_factory=dict)
    guest_marks: dict[str, float] = field(default_factory=dict)
    console: list[str] = field(default_factory=list)
    returncode: int | None = None
    wall_s: float = 0.0
    failure: str | None = None

    def tail(self, n: int = 40) -> str:
        return "\n".join(self.console[-n:]) or "(the console printed nothing)"

    @property
    def boot_s(self) -> float | None:
        """qemu start to vcan0 up, on the host's clock."""
        return self.host_marks.get("vcan0 up")


def command(kit, initrd: Path, results: Path, accel: str) -> list[str]:
    cpu = ["-accel", "kvm", "-cpu", "host"] if accel == "kvm" else \
          ["-accel", "tcg,thread=multi", "-cpu", "max"]
    return [kit.qemu, *cpu, "-m", str(MEM_MB), "-smp", str(SMP),
            "-nodefaults", "-no-user-config", "-display", "none", "-no-reboot",
            "-serial", "stdio", "-monitor", "none",
            "-kernel", str(kit.vmlinuz), "-initrd", str(initrd), "-append", APPEND,
            "-virtfs", "local,path=/,mount_tag=host,security_model=none,readonly=on,"
                       "multidevs=remap",
            "-virtfs", f"local,path={results},mount_tag=results,security_model=none"]


def _parse_mark(line: str) -> tuple[str, float] | None:
    # "SMA_HIL_VM: vcan0 up at 2.93 s"
    i = line.find(MARK)
    if i < 0:
        return None
    body = line[i + len(MARK):].strip()
    name, sep, rest = body.rpartition(" at ")
    if not sep:
        return body, float("nan")
    try:
        return name, float(rest.split()[0])
    except (ValueError, IndexError):
        return body, float("nan")


def run(kit, initrd: Path, results: Path, accel: str, timeout_s: float,
        boot_timeout_s: float = 90.0, log: Log = lambda s: None,
        console_path: Path | None = None) -> Boot:
    """Boot, let ``/init`` run the job in ``results``, wait for power-off."""
    b = Boot(accel=accel)
    cmd = command(kit, initrd, results, accel)
    t0 = time.monotonic()
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, errors="replace", bufsize=1)
    except OSError as err:
        raise VMError(f"cannot start {kit.qemu}: {err}") from err
    out = open(console_path, "w") if console_path else None

    def reader():
        for line in proc.stdout:
            line = line.rstrip("\r\n")
            b.console.append(line)
            if out:
                out.write(line + "\n")
                out.flush()
            m = _parse_mark(line)
            if m:
                name, guest_t = m
                b.host_marks[name] = time.monotonic() - t0
                b.guest_marks[name] = guest_t
                log(f"vm: {name} (guest {guest_t:.1f} s, host {b.host_marks[name]:.1f} s)")
                if name.startswith("FAIL"):
                    b.failure = name[4:].strip()

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    why = None
    try:
        while proc.poll() is None:
            now = time.monotonic() - t0
            if "vcan0 up" not in b.host_marks and b.failure is None and now > boot_timeout_s:
                why = f"the VM did not bring up vcan0 within {boot_timeout_s:g} s ({accel})"
                break
            if now > timeout_s:
                why = f"the VM did not power off within {timeout_s:g} s ({accel})"
                break
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        thread.join(5)
        if out:
            out.close()
    b.returncode, b.wall_s = proc.returncode, time.monotonic() - t0
    if why is None and b.failure is not None:
        why = f"the VM's init failed: {b.failure}"
    if why is None and "job exit" not in " ".join(b.host_marks):
        why = f"qemu exited ({proc.returncode}) before the job ran"
    if why:
        raise VMError(f"{why}\n  command: {' '.join(cmd)}\n  console (last lines):\n"
                      + "\n".join("    " + ln for ln in b.tail().splitlines()))
    return b


# -- accelerator ----------------------------------------------------------------------
def kvm_possible() -> str | None:
    """Why KVM cannot work here, or None if it might."""
    if not os.access("/dev/kvm", os.R_OK | os.W_OK):
        return "/dev/kvm missing or not accessible"
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "cannot read /proc/cpuinfo"
    words = set(flags.split())
    if not words & {"vmx", "svm"}:
        return "the CPU shows no vmx/svm flag (nested virtualisation not exposed)"
    return None


def _probe_key(kit) -> str:
    try:
        st = os.stat(kit.qemu)
        q = f"{kit.qemu}:{st.st_size}:{int(st.st_mtime)}"
    except OSError:
        q = kit.qemu
    return f"{platform.release()}|{q}|{kit.kernel_version}"


def choose_accel(kit, initrd: Path, requested: str | None = None,
                 log: Log = lambda s: None) -> tuple[str, str]:
    """``(accel, why)``: the accelerator to use and the reason, for the report."""
    requested = (requested or os.environ.get(ACCEL_ENV) or "auto").lower()
    if requested not in ACCELS:
        raise VMError(f"{ACCEL_ENV}={requested!r}: allowed {', '.join(ACCELS)}")
    if requested == "tcg":
        return "tcg", "requested"
    reason = kvm_possible()
    if requested == "kvm":
        if reason:
            raise VMError(f"KVM requested ({ACCEL_ENV}=kvm) but {reason}")
        return "kvm", "requested"
    if reason:
        return "tcg", f"KVM unusable: {reason}"
    cache = kit.cache / KVM_PROBE
    key = _probe_key(kit)
    try:
        known = json.loads(cache.read_text())
    except (OSError, ValueError):
        known = {}
    if key not in known:
        log("vm: probing KVM with a short boot")
        with tempfile.TemporaryDirectory(prefix="sma-hil-kvm-probe-") as d:
            Path(d, JOB).write_text("exit 0\n")
            Path(d, "vm.env").write_text(f"SMA_HIL_VM_RESULTS={d}\n")
            try:
                b = run(kit, initrd, Path(d), "kvm", timeout_s=40, boot_timeout_s=20)
                known[key] = {"ok": True, "boot_s": b.boot_s}
            except VMError as err:
                known[key] = {"ok": False, "error": str(err).splitlines()[0]}
        cache.write_text(json.dumps(known, indent=1) + "\n")
    verdict = known[key]
    if verdict["ok"]:
        return "kvm", f"KVM probe booted in {verdict['boot_s']:.1f} s"
    return "tcg", f"KVM probe failed ({verdict['error']}); delete {cache} to probe again"
