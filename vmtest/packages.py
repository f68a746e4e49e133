"""What the VM needs, from Debian packages, cached.

* the kernel: the package ``linux-image-amd64`` depends on (``linux-image-<abi>-amd64``),
  ``apt-get download`` + ``dpkg -x``: its ``vmlinuz`` and the few modules the initramfs
  loads; nothing is installed;
* ``busybox-static`` (the initramfs's only program) and ``can-utils`` (candump, cansend,
  cangen for the tests inside; dynamically linked against the host's libc, which the guest
  uses anyway), unpacked the same way;
* ``qemu-system-x86``: installed with apt-get when missing (it has dozens of library
  dependencies; unpacking is not enough), which needs root; otherwise :class:`VMError`
  says which command to run.

The cache (``$SMA_HIL_VM_CACHE``, default ``~/.cache/sma-hil-vm``, about 90 MB) keeps the
.debs, the unpacked trees (the kernel's pruned to vmlinuz and the modules the initramfs
loads) and ``kit.json`` naming what was fetched.  Once filled, no network and no
apt call is needed; ``refresh=True`` (``python -m vmtest fetch --refresh``) looks for a
newer kernel.  A file lock serialises concurrent runs on one cache.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from . import VMError
from .initramfs import WANTED

CACHE_ENV = "SMA_HIL_VM_CACHE"
KERNEL_ENV = "SMA_HIL_VM_KERNEL_PKG"        # e.g. linux-image-6.1.0-58-amd64, to pin one
KERNEL_META = "linux-image-amd64"
USER_PACKAGES = ("busybox-static", "can-utils")
QEMU = "qemu-system-x86_64"
QEMU_PACKAGE = "qemu-system-x86"
MANIFEST = "kit.json"
MANIFEST_VERSION = 1

Log = Callable[[str], None]


def cache_dir() -> Path:
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "sma-hil-vm")


@dataclass(frozen=True)
class Kit:
    """Everything unpacked and ready: paths on the host (the guest sees the same paths)."""

    cache: Path
    kernel_package: str
    kernel_version: str          # the modules directory name, e.g. 6.1.0-58-amd64
    vmlinuz: Path
    modules: Path                # .../lib/modules/<kernel_version>
    busybox: Path
    can_utils_bin: Path          # holds candump, cansend, cangen, ...
    qemu: str
    versions: dict

    def describe(self) -> str:
        v = ", ".join(f"{k} {ver}" for k, ver in sorted(self.versions.items()))
        return f"{v}; {self.qemu}"


@contextlib.contextmanager
def locked(cache: Path) -> Iterator[None]:
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / ".lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _run(cmd: list[str], cwd: Path | None = None,
         timeout: float = 600) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except FileNotFoundError as err:
        raise VMError(f"{cmd[0]} not found: the VM's packages come from Debian's apt "
                      f"(a Debian or Ubuntu host is needed), {err}") from err
    except subprocess.TimeoutExpired as err:
        raise VMError(f"{' '.join(cmd)} did not finish in {timeout:g} s") from err


def _tail(text: str, n: int = 6) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return "\n    ".join(lines[-n:]) or "(no output)"


def _is_root() -> bool:
    return os.geteuid() == 0


def _apt_update(log: Log) -> None:
    if not _is_root():
        raise VMError("apt's package lists are missing or stale and updating them needs root: "
                      "run `sudo apt-get update`, then try again")
    log("apt-get update")
    r = _run(["apt-get", "update"])
    if r.returncode:
        raise VMError(f"apt-get update failed:\n    {_tail(r.stderr + r.stdout)}")


def _with_update(cmd: list[str], log: Log, cwd: Path | None = None, what: str = "") -> str:
    """Run an apt command; on failure update the lists once and retry."""
    r = _run(cmd, cwd)
    if r.returncode:
        log(f"{' '.join(cmd[:2])} failed ({_tail(r.stderr, 1)}); updating the package lists")
        _apt_update(log)
        r = _run(cmd, cwd)
    if r.returncode:
        raise VMError(f"{what or ' '.join(cmd)} failed:\n    {_tail(r.stderr + r.stdout)}")
    return r.stdout


def kernel_package(log: Log) -> str:
    """The versioned kernel package: $SMA_HIL_VM_KERNEL_PKG, or what linux-image-amd64 pulls in."""
    pinned = os.environ.get(KERNEL_ENV)
    if pinned:
        return pinned
    out = _with_update(["apt-cache", "depends", "--no-recommends", "--no-suggests", KERNEL_META],
                       log, what=f"apt-cache depends {KERNEL_META}")
    found = re.findall(r"Depends:\s*(linux-image-\S+)", out)
    if not found:
        raise VMError(f"{KERNEL_META} depends on no linux-image package here:\n    {_tail(out)}; "
                      f"set {KERNEL_ENV} to a kernel package name")
    return found[0]


def _download_and_unpack(names: list[str], cache: Path, log: Log) -> dict[str, str]:
    debs = cache / "debs"
    debs.mkdir(parents=True, exist_ok=True)
    log(f"apt-get download {' '.join(names)}")
    _with_update(["apt-get", "download", *names], log, cwd=debs, what="apt-get download")
    versions = {}
    for name in names:
        cands = sorted((p for p in debs.glob(f"{name}_*.deb")), key=lambda p: p.stat().st_mtime)
        if not cands:
            raise VMError(f"apt-get download left no {name}_*.deb in {debs}")
        deb = cands[-1]
        version = deb.name.split("_")[1].replace("%3a", ":")
        dest = cache / "pkgs" / name
        tmp = dest.with_name(name + ".part")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        r = _run(["dpkg-deb", "-x", str(deb), str(tmp)])
        if r.returncode:
            raise VMError(f"dpkg-deb -x {deb.name} failed:\n    {_tail(r.stderr)}")
        shutil.rmtree(dest, ignore_errors=True)
        tmp.rename(dest)
        versions[name] = version
        for old in cands[:-1]:
            old.unlink()
    return versions


def _prune_kernel(root: Path) -> list[str]:
    """Keep vmlinuz and the modules the initramfs loads: 400 MB unpacked becomes ~15 MB."""
    from .initramfs import resolve_modules
    mods = sorted((root / "lib" / "modules").iterdir())
    if len(mods) != 1:
        raise VMError(f"{root}: expected one lib/modules/<version>, found {[m.name for m in mods]}")
    keep = {name for name, _ in resolve_modules(mods[0])}
    for p in list(mods[0].rglob("*.ko*")):
        if p.name.split(".ko")[0] + ".ko" not in keep:
            p.unlink()
    for p in (root / "usr", root / "etc"):
        shutil.rmtree(p, ignore_errors=True)
    return sorted(keep)


def ensure_qemu(log: Log) -> str:
    found = shutil.which(QEMU)
    if found:
        return found
    if not _is_root():
        raise VMError(f"{QEMU} is not installed and installing it needs root: run "
                      f"`sudo apt-get install --no-install-recommends {QEMU_PACKAGE}`")
    log(f"apt-get install {QEMU_PACKAGE}")
    os.environ.setdefault("DEBIAN_FRONTEND", "noninteractive")
    _with_update(["apt-get", "install", "-y", "-q", "--no-install-recommends", QEMU_PACKAGE],
                 log, what=f"apt-get install {QEMU_PACKAGE}")
    found = shutil.which(QEMU)
    if not found:
        raise VMError(f"{QEMU_PACKAGE} was installed but {QEMU} is not on PATH")
    return found


def _kit_from_manifest(cache: Path, m: dict, qemu: str) -> Kit | None:
    try:
        if m.get("version") != MANIFEST_VERSION or m.get("modules_for") != list(WANTED):
            return None
        kpkg = m["kernel_package"]
        kroot = cache / "pkgs" / kpkg
        mods = sorted((kroot / "lib" / "modules").iterdir())
        if len(mods) != 1:
            return None
        kver = mods[0].name
        kit = Kit(cache=cache, kernel_package=kpkg, kernel_version=kver,
                  vmlinuz=kroot / "boot" / f"vmlinuz-{kver}", modules=mods[0],
                  busybox=cache / "pkgs" / "busybox-static" / "bin" / "busybox",
                  can_utils_bin=cache / "pkgs" / "can-utils" / "usr" / "bin",
                  qemu=qemu, versions=dict(m["versions"]))
    except (KeyError, OSError):
        return None
    needed = [kit.vmlinuz, kit.busybox, kit.can_utils_bin / "candump"]
    return kit if all(p.exists() for p in needed) else None


def ensure_kit(log: Log = lambda s: None, refresh: bool = False) -> Kit:
    """Fetch (first time) or reuse (afterwards) everything the VM needs."""
    cache = cache_dir()
    with locked(cache):
        qemu = ensure_qemu(log)
        manifest = cache / MANIFEST
        if manifest.exists() and not refresh:
            try:
                kit = _kit_from_manifest(cache, json.loads(manifest.read_text()), qemu)
            except ValueError:
                kit = None
            if kit is not None:
                return kit
        kpkg = kernel_package(log)
        versions = _download_and_unpack([kpkg, *USER_PACKAGES], cache, log)
        modules = _prune_kernel(cache / "pkgs" / kpkg)
        m = {"version": MANIFEST_VERSION, "kernel_package": kpkg, "versions": versions,
             "modules_for": list(WANTED), "modules": modules}
        manifest.write_text(json.dumps(m, indent=1) + "\n")
        kit = _kit_from_manifest(cache, m, qemu)
        if kit is None:
            raise VMError(f"the unpacked packages in {cache}/pkgs lack a vmlinuz, busybox or "
                          f"candump; delete {cache} and try again")
        for p in [*(cache / "pkgs").iterdir(), *(cache / "debs").iterdir()]:
            if p.name.startswith("linux-image-") and not p.name.startswith(kpkg + "_") \
                    and p.name != kpkg:                    # kernels of earlier fetches
                shutil.rmtree(p) if p.is_dir() else p.unlink()
        return kit
