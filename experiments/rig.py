"""The simulated robots and sensors in one process, on a simulated clock.

``Rig.run(duration_s, control)`` steps the simulator at ``physics_hz`` and
yields sensor events in time order, exactly as the drivers would publish them:

* ``Tick(stamp_ns, right, left)``: cumulative encoder counts at ``tick_hz``
  (the true wheel rotation quantized, as the sim wheel backend does);
* ``Frame(stamp_ns, image, karel, humanoid)``: a rendered camera image at
  the camera's ``rate_hz`` and the true poses it shows (for scoring only).

``control(t_s, world)`` is called before every physics step to set the
actuators (``world.set_wheel_speeds``, ``world.set_command``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from services.camera.config import CameraConfig
from services.camera.render import render
from services.world.config import WorldConfig
from services.world.core import World
from shared.arena import Arena
from shared.models import Models

T0_NS = 1_000_000_000_000        # simulated clock origin (any positive stamp would do)


@dataclass(frozen=True)
class Tick:
    stamp_ns: int
    right: int
    left: int


@dataclass(frozen=True)
class Frame:
    stamp_ns: int
    image: np.ndarray
    karel: np.ndarray
    humanoid: np.ndarray


class Rig:
    def __init__(self, models: Models, world_cfg: WorldConfig, arena: Arena, seed: int,
                 camera: CameraConfig | None = None, physics_hz: float = 100.0, tick_hz: float = 50.0,
                 render_humanoid: bool = True):
        self.models, self.arena = models, arena
        self.world = World(world_cfg, models, arena, seed)
        self.rng = np.random.default_rng(seed + 1)
        self.camera = camera or CameraConfig()
        self.physics_hz, self.tick_hz, self.camera_hz = physics_hz, tick_hz, self.camera.rate_hz
        self.render_humanoid = render_humanoid
        self.obstacles = [(o.x0, o.x1, o.y0, o.y1, arena.obstacle_height_m) for o in arena.obstacles]

    def counts(self) -> tuple[int, int]:
        per_tick = self.models.karel.rad_per_tick
        return math.floor(self.world.wheel_angles[0] / per_tick), math.floor(self.world.wheel_angles[1] / per_tick)

    def frame(self, stamp_ns: int) -> Frame:
        w = self.world
        hum = w.humanoid.copy() if self.render_humanoid else None
        c = self.camera
        img = render(w.karel, hum, self.obstacles, self.models, rng=self.rng, noise_std=c.noise_std,
                     blur_px=c.blur_px, supersample=c.supersample)
        return Frame(stamp_ns, img, w.karel.copy(), w.humanoid.copy())

    def run(self, duration_s: float, control: Callable[[float, World], None]) -> Iterator[Tick | Frame]:
        n = int(round(duration_s * self.physics_hz))
        dt = 1.0 / self.physics_hz
        tick_every = int(round(self.physics_hz / self.tick_hz))
        next_frame = 0.0
        yield Tick(T0_NS, *self.counts())
        for i in range(1, n + 1):
            control((i - 1) * dt, self.world)
            self.world.step(dt)
            t = i * dt
            stamp = T0_NS + int(round(t * 1e9))
            if i % tick_every == 0:
                yield Tick(stamp, *self.counts())
            if t + 1e-9 >= next_frame:
                next_frame += 1.0 / self.camera_hz
                yield self.frame(stamp)


def stamp_s(stamp_ns: int) -> float:
    """Seconds since the simulated clock's origin."""
    return (stamp_ns - T0_NS) * 1e-9
