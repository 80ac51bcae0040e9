"""How readable the house is, in figures (issue 14's targets): modules over 400 lines, functions over 60,
and import cycles between the project's modules (module-level imports; imports inside functions are
deferred on purpose and do not make a cycle at import time).

    python benchmarks/house.py
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fleet", "lci", "policy_service", "sim")


def modules() -> dict[str, Path]:
    out = {}
    for top in PACKAGES:
        for f in (ROOT / top).rglob("*.py"):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def top_level_imports(name: str, tree: ast.Module, known: set[str]) -> set[str]:
    out = set()
    pkg = name if (ROOT / name.replace(".", "/") / "__init__.py").exists() else name.rpartition(".")[0]
    for node in tree.body:
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(pkg.split(".")[: len(pkg.split(".")) - node.level + 1] + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        out |= {t for t in targets if t in known and t != name}
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    found, state, stack = [], {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                found.append(stack[stack.index(m) :] + [m])
            elif m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)
    return found


def main() -> int:
    mods = modules()
    long_mods, long_funcs, graph = [], [], {}
    for name, f in sorted(mods.items()):
        src = f.read_text()
        tree = ast.parse(src)
        lines = src.count("\n")
        if lines > 400:
            long_mods.append((lines, name))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > 60:
                    long_funcs.append((n, f"{name}.{node.name}"))
        graph[name] = top_level_imports(name, tree, set(mods))
    # a package's __init__ importing its own submodules is how Python packages work, not a cycle
    graph = {n: {m for m in deps if not m.startswith(n + ".")} for n, deps in graph.items()}
    cyc = cycles(graph)
    print(
        f"modules: {len(mods)}; over 400 lines: {len(long_mods)}; functions over 60 lines: {len(long_funcs)}; "
        f"import cycles: {len(cyc)}"
    )
    for n, what in sorted(long_mods, reverse=True):
        print(f"  module   {n:4d} lines  {what}")
    for n, what in sorted(long_funcs, reverse=True):
        print(f"  function {n:4d} lines  {what}")
    for c in cyc:
        print("  cycle   ", " -> ".join(c))
    return 0


if __name__ == "__main__":
    sys.exit(main())
