"""Wiring of the loop mission; see the package docstring for the contract."""

from __future__ import annotations

import time

from services.mission.config import LoopConfig
from services.mission.core import SquareLoop
from shared.runtime import Service, StatusPublisher, run


def main() -> None:
    svc = Service("mission", LoopConfig)
    cfg: LoopConfig = svc.config
    route = SquareLoop(cfg)
    with svc.bus() as bus:
        cmd = bus.publisher(bus.keys.wheel_cmd, "karel.wheel_cmd", "karel")
        state = {"leg": -1, "lap": 0}
        status = StatusPublisher(svc, bus, lambda: dict(state))
        t0 = time.monotonic()
        for now in svc.loop(cfg.rate_hz):
            v, w, state["leg"], state["lap"] = route.command(time.monotonic() - t0)
            right, left = svc.models.karel.wheel_speeds(v, w)
            cmd.put({"right_radps": right, "left_radps": left}, now)
            status.maybe_publish()
        cmd.put({"right_radps": 0.0, "left_radps": 0.0}, time.time_ns())


if __name__ == "__main__":
    run(main)
