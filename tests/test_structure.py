"""The code's shape, as the project states it (docs/api.md): modules short enough to read
in one sitting, an import graph without cycles, firmware_model pure.

The graph is read from the source (ast), not by importing: a module-level import is an
edge; an import inside a function is not (it runs later, and it is how heavy modules are
kept out of ``sma-hil --help``).  ``from pkg import name`` is an edge to ``pkg.name``
when that is a module, else to ``pkg``.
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
    for node in tree.body:              # module level only (also under if/try at top)
        for n in ast.walk(node) if isinstance(node, (ast.If, ast.Try)) else (node,):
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


def test_the_import_graph_has_no_cycle():
    assert _cycles(_graph()) == []


def test_the_graph_reader_sees_a_cycle(tmp_path, monkeypatch):
    # the oracle above must be able to fail: two modules importing each other
    pkg = tmp_path / "hil"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from hil import b\n")
    (pkg / "b.py").write_text("import hil.a\n\ndef f():\n    import hil.c\n")
    (pkg / "c.py").write_text("")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGES", ("hil",))
    graph = _graph()
    assert graph["hil.a"] == {"hil.b"} and graph["hil.b"] == {"hil.a"}   # not the lazy hil.c
    assert _cycles(graph) == [["hil.a", "hil.b", "hil.a"]]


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
