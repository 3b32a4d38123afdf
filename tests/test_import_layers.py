"""Import structure: no module imports another that imports it back (counting imports inside
functions and under TYPE_CHECKING, which only hide a circle), and nothing below the CLI imports it."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "lcvn_bench"
# packages whose modules must form no circle (a shared piece lives below both of its users)
ACYCLIC = (
    "lcvn_bench.annotate",
    "lcvn_bench.leaderboard",
    "lcvn_bench.builder",
    "lcvn_bench.cli",
    "lcvn_bench.predictors",
)


def _module(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _graph() -> dict[str, set[str]]:
    mods = {_module(p): p for p in PKG.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            graph[mod] |= {n for n in names if n in mods and n != mod and not mod.startswith(n + ".")}
    return graph


def _cycles(graph: dict[str, set[str]], within: str) -> list[list[str]]:
    nodes = {m for m in graph if m == within or m.startswith(within + ".")}
    found = []
    for start in sorted(nodes):
        stack = [(start, [start])]
        while stack:
            node, path = stack.pop()
            for nxt in graph[node] & nodes:
                if nxt == start:
                    found.append(path)
                elif nxt not in path and nxt > start:
                    stack.append((nxt, [*path, nxt]))
    return found


def test_the_graph_sees_function_level_imports() -> None:
    g = _graph()
    assert "lcvn_bench.annotate.drafting" in g["lcvn_bench.builder.stages"]  # imported inside run_annotate


def test_no_import_circles() -> None:
    g = _graph()
    for pkg in ACYCLIC:
        assert _cycles(g, pkg) == [], f"import circle in {pkg}"


def test_nothing_below_the_cli_imports_it() -> None:
    g = _graph()
    for mod, deps in g.items():
        if not mod.startswith("lcvn_bench.cli"):
            assert not {d for d in deps if d.startswith("lcvn_bench.cli")}, mod


# Folder names that global gitignores and packaging tools commonly treat as build output: a
# package under one of them can be left out of a commit or a wheel without any warning.
OUTPUT_LIKE_NAMES = {"build", "dist", "out", "output", "target", "bin", "obj", "tmp", "cache"}


def test_no_package_is_named_like_build_output() -> None:
    packages = {p.parent.relative_to(PKG) for p in PKG.rglob("__init__.py")}
    bad = sorted(str(p) for p in packages if any(part in OUTPUT_LIKE_NAMES for part in p.parts))
    assert not bad, f"rename these packages: {bad}"
