"""The simulator node: the world steps every ``1/rate_hz`` s of the node's clock and says where the robots truly are.

In:   ``sim_karel_drive`` (wheel speeds from the sim wheels), ``sim_humanoid_drive``
      (the gait the sim IR emitter commands; a bad command name is counted,
      ``bad_command``). No wheel command for ``actuator_timeout_ms`` stops Karel.
Out:  ``truth_karel`` (pose and wheel angles) and ``truth_humanoid`` (pose, sway,
      roll), at ``truth_hz`` (the step falling due then), stamped with the step's time.
Restart: the robots' poses, the wheels' angles and the gait in effect are kept
      every 0.1 s (``Node.keep``); a restarted world resumes from them.
"""

from __future__ import annotations

import logging

from services.world.config import WorldConfig
from services.world.core import World
from shared import topics
from shared.messages import IrCmd, Truth, WheelCmd
from shared.node import Node

log = logging.getLogger("world")


class WorldNode(Node):
    def __init__(self, cfg: WorldConfig, world: World):
        super().__init__("world")
        self.world = world
        self.timeout_ns = int(cfg.actuator_timeout_ms * 1e6)
        self._half_step_ns = int(0.5e9 / cfg.rate_hz)
        self.karel_out = self.publisher(topics.TRUTH_KAREL)
        self.humanoid_out = self.publisher(topics.TRUTH_HUMANOID)
        self._last_cmd_ns: int | None = None
        self._last_step_ns: int | None = None
        self._truth_period_ns = int(1e9 / min(cfg.truth_hz, cfg.rate_hz))
        self._next_truth_ns: int | None = None
        self.subscribe(topics.SIM_KAREL_DRIVE, self.on_karel_drive)
        self.subscribe(topics.SIM_HUMANOID_DRIVE, self.on_humanoid_drive)
        self.every(1.0 / cfg.rate_hz, self.step)
        self.keep(self.state, every_s=0.1)     # Karel moves ≤ 1.5 cm in that time: a restart hardly moves it

    def state(self) -> dict:
        """What a restarted world resumes from: where the robots are, the wheels' angles, the gait in effect."""
        w = self.world
        return {"karel": w.karel.tolist(), "humanoid": w.humanoid.tolist(), "wheel_angles": w.wheel_angles.tolist(),
                "t_s": w.t_s, "command": str(w.command)}

    def start(self) -> None:
        self._last_cmd_ns = self.now_ns()
        if self.restored:           # a restart: the robots stay where they were (no teleport to the start)
            self.world.resume(self.restored)
            self.count("resumed")

    def on_karel_drive(self, msg: WheelCmd) -> None:
        self.world.set_wheel_speeds(msg.right_radps, msg.left_radps)
        self._last_cmd_ns = self.now_ns()

    def on_humanoid_drive(self, msg: IrCmd) -> None:
        try:
            self.world.set_command(msg.command)
        except ValueError as exc:
            self.count("bad_command")
            log.warning("%s", exc)

    def step(self, now_ns: int) -> None:
        w = self.world
        if self._last_cmd_ns is not None and now_ns - self._last_cmd_ns > self.timeout_ns:
            w.set_wheel_speeds(0.0, 0.0)
        if self._last_step_ns is not None:
            w.step((now_ns - self._last_step_ns) * 1e-9)
        self._last_step_ns = now_ns
        if self._next_truth_ns is not None and now_ns < self._next_truth_ns - self._half_step_ns:
            return
        due = self._next_truth_ns                  # keep the phase (40 Hz on a 10 ms grid: gaps 20, 30, 20 ms...)
        self._next_truth_ns = (due if due is not None and now_ns - due < self._truth_period_ns else now_ns) \
            + self._truth_period_ns
        self.karel_out.put(Truth(stamp_ns=now_ns, pose=w.karel, wheel_angles=w.wheel_angles))
        self.humanoid_out.put(Truth(stamp_ns=now_ns, pose=w.humanoid, sway_m=float(w.sway_m),
                                    roll_rad=float(w.roll_rad)))

    def health(self) -> dict:
        w = self.world
        return {**{"blocked_" + r: n for r, n in w.blocked.items()}, "ir_lost": w.ir_lost, "ir_received": w.ir_received}
