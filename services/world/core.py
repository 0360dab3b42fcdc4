"""The simulated world: both robots' true motion, pure and seeded.

Karel (THESIS.md §3): the wheels turn at the commanded speeds; the body moves
by the exact arc of the *true* wheel travel, i.e. the true radii (nominal
times ``1 + radius_error``) times the wheel rotation, plus per-step slip with a
standard deviation proportional to the increment. The encoders measure the
wheel rotation, so odometry drifts by the radius error and the slip.

Humanoid (THESIS.md §6): a unicycle at the commanded (v, w) of the current IR
command, scaled by a gain drawn once per command (a toy never walks at its
nominal speed) and jittered per step.

Collisions: a step that would put a footprint disc into an obstacle, across
the border, or into the other robot is refused; the robot stays where it is.
"""

from __future__ import annotations

import math

import numpy as np

from services.ir.codes import IrCommand, command_velocity, parse_command
from services.world.config import WorldConfig
from shared.arena import Arena
from shared.geometry import wrap_scalar
from shared.models import Models


class World:
    """True state of Karel and the humanoid, advanced by ``step(dt)``."""

    def __init__(self, cfg: WorldConfig, models: Models, arena: Arena, seed: int):
        self.cfg, self.models, self.arena = cfg, models, arena
        self.rng = np.random.default_rng(seed)
        kx, ky, kt = cfg.karel_start
        hx, hy, ht = cfg.humanoid_start
        self.karel = np.array([kx, ky, math.radians(kt)])
        self.humanoid = np.array([hx, hy, math.radians(ht)])
        self.wheel_angles = np.zeros(2)          # right, left (rad)
        self.wheel_speeds = np.zeros(2)          # commanded right, left (rad/s)
        self.command = IrCommand.STOP
        self._gain = (1.0, 1.0)
        self.blocked = {"karel": 0, "humanoid": 0}
        k = models.karel
        self.true_radii = (k.wheel_radius_right_m * (1 + cfg.wheel_radius_error_right),
                           k.wheel_radius_left_m * (1 + cfg.wheel_radius_error_left))

    # --- actuators -----------------------------------------------------
    def set_wheel_speeds(self, right_radps: float, left_radps: float) -> None:
        vmax = self.models.karel.max_wheel_speed_radps
        self.wheel_speeds = np.clip([right_radps, left_radps], -vmax, vmax)

    def set_command(self, command: str) -> None:
        cmd = parse_command(command)
        if cmd != self.command:
            c = self.cfg
            self._gain = (1.0 + c.walk_speed_std_frac * self.rng.standard_normal(),
                          1.0 + c.turn_rate_std_frac * self.rng.standard_normal())
        self.command = cmd

    # --- physics -------------------------------------------------------
    def slip_std(self) -> float:
        d = self.cfg.disturbance
        if d.radius_m > 0 and math.hypot(self.karel[0] - d.centre_m[0], self.karel[1] - d.centre_m[1]) < d.radius_m:
            return self.cfg.slip_std * math.sqrt(d.slip_variance_factor)
        return self.cfg.slip_std

    def step(self, dt: float) -> None:
        self._step_karel(dt)
        self._step_humanoid(dt)

    def _step_karel(self, dt: float) -> None:
        dphi = self.wheel_speeds * dt
        self.wheel_angles = self.wheel_angles + dphi
        std = self.slip_std()
        travel = np.array(self.true_radii) * dphi * (1.0 + std * self.rng.standard_normal(2))
        dl = (travel[0] + travel[1]) / 2.0
        dth = (travel[0] - travel[1]) / self.models.karel.wheel_separation_m
        x, y, th = self.karel
        chord = dl * np.sinc(dth / 2.0 / math.pi)
        new = np.array([x + chord * math.cos(th + dth / 2), y + chord * math.sin(th + dth / 2), wrap_scalar(th + dth)])
        if self._free(new, self.models.karel.footprint_radius_m, self.humanoid, self.models.humanoid.footprint_radius_m):
            self.karel = new
        elif dl != 0.0:
            self.blocked["karel"] += 1

    def _step_humanoid(self, dt: float) -> None:
        h = self.models.humanoid
        v, w = command_velocity(self.command, h.walk_speed_mps, h.turn_rate_radps)
        jitter = self.cfg.gait_jitter_std_frac * self.rng.standard_normal(2)
        v *= self._gain[0] * (1.0 + jitter[0])
        w *= self._gain[1] * (1.0 + jitter[1])
        x, y, th = self.humanoid
        new = np.array([x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, wrap_scalar(th + w * dt)])
        if self._free(new, h.footprint_radius_m, self.karel, self.models.karel.footprint_radius_m):
            self.humanoid = new
        elif v != 0.0:
            self.blocked["humanoid"] += 1

    def _free(self, pose: np.ndarray, r: float, other: np.ndarray, r_other: float) -> bool:
        if not self.arena.disc_free(pose[0], pose[1], r):
            return False
        return math.hypot(pose[0] - other[0], pose[1] - other[1]) >= r + r_other
