"""The code's shape, as the project states it (docs/api.md, "The rooms"): modules short
enough to read in one sitting, an import graph without cycles between modules or between
packages, firmware_model pure, drivers below hil, and a bench's configuration read only
by the composition root and the commands.

The graph is read from the source (ast), not by importing.  Every import is an edge,
those inside a function too: they run later (it is how heavy modules are kept out of
``sma-hil --help``), but a module that imports another only when called depends on it
all the same.  ``from pkg import name`` is an edge to ``pkg.name`` when that is a
module, else to ``pkg``.  A package is ``hil.X`` or ``drivers.X`` (``hil``, ``drivers``
for what stands at their root), or ``firmware_model``.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("firmware_model", "hil", "drivers")
MAX_LINES = 400


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _edges(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for n in ast.walk(tree):                # every import, at module level or in a function
        if isinstance(n, ast.Import):
            out.update(a.name for a in n.names)
        elif isinstance(n, ast.ImportFrom):
            base = n.module or ""
            if n.level:
                up = package.split(".")[: len(package.split(".")) - n.level + 1]
                base = ".".join(up + ([base] if base else []))
            for a in n.names:
                sub = f"{base}.{a.name}"
                out.add(sub if sub in modules else base)
    return {m for m in out if m in modules and m != name}


def package_of(module: str) -> str:
    parts = module.split(".")
    if parts[0] in ("hil", "drivers") and len(parts) > 2:
        return ".".join(parts[:2])
    if parts[0] in ("hil", "drivers") and len(parts) == 2 and _is_package(parts):
        return module
    return parts[0]


def _is_package(parts: list[str]) -> bool:
    return (ROOT.joinpath(*parts) / "__init__.py").is_file()


def test_no_module_is_over_the_limit():
    long = {n: len(p.read_text().splitlines()) for n, p in _modules().items()}
    assert {n: k for n, k in long.items() if k > MAX_LINES} == {}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    state: dict[str, int] = {}          # 1 on the path, 2 done
    cycles = []

    def visit(n: str, path: list[str]) -> None:
        state[n] = 1
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                cycles.append(path[path.index(m):] + [m])
            elif m not in state:
                visit(m, path + [m])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    return cycles


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {n: _edges(n, p, modules) for n, p in modules.items()}


def _packages(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for m, deps in graph.items():
        a = package_of(m)
        out.setdefault(a, set()).update(b for b in map(package_of, deps) if b != a)
    return out


def test_the_import_graph_has_no_cycle():
    assert _cycles(_graph()) == []


def test_the_packages_import_each_other_without_a_cycle():
    assert _cycles(_packages(_graph())) == []


def test_the_graph_reader_sees_a_cycle(tmp_path, monkeypatch):
    # the oracles above must be able to fail: two modules importing each other, and two
    # packages of which one imports the other only inside a function
    for d in ("hil", "hil/up", "hil/down", "hil/bench", "hil/nodes"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "__init__.py").write_text("")
    (tmp_path / "hil" / "a.py").write_text("from hil import b\n")
    (tmp_path / "hil" / "b.py").write_text("import hil.a\n\ndef f():\n    import hil.c\n")
    (tmp_path / "hil" / "c.py").write_text("")
    (tmp_path / "hil" / "up" / "cmd.py").write_text("from hil.down import lib\n")
    (tmp_path / "hil" / "down" / "lib.py").write_text("def f():\n    from hil.up import cmd\n")
    (tmp_path / "hil" / "bench" / "config.py").write_text("")
    (tmp_path / "hil" / "nodes" / "node.py").write_text("def f():\n    from hil.bench import config\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGES", ("hil",))
    graph = _graph()
    assert graph["hil.a"] == {"hil.b"} and graph["hil.b"] == {"hil.a", "hil.c"}
    assert graph["hil.down.lib"] == {"hil.up.cmd"}       # the import inside a function
    assert ["hil.a", "hil.b", "hil.a"] in _cycles(graph)
    assert _cycles(_packages(graph)) == [["hil.down", "hil.up", "hil.down"]]
    assert _config_readers(graph) == {"hil.nodes.node"}


# who may read a bench's configuration: the composition root's room (hil.bench: the file,
# its validation, the parts assembled from it) and the commands (the command line, the
# campaign, the console, the identification, the pytest plugin, the benchmarks)
CONFIG = "hil.bench.config"
READERS = ("hil.bench", "hil.app", "hil.campaign", "hil.console", "hil.identify",
           "hil.testing", "hil.benchmarks")


def _config_readers(graph: dict[str, set[str]]) -> set[str]:
    return {m for m, deps in graph.items() if CONFIG in deps and package_of(m) not in READERS}


def test_only_the_composition_root_and_the_commands_read_a_bench_config():
    # the nodes, the loops, the session runner, the measurements, the outcome take parts
    assert _config_readers(_graph()) == set()


def test_the_drivers_import_nothing_of_hil():
    assert {m: d for m, d in _graph().items() if m.startswith("drivers")
            and any(x.startswith("hil") for x in d)} == {}


def test_firmware_model_imports_only_itself_and_numeric_libraries():
    allowed = {"firmware_model", "numpy", "numba", "math", "bisect", "__future__", "dataclasses",
               "typing", "enum", "hashlib", "importlib", "os", "sys", "types"}
    bad = {}
    for path in (ROOT / "firmware_model").rglob("*.py"):
        for n in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in n.names] if isinstance(n, ast.Import) else
                     [n.module or ""] if isinstance(n, ast.ImportFrom) and not n.level else [])
            for m in names:
                if m.split(".")[0] not in allowed:
                    bad.setdefault(path.name, []).append(m)
    assert bad == {}
