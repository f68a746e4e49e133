"""The rig firmware as a host process (``rig_firmware/port/posix``): its sources, the
private cache it is built into on first use, and its command line for a bench.

Sources: the kit beside this package (a clone of sma-hil), or the tree named by
``$SMA_HIL_RIG_FIRMWARE`` (a bench builder's own, modified firmware).  The build is
``make -C <tree> posix BUILD=<dir>``, the documented command, into
``<cache>/rig-posix-<hash>``: the hash covers every source the binary is made of, the
Makefile and the compiler's identity, so an edited source (or another compiler) is a new
build and an unchanged one is found again at once.  A build goes into a temporary
directory first and is renamed into place, so two processes building at once never run
half a binary.

The cache is code that is run, so it must be a directory only this user can write, as
numba's fallback cache is (``firmware_model/jit.py``): ``$XDG_CACHE_HOME/sma-hil`` (or
``~/.cache/sma-hil``), else ``$XDG_RUNTIME_DIR/sma-hil-build``, else
``<$TMPDIR or /tmp>/sma-hil-build-<uid>``, each used only if it is (or can be made) a real
directory of this uid with mode 0700 in a parent no other user can change; never the
source tree or site-packages.  No compiler, no cache, a build that fails: a one-line
``ConfigError`` (exit status 2) before any process starts.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

from drivers.errors import ConfigError
# this user's own directory, as numba's cache finds one (the same checks)
from firmware_model.jit import own_dir, safe_parent

ENV_TREE = "SMA_HIL_RIG_FIRMWARE"
ENV_CACHE = "SMA_HIL_RIG_CACHE"      # a prepared cache (the SocketCAN VM's read-only one)
KIT = Path(__file__).resolve().parents[2] / "rig_firmware"
HASHED = ("include", "src", "generated", "port/posix")
BINARY = "posix/rig_posix"
KEY = "rig.implementation"


def tree() -> Path:
    """The firmware sources to build."""
    env = os.environ.get(ENV_TREE)
    root = Path(env) if env else KIT
    if not (root / "Makefile").is_file() or not (root / "port" / "posix" / "main.c").is_file():
        where = f"${ENV_TREE} = {env}" if env else f"{root}"
        raise ConfigError(KEY, "c-sil", f"runs the rig firmware kit's host port, and {where} "
                          "holds no rig_firmware tree (Makefile, port/posix/): the kit comes with "
                          f"a clone of sma-hil, not with the wheel; set ${ENV_TREE} to one")
    return root


def _tools() -> tuple[str, str]:
    cc = os.environ.get("CC") or "cc"
    make, compiler = shutil.which("make"), shutil.which(cc)
    if make is None or compiler is None:
        missing = " and ".join(n for n, p in (("make", make), (f"C compiler ({cc})", compiler))
                               if p is None)
        raise ConfigError(KEY, "c-sil", f"builds the rig firmware with make and a C compiler, "
                          f"and found no {missing} (Debian: apt-get install make gcc)")
    return make, cc


def source_hash(root: Path, cc: str) -> str:
    h = hashlib.sha256()
    files = [root / "Makefile"] + sorted(p for d in HASHED for p in (root / d).rglob("*")
                                         if p.is_file() and p.suffix in (".c", ".h"))
    for p in files:
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    try:
        ident = subprocess.run([cc, "--version"], capture_output=True, text=True,
                               timeout=30).stdout.splitlines()[:1]
    except (OSError, subprocess.SubprocessError):
        ident = []
    h.update(repr((cc, ident)).encode())
    return h.hexdigest()[:16]


def cache_dir() -> str:
    """The private build cache (module docstring); ConfigError when there is none."""
    uid = os.geteuid()
    places = []
    xdg_cache = os.environ.get("XDG_CACHE_HOME")
    home = os.path.expanduser("~")
    base = xdg_cache if xdg_cache and os.path.isabs(xdg_cache) else \
        os.path.join(home, ".cache") if os.path.isabs(home) else None
    if base:
        places.append((base, "sma-hil"))
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and os.path.isabs(xdg):
        places.append((xdg, "sma-hil-build"))
    places.append((os.environ.get("TMPDIR") or "/tmp", f"sma-hil-build-{uid}"))
    for parent, name in places:
        if parent == base and not os.path.isdir(parent) \
                and safe_parent(os.path.dirname(parent.rstrip("/")) or "/"):
            try:
                os.mkdir(parent, 0o700)       # the XDG cache directory, made as the spec says
            except OSError:
                pass
        path = own_dir(parent, name)
        if path is not None:
            return path
    raise ConfigError(KEY, "c-sil", "found no private directory to build the rig firmware in "
                      f"(tried {', '.join(os.path.join(p, n) for p, n in places)}: each must be "
                      "yours with mode 0700, in a parent only you can change)")


def _usable(path: str) -> bool:
    """A binary of this user's that nobody else can change."""
    try:
        st = os.lstat(path)
    except OSError:
        return False
    return stat.S_ISREG(st.st_mode) and st.st_uid == os.geteuid() and not st.st_mode & 0o022 \
        and bool(st.st_mode & 0o100)


def binary(quiet: bool = False) -> str:
    """The host port's binary for the current sources, built if needed (module docstring)."""
    prepared = os.environ.get(ENV_CACHE)
    root = tree()
    make, cc = _tools()
    digest = source_hash(root, cc)
    name = f"rig-posix-{digest}"
    if prepared:
        path = os.path.join(prepared, name, BINARY)
        if _usable(path):
            return path
    cache = cache_dir()
    path = os.path.join(cache, name, BINARY)
    if _usable(path):
        return path
    if not quiet:
        print(f"sma-hil: building the rig firmware's host port from {root} into {cache} "
              "(once per change of its sources)", file=sys.stderr, flush=True)
    tmp = tempfile.mkdtemp(prefix=".build-", dir=cache)
    try:
        r = subprocess.run([make, "-s", "-C", str(root), "posix", f"BUILD={tmp}",
                            f"HOST_CC={cc}"], capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            lines = [ln for ln in (r.stderr + r.stdout).splitlines() if ln.strip()]
            first = next((ln for ln in lines if "error" in ln), lines[0] if lines else "")
            raise ConfigError(KEY, "c-sil", f"the rig firmware did not build (make -C {root} "
                              f"posix): {first.strip()[:300]}")
        try:
            os.rename(tmp, os.path.join(cache, name))
        except OSError:              # another process built the same sources first
            pass
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for old in os.listdir(cache):    # earlier builds of this user's: no longer the sources
        if old.startswith("rig-posix-") and old != name:
            shutil.rmtree(os.path.join(cache, old), ignore_errors=True)
    if not _usable(path):
        raise ConfigError(KEY, "c-sil", f"the rig firmware's build left no usable {path}")
    return path


def _gen():
    """rig_firmware/gen.py, the one conversion of a bench to the firmware's units."""
    name = "rig_firmware_gen"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, KIT / "gen.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def config_args(cfg) -> list[str]:
    """``--cfg FIELD=VALUE`` for each rig_config_t field, from the bench (gen.py's values:
    the same as the committed header would hold for this bench)."""
    gen = _gen()
    try:
        values = gen.config_values(cfg)
    except gen.GenError as err:
        raise ConfigError(cfg.path, KEY, f"c-sil: {err}") from None
    out = []
    for field, kind in gen.CONFIG_FIELDS:
        v = values[field]
        out += ["--cfg", f"{field}={v!r}" if kind == "f" else f"{field}={int(v)}"]
    return out


def link_args(bus) -> list[str]:
    """The port's link for a bench's bus (``drivers.transports.bus.BusConfig``)."""
    kw = dict(bus.kwargs)
    if bus.interface == "sma_local":
        return ["--bus", "sma_local", "--channel", str(bus.channel),
                *(["--exclusive"] if kw.get("exclusive") else [])]
    if bus.interface == "socketcan":
        out = ["--bus", "socketcan", "--channel", str(bus.channel)]
        for f in kw.get("can_filters") or ():
            out += ["--can-filter", f"{int(f['can_id'])}:{int(f['can_mask'])}"
                    + (":ext" if f.get("extended") else "")]
        return out
    if bus.interface == "sma_serial":
        return ["--bus", "serial", "--channel", str(bus.channel),
                "--baud", str(int(kw.get("baudrate", 1_000_000)))]
    raise ConfigError(bus.where if hasattr(bus, "where") else "bus", "bus.interface",
                      f"{bus.interface!r}: the C rig's links are sma_local, socketcan and "
                      "sma_serial (rig.implementation = \"c-sil\")")


def realtime_args(cfg, no_rt: bool = False) -> list[str]:
    r = cfg.runner
    if no_rt:
        return []
    return [*(["--priority", str(r.priority)] if r.priority else []),
            *(["--cpu", str(r.rig_cpu)] if r.rig_cpu >= 0 else []),
            *(["--lock-memory"] if r.lock_memory else [])]
