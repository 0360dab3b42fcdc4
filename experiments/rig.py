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

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from services.camera.config import CameraConfig
from services.camera.exposure import Exposure, TruthHistory
from services.world.config import WorldConfig
from services.world.core import World
from services.world.truth import Realized, load_truth, realize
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
                 render_humanoid: bool = True, realized: Realized | None = None):
        self.models, self.arena = models, arena
        self.world = World(world_cfg, realized or realize(load_truth({}), seed), arena, seed)   # default: ideal
        self.rng = np.random.default_rng(seed + 1)
        self.camera = camera or CameraConfig()
        self.physics_hz, self.tick_hz, self.camera_hz = physics_hz, tick_hz, self.camera.rate_hz
        self.render_humanoid = render_humanoid
        self.obstacles = [(o.x0, o.x1, o.y0, o.y1, arena.obstacle_height_m) for o in arena.obstacles]
        realized, c = self.world.realized, self.camera
        truth = realized.truth.camera
        instant = truth.exposure_ms <= 0 and truth.readout_ms <= 0
        self._exposure = Exposure(models, realized.camera, truth, realized.seed, self.obstacles,
                                  c.exposure_samples, c.supersample if instant else c.exposure_supersample)
        self._history = TruthHistory(3.0)
        self.dropped = 0

    def _record(self, stamp_ns: int) -> None:
        """The true poses at ``stamp_ns`` into the camera's history (what the sim camera hears from the world)."""
        w = self.world
        self._history.add_karel(stamp_ns, w.karel)
        if self.render_humanoid:
            self._history.add_humanoid(stamp_ns, w.humanoid, w.sway_m, w.roll_rad)

    def counts(self) -> tuple[int, int]:
        """Encoder counts at the true resolution, as the sim wheel driver reports them."""
        return self.world.encoder_counts()

    def frame(self, stamp_ns: int) -> Frame:
        """The frame that arrives at ``stamp_ns``, through the run's true camera (world.realized).

        The scene is the one at exposure time (true latency, exposure, readout:
        services/camera/exposure.py), from a history of the true poses sampled
        at every wheel tick; the frame is stamped as the drivers stamp it
        (arrival − ``latency_offset_ms``); ``karel``/``humanoid`` are the true
        poses at the middle of its exposure. ``run`` drops frames at the true
        camera's ``drop_fraction``.
        """
        w, c = self.world, self.camera
        realized = w.realized
        truth = realized.truth.camera
        self._record(stamp_ns)
        jitter = self.rng.normal(0.0, truth.latency_jitter_ms) if truth.latency_jitter_ms > 0 else 0.0
        t0 = stamp_ns - int(round(max(0.0, realized.camera_latency_ms + jitter) * 1e6))
        img = self._exposure.frame(self._history.at, t0, self.rng)
        instants = self._exposure.instants_ns(t0)
        shown = self._history.at(instants[len(instants) // 2])
        humanoid = np.array(shown.humanoid) if shown.humanoid is not None else w.humanoid.copy()
        return Frame(stamp_ns - int(round(c.latency_offset_ms * 1e6)), img, np.array(shown.karel), humanoid)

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
                self._record(stamp)
                yield Tick(stamp, *self.counts())
            if t + 1e-9 >= next_frame:
                next_frame += 1.0 / self.camera_hz
                if self.rng.random() < self.world.realized.truth.camera.drop_fraction:
                    self.dropped += 1          # lost between sensor and host, as the sim camera drops them
                    continue
                yield self.frame(stamp)


def stamp_s(stamp_ns: int) -> float:
    """Seconds since the simulated clock's origin."""
    return (stamp_ns - T0_NS) * 1e-9
