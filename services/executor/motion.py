"""Per-segment controllers of the executor (pure): where a robot is along its segment.

- :class:`Line` and :class:`Turn`: progress along a straight leg (projection on
  the planned start → end line) and along a turn (heading change accumulated
  cycle by cycle from wrapped differences, so turns beyond 180° work).
- :func:`align_target`: the turn before a walk, aiming it at its segment's end.
- :func:`gaze_rate`: Karel's turn in place that keeps a walking humanoid in view.
- :class:`HumanoidMotion`: one IR command held until the estimate shows it
  done (remaining ≤ speed × (stop lead + the estimate's age)) or its time limit
  ``time_margin · amount / nominal speed + time_extra_s`` passes.
- :class:`KarelLeg`: P control of Karel toward a segment's end, clamped
  speeds; straight legs steer back onto the line (a lateral term), turns in
  place use a heading term.

See docs/executor.md.
"""

from __future__ import annotations

import math

from services.executor.config import ExecutorConfig
from services.executor.segments import Pose, Segment
from shared.geometry import wrap_scalar
from shared.ir_codes import IrCommand
from shared.models import Models


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def brake_speed(err: float, decel: float, lo: float, hi: float) -> float:
    """Signed speed toward err = 0 that can still stop there at ``decel``: √(2·decel·|err|), clamped to [lo, hi]."""
    return math.copysign(clamp(math.sqrt(2.0 * decel * abs(err)), lo, hi), err)


class Line:
    """A straight leg from a to b (positions), with its unit direction u and length."""

    def __init__(self, a: Pose, b: Pose, heading_if_zero: float):
        self.ax, self.ay = a[0], a[1]
        dx, dy = b[0] - a[0], b[1] - a[1]
        self.length = math.hypot(dx, dy)
        if self.length > 1e-9:
            self.ux, self.uy = dx / self.length, dy / self.length
        else:
            self.ux, self.uy = math.cos(heading_if_zero), math.sin(heading_if_zero)

    def along(self, p: Pose) -> float:
        return (p[0] - self.ax) * self.ux + (p[1] - self.ay) * self.uy

    def lateral(self, p: Pose) -> float:
        """Signed distance left of the line."""
        return self.ux * (p[1] - self.ay) - self.uy * (p[0] - self.ax)

    def distance(self, p: Pose) -> float:
        """Distance to the nearest point of the segment [a, b]."""
        t = clamp(self.along(p), 0.0, self.length)
        return math.hypot(p[0] - self.ax - t * self.ux, p[1] - self.ay - t * self.uy)


def align_target(line: Line, heading: float, backward: bool, pose: Pose, cfg: ExecutorConfig,
                 turn_rate: float) -> float | None:
    """The heading to turn to before a walk along ``line`` (planned ``heading``), or None to walk on as the
    toy stands at ``pose``.

    An align when the heading is more than ``align_tol_deg`` off the walk's, or when walking on would end
    more than ``align_lateral_m`` off the line and the turn makes that less: the turn can be no shorter
    than the IR's gap lets it (``turn_rate · min_gap_s``), so a smaller correction would overshoot. The
    target points the walk at the segment's end (the lateral error at the start made good by the end),
    at most ``align_aim_max_deg`` off the planned heading.
    """
    rest = max(line.length - line.along(pose), 0.0)
    back = math.pi if backward else 0.0
    direction = math.atan2(line.uy, line.ux)
    lateral = line.lateral(pose)

    def end_lateral(theta: float) -> float:          # where walking at heading theta ends, off the line
        return lateral + rest * math.sin(wrap_scalar(theta + back - direction))

    target = heading
    if rest > 1e-3:                                  # toward the end, at most align_aim_max_deg off the plan's
        cap = math.radians(cfg.align_aim_max_deg)
        target = wrap_scalar(heading + clamp(wrap_scalar(direction + math.atan2(-lateral, rest) - back - heading),
                                             -cap, cap))
    if abs(wrap_scalar(heading - pose[2])) > math.radians(cfg.align_tol_deg):
        return target
    need = wrap_scalar(target - pose[2])
    done = pose[2] + math.copysign(max(abs(need), turn_rate * cfg.min_gap_s), need)
    if abs(end_lateral(pose[2])) > cfg.align_lateral_m and abs(end_lateral(done)) < abs(end_lateral(pose[2])):
        return target
    return None


def gaze_rate(h: Pose, k: Pose, planned_heading: float, gazing: bool, cfg: ExecutorConfig, camera_offset_m: float
              ) -> tuple[bool, float]:
    """(gazing, Karel's turn rate rad/s) while the humanoid's segment runs and the plan has Karel stand.

    The humanoid walks open-loop and drifts to the side of the camera's axis: once its bearing from the
    camera is beyond ``karel_gaze_start_deg`` Karel turns toward it (``karel_gaze_rate_radps`` at most)
    until it is within ``karel_gaze_stop_deg``, its heading never more than ``karel_gaze_max_deg`` off
    ``planned_heading`` (inside the drift tolerance: the plan still holds) and the marker's angle
    ψ = θ_H − θ_R never turned past ``karel_gaze_marker_deg``. ``gazing``: the hysteresis state.

    With ``karel_gaze_balance`` the two limits are kept alike: a turn of Karel by δ moves both the bearing
    β and ψ by −δ, so the turn that leaves the worse of them least is δ* = (β + ψ)/2, which leaves each
    |β − ψ|/2 (Karel then faces midway between the line of sight and the humanoid's heading). Karel turns
    toward it once the worse of |β|, |ψ| is beyond ``karel_gaze_start_deg``, until it is within
    ``karel_gaze_stop_deg`` or δ* within ``karel_heading_tol_deg``; ψ needs no guard of its own. The
    camera sits ahead of Karel's centre, so turning toward the humanoid brings it closer: the turn stops
    rather than take the camera nearer than ``karel_gaze_min_distance_m`` (the distance band's lower end
    is near at the thesis's starts).
    """
    cx, cy = k[0] + camera_offset_m * math.cos(k[2]), k[1] + camera_offset_m * math.sin(k[2])
    bearing = wrap_scalar(math.atan2(h[1] - cy, h[0] - cx) - k[2])       # left of the axis > 0
    psi = wrap_scalar(h[2] - k[2])
    balance = cfg.karel_gaze_balance
    worst, turn = (max(abs(bearing), abs(psi)), 0.5 * (bearing + psi)) if balance else (abs(bearing), bearing)
    if worst > math.radians(cfg.karel_gaze_start_deg):
        gazing = True
    elif worst < math.radians(cfg.karel_gaze_stop_deg) or (balance and
                                                           abs(turn) < math.radians(cfg.karel_heading_tol_deg)):
        gazing = False
    if not gazing:
        return False, 0.0
    w = clamp(cfg.karel_kp_heading_per_s * turn, -cfg.karel_gaze_rate_radps, cfg.karel_gaze_rate_radps)
    after = k[2] + w / cfg.rate_hz
    too_far = abs(wrap_scalar(after - planned_heading)) > math.radians(cfg.karel_gaze_max_deg)
    psi_after = abs(wrap_scalar(h[2] - after))
    if too_far or (not balance and psi_after > math.radians(cfg.karel_gaze_marker_deg) and psi_after > abs(psi)):
        return True, 0.0
    if balance:
        near = math.hypot(h[0] - cx, h[1] - cy)
        near_after = math.hypot(h[0] - k[0] - camera_offset_m * math.cos(after),
                                h[1] - k[1] - camera_offset_m * math.sin(after))
        if near_after < cfg.karel_gaze_min_distance_m and near_after < near:
            return True, 0.0
    return True, w


class Turn:
    """Heading change toward an absolute target, tracked cumulatively (turns beyond 180° work)."""

    def __init__(self, target: float, nominal: float, start_heading: float):
        self.needed = nominal + wrap_scalar(target - start_heading - nominal)
        self.sign = 1.0 if self.needed >= 0 else -1.0
        self.turned = 0.0
        self._prev = start_heading

    def track(self, heading: float) -> None:
        self.turned += wrap_scalar(heading - self._prev)
        self._prev = heading

    @property
    def remaining(self) -> float:
        return abs(self.needed) - self.sign * self.turned

    @property
    def error(self) -> float:
        return self.needed - self.turned

    @property
    def progress(self) -> float:
        return 1.0 if abs(self.needed) < 1e-9 else clamp(self.sign * self.turned / abs(self.needed), 0.0, 1.0)


class HumanoidMotion:
    """One IR command held until the estimate shows it done (or its time limit passes)."""

    def __init__(self, kind: str, cfg: ExecutorConfig, models: Models, pose: Pose, *,
                 line: Line | None = None, command: IrCommand | None = None,
                 target: float = 0.0, nominal: float = 0.0):
        h = models.humanoid
        self.kind = kind                      # "walk" | "turn" | "align"
        self.line, self.turn = line, None
        if kind == "walk":
            self.command = command
            size, rate = line.length, h.walk_speed_mps
        else:
            self.turn = Turn(target, nominal, pose[2])
            self.command = IrCommand.TURN_LEFT if self.turn.needed > 0 else IrCommand.TURN_RIGHT
            size, rate = abs(self.turn.needed), h.turn_rate_radps
        self.rate, self.stop_lead_s = rate, cfg.humanoid_stop_lead_s
        self.lead = rate * cfg.humanoid_stop_lead_s
        self.time_limit_s = cfg.time_margin * size / rate + cfg.time_extra_s
        self.active_since: float | None = None
        self.timed_out = False

    def set_pose_age(self, age_s: float) -> None:
        """Stop earlier by what the toy moves while its estimate is ``age_s`` old: lead = rate·(stop lead + age)."""
        self.lead = self.rate * (self.stop_lead_s + max(0.0, age_s))

    def track(self, pose: Pose) -> None:
        if self.turn is not None:
            self.turn.track(pose[2])

    def remaining(self, pose: Pose) -> float:
        if self.turn is not None:
            return self.turn.remaining
        return self.line.length - self.line.along(pose)

    def progress(self, pose: Pose) -> float:
        if self.turn is not None:
            return self.turn.progress
        return 1.0 if self.line.length < 1e-9 else clamp(self.line.along(pose) / self.line.length, 0.0, 1.0)


class KarelLeg:
    """P control of Karel toward a segment's end: a straight leg or a turn in place."""

    def __init__(self, seg: Segment, cfg: ExecutorConfig, models: Models, pose: Pose):
        self.cfg, self.model = cfg, models.karel
        self.turn: Turn | None = None
        self.line: Line | None = None
        if seg.is_turn:
            self.turn = Turn(seg.end_karel[2], seg.amount, pose[2])
            self.time_limit_s = (cfg.time_margin * (abs(self.turn.needed) / cfg.karel_turn_rate_radps
                                                    + cfg.karel_turn_rate_radps / cfg.karel_turn_decel_radps2)
                                 + cfg.time_extra_s)
        else:
            self.direction = -1.0 if seg.move == "backward" else 1.0
            self.line = Line(seg.start_karel, seg.end_karel, wrap_scalar(
                seg.start_karel[2] + (math.pi if self.direction < 0 else 0.0)))
            self.heading_ref = math.atan2(self.line.uy, self.line.ux) + (math.pi if self.direction < 0 else 0.0)
            self.time_limit_s = (cfg.time_margin * (self.line.length / cfg.karel_speed_mps
                                                    + cfg.karel_speed_mps / cfg.karel_decel_mps2) + cfg.time_extra_s)
        self.started: float | None = None
        self._speed = 0.0              # the last commanded speed along the leg (m/s, or rad/s for a turn)

    def control(self, now: float, pose: Pose, cap: float = 1.0) -> tuple[float, float, bool]:
        """(v m/s, w rad/s, finished) for this cycle.

        ``cap`` < 1: go no further than that fraction of the leg for now (Karel
        following the humanoid): hold there, unfinished, until the cap grows.
        """
        c = self.cfg
        if self.started is None:
            self.started = now
        held = cap < 1.0
        if self.turn is not None:
            self.turn.track(pose[2])
            err = self.turn.error - (1.0 - cap) * self.turn.needed
            w = self._brake(err, math.radians(c.karel_heading_tol_deg), held, c.karel_turn_decel_radps2,
                            c.karel_min_turn_rate_radps, c.karel_turn_rate_radps)
            return 0.0, w or 0.0, w is None
        remaining = cap * self.line.length - self.line.along(pose)
        v_line = self._brake(remaining, c.karel_pos_tol_m, held, c.karel_decel_mps2, c.karel_min_speed_mps,
                             c.karel_speed_mps)
        if v_line is None:
            return 0.0, 0.0, True
        if v_line == 0.0:
            return 0.0, 0.0, False
        lateral = self.line.lateral(pose)
        correction = min(math.atan(c.karel_k_lateral_per_m * abs(lateral)), math.radians(c.karel_max_correction_deg))
        desired = self.heading_ref - math.copysign(correction, v_line * lateral)
        herr = wrap_scalar(desired - pose[2])
        w = clamp(c.karel_kp_heading_per_s * herr, -c.karel_turn_rate_radps, c.karel_turn_rate_radps)
        return self.direction * v_line * max(0.0, math.cos(herr)), w, False

    def _brake(self, err: float, tol: float, held: bool, decel: float, lo: float, hi: float) -> float | None:
        """The signed speed along the leg for a remainder ``err``: None when the leg is done (within ``tol``),
        0 when Karel may coast there (its wheels' lag, ``karel_stop_lead_s``, covers the rest) or is held
        at its cap, else :func:`brake_speed` on the remainder left after that lag."""
        if held and err * (1.0 if self.turn is None else self.turn.sign) <= tol:
            self._speed = 0.0
            return 0.0
        if abs(err) <= tol:
            self._speed = 0.0
            return None
        ahead = err - self._speed * self.cfg.karel_stop_lead_s
        self._speed = 0.0 if ahead * err <= 0 else brake_speed(ahead, decel, lo, hi)
        return self._speed

    def progress(self, pose: Pose) -> float:
        if self.turn is not None:
            return self.turn.progress
        return 1.0 if self.line.length < 1e-9 else clamp(self.line.along(pose) / self.line.length, 0.0, 1.0)
