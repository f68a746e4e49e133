"""This checkout as a pip user gets it: a wheel built from the sources, installed (not
editable) into a virtual environment of its own, run from an empty directory.

The wheel is built by pip from a copy of what ``pyproject.toml`` packages (the build
never writes into the checkout), so only files the package data names reach the install:
a bench file, a DBC or a data file the wheel forgot makes the tests that use it fail, as
it would for a user.  The new environment gets the wheel and nothing else; its
dependencies (numpy, numba, python-can, pytest, ...) come from the environment running the
tests, by one ``.pth`` line to its site-packages.  That directory also holds this
checkout's editable install, but only as metadata: a ``.pth`` line adds a plain directory,
whose own ``.pth`` files (the editable finder) are not run, so ``import hil`` can only find
the installed copy (``Installed.check`` asserts it).
"""
from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("firmware_model", "hil", "drivers", "bench_configs")   # pyproject's include
BUILD_TIMEOUT_S = 600


def _pip(*args, timeout=BUILD_TIMEOUT_S) -> None:
    r = subprocess.run([sys.executable, "-m", "pip", "--disable-pip-version-check", *args],
                       capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"pip {' '.join(map(str, args))} failed:\n{r.stdout}\n{r.stderr}")


def build_wheel(work: Path) -> Path:
    """``pip wheel`` of a copy of the sources (``.pyc`` and caches left behind)."""
    src = work / "sma_hil_sources"
    src.mkdir(parents=True)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, src / pkg,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc"))
    out = work / "wheel"
    _pip("wheel", "-q", "--no-deps", "-w", str(out), str(src))
    (wheel,) = out.glob("sma_hil-*.whl")
    return wheel


@dataclass(frozen=True)
class Installed:
    venv: Path
    python: Path
    sma_hil: Path            # the console script
    site_packages: Path

    def env(self, home: Path | None = None) -> dict:
        """The environment of a user's shell: nothing pointing at the checkout."""
        env = {k: v for k, v in os.environ.items()
               if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTEST_ADDOPTS")
               and not k.startswith("PYTEST_")}
        env["PATH"] = f"{self.venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
        if home is not None:
            env["HOME"] = str(home)
        return env

    def check(self, cwd: Path) -> None:
        """The installed copy is what imports, not the checkout."""
        r = subprocess.run([str(self.python), "-c", "import hil, drivers, bench_configs; "
                            "print(hil.__file__); print(drivers.__file__); "
                            "print(bench_configs.__file__)"],
                           cwd=cwd, env=self.env(), capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        for line in r.stdout.split():
            assert Path(line).resolve().is_relative_to(self.site_packages.resolve()), line


def install(wheel: Path, venv: Path) -> Installed:
    """A new virtual environment with ``wheel`` installed, its dependencies borrowed."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120)
    python = venv / "bin" / "python"
    _pip("--python", str(python), "install", "-q", "--no-deps", "--no-index", str(wheel))
    (sp,) = (venv / "lib").glob("python3*/site-packages")
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
    (sp / "_sma_hil_test_dependencies.pth").write_text("".join(f"{p}\n" for p in deps))
    return Installed(venv, python, venv / "bin" / "sma-hil", sp)


def package_tree(inst: Installed) -> list[Path]:
    """What the wheel put into site-packages: the packages and the dist-info."""
    return [inst.site_packages / p for p in PACKAGES] + \
        list(inst.site_packages.glob("sma_hil-*.dist-info"))


def snapshot(roots) -> dict[str, tuple[int, int, bytes]]:
    """Every file and directory under ``roots``: (mode, size, content) by path."""
    out = {}
    for root in roots:
        for dirpath, dirnames, filenames in os.walk(root):
            out[dirpath] = (os.stat(dirpath).st_mode, 0, b"")
            for f in filenames:
                p = os.path.join(dirpath, f)
                st = os.lstat(p)
                out[p] = (st.st_mode, st.st_size, Path(p).read_bytes())
    return out


def changes(before: dict, after: dict) -> list[str]:
    added = sorted(set(after) - set(before))
    removed = sorted(set(before) - set(after))
    changed = sorted(p for p in set(before) & set(after) if before[p] != after[p])
    return [f"+ {p}" for p in added] + [f"- {p}" for p in removed] + [f"~ {p}" for p in changed]
