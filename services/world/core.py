"""The simulated world: both robots' *true* physics, pure and seeded.

The numbers come from the run's realized truth (``services/world/truth.py``:
the ``[world]`` profile and its per-run draws), never from ``[model.*]``,
which is what the estimators *assume*. The physics is written here on its own,
deliberately unlike the estimators' models (no closed-form arc, no shared
code), so that a model error in them shows up as an estimate error.

Units: metres, radians, seconds; angles counter-clockwise positive; wheel
order (right, left).

Karel (docs/thesis.md §3), advanced in sub-steps of at most ``SUBSTEP_S`` (1 ms):

* Motor: the set point (clipped to ``max_wheel_speed_radps``) drives each
  wheel's actual speed through a first-order lag of time constant
  ``motor_lag_s`` (exact exponential per sub-step; 0 = no lag); a wheel
  set to 0 stops dead once slower than ``stop_speed_radps`` (friction). The
  wheel angle is the exact integral of the actual speed; the encoders see it.
* Wheel travel = true radius (``radius_right_m``/``radius_left_m`` of the
  per-run draw) × wheel rotation, then slip:
  (a) ``slip_per_step_frac``: a factor ``1 + s·N(0,1)`` per wheel drawn once
  per ``step(dt)`` call and applied to that step's travel (white slip);
  (b) ``slip_frac_of_distance``: a random walk added to each wheel's travel,
  ``N(0, (f·sqrt(|d|·1 m))²)`` for a travel ``d``, so that its σ after 1 m
  driven is ``f`` metres per metre (the variance grows linearly with distance).
  In the disturbance zone both variances are multiplied by its factor.
* Body: Euler-midpoint integration of ``v = (d_r + d_l)/2``,
  ``dθ = (d_r - d_l)/separation_m`` per sub-step.

Humanoid (docs/thesis.md §6), in sub-steps while a command is in transmission,
starting or fading (a steady gait is one midpoint step per ``step`` call):

* IR: every ``set_command`` is one code Karel transmits. It is lost with
  probability ``p = min(1, (ir_loss_frac + ir_loss_wide_frac·(α/60°)²) ·
  (1 + r/ir_loss_range_m))``, α the angle between the humanoid's rearward
  axis (its receiver faces back) and the direction to Karel's centre, r their
  distance (so the loss doubles at ``ir_loss_range_m``). A received code takes
  effect ``ir_code_ms`` later (its transmission time); a repeat of the command
  in effect changes nothing; a newer code replaces one still in transmission.
* Gait: a unicycle at the command's nominal (v, w) from
  :func:`shared.ir_codes.command_velocity` with the truth's walk speed and
  turn rate, times the run's ``speed_gain``/``turn_gain``, times a gain drawn
  at every new command (``1 + command_gain_std_frac·N``, separately for v and
  w), times a per-``step`` jitter (``1 + step_std_frac·N``). A new walk or turn
  starts ``start_delay_s`` after its code takes effect; the previous motion
  fades linearly to zero over ``stop_delay_s`` from that instant.
* Drift: while walking, ``dθ += drift_rad_per_m · |ds|``.
* Turn shuffle: during a turn, the gait centre moves by a random walk whose
  forward and sideways components each have σ ``turn_displacement_m/√2`` per
  full turn (total RMS ``turn_displacement_m``), variance ∝ angle turned.
* Sway and roll: the upper body (marker) swings sideways by
  ``sway_m·e·sin φ`` (+ = the humanoid's left) and rolls by
  ``roll_deg·e·sin φ``; the phase φ advances at ``2π·gait_hz`` only while the
  gait is active (walking or turning); the envelope ``e`` follows the gait's
  activity (0..1) with a time constant of half a gait period, so it fades when
  stopped. The pose stays the centre of the gait.

Collisions: a step that would put a footprint disc (``footprint_radius_m`` of
each truth) into an obstacle, across the border, or into the other robot is
refused (counted in ``blocked``). Karel stays where it is (its wheels spin, the
encoders count) but keeps the step's turn: its footprint is round, so turning
never runs into anything. The humanoid keeps the turn and the free component of the
step: its feet slide along the wall (the x-only, then the y-only part of the
step, else the turn alone), so that a toy pressed against a wall can still
turn away from it, as a real one does.

Randomness: three numpy Generators spawned from ``seed`` (Karel's slip, the
gait, the IR channel), so a run is reproducible for a given seed and command
sequence, and e.g. IR losses do not change Karel's slip sequence.
"""

from __future__ import annotations

import math

import numpy as np

from services.world.config import WorldConfig
from services.world.truth import Realized
from shared.arena import Arena
from shared.ir_codes import IrCommand, command_velocity, parse_command

SUBSTEP_S = 0.001           # longest physics sub-step (s)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class World:
    """True state of Karel and the humanoid, advanced by ``step(dt)``.

    Public state: ``karel``, ``humanoid`` (x m, y m, θ rad; the humanoid's is
    the centre of its gait), ``wheel_angles`` (cumulative rad, right, left),
    ``wheel_cmd_radps`` (set points), ``wheel_speeds_radps`` (actual),
    ``command`` (the IR command in effect), ``command_gain`` (speed, turn),
    ``sway_m``, ``roll_rad``, ``t_s``; counters ``blocked``, ``ir_lost``,
    ``ir_received``.
    """

    def __init__(self, cfg: WorldConfig, realized: Realized, arena: Arena, seed: int):
        self.cfg, self.realized, self.arena = cfg, realized, arena
        self.kt, self.ht = realized.truth.karel, realized.truth.humanoid
        self.rk, self.rh = realized.karel, realized.humanoid
        rk, rh, ri = np.random.SeedSequence(seed).spawn(3)
        self.rng_karel, self.rng_gait, self.rng_ir = (np.random.default_rng(s) for s in (rk, rh, ri))
        kx, ky, kt = cfg.karel_start
        hx, hy, ht = cfg.humanoid_start
        self.karel = np.array([kx, ky, math.radians(kt)])
        self.humanoid = np.array([hx, hy, math.radians(ht)])
        self.t_s = 0.0
        # Karel
        self.wheel_angles = np.zeros(2)
        self.wheel_cmd_radps = np.zeros(2)
        self.wheel_speeds_radps = np.zeros(2)
        # humanoid
        self.command = IrCommand.STOP
        self.command_gain = (1.0, 1.0)
        self._pending: tuple[float, IrCommand] | None = None     # (effect time s, command)
        self._t_change = -math.inf                               # when the command in effect took effect
        self._prev_vw = (0.0, 0.0)                               # the motion it replaced (fading out)
        self._phase = 0.0
        self._envelope = 0.0
        self.sway_m = 0.0
        self.roll_rad = 0.0
        # counters
        self.blocked = {"karel": 0, "humanoid": 0}
        self.ir_lost = 0
        self.ir_received = 0

    # --- actuators -----------------------------------------------------
    def set_wheel_speeds(self, right_radps: float, left_radps: float) -> None:
        """Motor set points (rad/s); the wheels follow through the motor lag."""
        vmax = self.kt.max_wheel_speed_radps
        self.wheel_cmd_radps = np.clip([right_radps, left_radps], -vmax, vmax).astype(float)

    def resume(self, state: dict) -> None:
        """Go on from a kept state (the world node's ``state``): the poses, wheel angles, clock and gait."""
        self.karel = np.array(state["karel"], dtype=float)
        self.humanoid = np.array(state["humanoid"], dtype=float)
        self.wheel_angles = np.array(state["wheel_angles"], dtype=float)
        self.t_s = float(state["t_s"])
        self.command, self._pending = parse_command(state["command"]), None

    def set_command(self, command: str | IrCommand) -> bool:
        """Karel transmits one IR code now; False when the humanoid did not receive it."""
        cmd = parse_command(command)
        p = self.ir_loss_probability()
        if p > 0 and self.rng_ir.random() < p:
            self.ir_lost += 1
            return False
        self.ir_received += 1
        if self._pending is not None and self._pending[1] == cmd:
            return True                      # the same code is already on its way
        if self._pending is None and cmd == self.command:
            return True                      # a repeat of the gait in effect
        self._pending = (self.t_s + self.ht.ir_code_ms * 1e-3, cmd)
        self._apply_due(self.t_s)
        return True

    def ir_loss_probability(self) -> float:
        """Probability that a code sent now is lost (law in the module docstring)."""
        h = self.ht
        if h.ir_loss_frac == 0 and h.ir_loss_wide_frac == 0:
            return 0.0
        dx, dy = self.karel[0] - self.humanoid[0], self.karel[1] - self.humanoid[1]
        r = math.hypot(dx, dy)
        alpha = abs(_wrap(math.atan2(dy, dx) - (self.humanoid[2] + math.pi))) if r > 0 else 0.0
        p = (h.ir_loss_frac + h.ir_loss_wide_frac * (math.degrees(alpha) / 60.0) ** 2) * (1 + r / h.ir_loss_range_m)
        return min(1.0, p)

    # --- derived -------------------------------------------------------
    def slip_factor(self) -> float:
        """Standard-deviation factor of both slip terms at Karel's position (disturbance zone)."""
        d = self.cfg.disturbance
        if d.radius_m > 0 and math.hypot(self.karel[0] - d.centre_m[0], self.karel[1] - d.centre_m[1]) < d.radius_m:
            return math.sqrt(d.slip_variance_factor)
        return 1.0

    def encoder_counts(self) -> tuple[int, int]:
        """Cumulative encoder counts (right, left) with the true resolution."""
        per = 2.0 * math.pi / self.kt.ticks_per_rev
        return math.floor(self.wheel_angles[0] / per), math.floor(self.wheel_angles[1] / per)

    def humanoid_marker(self) -> np.ndarray:
        """Where the upper body (marker) is: the gait centre shifted sideways by the sway."""
        x, y, th = self.humanoid
        return np.array([x - self.sway_m * math.sin(th), y + self.sway_m * math.cos(th), th])

    # --- physics -------------------------------------------------------
    def step(self, dt: float) -> None:
        if dt <= 0:
            return
        n = max(1, math.ceil(dt / SUBSTEP_S - 1e-9))
        self._step_karel(dt, n)
        self._step_humanoid(dt, n)
        self.t_s += dt

    def _step_karel(self, dt: float, n: int) -> None:
        k, rk = self.kt, self.rk
        ur, ul = float(self.wheel_cmd_radps[0]), float(self.wheel_cmd_radps[1])
        wr, wl = float(self.wheel_speeds_radps[0]), float(self.wheel_speeds_radps[1])
        if ur == ul == wr == wl == 0.0:
            return
        h = dt / n
        decay = math.exp(-h / k.motor_lag_s) if k.motor_lag_s > 0 else 0.0
        lag_area = k.motor_lag_s * (1.0 - decay)       # ∫ e^(-t/τ) dt over a sub-step
        f = self.slip_factor()
        white = (1.0, 1.0)
        if k.slip_per_step_frac > 0:
            white = tuple(1.0 + k.slip_per_step_frac * f * self.rng_karel.standard_normal(2))
        walk = k.slip_frac_of_distance * f
        noise = self.rng_karel.standard_normal((n, 2)).tolist() if walk > 0 else None
        rr, rl, b = rk.radius_right_m, rk.radius_left_m, rk.separation_m
        x, y, th = (float(v) for v in self.karel)
        pr = pl = 0.0
        moved = 0.0
        stop = k.stop_speed_radps
        for i in range(n):
            wr1, wl1 = ur + (wr - ur) * decay, ul + (wl - ul) * decay
            if ur == 0.0 and abs(wr1) < stop:         # friction holds an undriven wheel that slowed enough
                wr1 = 0.0
            if ul == 0.0 and abs(wl1) < stop:
                wl1 = 0.0
            dpr, dpl = ur * h + (wr - ur) * lag_area, ul * h + (wl - ul) * lag_area
            pr, pl = pr + dpr, pl + dpl
            dr, dl = rr * dpr * white[0], rl * dpl * white[1]
            if noise is not None:                       # σ = f·sqrt(|d|·1 m)
                dr += walk * math.sqrt(abs(rr * dpr)) * noise[i][0]
                dl += walk * math.sqrt(abs(rl * dpl)) * noise[i][1]
            ds, dth = 0.5 * (dr + dl), (dr - dl) / b
            x += ds * math.cos(th + 0.5 * dth)
            y += ds * math.sin(th + 0.5 * dth)
            th += dth
            moved += abs(ds) + abs(dth)
            wr, wl = wr1, wl1
        if abs(wr - ur) < 1e-9:
            wr = ur
        if abs(wl - ul) < 1e-9:
            wl = ul
        self.wheel_speeds_radps = np.array([wr, wl])
        self.wheel_angles = self.wheel_angles + np.array([pr, pl])
        new = np.array([x, y, _wrap(th)])
        if self._free(new, k.footprint_radius_m, self.humanoid, self.ht.footprint_radius_m):
            self.karel = new
        elif moved > 0.0:
            self.blocked["karel"] += 1          # its motion stopped, its wheels slipping; its footprint is round,
            self.karel = np.array([self.karel[0], self.karel[1], _wrap(th)])    # so it still turns

    # humanoid ----------------------------------------------------------
    def _apply_due(self, t: float) -> None:
        """Let a code whose transmission ended by ``t`` take effect (at its own instant)."""
        if self._pending is None or self._pending[0] > t:
            return
        t_eff, cmd = self._pending
        self._pending = None
        if cmd == self.command:
            return
        self._prev_vw = self._nominal_vw(t_eff)
        self.command, self._t_change = cmd, t_eff
        c = self.ht.command_gain_std_frac
        self.command_gain = (1.0 + c * self.rng_gait.standard_normal(), 1.0 + c * self.rng_gait.standard_normal())

    def _target_vw(self) -> tuple[float, float]:
        h, rh = self.ht, self.rh
        v, w = command_velocity(self.command, h.walk_speed_mps, h.turn_rate_radps)
        return v * rh.speed_gain * self.command_gain[0], w * rh.turn_gain * self.command_gain[1]

    def _nominal_vw(self, t: float) -> tuple[float, float]:
        """The gait's (v, w) at time ``t`` before the per-step jitter: fading old motion + delayed new one."""
        h = self.ht
        since = max(0.0, t - self._t_change)
        fade = max(0.0, 1.0 - since / h.stop_delay_s) if h.stop_delay_s > 0 else 0.0
        v, w = self._prev_vw[0] * fade, self._prev_vw[1] * fade
        if since >= h.start_delay_s:
            tv, tw = self._target_vw()
            v, w = v + tv, w + tw
        return v, w

    def _at_rest(self, t: float) -> bool:
        h = self.ht
        return (self._pending is None and self.command == IrCommand.STOP
                and (t - self._t_change >= h.stop_delay_s or self._prev_vw == (0.0, 0.0)))

    def _step_humanoid(self, dt: float, n: int) -> None:
        h, rh = self.ht, self.rh
        t0 = self.t_s
        tau_env = 0.5 / h.gait_hz
        if self._at_rest(t0):
            self._envelope *= math.exp(-dt / tau_env)
            self._update_sway()
            return
        if self._pending is None and t0 - self._t_change >= max(h.start_delay_s, h.stop_delay_s):
            n = 1                            # a steady gait: no event inside the step
        step = dt / n
        jv, jw = 1.0 + h.step_std_frac * self.rng_gait.standard_normal(2)
        env_gain = 1.0 - math.exp(-step / tau_env)
        x, y, th = (float(v) for v in self.humanoid)
        turned = moved = 0.0
        for i in range(n):
            tm = t0 + (i + 0.5) * step
            self._apply_due(tm)
            v, w = self._nominal_vw(tm)
            active = min(1.0, max(abs(v) / h.walk_speed_mps, abs(w) / h.turn_rate_radps))
            v, w = v * jv, w * jw
            ds = v * step
            dth = w * step + rh.drift_rad_per_m * abs(ds)
            x += ds * math.cos(th + 0.5 * dth)
            y += ds * math.sin(th + 0.5 * dth)
            th += dth
            turned += abs(w * step)
            moved += abs(ds) + abs(dth)
            if active > 0:
                self._phase += 2.0 * math.pi * h.gait_hz * step
            self._envelope += (active - self._envelope) * env_gain
        if turned > 0 and h.turn_displacement_m > 0:
            sigma = h.turn_displacement_m / math.sqrt(2.0) * math.sqrt(turned / (2.0 * math.pi))
            fwd, side = sigma * self.rng_gait.standard_normal(2)
            x += fwd * math.cos(th) - side * math.sin(th)
            y += fwd * math.sin(th) + side * math.cos(th)
            moved += abs(fwd) + abs(side)
        self._phase %= 2.0 * math.pi
        self._update_sway()
        new = np.array([x, y, _wrap(th)])
        if self._free(new, h.footprint_radius_m, self.karel, self.kt.footprint_radius_m):
            self.humanoid = new
            return
        if moved > 0.0:
            self.blocked["humanoid"] += 1
        # against a wall the feet still turn and shuffle along it: keep the turn and the free component of
        # the step (a disc that only turns stays free)
        old = self.humanoid
        for cand in ((x, old[1]), (old[0], y), (old[0], old[1])):
            slid = np.array([cand[0], cand[1], new[2]])
            if self._free(slid, h.footprint_radius_m, self.karel, self.kt.footprint_radius_m):
                self.humanoid = slid
                return

    def _update_sway(self) -> None:
        s = math.sin(self._phase) * self._envelope
        self.sway_m = self.ht.sway_m * s
        self.roll_rad = math.radians(self.ht.roll_deg) * s

    def _free(self, pose: np.ndarray, r: float, other: np.ndarray, r_other: float) -> bool:
        if not self.arena.disc_free(pose[0], pose[1], r):
            return False
        return math.hypot(pose[0] - other[0], pose[1] - other[1]) >= r + r_other
