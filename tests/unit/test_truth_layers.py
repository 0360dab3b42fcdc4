"""Truth apart from belief: what the world *is* reaches only the world and the simulated drivers.

No estimator, vision, planner, executor, recorder or mission module may import,
directly or through any chain of imports inside the repo, the world's truth
(``services.world.truth``), the sim camera's true optics (``services.camera.lens``)
or the simulator itself (``services.world.core``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TRUTH = {"services.world.truth", "services.camera.lens", "services.world.core"}
BELIEF = ["services.karel_ekf", "services.humanoid_kf", "services.vision", "services.planner",
          "services.executor", "services.mission", "services.recorder", "shared"]


def _module_file(name: str) -> Path | None:
    base = ROOT.joinpath(*name.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.exists():
            return p
    return None


def _imports(path: Path, name: str) -> set[str]:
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
    return {m for m in out if m.split(".")[0] in {"services", "shared", "experiments", "calibration"}}


def _closure(start: str) -> dict[str, str]:
    """Every repo module reachable from ``start`` → the module that imported it."""
    seen, todo = {start: ""}, [start]
    while todo:
        name = todo.pop()
        path = _module_file(name)
        if path is None:
            continue
        for dep in _imports(path, name):
            if _module_file(dep) is not None and dep not in seen:
                seen[dep] = name
                todo.append(dep)
    return seen


def _modules_under(prefix: str) -> list[str]:
    base = ROOT.joinpath(*prefix.split("."))
    return sorted(".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
                  for p in base.rglob("*.py"))


@pytest.mark.parametrize("package", BELIEF)
def test_belief_never_imports_truth(package):
    for module in _modules_under(package):
        reach = _closure(module)
        bad = TRUTH & set(reach)
        if module.startswith("shared.") and module in {"shared.launcher", "shared.cli"}:
            continue   # import services dynamically (importlib), by design
        chain = []
        if bad:
            node = sorted(bad)[0]
            while node:
                chain.append(node)
                node = reach[node]
        assert not bad, f"{module} reaches the world's truth: {' <- '.join(chain)}"


def test_the_check_sees_a_real_import():
    """The sim camera driver does read the truth: the check must find it."""
    assert "services.camera.lens" in _closure("services.camera.render") or \
        "services.world.truth" in _closure("services.camera.__main__")
