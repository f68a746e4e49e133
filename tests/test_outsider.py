"""Another user on the same host plants files; nothing they plant changes a run.

As root (CI), a forked child drops to uid/gid 65534 (nobody) and plants, in a sticky
world-writable temporary directory of the test's own (``TMPDIR`` for the commands, the
same attack surface as /tmp): stale-looking run directories whose ``owner.pid`` is a
FIFO, a link to /dev/zero, a number beyond any pid, or a dead pid atop a 1500-deep tree;
the name of the user's own run-directory parent and numba cache directory; and, in a
directory of its own, symbolic links to a third user's file where root was told to write
its outputs.  Each test asserts the run is not affected: bounded time, the verdict (or
the one-line refusal) first, no traceback, every planted file and the third user's file
as they were.  Without root the tests are skipped, saying so.
"""
from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOBODY, THIRD = 65534, 54321             # the outsider, and a third user (owns the victim)
pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="planting files as another uid "
                                "(os.setuid to nobody) needs root; CI runs the suite as root")


def as_nobody(plant) -> None:
    """``plant()`` in a forked child running as nobody (no groups, no capabilities)."""
    pid = os.fork()
    if pid == 0:                                    # pragma: no cover - the child
        code = 1
        try:
            os.setgroups([])
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            plant()
            code = 0
        except BaseException:
            traceback.print_exc()
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, "planting as nobody failed"


def snapshot(*paths) -> dict:
    """What each path is (links not followed): type, owner, inode, size, mtime, target,
    and the first bytes of a regular file."""
    out = {}
    for p in map(str, paths):
        st = os.lstat(p)
        head = None
        if os.path.isfile(p) and not os.path.islink(p):
            with open(p, "rb") as f:
                head = f.read(64)
        out[p] = (st.st_mode, st.st_uid, st.st_ino, st.st_size, st.st_mtime_ns,
                  os.readlink(p) if os.path.islink(p) else None, head)
    return out


@pytest.fixture
def shared():
    """A sticky, world-writable directory like /tmp, of this test's own."""
    d = tempfile.mkdtemp(prefix="sma-hil-outsider-")
    os.chmod(d, 0o1777)
    yield Path(d)
    subprocess.run(["rm", "-rf", "--one-file-system", d], check=False)   # 1500 deep


@pytest.fixture
def third(tmp_path):
    """A third user's file, which nobody points links at."""
    home = tmp_path / "third"
    home.mkdir()
    victim = home / "results.json"
    victim.write_text('{"the third user": "kept"}\n')
    os.chown(home, THIRD, THIRD)
    os.chown(victim, THIRD, THIRD)
    return victim


def dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def plant_run_dir(shared: Path, name: str, victim: Path | None = None):
    """Nobody's stale-looking run directory ``sma-hil-run-<name>``, old style (in the
    temp dir itself, where a sweep used to look)."""
    d = shared / f"sma-hil-run-{name}"
    pid = dead_pid()

    def plant():
        d.mkdir(mode=0o777)
        owner = d / "owner.pid"
        if name == "fifo":
            os.mkfifo(owner)
        elif name == "zero":
            owner.symlink_to("/dev/zero")
        elif name == "huge":
            owner.write_text("99999999999999999999")
        else:
            owner.write_text(str(pid))
        if name == "deep":
            fd = os.open(d, os.O_RDONLY)
            for _ in range(1500):                       # by descriptors: no PATH_MAX
                os.mkdir("d", dir_fd=fd)
                new = os.open("d", os.O_RDONLY, dir_fd=fd)
                os.close(fd)
                fd = new
            os.close(fd)
        if name == "third":
            (d / "results.json").symlink_to(victim)
    as_nobody(plant)
    return d, d / "owner.pid"


PLANTS = ("fifo", "zero", "huge", "deep", "third")


def _limited():                                   # pragma: no cover - in the child
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))   # /dev/zero must not eat RAM


@pytest.mark.parametrize("plant", PLANTS)
def test_a_new_run_directory_ignores_what_another_user_planted(plant, shared, third):
    d, owner = plant_run_dir(shared, plant, third)
    before = snapshot(d, owner, third)
    code = ("from hil.runtime.rigproc import RunDir\n"
            "with RunDir() as w:\n    print(w)\n")
    t0 = time.monotonic()
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=30, env={**os.environ, "TMPDIR": str(shared)},
                           preexec_fn=_limited, cwd=ROOT)
    except subprocess.TimeoutExpired:
        pytest.fail(f"a run directory was not made within 30 s beside a planted {plant}")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-800:]
    assert time.monotonic() - t0 < 30
    assert snapshot(d, owner, third) == before         # nobody's files, as planted
    made = Path(r.stdout.strip())
    assert made.parent == shared / f"sma-hil-runs-{os.geteuid()}" and not made.exists()
    if plant == "deep":
        assert (d / ("d/" * 20)).is_dir()                  # the tree is all there


def test_a_run_is_not_changed_by_everything_planted_at_once(shared, third, tmp_path):
    planted = [p for name in PLANTS for p in plant_run_dir(shared, name, third)]
    squat = shared / f"sma-hil-runs-{os.geteuid()}"          # the user's own parent's name
    as_nobody(lambda: (squat.mkdir(), os.chmod(squat, 0o777)))
    before = snapshot(*planted, squat, third)
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "hil", "run", "--duration", "0.3", "--json",
                        str(tmp_path / "x.json")], capture_output=True, text=True, timeout=180,
                       env={**os.environ, "TMPDIR": str(shared)}, preexec_fn=_limited,
                       cwd=tmp_path)
    assert time.monotonic() - t0 < 180
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr, r.stdout + r.stderr[-800:]
    assert r.stdout.splitlines()[0].startswith(("HELD", "NOT HELD")), r.stdout
    assert json.loads((tmp_path / "x.json").read_text())["verdict"]["headline"]
    assert snapshot(*planted, squat, third) == before
    # the run's own directory (a private one of its own: the parent's name was taken) is gone
    assert sorted(p.name for p in shared.iterdir()) == sorted(
        [f"sma-hil-run-{n}" for n in PLANTS] + [squat.name])


def test_the_sweep_still_clears_the_users_own_stale_directories(shared):
    from hil.runtime import rigproc
    parent = shared / f"sma-hil-runs-{os.geteuid()}"
    with_env = {**os.environ, "TMPDIR": str(shared)}
    code = ("from hil.runtime.rigproc import RunDir\nRunDir()\n")   # never removed: "killed"
    subprocess.run([sys.executable, "-c", code], check=True, env=with_env, cwd=ROOT)
    (stale,) = parent.iterdir()
    deep = parent / "sma-hil-run-deep"                 # deeper than any run directory
    os.makedirs(deep / ("d/" * 20))
    (deep / "owner.pid").write_text(f"{dead_pid()}\n")
    live = parent / "sma-hil-run-live"
    live.mkdir()
    (live / "owner.pid").write_text(f"{os.getpid()}\n")
    assert rigproc.sweep_stale(str(parent)) == 1
    assert not stale.exists() and deep.exists() and live.exists()


# -- outputs through another user's links -------------------------------------------------
@pytest.fixture
def nobodys_dir(shared, third):
    """Nobody's world-writable directory, holding links to the third user's file."""
    d = shared / "nobody"

    def plant():
        d.mkdir()
        os.chmod(d, 0o777)
        for name in ("link.json", "link.log", "link.png"):
            (d / name).symlink_to(third)
    as_nobody(plant)
    return d


def test_root_does_not_write_through_another_users_link(nobodys_dir, third, tmp_path):
    links = [nobodys_dir / n for n in ("link.json", "link.log", "link.png")]
    before = snapshot(*links, third)
    r = subprocess.run([sys.executable, "-m", "hil", "run", "--duration", "0.3", "--json",
                        str(links[0])], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == "", r.stdout + r.stderr
    assert r.stderr.count("\n") == 1 and "symbolic link owned by uid 65534" in r.stderr
    from hil.app import cli
    for option, link in (("--trace", links[1]), ("--plot", links[2])):
        assert cli.main(["run", option, str(link)]) == 2
    assert snapshot(*links, third) == before


def test_a_link_planted_after_the_check_is_not_followed_either(nobodys_dir, third):
    from hil.outcome.outputs import AtomicFile, OutputError, check, replacing
    target = nobodys_dir / "late.json"
    assert check("--json", str(target), "json")          # a new name: accepted
    as_nobody(lambda: target.symlink_to(third))          # planted while the run runs
    with pytest.raises(OutputError, match="owned by uid 65534"):
        with replacing(str(target)) as f:
            f.write("x")
    # planted between the temporary file and the rename: the rename replaces the link
    other = nobodys_dir / "later.json"
    out = AtomicFile(str(other))
    out.file.write(b"{}\n")
    as_nobody(lambda: other.symlink_to(third))
    out.commit()
    assert other.read_text() == "{}\n" and not other.is_symlink()
    assert third.read_text() == '{"the third user": "kept"}\n'


def test_a_squatted_numba_cache_directory_is_never_used(shared, monkeypatch):
    from firmware_model import jit
    squat = shared / f"sma-hil-numba-{os.geteuid()}"
    as_nobody(lambda: (squat.mkdir(), os.chmod(squat, 0o777)))
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    monkeypatch.setenv("TMPDIR", str(shared))
    assert jit.private_cache_dir() is None               # another user's: not ours to load
    shutil.rmtree(squat)
    assert jit.private_cache_dir() == str(squat) and squat.stat().st_uid == os.geteuid()


# -- a user whose home and source tree are not writable --------------------------------
def _namespace_ok() -> str | None:
    if shutil.which("unshare") is None:
        return "unshare (util-linux) is not installed"
    r = subprocess.run(["unshare", "-m", "true"], capture_output=True, text=True)
    return None if r.returncode == 0 else f"no private mount namespace here: {r.stderr.strip()}"


def _read_only(tmp_path, commands: str, env: str = "") -> subprocess.CompletedProcess:
    """``commands`` (sh) in a private mount namespace where this checkout and HOME are
    read-only bind mounts: numba finds neither __pycache__ nor ~/.cache writable."""
    why = _namespace_ok()
    if why:
        pytest.skip(f"needs a private mount namespace (root): {why}")
    home = tmp_path / "home"
    home.mkdir(exist_ok=True)
    script = (f"set -e; mount --bind -o ro {ROOT} {ROOT}; mount --bind -o ro {home} {home}; "
              f"export HOME={home}; unset XDG_CACHE_HOME NUMBA_CACHE_DIR XDG_RUNTIME_DIR; "
              f"{env} cd {tmp_path}; {commands}")
    return subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", script],
                          capture_output=True, text=True, timeout=600)


def test_no_writable_home_runs_and_simulates_without_a_traceback(tmp_path):
    py = sys.executable
    r = _read_only(tmp_path, f"{py} -c 'import firmware_model.frames' && "
                             f"{py} -m hil sim --duration 0.05 && "
                             f"{py} -m hil run --duration 0.3 --json run.json")
    assert "Traceback" not in r.stderr and "no locator" not in r.stderr, r.stderr[-2000:]
    assert r.returncode in (0, 1), r.stdout[-1000:] + r.stderr[-1000:]
    assert r.stdout.startswith("HELD: offline simulation"), r.stdout
    assert "closed loop in real time" in r.stdout and (tmp_path / "run.json").exists()


def test_no_cache_at_all_is_one_line_and_still_runs(tmp_path, shared):
    squat = shared / f"sma-hil-numba-{os.geteuid()}"
    as_nobody(lambda: (squat.mkdir(), os.chmod(squat, 0o777)))
    r = _read_only(tmp_path, f"{sys.executable} -c 'import firmware_model.frames, "
                             "hil.physics.plant; print(\"imported\")'",
                   env=f"export TMPDIR={shared};")
    assert r.returncode == 0 and r.stdout == "imported\n", r.stderr[-2000:]
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and "compiling without a cache" in lines[0], r.stderr[-2000:]
