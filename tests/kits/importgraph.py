"""The import graph of the project, read from the source (``make structure`` prints it).

Every ``import`` counts, also inside functions and inside ``if TYPE_CHECKING:`` blocks, so
neither a lazy import nor a type-only one can hide a circle. Used by ``tests/test_structure.py``.
"""

from __future__ import annotations

import ast
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: folder -> installed package, lowest layer first (a layer may import only layers below it)
LAYERS = {"protocol": "etswarm.protocol", "agents": "etswarm.agents",
          "scenarios": "etswarm.scenarios", "etswarm": "etswarm"}
#: at most this many modules directly in one folder: more, and it wants wings
MAX_MODULES_PER_FOLDER = 15


def _modules() -> dict[str, Path]:
    out = {}
    for folder, pkg in LAYERS.items():
        for f in sorted((ROOT / folder).rglob("*.py")):
            rel = f.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([pkg, *parts])] = f
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def imports(name: str) -> list[tuple[str, list[str], int]]:
    """(module imported, names taken from it, line) for every import of module ``name``."""
    tree = ast.parse(MODULES[name].read_text())
    base = name if _is_package(name) else name.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                pkg = base.rsplit(".", node.level - 1)[0] if node.level > 1 else base
                mod = f"{pkg}.{node.module}" if node.module else pkg
            else:
                mod = node.module or ""
            out.append((mod, [a.name for a in node.names], node.lineno))
    return out


def edges() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for m in MODULES:
        for mod, names, _ in imports(m):
            targets = [f"{mod}.{n}" for n in names if f"{mod}.{n}" in MODULES]
            if not targets and mod in MODULES:
                targets = [mod]
            graph[m].update(t for t in targets if t != m)
    return graph


def layer(mod: str) -> int:
    order = list(LAYERS.values())
    best = max((p for p in order if mod == p or mod.startswith(p + ".")), key=len)
    return order.index(best)


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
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


def _room(mod: str) -> str:
    """The folder a module lives in, as a path (``protocol/theory``)."""
    f = MODULES[mod].parent.relative_to(ROOT)
    return str(f)


def folders() -> dict[str, int]:
    """Folder -> the number of modules directly in it (``__init__`` counted)."""
    return dict(Counter(_room(m) for m in MODULES))


def longest_functions(count: int = 8) -> list[tuple[int, str]]:
    """The ``count`` longest functions and methods: (lines, ``path:line name``)."""
    out = []
    for f in MODULES.values():
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                out.append((n, f"{f.relative_to(ROOT)}:{node.lineno} {node.name}"))
    return sorted(out, reverse=True)[:count]


def summary() -> str:
    """Rooms (folders) with their modules and lines, the arrows between rooms, the circles."""
    graph = edges()
    lines: dict[str, list[tuple[str, int]]] = {}
    for m, f in MODULES.items():
        lines.setdefault(_room(m), []).append((f.name, len(f.read_text().splitlines())))
    out = ["rooms (modules, lines):"]
    for room in sorted(lines, key=lambda r: -sum(n for _, n in lines[r])):
        mods = sorted(lines[room], key=lambda x: -x[1])
        out.append(f"  {room:<18} {len(mods):>2} modules {sum(n for _, n in mods):>5} lines, "
                   f"largest {mods[0][0]} {mods[0][1]}")
    arrows = Counter((_room(a), _room(b)) for a, bs in graph.items() for b in bs
                     if _room(a) != _room(b))
    out.append("arrows between rooms (imports):")
    out += [f"  {a:<18} -> {b:<18} {n}" for (a, b), n in sorted(arrows.items())]
    up = [(a, b) for a, bs in graph.items() for b in bs if layer(b) > layer(a)]
    out.append(f"upward imports: {len(up)}; circles (type-checking imports counted): "
               f"{circles(graph) or 0}")
    out.append("longest functions (lines):")
    out += [f"  {n:>4}  {where}" for n, where in longest_functions()]
    return "\n".join(out)


if __name__ == "__main__":
    print(summary())
