"""Wiring of the wheel driver; see the package docstring for the contract."""

from __future__ import annotations

from services.wheels.backends import open_backend
from services.wheels.config import WheelsConfig
from services.world.truth import load_truth
from shared.errors import ConfigError, TandemError
from shared.runtime import Service, StatusPublisher, run


def main() -> None:
    svc = Service("wheels", WheelsConfig)
    cfg: WheelsConfig = svc.config
    timeout_ns = int(cfg.cmd_timeout_ms * 1e6)
    with svc.bus() as bus:
        try:
            truth = None
            if cfg.backend == "sim":        # the simulated encoders are the world's true ones
                truth = load_truth(svc.deployment.world, svc.deployment.path).karel
            backend = open_backend(cfg.backend, bus, svc.models.karel, cfg, truth)
        except TandemError as exc:  # a missing or silent motor board
            raise ConfigError(str(exc)) from None
        cmds = bus.subscribe(bus.keys.wheel_cmd, "karel.wheel_cmd")
        ticks = bus.publisher(bus.keys.ticks, "karel.ticks", "karel")
        ticks_per_rev = getattr(backend, "ticks_per_rev", svc.models.karel.ticks_per_rev)
        status = StatusPublisher(svc, bus)
        last_cmd_ns, stopped = 0, True
        try:
            for now in svc.loop(cfg.rate_hz):
                for msg in cmds.messages():
                    backend.set_speeds(msg["right_radps"], msg["left_radps"])
                    last_cmd_ns, stopped = now, False
                if not stopped and now - last_cmd_ns > timeout_ns:
                    backend.set_speeds(0.0, 0.0)
                    stopped = True
                    svc.count("watchdog_stops")
                for stamp, right, left in backend.poll(now):
                    ticks.put({"right": right, "left": left,
                               "ticks_per_rev": ticks_per_rev}, stamp)
                status.maybe_publish()
        finally:
            backend.close()


if __name__ == "__main__":
    run(main)
