"""Every key expression of the bus, built under one namespace.

Nothing else in the code spells a key by hand. The full table, with the
schema each key carries, is in ``docs/bus.md`` (generated from
:data:`KEYS` and :mod:`shared.messages` by ``tandem keys --markdown``).
"""

from __future__ import annotations

from dataclasses import dataclass

# name -> (path under the namespace, schema carried, one-line meaning)
KEYS: dict[str, tuple[str, str, str]] = {
    "wheel_cmd": ("karel/wheels/cmd", "karel.wheel_cmd", "wheel speed set points for Karel (executor/mission -> wheels)"),
    "ticks": ("karel/wheels/ticks", "karel.ticks", "cumulative encoder counts, 50 Hz (wheels driver)"),
    "image": ("karel/camera/image", "karel.image", "camera frames (camera driver)"),
    "lines": ("karel/vision/lines", "karel.lines", "floor lines in Karel's frame (vision)"),
    "marker": ("humanoid/vision/marker", "humanoid.marker", "rhombus marker points and features (vision)"),
    "karel_pose": ("karel/pose", "pose2d", "Karel's pose from the EKF, world frame"),
    "karel_pose_odom": ("karel/pose/odometry", "pose2d", "Karel's pose, odometry-only baseline"),
    "karel_pose_geometric": ("karel/pose/geometric", "pose2d", "Karel's pose, geometric-correction baseline"),
    "karel_ekf_status": ("karel/ekf/status", "status", "Karel EKF counters (accepted, gated, stale)"),
    "ir_cmd": ("humanoid/ir/cmd", "humanoid.ir_cmd", "IR command for the humanoid (executor/mission -> ir)"),
    "ir_sent": ("humanoid/ir/sent", "humanoid.ir_cmd", "IR code actually emitted, with its time (ir driver)"),
    "humanoid_pose": ("humanoid/pose", "pose2d", "humanoid's pose in the world (humanoid_kf)"),
    "humanoid_pose_rel": ("humanoid/pose/relative", "pose2d", "humanoid's pose in Karel's camera frame: (d, e, psi)"),
    "humanoid_pose_geometric": ("humanoid/pose/geometric", "pose2d", "humanoid's world pose, geometric inversion baseline"),
    "humanoid_kf_status": ("humanoid/kf/status", "status", "humanoid KF status (marker lost, gated)"),
    "plan": ("plan", "plan", "the current team plan (planner)"),
    "plan_request": ("plan/request", "plan.request", "queryable: ask the planner for a plan"),
    "executor_status": ("executor/status", "status", "executor progress, segment, re-plans"),
    "mission_status": ("mission/status", "status", "mission source progress"),
    "truth_karel": ("sim/truth/karel", "sim.truth", "simulation only: Karel's true pose and wheel angles"),
    "truth_humanoid": ("sim/truth/humanoid", "sim.truth", "simulation only: the humanoid's true pose"),
    "sim_karel_drive": ("sim/actuator/karel", "karel.wheel_cmd", "simulation only: wheel speeds the sim wheels apply"),
    "sim_humanoid_drive": ("sim/actuator/humanoid", "humanoid.ir_cmd", "simulation only: gait the sim IR emitter applies"),
    "service_status": ("service/*/status", "status", "per-service health counters (drops, overruns), 1 Hz"),
}


@dataclass(frozen=True)
class Keys:
    """Key expressions under ``namespace`` (default ``tandem``)."""

    namespace: str = "tandem"

    def __post_init__(self) -> None:
        ns = self.namespace
        if not ns or ns.startswith("/") or ns.endswith("/") or any(c in ns for c in "*$?#"):
            raise ValueError(f"bad namespace {ns!r}")

    def __getattr__(self, name: str) -> str:
        try:
            path = KEYS[name][0]
        except KeyError:
            raise AttributeError(f"no bus key named {name!r}") from None
        return f"{self.namespace}/{path}"

    def status_of(self, service: str) -> str:
        return f"{self.namespace}/service/{service}/status"

    def alive(self, service: str) -> str:
        """Liveliness token of a running service."""
        return f"{self.namespace}/alive/{service}"

    @property
    def alive_all(self) -> str:
        return f"{self.namespace}/alive/*"

    @property
    def everything(self) -> str:
        return f"{self.namespace}/**"

    def name_of(self, key: str) -> str | None:
        """Inverse lookup: the KEYS name of a concrete key, or None."""
        rel = key.removeprefix(self.namespace + "/")
        for name, (path, _, _) in KEYS.items():
            if path == rel:
                return name
        if rel.startswith("service/") and rel.endswith("/status"):
            return "service_status"
        return None

    def schema_of(self, key: str) -> str | None:
        name = self.name_of(key)
        return KEYS[name][1] if name else None
