"""A service process's main: its settings, its node, served on the bus on the deployment's clock.

``run_service(name, ConfigClass, build)`` is every service's ``__main__``: the
settings (:class:`shared.runtime.Service`), ``build(svc)`` its node, and the
node served until stopped, by :class:`shared.runner.ZenohRunner` on the wall
clock or :class:`shared.lockstep.LockstepRunner` on the simulation clock
(``[run] clock``; docs/clock.md).
"""

from __future__ import annotations

from collections.abc import Callable

from shared.lockstep import LockstepRunner
from shared.node import Node
from shared.runner import ZenohRunner
from shared.runtime import Service, run, settle_for_latency


def serve(svc: Service, node: Node) -> None:
    """Run ``node`` as this process's service on the deployment's bus, until stopped (its kept state in the
    run folder's ``state/``)."""
    runner = LockstepRunner if svc.deployment.run.clock == "sim" else ZenohRunner
    settle_for_latency()      # before the runner subscribes: a message handled at once must find the node resumed
    with svc.bus() as bus:
        runner(node, bus, svc.stop, svc.run_dir / "state" if svc.run_dir else None).run()


def run_service(name: str, config_cls: type, build: Callable[[Service], Node]) -> None:
    """A service process's whole ``main``: its settings, ``build(svc)`` its node, serve it on the bus."""
    def main() -> None:
        svc = Service(name, config_cls)
        serve(svc, build(svc))
    run(main)
