"""What the simulated world *is*: the ``[world]`` section and its profile file.

The deploy file's ``[model.*]`` is what the system *assumes* (calibration,
nominal gait, wheel sizes). This module holds what the simulated robots and
sensors really are, configured apart from it: only the world and the
simulated drivers (camera, wheels, IR) read it; no estimator, planner or
executor imports it (``tests/unit/test_truth_layers.py`` enforces this).

A deploy file names a profile and may override any of its keys::

    [world]
    profile = "realistic"        # deploy/profiles/realistic.toml (or a path)
    [world.camera]
    pitch_deg = 1.0              # overrides the profile's key

Every value has its unit in its name. A ``*_draw_*`` key is the half-width of
a uniform draw around the nominal value, made once per run from the run's
seed (:func:`realize`), so that every simulated process sees the same true
camera mount, wheel sizes and gait. Sources of the magnitudes:
``docs/realism.md``.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from services.world.lens import TrueCamera
from shared.config import from_dict, read_toml
from shared.errors import ConfigError


def _check(cond: bool, message: str) -> None:
    if not cond:
        raise ValueError(message)


def _non_negative(obj: Any, skip: tuple[str, ...] = ()) -> None:
    """Every float/int field not in ``skip`` must be finite and >= 0."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        if f.name in skip or isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        _check(math.isfinite(v) and v >= 0, f"{f.name} must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class CameraTruth:
    """The true camera on Karel: mount, lens, timing and image formation."""
    # optics (nominal values, then the seeded draw half-widths)
    focal_px: float = 200.0
    focal_draw_frac: float = 0.0           # ± fraction of focal_px
    cu_px: float = 320.0
    cv_px: float = 240.0
    principal_draw_px: float = 0.0         # ± px on each of cu, cv
    k1: float = 0.0                        # OpenCV radial / tangential distortion
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    distortion_residual_px: float = 0.0    # RMS px by which the true lens differs from k1..k3 above
    # mount on Karel (frame K: x forward, y left, z up)
    height_m: float = 0.30
    height_draw_m: float = 0.0
    offset_m: float = 0.08                 # forward of Karel's centre
    lateral_m: float = 0.0                 # to the left of Karel's axis
    lateral_draw_m: float = 0.0
    pitch_deg: float = 0.0                 # down is positive
    pitch_draw_deg: float = 0.0
    roll_deg: float = 0.0
    yaw_deg: float = 0.0                   # to the left is positive
    angle_draw_deg: float = 0.0            # ± on roll and yaw
    # timing: exposure start -> delivery to the host
    latency_ms: float = 0.0
    latency_draw_ms: float = 0.0           # ± per-run draw of the mean latency
    latency_jitter_ms: float = 0.0         # std of the per-frame latency
    drop_fraction: float = 0.0             # frames lost between sensor and host
    exposure_ms: float = 0.0               # motion blur over the exposure
    readout_ms: float = 0.0                # rolling shutter: top row to bottom row
    # image formation
    noise_std: float = 4.0                 # grey levels (sensor noise)
    blur_px: float = 0.8                   # Gaussian lens blur, sigma px
    gain_change_frac: float = 0.0          # auto-gain: std of the slowly varying gain around 1
    gain_period_s: float = 4.0             # its correlation time
    vignetting_frac: float = 0.0           # brightness lost at the image corners
    shadow_strength_frac: float = 0.0      # darkening under each robot's soft shadow
    floor_texture_grey: float = 0.0        # std of the floor's low-frequency texture, grey levels
    tape_width_std_m: float = 0.0          # per-line variation of the tape's width
    tape_wear_frac: float = 0.0            # fraction of tape length faded

    def validate(self) -> None:
        _non_negative(self, skip=("k1", "k2", "p1", "p2", "k3", "offset_m", "lateral_m", "pitch_deg",
                                  "roll_deg", "yaw_deg"))
        _check(self.focal_px > 0 and self.height_m > 0, "focal_px and height_m must be positive")
        _check(self.focal_draw_frac < 0.5, "focal_draw_frac must be < 0.5")
        _check(self.drop_fraction < 1, "drop_fraction must be < 1")
        _check(abs(self.pitch_deg) + self.pitch_draw_deg < 60, "|pitch_deg| + pitch_draw_deg must be < 60")
        _check(self.latency_ms < 2000 and self.exposure_ms < 200 and self.readout_ms < 200,
               "latency_ms < 2000, exposure_ms < 200, readout_ms < 200")
        _check(self.gain_change_frac < 0.9 and self.vignetting_frac < 1 and self.shadow_strength_frac < 1
               and self.tape_wear_frac < 1, "gain, vignetting, shadow and wear fractions must be < 1")
        _check(self.gain_period_s > 0, "gain_period_s must be positive")


@dataclass(frozen=True)
class KarelTruth:
    """Karel's true wheels and body."""
    wheel_radius_m: float = 0.05
    wheel_radius_right_frac: float = 0.0   # fixed error of the right wheel's radius (fraction)
    wheel_radius_left_frac: float = 0.0
    wheel_radius_draw_frac: float = 0.0    # ± seeded, each wheel
    wheel_separation_m: float = 0.30
    wheel_separation_draw_frac: float = 0.0
    slip_per_step_frac: float = 0.0        # white slip per physics step, fraction of the increment
    slip_frac_of_distance: float = 0.0     # random-walk slip: σ after 1 m driven, fraction of it
    motor_lag_s: float = 0.0               # first-order lag from set point to wheel speed
    ticks_per_rev: int = 4096              # the true encoders' resolution
    footprint_radius_m: float = 0.15
    max_wheel_speed_radps: float = 12.0

    def validate(self) -> None:
        _non_negative(self, skip=("wheel_radius_right_frac", "wheel_radius_left_frac"))
        _check(self.wheel_radius_m > 0 and self.wheel_separation_m > 0 and self.ticks_per_rev > 0,
               "wheel_radius_m, wheel_separation_m and ticks_per_rev must be positive")
        _check(max(abs(self.wheel_radius_right_frac), abs(self.wheel_radius_left_frac),
                   self.wheel_radius_draw_frac, self.wheel_separation_draw_frac) < 0.2,
               "wheel size errors must be below 20 %")
        _check(self.motor_lag_s < 5, "motor_lag_s must be < 5")


@dataclass(frozen=True)
class HumanoidTruth:
    """The true Robosapien: its gait, its IR receiver and its body."""
    walk_speed_mps: float = 0.08
    turn_rate_radps: float = 0.5
    speed_gain_draw_frac: float = 0.0      # ± per-run speed gain
    turn_gain_draw_frac: float = 0.0       # ± per-run turn-rate error
    command_gain_std_frac: float = 0.05    # gain drawn at every new command
    step_std_frac: float = 0.10            # per-step jitter of speed and turn rate
    drift_draw_deg_per_m: float = 0.0      # ± per-run turning bias while walking straight
    turn_displacement_m: float = 0.0       # std of the sideways shuffle during a turn in place (per turn)
    start_delay_s: float = 0.0             # a new gait starts this long after its code
    stop_delay_s: float = 0.0              # ... and a stop takes this long to settle
    ir_code_ms: float = 0.0                # one code's transmission time
    ir_loss_frac: float = 0.0              # codes lost facing the transmitter at short range
    ir_loss_wide_frac: float = 0.0         # extra loss at 60° off the receiver's axis
    ir_loss_range_m: float = 3.0           # range at which the loss doubles
    sway_m: float = 0.0                    # lateral body sway amplitude while walking
    roll_deg: float = 0.0                  # marker roll amplitude while walking
    gait_hz: float = 1.5                   # the sway's frequency
    footprint_radius_m: float = 0.12
    body_width_m: float = 0.22
    body_depth_m: float = 0.10
    body_height_m: float = 0.38

    def validate(self) -> None:
        _non_negative(self)
        _check(self.walk_speed_mps > 0 and self.turn_rate_radps > 0 and self.gait_hz > 0 and self.ir_loss_range_m > 0,
               "walk_speed_mps, turn_rate_radps, gait_hz and ir_loss_range_m must be positive")
        _check(self.speed_gain_draw_frac < 0.9 and self.turn_gain_draw_frac < 0.9, "gain draws must be < 0.9")
        _check(self.ir_loss_frac + self.ir_loss_wide_frac < 1, "IR loss fractions must add up to < 1")
        _check(self.sway_m < 0.2 and self.roll_deg < 45, "sway_m < 0.2 and roll_deg < 45")


@dataclass(frozen=True)
class WorldTruth:
    """A whole profile: ``[camera]``, ``[karel]``, ``[humanoid]``."""
    camera: CameraTruth = field(default_factory=CameraTruth)
    karel: KarelTruth = field(default_factory=KarelTruth)
    humanoid: HumanoidTruth = field(default_factory=HumanoidTruth)


PROFILES_DIR = Path(__file__).resolve().parents[2] / "deploy" / "profiles"


def profile_path(name: str, deploy_path: str | Path | None = None) -> Path:
    """A profile name (``realistic``) → ``deploy/profiles/realistic.toml``; a path stays a path."""
    if name.endswith(".toml") or "/" in name:
        p = Path(name)
        if not p.is_absolute() and deploy_path is not None and not p.exists():
            p = Path(deploy_path).parent / p
        return p
    return PROFILES_DIR / f"{name}.toml"


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_truth(section: dict[str, Any], deploy_path: str | Path = "deploy") -> WorldTruth:
    """``[world]`` of a deploy file → :class:`WorldTruth`; errors name the file and the key.

    A section without ``profile`` is the ``ideal`` profile; ``profile = ""``
    starts from the dataclass defaults (a run folder's resolved config).
    """
    section = dict(section)
    name = section.pop("profile", "ideal")
    if not isinstance(name, str):
        raise ConfigError(f"{deploy_path}: world.profile: expected str, got {type(name).__name__}")
    base: dict[str, Any] = {}
    if name:                                          # "" : no profile, every key given here
        path = profile_path(name, deploy_path)
        if not path.exists():
            raise ConfigError(f"{deploy_path}: world.profile: no profile {name!r} ({path} does not exist)")
        base = read_toml(path)
        from_dict(WorldTruth, base, f"{path}:")      # the profile itself must be valid
    return from_dict(WorldTruth, _merge(base, section), f"{deploy_path}: world")


def resolved_section(section: dict[str, Any], deploy_path: str | Path = "deploy") -> dict[str, Any]:
    """``[world]`` with its profile inlined: every key, so a run folder's config.toml needs no profile file."""
    from shared.config import to_dict

    return {"profile": "", **to_dict(load_truth(section, deploy_path))}


@dataclass(frozen=True)
class RealizedKarel:
    radius_right_m: float
    radius_left_m: float
    separation_m: float


@dataclass(frozen=True)
class RealizedHumanoid:
    speed_gain: float
    turn_gain: float
    drift_rad_per_m: float


@dataclass(frozen=True)
class Realized:
    """One run's drawn truth: the same in every simulated process of the run."""
    truth: WorldTruth
    camera: TrueCamera | None
    karel: RealizedKarel
    humanoid: RealizedHumanoid
    camera_latency_ms: float      # this run's mean latency, exposure start -> delivery
    seed: int


def truth_seed(run_seed: int, what: str = "world.truth") -> int:
    digest = hashlib.sha256(f"{run_seed}:{what}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def realize(truth: WorldTruth, run_seed: int, width_px: int = 640, height_px: int = 480) -> Realized:
    """Draw the run's true camera mount, wheel sizes and gait gains from ``run_seed``."""
    rng = np.random.default_rng(truth_seed(run_seed))

    def u(half: float) -> float:
        return float(rng.uniform(-half, half)) if half > 0 else 0.0

    c = truth.camera
    cam = TrueCamera(width_px=width_px, height_px=height_px,
                     fx=c.focal_px * (1 + u(c.focal_draw_frac)), fy=0.0,
                     cx=c.cu_px + u(c.principal_draw_px), cy=c.cv_px + u(c.principal_draw_px),
                     k1=c.k1, k2=c.k2, p1=c.p1, p2=c.p2, k3=c.k3,
                     height_m=c.height_m + u(c.height_draw_m), forward_m=c.offset_m,
                     lateral_m=c.lateral_m + u(c.lateral_draw_m),
                     pitch_deg=c.pitch_deg + u(c.pitch_draw_deg),
                     roll_deg=c.roll_deg + u(c.angle_draw_deg), yaw_deg=c.yaw_deg + u(c.angle_draw_deg))
    cam = cam.with_fy_equal()
    if c.distortion_residual_px > 0:
        cam = cam.perturbed_distortion(c.distortion_residual_px, rng)
    k = truth.karel
    karel = RealizedKarel(
        radius_right_m=k.wheel_radius_m * (1 + k.wheel_radius_right_frac + u(k.wheel_radius_draw_frac)),
        radius_left_m=k.wheel_radius_m * (1 + k.wheel_radius_left_frac + u(k.wheel_radius_draw_frac)),
        separation_m=k.wheel_separation_m * (1 + u(k.wheel_separation_draw_frac)))
    h = truth.humanoid
    humanoid = RealizedHumanoid(speed_gain=1 + u(h.speed_gain_draw_frac), turn_gain=1 + u(h.turn_gain_draw_frac),
                                drift_rad_per_m=math.radians(u(h.drift_draw_deg_per_m)))
    latency = max(0.0, c.latency_ms + u(c.latency_draw_ms))
    return Realized(truth=truth, camera=cam, karel=karel, humanoid=humanoid, camera_latency_ms=latency,
                    seed=run_seed)


def realize_deployment(dep, seed: int | None = None, profile: str | None = None) -> Realized:
    """The run's realized truth from a loaded :class:`shared.runtime.Deployment`.

    ``seed`` and ``profile`` replace the deployment's ``[run] seed`` and ``[world] profile``.
    """
    section = {**dep.world, **({"profile": profile} if profile else {})}
    return realize(load_truth(section, dep.path), dep.run.seed if seed is None else seed,
                   dep.model.camera.width_px, dep.model.camera.height_px)


def profile_name(dep, profile: str | None = None) -> str:
    """The profile a deployment runs in (``profile`` replacing its ``[world] profile``)."""
    return profile or dep.world.get("profile", "ideal")
