"""Wiring of the simulator process; see the package docstring for the contract."""

from __future__ import annotations

import dataclasses
import logging
import time

from services.world.config import WorldConfig
from services.world.core import World
from services.world.truth import realize_deployment
from shared.runtime import Service, StatusPublisher, run

log = logging.getLogger("world")


def main() -> None:
    svc = Service("world", WorldConfig)
    cfg: WorldConfig = svc.config
    if svc.scenario is not None:       # a scenario sets where both robots start
        sc = svc.scenario
        cfg = dataclasses.replace(cfg, karel_start=(sc.karel_start.x_m, sc.karel_start.y_m, sc.karel_start.theta_deg),
                                  humanoid_start=(sc.humanoid_start.x_m, sc.humanoid_start.y_m,
                                                  sc.humanoid_start.theta_deg))
    world = World(cfg, realize_deployment(svc.deployment), svc.arena(cfg.map_file), svc.seed)
    timeout_ns = int(cfg.actuator_timeout_ms * 1e6)
    with svc.bus() as bus:
        k = bus.keys
        drive_karel = bus.subscribe(k.sim_karel_drive, "karel.wheel_cmd")
        drive_humanoid = bus.subscribe(k.sim_humanoid_drive, "humanoid.ir_cmd")
        pub_karel = bus.publisher(k.truth_karel, "sim.truth", "world")
        pub_humanoid = bus.publisher(k.truth_humanoid, "sim.truth", "world")
        status = StatusPublisher(svc, bus, lambda: {**{"blocked_" + r: n for r, n in world.blocked.items()},
                                                    "ir_lost": world.ir_lost, "ir_received": world.ir_received})
        last_karel_cmd = time.time_ns()
        last = None
        for now in svc.loop(cfg.rate_hz):
            for msg in drive_karel.messages():
                world.set_wheel_speeds(msg["right_radps"], msg["left_radps"])
                last_karel_cmd = now
            for msg in drive_humanoid.messages():
                try:
                    world.set_command(msg["command"])
                except ValueError as exc:
                    svc.count("bad_command")
                    log.warning("%s", exc)
            if now - last_karel_cmd > timeout_ns:
                world.set_wheel_speeds(0.0, 0.0)
            if last is not None:
                world.step((now - last) * 1e-9)
            last = now
            pub_karel.put({"pose": world.karel, "wheel_angles": world.wheel_angles}, now)
            pub_humanoid.put({"pose": world.humanoid, "sway_m": float(world.sway_m),
                              "roll_rad": float(world.roll_rad)}, now)
            status.maybe_publish()


if __name__ == "__main__":
    run(main)
