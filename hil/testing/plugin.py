"""sma-hil's pytest plugin: HIL tests of a controller against the virtual rig (or a
physical one), registered through the ``pytest11`` entry point, so it is active in every
pytest session where sma-hil is installed (docs/testing.md).

Fixtures: ``sma_bench`` (a started bench, torn down with heaters off after the test)
and ``sma_bench_factory(bench=None, *, controller=True, mode=None, overrides=None,
rig=None, trace=True, history=None)`` for several benches or other options in one test.
Options (command line, or the ini key of the same name without dashes):
``--sma-bench NAME|FILE``, ``--sma-mode realtime|lockstep``, ``--sma-rig virtual|external``,
``--sma-set SECTION.KEY=VALUE`` (repeatable; ini: one per line).  The marker
``@pytest.mark.sma_bench(...)`` gives the ``sma_bench`` fixture the factory's arguments.

Importing this module costs pytest and the standard library only: it is loaded by every
pytest session of every project that installs sma-hil.  Benches (numpy, numba, python-can)
load when a fixture is first used.
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import pytest

_BENCHES = pytest.StashKey[list]()
_REPORTED = pytest.StashKey[set]()
DEFAULTS = {"mode": "realtime", "rig": "virtual"}


def pytest_addoption(parser) -> None:
    g = parser.getgroup("sma-hil", "sma-hil benches (fixtures sma_bench, sma_bench_factory)")
    g.addoption("--sma-bench", metavar="NAME|FILE", default=None,
                help="bench of the sma_bench fixtures: a packaged bench (sma-hil benches) or "
                     "a TOML file (default: the ini key sma_bench, else virtual_rig)")
    g.addoption("--sma-mode", default=None, metavar="realtime|lockstep",
                help="realtime: rig and controller as processes on the bus; lockstep: the "
                     "same nodes in the test process on simulated time (default: the ini key "
                     "sma_mode, else realtime)")
    g.addoption("--sma-rig", default=None, metavar="virtual|external",
                help="virtual: start the virtual rig; external: a rig (physical, or another "
                     "program) is on the bench's bus already (default: ini sma_rig, else virtual)")
    g.addoption("--sma-set", action="append", default=None, metavar="SECTION.KEY=VALUE",
                help="override a value of every bench (TOML syntax), before a factory's own "
                     "overrides; repeatable (ini sma_set: one per line)")
    parser.addini("sma_bench", "bench of the sma_bench fixtures (name or file, relative to "
                  "the ini file)", default=None)
    parser.addini("sma_mode", "realtime or lockstep", default=None)
    parser.addini("sma_rig", "virtual or external", default=None)
    parser.addini("sma_set", "bench overrides, SECTION.KEY=VALUE, one per line",
                  type="linelist", default=[])


def pytest_configure(config) -> None:
    config.addinivalue_line(
        "markers", "sma_bench(bench=None, *, controller=True, mode=None, overrides=None, "
        "rig=None): the sma_bench fixture's bench and options (as sma_bench_factory's)")


def _option(config, name: str):
    value = config.getoption(f"sma_{name}") or config.getini(f"sma_{name}")
    return value or DEFAULTS.get(name)


def session_bench(config) -> str | None:
    if config.getoption("sma_bench"):
        return config.getoption("sma_bench")          # relative to where pytest runs
    ini = config.getini("sma_bench")
    if ini and config.inipath is not None and not Path(ini).is_absolute():
        beside = config.inipath.parent / ini
        if beside.exists():
            return str(beside)
    return ini or None


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)                       # a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


def overrides_of(overrides) -> tuple[str, ...]:
    """``["section.key=value", ...]`` or ``{"section.key": value}`` -> --set strings."""
    if overrides is None:
        return ()
    if isinstance(overrides, str):
        return (overrides,)
    if isinstance(overrides, Mapping):
        return tuple(f"{k}={_toml(v)}" for k, v in overrides.items())
    out = tuple(overrides) if isinstance(overrides, (list, tuple)) else None
    if out is None or not all(isinstance(o, str) for o in out):
        from drivers.errors import ConfigError
        raise ConfigError("sma_bench", "overrides", f"{overrides!r}: give a list of "
                          "\"SECTION.KEY=VALUE\" strings or a {\"SECTION.KEY\": value} dict")
    return out


class BenchFactory:
    """``sma_bench_factory``: benches for this test, all torn down after it."""

    def __init__(self, request, out_dir: Path):
        self.request, self.out_dir = request, out_dir
        self.benches: list = []
        request.node.stash[_BENCHES] = self.benches

    def __call__(self, bench=None, *, controller=True, mode=None, overrides=None, rig=None,
                 trace=True, history=None):
        __tracebackhide__ = True
        from drivers.errors import ConfigError, SmaHilError
        from hil.testing.spec import BenchSpec
        from hil.testing.signals import HISTORY_FRAMES
        cfg = self.request.config
        stem = self.out_dir / f"sma_bench-{len(self.benches) + 1}"
        try:
            spec = BenchSpec(
                bench=session_bench(cfg) if bench is None else str(bench),
                controller=controller, mode=mode or _option(cfg, "mode"),
                rig=rig or _option(cfg, "rig"),
                overrides=(*(cfg.getoption("sma_set") or cfg.getini("sma_set") or ()),
                           *overrides_of(overrides)),
                trace_path=f"{stem}.log" if trace else None, plot_path=f"{stem}.png",
                history=HISTORY_FRAMES if history is None else history)
            b = open_bench(spec)
        except ConfigError as err:
            problem = f"configuration error: {err}"
        except SmaHilError as err:
            problem = f"the bench did not start: {err}"
        else:
            self.benches.append(b)
            return b
        pytest.fail(f"sma_bench: {problem}", pytrace=False)     # outside: no chained error

    def close(self) -> None:
        problems = []
        for b in reversed(self.benches):            # each one, whatever the others did
            try:
                b.close()
            except Exception as err:
                b.problems.append(f"teardown failed: {type(err).__name__}: {err}")
            problems += [f"{b.spec.bench or 'default bench'}: {p}" for p in b.problems]
        if problems:
            pytest.fail("sma_bench teardown: " + "; ".join(problems), pytrace=False)


def open_bench(spec):
    from hil.testing.spec import check_spec
    check_spec(spec)
    if spec.mode == "lockstep":
        from hil.testing.lockstep import LockstepBench
        return LockstepBench(spec)
    from hil.testing.realtime import RealtimeBench
    return RealtimeBench(spec)


@pytest.fixture
def sma_bench_factory(request, tmp_path):
    """Make benches: ``sma_bench_factory(bench=None, *, controller=True, mode=None,
    overrides=None, rig=None, trace=True, history=None)`` (docs/testing.md)."""
    factory = BenchFactory(request, tmp_path)
    yield factory
    factory.close()


@pytest.fixture
def sma_bench(request, sma_bench_factory):
    """A started bench (``--sma-bench``, ini ``sma_bench``, marker ``sma_bench``), torn
    down after the test with heaters off."""
    m = request.node.get_closest_marker("sma_bench")
    return sma_bench_factory(*(m.args if m else ()), **(m.kwargs if m else {}))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    benches = item.stash.get(_BENCHES, None)
    if benches and rep.failed and rep.when not in item.stash.setdefault(_REPORTED, set()):
        item.stash[_REPORTED].add(rep.when)
        from hil.testing.report import attach
        attach(item, rep, benches)
