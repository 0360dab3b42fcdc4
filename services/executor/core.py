"""The plan executor: a pure state machine fed at a fixed rate (docs/executor.md).

``Executor.update(now_s, humanoid_est, karel_est, marker_visible)`` is called
at ``rate_hz`` with both robots' estimated poses ``(x m, y m, theta rad)`` and
returns :class:`Commands`: the humanoid's IR command name (repeated every
cycle while a plan is loaded, so the IR driver's staleness stop never fires),
Karel's wheel speeds ``(right, left)`` in rad/s, a status dict and, once per
re-planning episode, a :class:`ReplanRequest`. No bus, no clock: time comes in
as ``now_s``.

States: ``idle`` (no plan) → ``running`` → ``done`` | ``replanning`` (stopped,
waiting for ``load``) | ``failed``. While one robot moves the other is held
(humanoid: ``stop``; Karel: zero wheel speeds), except where the plan lets Karel
follow: a Karel segment marked ``follows`` runs with the humanoid segment before
it, Karel's progress along its own never ahead of the humanoid's
(``karel_follows``; docs/executor.md).
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from typing import Any

from services.executor.config import ExecutorConfig
from services.executor.motion import HumanoidMotion, KarelLeg, Line, align_target, clamp, gaze_rate
from services.executor.progress import mission_left, nominal_s
from services.executor.recovery import recovery_steps
from services.executor.segments import (
    Pose,
    Segment,
    build_segments,
    infer_start,
    pose_from_plan,
    pose_to_plan,
    read_steps,
)
from shared.config import checked
from shared.geometry import wrap_scalar
from shared.ir_codes import IrCommand
from shared.messages import EXECUTOR_STATES
from shared.models import Models

log = logging.getLogger(__name__)

STATES = EXECUTOR_STATES
#: plan ``status`` values that mean "a path was found"; a plan without ``status`` is accepted too
OK_PLAN_STATUSES = frozenset({"ok", "found", "success", "solved", "reached", "goal"})
STOP = IrCommand.STOP


@dataclass(frozen=True)
class ReplanRequest:
    """Why and from where to plan again; poses are estimates with both robots stopped."""
    reason: str          # "drift" | "marker_lost" | "goal_missed" | "recovered" | "bridge_end" | "plan_timeout"
    detail: str
    humanoid: Pose       # (x m, y m, theta rad)
    karel: Pose
    time_s: float

    def start_poses(self) -> dict[str, list[float]]:
        """The poses as plan JSON ``[x m, y m, theta deg]`` (a planner request's start)."""
        return {"humanoid": pose_to_plan(self.humanoid), "karel": pose_to_plan(self.karel)}


@dataclass(frozen=True)
class Commands:
    ir: str | None                 # IR command name to (re)send; None only when idle (no plan ever loaded)
    wheels: tuple[float, float]    # Karel's (right, left) wheel speeds, rad/s
    status: dict[str, Any]
    replan: ReplanRequest | None = None   # set on the one update that asks for a new plan


class Executor:
    """Executes a plan segment by segment; see the module docstring and docs/executor.md."""

    def __init__(self, config: ExecutorConfig | None = None, models: Models | None = None):
        self.cfg = config or ExecutorConfig()
        checked(self.cfg)
        self.models = models or Models()
        checked(self.models.humanoid, "model.humanoid")   # their declared ranges: a Models built in code
        checked(self.models.karel, "model.karel")
        self._ir: IrCommand | None = None        # IR command being output
        self._ir_since: float | None = None      # when it last changed
        self.replans = 0
        self.stalled = 0                         # re-plans since the plan's cost last fell (see max_replans)
        self._best_cost: float | None = None
        self.recoveries = 0
        self._hum_age = 0.0
        self._clear()
        self.state = "idle"

    # -- plan ---------------------------------------------------------------------------

    def _clear(self) -> None:
        self.state, self.reason, self.detail = "idle", "", ""
        self.plan: dict[str, Any] | None = None
        self.segments: list[Segment] | None = None
        self._nominal_s: list[float] = []     # each segment's duration under the command model
        self.index = 0
        self._steps: list[dict] = []
        self._start: tuple[Pose, Pose] | None = None
        self._motions: list[HumanoidMotion] | None = None
        self._chained = False         # the last segment's turn runs on into this segment's walk (no align)
        self._leg: KarelLeg | None = None
        self._phase = ""
        self._phase_since = 0.0
        self._marker_seen: float | None = None
        self.pending_replan: ReplanRequest | None = None
        self._request_sent = False
        self._drift = (0.0, 0.0)
        self._seg_progress = 0.0
        self._recovering = False
        self._reset_pair()
        self._gazing = False          # Karel is turning in place to keep the walking humanoid in view
        self._bridge = False          # the plan ends short of its goal (the planner's bridge): re-plan there
        self._beyond_m = 0.0          # then: the straight line from the plan's end to the goal

    def _reset_pair(self) -> None:
        self._h_done, self._h_done_at = False, 0.0     # the humanoid's part of a pair is over (and when)
        self._kphase, self._kphase_since = "", 0.0      # Karel's part: "go" | "settle" | "done"
        self._k_progress = 0.0

    def reset(self) -> None:
        """Forget the plan and the re-plan count (a new mission); the IR timing is kept."""
        self._clear()
        self.replans = self.recoveries = self.stalled = 0
        self._best_cost = None

    def load(self, plan: dict[str, Any] | str, humanoid_start: Pose | None = None,
             karel_start: Pose | None = None) -> None:
        """Execute ``plan`` (planner JSON, a dict or its text) from now on.

        The start poses of the first segment are, in order of preference, the
        plan's ``start`` entry (``{"humanoid": [x, y, deg], "karel": [...]}``), the
        arguments (radians), or the estimates of the first ``update``. A plan
        whose ``status`` is not a success puts the executor in ``failed``; a
        malformed plan raises ``ValueError`` (state ``failed`` too). The re-plan
        count is kept (see :meth:`reset`).
        """
        was = self.state
        replans = self.replans
        self._clear()
        self.replans = replans
        try:
            if isinstance(plan, str):
                plan = json.loads(plan)
            if not isinstance(plan, dict):
                raise ValueError(f"a plan is a JSON object, got {type(plan).__name__}")
            steps = plan.get("steps") or []
            read_steps(steps)   # raises ValueError on a malformed step
            start = plan.get("start")
            if start:
                self._start = (pose_from_plan(start["humanoid"]), pose_from_plan(start["karel"]))
            elif humanoid_start is not None and karel_start is not None:
                self._start = (tuple(map(float, humanoid_start)), tuple(map(float, karel_start)))
        except (ValueError, KeyError, TypeError) as exc:
            self._set_final("failed", "bad_plan", str(exc))
            raise ValueError(f"cannot execute plan: {exc}") from None
        self.plan, self._steps = plan, list(steps)
        status = plan.get("status")
        if status is not None and str(status).lower() not in OK_PLAN_STATUSES:
            if str(status).lower() == "invalid request" and self._start is not None and self._recover(*self._start):
                return
            if plan.get("exhausted") is True and self.stalled < self.cfg.max_replans:
                self._ask_again(f"the planner's budget ran out: {plan.get('reason', '')}")
                return
            self._set_final("failed", "plan_failed", f"planner status {status!r}")
            return
        self.state = "running"
        goal = (plan.get("goal") or {}).get("humanoid")
        if goal is not None and steps:
            end = pose_from_plan(steps[-1]["humanoid"])
            beyond = math.hypot(end[0] - float(goal[0]), end[1] - float(goal[1]))
            self._bridge = beyond > self.cfg.goal_pos_m
            self._beyond_m = beyond if self._bridge else 0.0
        self._note_progress(plan.get("cost"))
        log.info("executor: plan loaded (%d steps, was %s, %d re-plans so far)", len(steps), was, self.replans)
        if self._start is not None:
            self._build(*self._start)

    def _ask_again(self, detail: str) -> None:
        """Re-plan at once from where the team stands (it is stopped already), as one re-plan without progress."""
        log.warning("executor: asking again: %s", detail)
        self.state, self.reason, self.detail = "replanning", "plan_timeout", detail
        self._phase, self._phase_since = "stopping", -math.inf
        self._request_sent = False

    def _note_progress(self, cost) -> None:
        """A plan whose cost is ``progress_frac`` below the best so far is progress: the stall count restarts."""
        try:
            cost = float(cost)
        except (TypeError, ValueError):
            return
        if self._best_cost is None or cost < (1.0 - self.cfg.progress_frac) * self._best_cost:
            self._best_cost, self.stalled = cost, 0

    def _recover(self, h: Pose, k: Pose) -> bool:
        """Run Karel's recovery moves (recovery.py), then re-plan; False if none helps or none is left.

        At the recovery plan's end the executor re-plans (reason "recovered").
        At most ``max_recoveries`` per mission.
        """
        if self.recoveries >= self.cfg.max_recoveries:
            return False
        steps = recovery_steps(h, k, self.cfg, self.models.camera.offset_m)
        if not steps:
            return False
        self.recoveries += 1
        self._steps, self._recovering = steps, True
        self.plan = {"status": "ok", "steps": self._steps, "recovery": True}
        self.state = "running"
        log.warning("executor: the planner refused the start; recovery %d: Karel %s to see the humanoid",
                    self.recoveries, ", ".join(st["action"][6:] for st in steps))
        self._build(h, k)
        return True

    def _build(self, h0: Pose, k0: Pose) -> None:
        together = ((self.plan or {}).get("concurrent") or ()) if self.cfg.karel_follows else ()
        self.segments = build_segments(self._steps, h0, k0, together)
        self._nominal_s = [self._nominal(seg) for seg in self.segments]
        log.info("executor: %d steps in %d segments", len(self._steps), len(self.segments))

    def _nominal(self, seg: Segment) -> float:
        h, c = self.models.humanoid, self.cfg
        return nominal_s(seg, h.walk_speed_mps, h.turn_rate_radps, c.karel_speed_mps, c.karel_turn_rate_radps)

    def _remaining(self) -> tuple[float, float] | None:
        """(walk left m, nominal time left s) to the goal (services.executor.progress), None before a plan."""
        if self.state == "done":
            return 0.0, 0.0
        if not self.segments or self.index >= len(self.segments):
            return None
        done = {self.index: self._seg_progress}
        if self._partner() is not None:
            done[self.index + 1] = self._k_progress
        return mission_left(self.segments, self._nominal_s, self.index, done, self._beyond_m,
                            self.models.humanoid.walk_speed_mps)

    def _set_final(self, state: str, reason: str, detail: str) -> None:
        self.state, self.reason, self.detail = state, reason, detail
        (log.info if state == "done" else log.error)("executor: %s (%s: %s)", state, reason, detail)

    # -- the cycle ----------------------------------------------------------------------

    def update(self, now_s: float, humanoid_est: Pose, karel_est: Pose, marker_visible: bool,
               humanoid_age_s: float = 0.0) -> Commands:
        """One control cycle; call at ``rate_hz`` with the latest estimates (radians).

        ``humanoid_age_s``: how old the humanoid's estimate is (now minus its
        stamp: the camera's latency and the vision time); a walk or turn stops
        that much earlier, since the toy moved on meanwhile.
        """
        now = float(now_s)
        self._hum_age = float(humanoid_age_s)
        h = tuple(float(v) for v in humanoid_est)
        k = tuple(float(v) for v in karel_est)
        if marker_visible or self._marker_seen is None:
            self._marker_seen = now
        wheels = (0.0, 0.0)
        request = None
        if self.state == "running":
            wheels = self._run(now, h, k)
        if self.state == "replanning":
            wheels = (0.0, 0.0)
            request = self._wait_for_plan(now, h, k)
        elif self.state in ("done", "failed"):
            self._want(now, STOP)
        return Commands(None if self._ir is None else str(self._ir), wheels, self.status(now), request)

    def _run(self, now: float, h: Pose, k: Pose) -> tuple[float, float]:
        if self.segments is None:
            self._build(*infer_start(self._steps, h, k))
        if not self.segments:
            self._want(now, STOP)
            self._set_final("done", "empty_plan", "nothing to do")
            return (0.0, 0.0)
        if now - self._marker_seen > self.cfg.marker_timeout_s:
            self._trigger(now, "marker_lost", f"marker unseen for {now - self._marker_seen:.2f} s")
            return (0.0, 0.0)
        for _ in range(2):               # a segment that ends starts the next in the same cycle
            index = self.index
            seg, partner = self.segments[index], self._partner()
            if partner is not None:
                wheels = self._run_pair(now, seg, partner, h, k)
            elif seg.robot == "humanoid":
                self._run_humanoid(now, seg, h, k)
                wheels = self._gaze(seg, h, k)
            else:
                wheels = self._run_karel(now, seg, h, k)
            if self.state != "running" or self.index == index:
                break
        if self.state == "running" and self.cfg.check_drift_continuously and self._phase:
            self._check_drift(now, self.segments[self.index], h, k, moving=True, partner=self._partner())
        return wheels if self.state == "running" else (0.0, 0.0)

    def _partner(self) -> Segment | None:
        """The Karel segment driven together with the current (humanoid) one, if the plan lets it follow."""
        segs, i = self.segments, self.index
        if segs and i + 1 < len(segs) and segs[i + 1].follows and segs[i].robot == "humanoid":
            return segs[i + 1]
        return None

    def _want(self, now: float, cmd: IrCommand) -> bool:
        """Ask for an IR command; True once it is the one output (the minimum gap allowing)."""
        if self._ir == cmd:
            return True
        if self._ir_since is not None and now - self._ir_since < self.cfg.min_gap_s - 1e-9:
            return False
        log.debug("executor: IR %s -> %s at %.3f s", self._ir, cmd, now)
        self._ir, self._ir_since = cmd, now
        return True

    # -- humanoid segments ------------------------------------------------------------------

    def _humanoid_motions(self, seg: Segment, h: Pose) -> list[HumanoidMotion]:
        c, m = self.cfg, self.models
        if seg.is_turn:
            return [HumanoidMotion("turn", c, m, h, target=seg.end_humanoid[2], nominal=seg.amount)]
        heading = seg.start_humanoid[2]          # the plan's steps go along the planned heading
        line = Line(seg.start_humanoid, seg.end_humanoid, heading)
        walk = HumanoidMotion("walk", c, m, h, line=line, command=IrCommand(seg.move))
        chained, self._chained = self._chained, False      # the turn before still fades into this heading
        if chained:
            return [walk]
        target = align_target(line, heading, seg.move == "backward", h, c, m.humanoid.turn_rate_radps)
        if target is not None:
            return [HumanoidMotion("align", c, m, h, target=target, nominal=wrap_scalar(target - h[2])), walk]
        return [walk]

    def _run_humanoid(self, now: float, seg: Segment, h: Pose, k: Pose) -> None:
        if self._motions is None:
            self._motions = self._humanoid_motions(seg, h)
            self._phase, self._phase_since = "go", now
            log.info("executor: segment %d/%d humanoid %s %.3f %s (%s)", self.index + 1, len(self.segments),
                     seg.move, seg.amount if not seg.is_turn else math.degrees(seg.amount),
                     "°" if seg.is_turn else "m", "+".join(mo.kind for mo in self._motions))
        mo = self._motions[0]
        mo.set_pose_age(self._hum_age)
        mo.track(h)
        self._seg_progress = mo.progress(h) if mo.kind != "align" else 0.0
        if self._phase == "go":
            if mo.active_since is None:
                if mo.remaining(h) <= mo.lead:
                    self._phase, self._phase_since = "stop", now      # nothing to do: no code sent
                elif self._want(now, mo.command):
                    mo.active_since = now
            elif mo.remaining(h) <= mo.lead or now - mo.active_since > mo.time_limit_s:
                if mo.remaining(h) > mo.lead:
                    mo.timed_out = True
                    log.warning("executor: humanoid %s timed out after %.2f s, %.3f short", mo.kind,
                                now - mo.active_since, mo.remaining(h))
                self._phase, self._phase_since = "stop", now
                if not mo.timed_out and self._walk_follows(mo, now):
                    self._motions.pop(0)                 # the walk's code replaces the turn's: no stop between
                    if self._motions:
                        self._phase, self._phase_since = "go", now
                    else:
                        self._chained = True
                        self._end_segment(now, h, k)
                    return
        if self._phase == "stop":
            # settle from the moment stop went out (at once when no code was sent for this motion), and
            # judge on an estimate taken after that: its stamp (now - age) settle_s after the stop
            if self._want(now, STOP) and now - self._hum_age - self._ir_since >= self.cfg.humanoid_settle_s:
                self._motions.pop(0)
                if self._motions:
                    self._phase, self._phase_since = "go", now
                elif self._partner() is not None:
                    self._h_done, self._h_done_at, self._phase = True, now, "done"   # Karel may finish its run
                else:
                    self._end_segment(now, h, k)

    def _walk_follows(self, mo: HumanoidMotion, now: float) -> bool:
        """A walk follows the turn ``mo`` at once (``humanoid_chain_turns``): next in this segment, or as the
        next segment (the humanoid's, no Karel run with this one), the IR gap allowing the switch now."""
        if not self.cfg.humanoid_chain_turns or mo.kind == "walk" or self._ir_since is None \
                or now - self._ir_since < self.cfg.min_gap_s - 1e-9:
            return False
        if len(self._motions) > 1:
            return True
        segs, i = self.segments, self.index
        return self._partner() is None and i + 1 < len(segs) and segs[i + 1].robot == "humanoid" \
            and not segs[i + 1].is_turn

    def _gaze(self, seg: Segment, h: Pose, k: Pose) -> tuple[float, float]:
        """Karel's wheels while the humanoid's segment runs and Karel stands: zero, or a turn in place that
        keeps the humanoid in view (``karel_gaze``, :func:`~services.executor.motion.gaze_rate`)."""
        if not self.cfg.karel_gaze:
            return (0.0, 0.0)
        self._gazing, w = gaze_rate(h, k, seg.end_karel[2], self._gazing, self.cfg, self.models.camera.offset_m)
        return self.models.karel.wheel_speeds(0.0, w) if w else (0.0, 0.0)

    # -- Karel segments ---------------------------------------------------------------------

    def _run_karel(self, now: float, seg: Segment, h: Pose, k: Pose) -> tuple[float, float]:
        self._want(now, STOP)
        if self._leg is None:
            self._leg = KarelLeg(seg, self.cfg, self.models, k)
            self._phase, self._phase_since = "go", now
            log.info("executor: segment %d/%d karel %s %.3f %s", self.index + 1, len(self.segments), seg.move,
                     math.degrees(seg.amount) if seg.is_turn else seg.amount, "°" if seg.is_turn else "m")
        if self._ir != STOP:
            return (0.0, 0.0)          # the humanoid is not yet commanded still
        if self._phase == "go":
            v, w, finished = self._leg.control(now, k)
            self._seg_progress = self._leg.progress(k)
            if not finished and now - self._leg.started > self._leg.time_limit_s:
                log.warning("executor: karel %s timed out after %.2f s", seg.move, now - self._leg.started)
                finished = True
            if not finished:
                return self.models.karel.wheel_speeds(v, w)
            self._phase, self._phase_since = "settle", now
            if self._next_is_karel():
                self._phase_since = -math.inf            # Karel's next leg follows on: no settle between them
        if now - self._phase_since >= self.cfg.karel_settle_s:
            self._end_segment(now, h, k)
        return (0.0, 0.0)

    def _next_is_karel(self) -> bool:
        """The segment after the current (Karel's) one is Karel's too: no settle is needed before it."""
        segs, i = self.segments, self.index
        return i + 1 < len(segs) and segs[i + 1].robot == "karel"

    # -- both at once: Karel following the humanoid -------------------------------------------

    def _run_pair(self, now: float, hseg: Segment, kseg: Segment, h: Pose, k: Pose) -> tuple[float, float]:
        """The humanoid's segment and Karel's next one at once; Karel goes no further along its run than the
        humanoid has gone along its own (the planner checked every such configuration, overlap.py)."""
        if not self._h_done:
            self._run_humanoid(now, hseg, h, k)
            if self.state != "running":
                return (0.0, 0.0)
        # Karel's cap: the humanoid's progress; all of its run once the humanoid's last motion is stopping
        # at its end (it coasts the stop lead there meanwhile)
        stopping = self._phase == "stop" and self._motions is not None and len(self._motions) == 1
        cap = 1.0 if self._h_done or stopping else self._seg_progress
        if self._leg is None:
            self._leg = KarelLeg(kseg, self.cfg, self.models, k)
            self._kphase, self._kphase_since = "go", now
            log.info("executor: segment %d/%d karel %s %.3f %s, following the humanoid", self.index + 2,
                     len(self.segments), kseg.move, math.degrees(kseg.amount) if kseg.is_turn else kseg.amount,
                     "°" if kseg.is_turn else "m")
        wheels = (0.0, 0.0)
        if self._kphase == "go":
            v, w, finished = self._leg.control(now, k, cap)
            self._k_progress = self._leg.progress(k)
            free_since = max(self._leg.started, self._h_done_at)     # its time limit counts once it may finish
            if not finished and self._h_done and now - free_since > self._leg.time_limit_s:
                log.warning("executor: karel %s timed out after %.2f s", kseg.move, now - free_since)
                finished = True
            if finished:
                self._kphase, self._kphase_since = "settle", now
            else:
                wheels = self.models.karel.wheel_speeds(v, w)
        if self._kphase == "settle" and now - self._kphase_since >= self.cfg.karel_settle_s:
            self._kphase = "done"
        if self._h_done and self._kphase == "done":
            self.index += 1                                  # the pair's end: Karel's segment ends both
            self._end_segment(now, h, k)
        return wheels

    # -- checks -------------------------------------------------------------------------

    def _end_segment(self, now: float, h: Pose, k: Pose) -> None:
        seg = self.segments[self.index]
        self._seg_progress = 1.0
        if self.index == len(self.segments) - 1 and self._recovering:
            self._phase = ""
            self._trigger(now, "recovered", "Karel moved to see the humanoid")
            return
        if self.index == len(self.segments) - 1 and self._bridge:
            self._phase = ""
            self._trigger(now, "bridge_end", "the team is back inside stricter rules")
            return
        if self.index == len(self.segments) - 1:
            goal = seg.end_humanoid
            d = math.hypot(h[0] - goal[0], h[1] - goal[1])
            dth = abs(math.degrees(wrap_scalar(h[2] - goal[2])))
            self._phase = ""
            if d <= self.cfg.goal_pos_m and dth <= self.cfg.goal_heading_deg:
                self._want(now, STOP)
                self._set_final("done", "goal_reached", f"humanoid {d:.3f} m, {dth:.1f}° from the goal")
            else:
                self._trigger(now, "goal_missed", f"humanoid {d:.3f} m, {dth:.1f}° from the goal")
            return
        if self._check_drift(now, seg, h, k, moving=False):
            self.index += 1
            self._motions, self._leg, self._phase, self._seg_progress = None, None, "", 0.0
            self._reset_pair()

    def _check_drift(self, now: float, seg: Segment, h: Pose, k: Pose, moving: bool,
                     partner: Segment | None = None) -> bool:
        """Compare the estimates with the plan; trigger a re-plan and return False when they drift.
        ``partner``: Karel's segment driven together with ``seg`` (the humanoid's)."""
        worst: list[tuple[str, float, float | None]] = []
        for robot, est in (("humanoid", h), ("karel", k)):
            own = partner if partner is not None and robot == partner.robot else seg
            end = own.end_humanoid if robot == "humanoid" else own.end_karel
            finished = self._h_done if robot == "humanoid" else self._kphase in ("settle", "done")
            if not moving or robot != own.robot or (partner is not None and finished):
                worst.append((robot, math.hypot(est[0] - end[0], est[1] - end[1]),
                              abs(wrap_scalar(est[2] - end[2]))))
                continue
            start = own.start
            if own.is_turn or (robot == "humanoid" and self._motions and self._motions[0].kind == "align"):
                worst.append((robot, math.hypot(est[0] - start[0], est[1] - start[1]), None))
            else:
                dist = Line(start, end, start[2]).distance(est)
                worst.append((robot, dist, abs(wrap_scalar(est[2] - start[2]))))
        self._drift = (max(w[1] for w in worst), math.degrees(max((w[2] or 0.0) for w in worst)))
        for robot, dist, dth in worst:
            if dist > self.cfg.drift_pos_m or (dth is not None and math.degrees(dth) > self.cfg.drift_heading_deg):
                deg = "" if dth is None else f", {math.degrees(dth):.1f}°"
                self._trigger(now, "drift", f"{robot} {dist:.3f} m{deg} off the plan in segment "
                              f"{self.index + 1} ({'moving' if moving else 'end'})")
                return False
        return True

    # -- re-planning ------------------------------------------------------------------------

    def _trigger(self, now: float, reason: str, detail: str) -> None:
        log.warning("executor: stopping to re-plan: %s (%s)", reason, detail)
        self.state, self.reason, self.detail = "replanning", reason, detail
        self._phase, self._phase_since = "stopping", now
        self._request_sent = False
        self._want(now, STOP)

    def _wait_for_plan(self, now: float, h: Pose, k: Pose) -> ReplanRequest | None:
        stopped = self._want(now, STOP)
        if self._request_sent or not stopped:
            return None
        if now - self._ir_since < self.cfg.humanoid_settle_s or now - self._phase_since < self.cfg.karel_settle_s:
            return None
        self._request_sent = True
        self._phase = "waiting"
        if self.stalled >= self.cfg.max_replans:
            self._set_final("failed", "too_many_replans",
                            f"{self.stalled} re-plans without progress ({self.replans} in all); last: "
                            f"{self.reason}: {self.detail}")
            return None
        self.replans += 1
        self.stalled += 1
        self.pending_replan = ReplanRequest(self.reason, self.detail, h, k, now)
        log.info("executor: re-plan %d requested (%s)", self.replans, self.reason)
        return self.pending_replan

    # -- status -------------------------------------------------------------------------

    def status(self, now: float | None = None) -> dict[str, Any]:
        """A plain, JSON-friendly dict (see docs/executor.md for the keys)."""
        segs = self.segments or []
        seg = segs[self.index] if segs and self.index < len(segs) else None
        n_steps = len(self._steps)
        if self.state == "done":
            progress = 1.0
        elif seg is not None and n_steps:
            progress = (seg.first_step + self._seg_progress * seg.n_steps) / n_steps
        else:
            progress = 0.0
        return {
            "state": self.state,
            "reason": self.reason,
            "detail": self.detail,
            "segment": self.index if seg is not None else -1,
            "segments": len(segs),
            "robot": seg.robot if seg is not None else None,
            "move": seg.move if seg is not None else None,
            "phase": self._phase,
            "progress": round(clamp(progress, 0.0, 1.0), 4),
            "segment_progress": round(self._seg_progress, 4),
            "steps": n_steps,
            "replans": self.replans,
            "ir": None if self._ir is None else str(self._ir),
            "drift_m": round(self._drift[0], 4),
            "drift_deg": round(self._drift[1], 2),
            "karel_following": self._partner() is not None and self.state == "running",
            "bridge": self._bridge or self._recovering,
            "time_s": now,
            **self._mission_left(now),
        }

    def _mission_left(self, now: float | None) -> dict[str, Any]:
        left = self._remaining()
        if left is None:
            return {"walk_left_m": None, "time_left_s": None, "eta_s": None}
        walk, time_s = left
        return {"walk_left_m": round(walk, 3), "time_left_s": round(time_s, 1),
                "eta_s": None if now is None else round(now + time_s, 1)}
