"""The repo's import graph, read from the source (ast): which module imports which.

Every import counts, at the top of a module or inside a function, so a lazy
import cannot hide a dependency from the layer checks.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("shared", "services", "experiments", "calibration", "tandem")


def module_file(name: str) -> Path | None:
    base = ROOT.joinpath(*name.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.exists():
            return p
    return None


def imports(name: str, third_party: bool = False) -> set[str]:
    """The repo modules (or, with ``third_party``, the outside top-level packages) ``name`` imports."""
    path = module_file(name)
    if path is None:
        return set()
    out = set()
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:
                parts = pkg.split(".")
                mod = ".".join(parts[: len(parts) - node.level + 1] + ([mod] if mod else []))
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    if third_party:
        return {m.split(".")[0] for m in out if m and m.split(".")[0] not in PACKAGES}
    return {m for m in out if m.split(".")[0] in PACKAGES and module_file(m) is not None}


def closure(start: str) -> dict[str, str]:
    """Every repo module reachable from ``start`` → the module that imported it."""
    seen, todo = {start: ""}, [start]
    while todo:
        name = todo.pop()
        for dep in imports(name):
            if dep not in seen:
                seen[dep] = name
                todo.append(dep)
    return seen


def chain(reach: dict[str, str], node: str) -> str:
    """``node <- importer <- ... <- start``, from a :func:`closure`."""
    out = []
    while node:
        out.append(node)
        node = reach[node]
    return " <- ".join(out)


def modules_under(prefix: str) -> list[str]:
    base = ROOT.joinpath(*prefix.split("."))
    return sorted(".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
                  for p in base.rglob("*.py"))
