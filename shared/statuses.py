"""The structure of each status topic's ``fields``: the states it takes and the keys it holds.

The ``status`` message (:mod:`shared.messages`) carries a state and a map whose
layout depends on the key; :mod:`shared.topics` binds each status key to one of
these, and docs/bus.md and the JSON Schemas describe them from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from shared.messages import (
    COMMAND_SOURCES,
    EXECUTOR_STATES,
    HUMANOID_KF_STATES,
    IR_COMMANDS,
    KAREL_EKF_STATES,
    Spec,
)


@dataclass(frozen=True)
class StatusOf:
    """What one status topic says: the values of its ``state`` and the keys of its ``fields``."""
    states: tuple[str, ...]
    fields: Spec


def _counters(*names: str) -> dict[str, Spec]:
    return {n: Spec("int", "event counter since the start") for n in names}


def _nullable(kind: str, doc: str, **more: Any) -> Spec:
    return Spec(kind, doc, nullable=True, **more)


EXECUTOR_STATUS_SPEC = StatusOf(EXECUTOR_STATES, Spec("map", "the executor's status dict (docs/executor.md §6)", keys={
    "state": Spec("str", "as the message's state", enum=EXECUTOR_STATES),
    "reason": Spec("str", "machine-readable reason of the state (drift, marker_lost, goal_missed, recovered, "
                          "bridge_end, plan_timeout, plan_failed, bad_plan, too_many_replans, empty_plan, "
                          "goal_reached)", special='"": none yet'),
    "detail": Spec("str", "human-readable detail of the reason"),
    "segment": Spec("int", "the current segment's index (0-based)", special="-1: no segment (before the start)"),
    "segments": Spec("int", "the plan's segment count (runs of one robot doing one move)"),
    "robot": _nullable("str", "the current segment's robot", enum=("humanoid", "karel", None),
                       special="nil: no segment"),
    "move": _nullable("str", "the current segment's move", enum=("forward", "backward", "turn_right", "turn_left",
                                                                  None), special="nil: no segment"),
    "phase": Spec("str", "go/stop (humanoid), go (Karel), stopping/waiting (re-planning)", special='"": between moves'),
    "progress": Spec("float", "share of the plan's steps done, 0..1"),
    "segment_progress": Spec("float", "share of the current segment done, 0..1"),
    "steps": Spec("int", "the plan's step count"),
    "replans": Spec("int", "re-plans so far"),
    "ir": _nullable("str", "the IR command being output", enum=(*IR_COMMANDS, None),
                    special="nil: none yet (no plan ever loaded)"),
    "drift_m": Spec("float", "the largest position deviation from the plan at the last check", unit="m"),
    "drift_deg": Spec("float", "the largest heading deviation from the plan at the last check", unit="deg"),
    "karel_following": Spec("bool", "Karel drives its run together with the humanoid's, never ahead of it (the plan's concurrent steps)"),
    "bridge": Spec("bool", "the plan in force ends short of the goal (the planner's bridge back inside its "
                           "strictest rules, or Karel's recovery moves): time_left_s counts the straight walk "
                           "beyond it"),
    "time_s": _nullable("float", "the executor's clock: since the node started", unit="s"),
    "walk_left_m": _nullable("float", "the humanoid's walk left to the goal: the rest of the plan, and from a plan "
                                      "that ends short of the goal the straight line on", unit="m",
                             special="nil: no plan yet"),
    "time_left_s": _nullable("float", "the mission's nominal time left: the rest of the plan's moves at the "
                                      "commanded rates (and the straight walk beyond a short plan)", unit="s",
                             special="nil: no plan yet"),
    "eta_s": _nullable("float", "time_s + time_left_s: when the mission should end, on the executor's clock",
                       unit="s", special="nil: no plan yet"),
}))

HUMANOID_KF_STATUS_SPEC = StatusOf(HUMANOID_KF_STATES, Spec("map", "the humanoid KF's counters and state", keys={
    **_counters("predictions", "updates", "accepted", "rejected_gate", "rejected_invalid", "rejected_depth",
                "dropped_stale", "late_command", "out_of_order", "replayed_events", "reinitialized"),
    "initialized": Spec("bool", "the filter has a state (from its first detection)"),
    "lost_for_s": Spec("float", "time since the last accepted detection", unit="s",
                       special="+infinity (a msgpack float, not finite): no detection accepted yet"),
    "marker_lost": Spec("bool", "not initialized, or no detection accepted for lost_timeout_s (state marker lost)"),
    "frame_age_s": Spec("float", "the node's clock minus the newest marker message's stamp (every frame has one, "
                                 "the marker found or not): a silent camera or vision, not a hidden marker",
                        unit="s", special="+infinity: no frame yet"),
    "stamp_ns": _nullable("int", "stamp of the filter's state", unit="ns", special="nil: no state nor command yet"),
    "gain_v": Spec("float", "the estimated walking-speed gain (1: the model's speed)", optional=True,
                   special="absent: not initialized"),
    "gain_w": Spec("float", "the estimated turn-rate gain (1: the model's rate)", optional=True,
                   special="absent: not initialized"),
}))

KAREL_EKF_STATUS_SPEC = StatusOf(KAREL_EKF_STATES, Spec("map", "Karel EKF's counters and uncertainty", keys={
    **_counters("predictions", "updates", "accepted", "rejected_gate", "rejected_ambiguous", "rejected_duplicate",
                "dropped_stale", "late_odometry", "out_of_order", "replayed_events", "rejected_invalid",
                "skipped_same_view"),
    "stamp_ns": _nullable("int", "stamp of the filter's state", unit="ns", special="nil: no measurement yet"),
    "pending_lines": Spec("int", "lines seen after the last wheel sample, waiting for the next one"),
    "trace_xy_m2": Spec("float", "σx² + σy² of the pose", unit="m²"),
    "std_theta_deg": Spec("float", "σθ of the pose", unit="deg"),
    "ticks_age_s": Spec("float", "the node's clock minus the newest wheel sample's stamp: beyond stale_after_s "
                                 "(1 s) the state is no wheels", unit="s",
                        special="+infinity (a msgpack float): no wheel sample yet"),
    "lines_age_s": Spec("float", "the node's clock minus the newest lines' stamp (a frame's, lines seen or not): "
                                 "beyond stale_after_s the state is odometry only", unit="s",
                        special="+infinity: no lines yet"),
    "stalled": Spec("bool", "Karel's wheels turn but its view of the floor stands still (state stalled): the "
                            "pose keeps its turn, not its motion (services/karel_ekf/stall.py)"),
    **_counters("stalls", "stall_checks"),
}, others=Spec("float", "with online calibration: calib_<name>_<unit> and calib_<name>_std_<unit> (or "
                        "calib_std_<name>_<unit>), the calibration states and their σ (pitch deg, height m, dt ms, "
                        "yaw deg, roll deg, lateral m, ... px)")))

SERVICE_STATUS_SPEC = StatusOf(("starting", "running"), Spec("map", "every service's health, 1 Hz (a query's answer "
                                                            "before the first: state starting, only declared)", keys={
    "overruns": Spec("int", "timer events more than a period late (the node's loop fell behind)"),
    "inboxes": Spec("map", "per input (topic name, or raw key path)", others=Spec("map", "one input's counters", keys={
        "received": Spec("int", "payloads received"),
        "dropped_bad": Spec("int", "payloads that did not decode (dropped)"),
        "dropped_overflow": Spec("int", "payloads dropped because the input's queue was full"),
        "dropped_future": Spec("int", "messages dropped because they were stamped more than 2 s ahead of the "
                                      "receiver's clock"),
    })),
    "declared": Spec("map", "the key expressions the service declared (for tandem info)", keys={
        "publishes": Spec("list[str]", "keys it publishes"),
        "subscribes": Spec("list[str]", "key expressions it subscribes"),
        "serves": Spec("list[str]", "queryables it serves"),
        "asks": Spec("list[str]", "queryables it asks"),
    }),
    # the actuator drivers' command mux (wheels, ir; shared/mux.py, docs/drivers.md)
    "active_source": Spec("str", "wheels and ir only: the command source in control", optional=True,
                          nullable=True, enum=(*COMMAND_SOURCES, None),
                          special="nil: no source fresh, the robot stopped; absent: not an actuator driver"),
    "source_stops": Spec("int", "wheels and ir only: times no command source was fresh any more (robot stopped)",
                         optional=True),
    "sources": Spec("map", "wheels and ir only: per configured command source", optional=True,
                    others=Spec("map", "one source's counters", keys={
                        "received": Spec("int", "commands on the source's key"),
                        "applied": Spec("int", "commands applied (the source in control)"),
                        "shadowed": Spec("int", "commands kept, not applied: a higher source was fresh"),
                        "rejected": Spec("int", "invalid commands (not applied, the source not refreshed)"),
                    })),
    "unconfigured_sources": Spec("map", "wheels and ir only: per source the driver is not configured with",
                                 optional=True, others=Spec("int", "commands on its key, ignored")),
}, others=Spec("any", "the node's own event counters (int) and its health fields (per service)")))
