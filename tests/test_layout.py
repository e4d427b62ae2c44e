"""The package's layering, read from its source (docs/contributing.md says why):

- no import cycle between modules (lazy imports inside functions count too; package
  ``__init__`` facades, which only re-export lazily, and ``if TYPE_CHECKING:`` imports
  do not);
- no module imports a private name (``_x``) from a module of another package;
- library code never imports :mod:`pebigrid.testing`;
- every exception class that can reach a user is defined in :mod:`pebigrid.errors`;
- :mod:`pebigrid.geometry` (input shapes) never imports the Grid.
"""

from __future__ import annotations

import ast
import functools
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "pebigrid"


def _modules() -> dict[str, Path]:
    mods = {}
    for p in sorted(SRC.rglob("*.py")):
        parts = p.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = p
    return mods


MODS = _modules()


def _package(mod: str) -> str:
    return mod if MODS[mod].name == "__init__.py" else mod.rpartition(".")[0]


def _type_checking_only(tree) -> set[int]:
    """ids of the nodes under ``if TYPE_CHECKING:`` (annotations only, never run)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            out |= {id(n) for b in node.body for n in ast.walk(b)}
    return out


@functools.lru_cache(maxsize=None)
def _imports(mod: str) -> tuple:
    """(target module, imported name or None) of every pebigrid import in ``mod`` that
    runs (imports under ``if TYPE_CHECKING:`` do not); each module is parsed once."""
    return tuple(_walk_imports(mod))


def _walk_imports(mod: str):
    tree = ast.parse(MODS[mod].read_text("utf-8"))
    annotation_only = _type_checking_only(tree)
    for node in ast.walk(tree):
        if id(node) in annotation_only:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = _package(mod).split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "pebigrid":
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in MODS:
                    yield sub, None
                else:
                    yield target, alias.name
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "pebigrid":
                    yield alias.name, None


def _graph() -> dict[str, set[str]]:
    g = {}
    for mod in MODS:
        g[mod] = {t for t, _ in _imports(mod)
                  if t in MODS and t != mod and MODS[t].name != "__init__.py"}
    return g


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]
    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    assert _cycles(_graph()) == []


def test_no_private_name_crosses_a_package():
    bad = []
    for mod in MODS:
        for target, name in _imports(mod):
            if name and name.startswith("_") and target in MODS \
                    and _package(target) != _package(mod):
                bad.append(f"{mod} imports {target}.{name}")
    assert bad == []


def test_library_code_never_imports_testing():
    users = [m for m in MODS if m != "pebigrid.testing" and not m.startswith("pebigrid.testing.")
             and any(t == "pebigrid.testing" or t.startswith("pebigrid.testing.")
                     for t, _ in _imports(m))]
    assert users == []


def test_geometry_package_never_imports_the_grid():
    # geometry/ reads and checks input shapes; it may build CSR arrays, never a Grid
    bad = [f"{m} imports {t}.{name}" for m in MODS if m.startswith("pebigrid.geometry")
           for t, name in _imports(m)
           if t == "pebigrid.grid.core" or (t.startswith("pebigrid.grid") and name == "Grid")]
    assert bad == []


@pytest.mark.parametrize("mod", sorted(MODS))
def test_exceptions_live_in_errors(mod):
    if mod == "pebigrid.errors":
        return
    import pebigrid.errors as errors

    known = {n for n in dir(errors) if isinstance(getattr(errors, n), type)}
    tree = ast.parse(MODS[mod].read_text("utf-8"))
    bad = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.ClassDef):
            continue
        bases = {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in node.bases}
        exceptional = bases & ({"Exception", "ValueError", "UserWarning", "Warning",
                                "RuntimeError", "TypeError"} | known)
        # private control flow (a retry signal, the CLI's exit) may stay where it is used,
        # as long as it is no pebigrid error a user could catch
        private_flow = node.name.startswith("_") and not (bases & known)
        if exceptional and not private_flow:
            bad.append(f"{node.name}({', '.join(sorted(bases))})")
    assert bad == [], f"{mod} defines exception classes outside pebigrid.errors"
