"""Every topic of the bus: a key under the namespace bound to one message type.

Publishing and subscribing name a topic (``topics.KAREL_POSE``), never a key
string and a schema string. :mod:`shared.keys` builds the key expressions from
this table, and docs/bus.md is generated from it (``tandem keys --markdown``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Generic, TypeVar

from shared.messages import (
    COMMAND_SOURCES,
    Image,
    IrCmd,
    LauncherEvent,
    Lines,
    Marker,
    Msg,
    PlanMsg,
    PlanRequest,
    Pose2D,
    Status,
    SwapRequest,
    Ticks,
    Truth,
    WheelCmd,
)
from shared.statuses import (
    EXECUTOR_STATUS_SPEC,
    HUMANOID_KF_STATUS_SPEC,
    KAREL_EKF_STATUS_SPEC,
    SERVICE_STATUS_SPEC,
    StatusOf,
)

M = TypeVar("M", bound=Msg)
R = TypeVar("R", bound=Msg)


#: the header's frames: what the geometry of a message is relative to (docs/thesis.md §2, shared/models.py)
FRAMES: dict[str, str] = {
    "world": "W, the arena's floor: x to the right and y up as on the map (deploy/maps), z up, in metres; "
             "headings θ counter-clockwise from +x, radians wrapped to [−π, π) (the plan messages: degrees)",
    "karel": "K, Karel's body: origin its centre on the floor, x forward along its heading, y to its left, "
             "z up, metres and radians; also the header of Karel's wheel and EKF messages",
    "camera": "C, Karel's camera (OpenCV): x right, y down, z forward along the optical axis; pixels (u, v) with "
              "u to the right and v down from the top-left pixel; the planar relative pose (d, e, ψ): d metres "
              "ahead of the lens along Karel's heading, e metres to Karel's right, ψ the humanoid's heading minus "
              "Karel's, radians",
    "humanoid": "the humanoid: its commands and its filter's status (no geometry)",
    "executor": "the executor's status (no geometry)",
    "mission": "the mission source's status (no geometry)",
    "": "no frame: service health, queryable requests and replies",
}


@dataclass(frozen=True)
class Topic(Generic[M]):
    """A stream: ``path`` under the namespace carries ``type`` messages in ``frame``; a status topic says
    what its ``state`` and ``fields`` hold (``status``)."""
    name: str
    path: str
    type: type[M]
    frame: str
    doc: str
    status: StatusOf | None = None


@dataclass(frozen=True)
class Query(Generic[M, R]):
    """A queryable: a ``request`` message to ``path``, answered by one ``reply`` message or an error."""
    name: str
    path: str
    request: type[M]
    reply: type[R]
    doc: str


# the command sources (COMMAND_SOURCES, highest priority first) each publish on a key of their own
# (``.../cmd/<source>``), so the key says who commands (an access-control list can enforce it) and the actuator
# drivers' command mux (shared/mux.py) applies the newest command of the highest-priority source still fresh
_BY = {"teleop": "a teleoperator", "executor": "the executor", "mission": "the mission"}


def _commands(name: str, path: str, type_: type[M], frame: str, what: str, driver: str) -> dict[str, Topic[M]]:
    """One command topic per source: ``<path>/<source>``."""
    return {s: Topic(f"{name}_{s}", f"{path}/{s}", type_, frame,
                     f"{what} from {_BY[s]} (-> {driver}, whose command mux prefers {' > '.join(COMMAND_SOURCES)})")
            for s in COMMAND_SOURCES}


#: wheel speed set points per source (``karel/wheels/cmd/<source>``)
WHEEL_CMDS = _commands("wheel_cmd", "karel/wheels/cmd", WheelCmd, "karel", "wheel speed set points for Karel",
                       "wheels")
WHEEL_CMD_TELEOP, WHEEL_CMD_EXECUTOR, WHEEL_CMD_MISSION = (WHEEL_CMDS[s] for s in COMMAND_SOURCES)
TICKS = Topic("ticks", "karel/wheels/ticks", Ticks, "karel", "cumulative encoder counts at the driver's rate (wheels driver)")
IMAGE = Topic("image", "karel/camera/image", Image, "camera", "camera frames (camera driver)")
LINES = Topic("lines", "karel/vision/lines", Lines, "karel", "floor lines in Karel's frame (vision)")
MARKER = Topic("marker", "humanoid/vision/marker", Marker, "camera", "rhombus marker points and features (vision)")
KAREL_POSE = Topic("karel_pose", "karel/pose", Pose2D, "world", "Karel's pose from the EKF, world frame")
KAREL_POSE_ODOM = Topic("karel_pose_odom", "karel/pose/odometry", Pose2D, "world",
                        "Karel's pose, odometry-only baseline")
KAREL_POSE_GEOMETRIC = Topic("karel_pose_geometric", "karel/pose/geometric", Pose2D, "world",
                             "Karel's pose, geometric-correction baseline (deterministic: cov all zeros)")
KAREL_EKF_STATUS = Topic("karel_ekf_status", "karel/ekf/status", Status, "karel",
                         "Karel EKF counters (accepted, gated, stale), 1 Hz", KAREL_EKF_STATUS_SPEC)
#: IR commands per source (``humanoid/ir/cmd/<source>``)
IR_CMDS = _commands("ir_cmd", "humanoid/ir/cmd", IrCmd, "humanoid", "IR command for the humanoid", "ir")
IR_CMD_TELEOP, IR_CMD_EXECUTOR, IR_CMD_MISSION = (IR_CMDS[s] for s in COMMAND_SOURCES)
IR_SENT = Topic("ir_sent", "humanoid/ir/sent", IrCmd, "humanoid",
                "IR code actually emitted, with its time (ir driver)")
HUMANOID_POSE = Topic("humanoid_pose", "humanoid/pose", Pose2D, "world", "humanoid's pose in the world (humanoid_kf)")
HUMANOID_POSE_REL = Topic("humanoid_pose_rel", "humanoid/pose/relative", Pose2D, "camera",
                          "humanoid's pose in Karel's camera frame: (d, e, psi)")
HUMANOID_POSE_GEOMETRIC = Topic("humanoid_pose_geometric", "humanoid/pose/geometric", Pose2D, "world",
                                "humanoid's world pose, geometric inversion baseline")
HUMANOID_KF_STATUS = Topic("humanoid_kf_status", "humanoid/kf/status", Status, "humanoid",
                           "humanoid KF status (marker lost, gated): each second and on a change of state",
                           HUMANOID_KF_STATUS_SPEC)
PLAN = Topic("plan", "plan", PlanMsg, "world", "the current team plan (planner)")
PLAN_REQUEST = Query("plan_request", "plan/request", PlanRequest, PlanMsg,
                     "queryable: ask the planner for a plan; it answers every decodable request with a plan (no "
                     "path and invalid request too, with the reason), and publishes an ok one on plan as well")
PLAN_REQUEST_EXECUTOR = Query("plan_request_executor", "plan/request/executor", PlanRequest, PlanMsg,
                              "queryable: the executor's own plan requests, as plan_request; the planner answers "
                              "them before any waiting on plan_request (a key an access rule can keep to the "
                              "executor; docs/planner.md §12)")
EXECUTOR_STATUS = Topic("executor_status", "executor/status", Status, "executor",
                        "executor progress, segment, re-plans: at status_hz and on each change of state",
                        EXECUTOR_STATUS_SPEC)
MISSION_STATUS = Topic("mission_status", "mission/status", Status, "mission",
                       "mission source progress (reserved: the mission publishes its leg and lap in its service "
                       "status)")
TRUTH_KAREL = Topic("truth_karel", "sim/truth/karel", Truth, "world",
                    "simulation only: Karel's true pose and wheel angles")
TRUTH_HUMANOID = Topic("truth_humanoid", "sim/truth/humanoid", Truth, "world",
                       "simulation only: the humanoid's true pose")
SIM_KAREL_DRIVE = Topic("sim_karel_drive", "sim/actuator/karel", WheelCmd, "world",
                        "simulation only: wheel speeds the sim wheels apply")
SIM_HUMANOID_DRIVE = Topic("sim_humanoid_drive", "sim/actuator/humanoid", IrCmd, "world",
                           "simulation only: gait the sim IR emitter applies")
LAUNCHER_EVENT = Topic("launcher_event", "service/launcher/event", LauncherEvent, "",
                       "what the launcher changed in the running deployment (a driver swapped), as it did it")
DRIVER_SWAP = Query("driver_swap", "service/launcher/swap", SwapRequest, LauncherEvent,
                    "queryable: ask the launcher to run one driver (camera, wheels, ir) on another backend; it "
                    "checks the new section before it stops anything (an error reply naming the key), stops the "
                    "old process, starts the new one and replies with the swapped event once it is alive, or "
                    "restarts the old one and replies with an error when the new one does not start")
SERVICE_STATUS = Topic("service_status", "service/*/status", Status, "",
                       "per-service health: counters (drops, overruns) and the keys it declares, 1 Hz; "
                       "a query gets the latest at once", SERVICE_STATUS_SPEC)


def status_of(service: str) -> Topic[Status]:
    """The health topic of one service (``service/<name>/status``)."""
    return dataclasses.replace(SERVICE_STATUS, path=f"service/{service}/status")


#: every topic and queryable, in docs/bus.md's order
ALL: tuple[Topic | Query, ...] = (
    *WHEEL_CMDS.values(), TICKS, IMAGE, LINES, MARKER, KAREL_POSE, KAREL_POSE_ODOM, KAREL_POSE_GEOMETRIC, KAREL_EKF_STATUS,
    *IR_CMDS.values(), IR_SENT, HUMANOID_POSE, HUMANOID_POSE_REL, HUMANOID_POSE_GEOMETRIC, HUMANOID_KF_STATUS, PLAN,
    PLAN_REQUEST, PLAN_REQUEST_EXECUTOR, EXECUTOR_STATUS, MISSION_STATUS, TRUTH_KAREL, TRUTH_HUMANOID, SIM_KAREL_DRIVE,
    SIM_HUMANOID_DRIVE, LAUNCHER_EVENT, DRIVER_SWAP, SERVICE_STATUS)
BY_NAME: dict[str, Topic | Query] = {t.name: t for t in ALL}


def schema_of(t: Topic | Query) -> str:
    return t.type.SCHEMA if isinstance(t, Topic) else t.request.SCHEMA
