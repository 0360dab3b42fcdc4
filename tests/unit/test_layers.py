"""The import layers (README, "Architecture"), checked on the source.

    tandem          the command line and its tools: may import everything below
    experiments, calibration    offline tools: shared and the services' code
    services.<x>    one process each: shared and its own package only; the
                    simulated drivers (camera, wheels, ir) also read the world
                    they simulate (services.world)
    shared          the library: nothing but itself

No module imports ``tandem``, no import cycle exists, and no robot process
needs matplotlib (plotting is the optional ``plots`` extra).
"""

from __future__ import annotations

import subprocess
import sys

from tests.importgraph import PACKAGES, ROOT, imports, module_file, modules_under

SIMULATED_DRIVERS = {"camera", "wheels", "ir"}
ALL = [m for p in PACKAGES for m in modules_under(p)]
SERVICES = sorted(p.name for p in (ROOT / "services").iterdir() if (p / "__main__.py").exists())


def allowed(module: str, dep: str) -> bool:
    layer, target = module.split(".")[0], dep.split(".")[0]
    if layer == "tandem":
        return True
    if target == "tandem":
        return False
    if layer == "shared":
        return target == "shared"
    if layer == "services":
        if target == "shared":
            return True
        if target != "services" or len(dep.split(".")) < 2:
            return False
        own, other = module.split(".")[1], dep.split(".")[1]
        return other == own or (own in SIMULATED_DRIVERS and other == "world")
    return target in ("shared", "services", "experiments", "calibration")     # experiments, calibration


def test_every_import_respects_the_layers():
    bad = [f"{m} -> {d}" for m in ALL for d in sorted(imports(m)) if not allowed(m, d)]
    assert not bad, "imports across the layers:\n" + "\n".join(bad)


def test_the_rules_catch_a_crossing():
    assert not allowed("shared.bus", "services.vision.pipeline")
    assert not allowed("services.executor.core", "services.ir.commander")
    assert not allowed("services.karel_ekf.ekf", "services.world.truth")
    assert not allowed("experiments.humanoid", "tandem.launcher")
    assert allowed("services.camera.render", "services.world.lens")
    assert allowed("tandem.plan", "services.planner.planner")


def cycles(graph: dict[str, list[str]]) -> list[list[str]]:
    """The import cycles of a graph (module -> the modules it imports)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:                          # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, []):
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

    for m in graph:
        if m not in index:
            visit(m)
    return out


def test_no_import_cycles():
    graph = {m: sorted(d for d in imports(m) if module_file(d) is not None) for m in ALL}
    assert cycles(graph) == []


def test_the_cycle_check_finds_a_cycle():
    assert cycles({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}) == [["a", "b", "c"]]
    assert cycles({"a": ["b"], "b": []}) == []


def test_every_robot_process_imports_without_matplotlib():
    """Every service's entry module imports with matplotlib made unimportable."""
    code = ("import importlib, sys\n"
            "sys.modules['matplotlib'] = None\n"           # `import matplotlib` now raises ImportError
            f"for s in {SERVICES!r}:\n"
            "    importlib.import_module(f'services.{s}.__main__')\n"
            "    print(s)\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.split() == SERVICES, p.stderr[-2000:]


def test_plotting_without_matplotlib_says_what_to_install():
    code = ("import sys\nsys.modules['matplotlib'] = None\n"
            "try:\n    import services.planner.plot\nexcept ImportError as exc:\n    print(exc)\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert "pip install -e '.[plots]'" in p.stdout


def test_the_library_does_not_depend_on_plotting():
    assert all("matplotlib" not in imports(m, third_party=True) for m in ALL
               if not m.startswith(("experiments.report", "services.planner.plot", "tandem.marker", "tandem.trials"))), \
        [m for m in ALL if "matplotlib" in imports(m, third_party=True)]

