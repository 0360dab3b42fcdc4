"""The recovery plan (pure): Karel's moves that bring the humanoid back into its camera's view.

When the planner refuses a start (the team drifted outside even its recovery
rules), Karel alone can restore the view (docs/executor.md §5): it turns to
face the humanoid, drives until the camera is ``recovery_distance_m`` from the
marker (when it is more than ``recovery_distance_tol_m`` off that), and turns
to the circular mean of the direction to the humanoid and the humanoid's
heading, so that the marker's bearing and the angle ψ = θ_H − θ_R are both
half their difference. The moves are plan steps (segments.py's format).
"""

from __future__ import annotations

import math

from services.executor.config import ExecutorConfig
from services.executor.segments import Pose, pose_to_plan
from shared.geometry import wrap_scalar


def recovery_steps(h: Pose, k: Pose, cfg: ExecutorConfig, camera_offset_m: float) -> list[dict]:
    """Plan steps of Karel's recovery from the humanoid at ``h`` and Karel at ``k`` (radians); [] if none helps."""
    towards = math.atan2(h[1] - k[1], h[0] - k[0])
    target = math.atan2(math.sin(towards) + math.sin(h[2]), math.cos(towards) + math.cos(h[2]))
    drive = math.hypot(h[0] - k[0], h[1] - k[1]) - camera_offset_m - cfg.recovery_distance_m
    if abs(drive) <= cfg.recovery_distance_tol_m:
        drive = 0.0
    tol = math.radians(cfg.karel_heading_tol_deg)
    steps, pose = [], k

    def step(action: str, to: Pose) -> None:
        nonlocal pose
        pose = to
        steps.append({"action": action, "humanoid": pose_to_plan(h), "karel": pose_to_plan(pose)})

    def turn_to(heading: float) -> None:
        turn = wrap_scalar(heading - pose[2])
        if abs(turn) >= tol:
            step("karel_turn_left" if turn > 0 else "karel_turn_right", (pose[0], pose[1], heading))

    if drive:
        turn_to(towards)
        step("karel_forward" if drive > 0 else "karel_backward",
             (pose[0] + drive * math.cos(towards), pose[1] + drive * math.sin(towards), towards))
    turn_to(target)
    return steps
