"""The deployed nodes of a deploy file, in one process, on the LocalBus's simulated clock.

Each node is built by its service's own ``build`` (``services/<name>/__main__.py``)
from the same settings the process would read, so an in-process run executes
exactly the code that is deployed, only bound to :class:`shared.localbus.LocalBus`
instead of Zenoh: deterministic, faster than real time when the nodes are.

    bus, nodes = deployed("deploy/sim.toml", ["world", "wheels", "camera", "vision", "karel_ekf"], seed=11)
    bus.tap(topics.KAREL_POSE, poses.append)
    bus.run_for(60.0)
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from services.world.truth import load_truth
from shared.localbus import LocalBus
from shared.node import Node
from shared.runtime import Deployment, Service


def deployment(deploy: str | Path | Deployment, seed: int | None = None, profile: str | None = None,
               scenario: str | None = None, services: dict[str, dict[str, Any]] | None = None) -> Deployment:
    """A deploy file with ``[run] seed``, ``[world] profile`` and ``[run] scenario`` replaced when given,
    and ``services`` merged into its ``[services.<name>]`` sections (nested tables merged key by key)."""
    dep = deploy if isinstance(deploy, Deployment) else Deployment.load(deploy)
    run = dataclasses.replace(dep.run, seed=dep.run.seed if seed is None else seed,
                              scenario=dep.run.scenario if scenario is None else str(scenario), run_dir="")
    world = {**dep.world, "profile": profile} if profile else dep.world
    load_truth(world, dep.path)                 # a wrong profile or world key stops here, before any output
    merged = {name: _merge(dep.services.get(name, {}), (services or {}).get(name, {}))
              for name in {*dep.services, *(services or {})}}
    return dataclasses.replace(dep, run=run, world=world, services=merged)


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def build(name: str, dep: Deployment) -> Node:
    """Service ``name``'s node, built by the service's own ``build`` from ``dep``."""
    config_cls = importlib.import_module(f"services.{name}.config").CONFIG
    svc = Service.inprocess(name, dep, config_cls)
    return importlib.import_module(f"services.{name}.__main__").build(svc)


def deployed(deploy: str | Path | Deployment, names: Iterable[str], *, seed: int | None = None,
             profile: str | None = None, scenario: str | None = None, services: dict[str, dict] | None = None,
             wire: bool = False) -> tuple[LocalBus, dict[str, Node]]:
    """A LocalBus running the named services of ``deploy`` (see :func:`deployment` for the rest);
    ``wire``: every message through the codec."""
    dep = deployment(deploy, seed, profile, scenario, services)
    bus = LocalBus(wire=wire)
    nodes = {name: bus.add(build(name, dep)) for name in names}
    return bus, nodes
