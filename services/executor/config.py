"""Config of the plan executor (``[services.executor]``), units in the field names.

Each field's range is declared with its type (shared/config.py); ``validate()``
holds the rules between fields. The
humanoid's nominal gait (v_walk, w_turn) and Karel's wheel geometry come from
``[model.humanoid]`` and ``[model.karel]`` (shared/models.py), not from here.
See docs/executor.md for what each group does. Example::

    [services.executor]
    rate_hz = 20.0
    min_gap_s = 0.25
    drift_pos_m = 0.05
    marker_timeout_s = 2.0
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Annotated

from shared.config import NonNegative, NonNegativeInt, Positive, Range, checked
from shared.errors import ConfigError


@dataclass(frozen=True)
class ExecutorConfig:
    rate_hz: Positive = 20.0                 # update() rate the caller keeps (used for checks and leads)
    # humanoid (IR) timing
    min_gap_s: NonNegative = 0.25               # least time between two different IR codes (transmitter)
    ir_stale_s: Positive = 0.45              # the IR driver stops the toy when commands are older than this (its stale_ms)
    humanoid_settle_s: Positive = 0.3        # after stop: wait before the next code / the end-of-segment check
    humanoid_stop_lead_s: NonNegative = 0.025   # stop this early (remaining <= speed * (lead + the estimate's age)):
                                          # the IR latency and the toy's stop delay
    time_margin: Annotated[float, Range(ge=1.0)] = 1.5              # time limit = margin * amount / nominal speed + extra
    time_extra_s: NonNegative = 0.5
    align_tol_deg: Positive = 6.0            # before a walk: turn first when the heading is off by more,
    align_lateral_m: Positive = 0.025        # ... or when the walk would end this far off its line (and a turn
                                             # of at least turn_rate·min_gap_s makes that less)
    align_aim_max_deg: Positive = 10.0       # ... to the heading at the segment's end, at most this off the plan's
    humanoid_chain_turns: bool = True        # a walk right after a turn: its code replaces the turn's, no stop between
    # Karel controller (P on the pose estimate, clamped)
    karel_speed_mps: Positive = 0.15         # top forward speed
    karel_min_speed_mps: Positive = 0.02     # least speed while the target is out of tolerance
    karel_turn_rate_radps: Positive = 0.8    # top yaw rate
    karel_min_turn_rate_radps: Positive = 0.1
    karel_decel_mps2: Positive = 0.3         # v = sqrt(2 decel * remaining): the speed that can still stop there
    karel_turn_decel_radps2: Positive = 2.0  # the same for turns in place
    karel_stop_lead_s: NonNegative = 0.1     # brake on the remainder this much later (the wheels' lag)
    karel_kp_heading_per_s: Positive = 3.0   # w = kp * heading error on straight legs
    karel_k_lateral_per_m: NonNegative = 15.0   # heading correction atan(k * lateral error) on straight legs
    karel_max_correction_deg: Positive = 10.0  # ... at most this (stays inside drift_heading_deg)
    karel_pos_tol_m: Positive = 0.008        # straight leg done within this of its end (along the leg)
    karel_heading_tol_deg: Positive = 2.0    # turn done within this of its end heading
    karel_settle_s: NonNegative = 0.2           # wheels at zero this long before the end-of-segment check
    karel_gaze: bool = True                  # while the humanoid's segment runs and Karel stands, Karel turns in
                                             # place to keep the humanoid near the camera's axis [ours]
    karel_gaze_start_deg: Positive = 25.0    # ... once its bearing is beyond this
    karel_gaze_stop_deg: Positive = 10.0     # ... until it is within this
    karel_gaze_rate_radps: Positive = 0.3    # ... at most this fast
    karel_gaze_max_deg: Positive = 12.0      # ... Karel's heading at most this off its planned one
    karel_gaze_marker_deg: Positive = 35.0   # ... and the marker angle ψ never turned past this
    karel_gaze_balance: bool = False         # turn toward the heading that leaves bearing and ψ equally far
                                             # inside their limits, instead of centring the bearing (motion.py)
    karel_gaze_min_distance_m: Positive = 0.25   # ... never turning the camera closer than this to the humanoid
    # drift and re-planning
    drift_pos_m: Positive = 0.05             # either robot this far from the plan -> replan (< the planner margin)
    drift_heading_deg: Positive = 15.0       # either robot's heading this far off -> replan
    check_drift_continuously: bool = True  # also check while moving (else only between segments)
    karel_follows: bool = False            # drive Karel's run with the humanoid's before it where the plan allows
                                            # (its `concurrent` steps), Karel's progress never ahead of the humanoid's;
                                            # off: one robot at a time, Karel gazing while the humanoid moves (§4)
    marker_timeout_s: Positive = 2.0         # marker unseen this long while running -> replan
    max_replans: NonNegativeInt = 20                 # more re-plans than this in a row without progress -> failed
    progress_frac: Annotated[float, Range(ge=0, lt=1)] = 0.02           # progress: a plan whose cost is this fraction below the best so far
    max_recoveries: NonNegativeInt = 5               # start refused by the planner: Karel moves to see the humanoid, this often
    recovery_distance_m: Positive = 0.40     # ... to this camera–marker distance (the thesis's band is 0.2-0.6 m)
    recovery_distance_tol_m: Positive = 0.20  # ... when it is more than this off it, i.e. outside the thesis's band
                                           # (else Karel only turns: a drive of a start refused for another reason
                                           # may hit the border)
    # goal (the final humanoid pose of the plan)
    goal_pos_m: Positive = 0.05
    goal_heading_deg: Positive = 15.0

    def validate(self) -> None:
        if self.min_gap_s >= self.ir_stale_s:
            raise ValueError(f"min_gap_s ({self.min_gap_s}) must be below ir_stale_s ({self.ir_stale_s})")
        if 1.0 / self.rate_hz > self.ir_stale_s / 2:
            raise ValueError(f"rate_hz {self.rate_hz} is too slow to repeat IR commands within "
                             f"ir_stale_s {self.ir_stale_s} (need at least two updates per period)")
        if self.humanoid_settle_s < self.min_gap_s:
            raise ValueError(f"humanoid_settle_s ({self.humanoid_settle_s}) must be >= min_gap_s "
                             f"({self.min_gap_s}) so the next code may follow the settle")
        if self.karel_min_speed_mps > self.karel_speed_mps:
            raise ValueError("karel_min_speed_mps must not exceed karel_speed_mps")
        if self.karel_min_turn_rate_radps > self.karel_turn_rate_radps:
            raise ValueError("karel_min_turn_rate_radps must not exceed karel_turn_rate_radps")
        if self.drift_heading_deg >= 180 or self.goal_heading_deg >= 180 or self.align_tol_deg >= 90:
            raise ValueError("heading tolerances must be below 180° (align_tol_deg below 90°)")
        if self.karel_gaze_stop_deg >= self.karel_gaze_start_deg:
            raise ValueError("karel_gaze_stop_deg must be below karel_gaze_start_deg")
        if self.karel_gaze_max_deg >= self.drift_heading_deg:
            raise ValueError("karel_gaze_max_deg must be below drift_heading_deg, or turning Karel to keep the "
                             "humanoid in view would itself count as drift")
        if self.align_aim_max_deg >= self.drift_heading_deg:
            raise ValueError("align_aim_max_deg must be below drift_heading_deg, or aiming a walk back onto its "
                             "line would itself count as drift")
        if self.karel_max_correction_deg >= self.drift_heading_deg:
            raise ValueError("karel_max_correction_deg must be below drift_heading_deg, or steering back onto "
                             "a leg would itself count as drift")

    def replace(self, **changes) -> ExecutorConfig:
        """A validated copy with some fields changed."""
        known = {f.name for f in fields(self)}
        unknown = set(changes) - known
        if unknown:
            raise ValueError(f"unknown executor config fields: {sorted(unknown)}")
        try:
            return checked(ExecutorConfig(**{**{f.name: getattr(self, f.name) for f in fields(self)}, **changes}))
        except ConfigError as exc:
            raise ValueError(str(exc)) from None




@dataclass(frozen=True)
class ExecutorServiceConfig:
    """The executor process (``[services.executor]``); the controller under ``control``."""
    scenario: str = ""                    # goal and map; "" = [run] scenario
    plan_timeout_s: Positive = 15.0          # wait for the planner's answer
    status_hz: Positive = 2.0
    control: ExecutorConfig = field(default_factory=ExecutorConfig)



CONFIG = ExecutorServiceConfig
