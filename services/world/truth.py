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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np

from services.world.lens import TrueCamera
from shared.config import NonNegative, Positive, PositiveInt, Range, from_dict, read_toml
from shared.errors import ConfigError

Below1 = Annotated[float, Range(ge=0, lt=1)]       # a fraction that must leave something: [0, 1)


@dataclass(frozen=True)
class CameraTruth:
    """The true camera on Karel: mount, lens, timing and image formation."""
    # optics (nominal values, then the seeded draw half-widths)
    focal_px: Positive = 200.0
    focal_draw_frac: Annotated[float, Range(ge=0, lt=0.5)] = 0.0   # ± fraction of focal_px
    cu_px: NonNegative = 320.0
    cv_px: NonNegative = 240.0
    principal_draw_px: NonNegative = 0.0   # ± px on each of cu, cv
    k1: float = 0.0                        # OpenCV radial / tangential distortion
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    distortion_residual_px: NonNegative = 0.0   # RMS px by which the true lens differs from k1..k3 above
    # mount on Karel (frame K: x forward, y left, z up)
    height_m: Positive = 0.30
    height_draw_m: NonNegative = 0.0
    offset_m: float = 0.08                 # forward of Karel's centre
    lateral_m: float = 0.0                 # to the left of Karel's axis
    lateral_draw_m: NonNegative = 0.0
    pitch_deg: Annotated[float, Range(gt=-60, lt=60)] = 0.0   # down is positive; with its draw see validate()
    pitch_draw_deg: NonNegative = 0.0
    roll_deg: float = 0.0
    yaw_deg: float = 0.0                   # to the left is positive
    angle_draw_deg: NonNegative = 0.0      # ± on roll and yaw
    # timing: exposure start -> delivery to the host
    latency_ms: Annotated[float, Range(ge=0, lt=2000)] = 0.0
    latency_draw_ms: NonNegative = 0.0     # ± per-run draw of the mean latency
    latency_jitter_ms: NonNegative = 0.0   # std of the per-frame latency
    drop_fraction: Below1 = 0.0            # frames lost between sensor and host
    exposure_ms: Annotated[float, Range(ge=0, lt=200)] = 0.0   # motion blur over the exposure
    readout_ms: Annotated[float, Range(ge=0, lt=200)] = 0.0    # rolling shutter: top row to bottom row
    # image formation
    noise_std: NonNegative = 4.0           # grey levels (sensor noise)
    blur_px: NonNegative = 0.8             # Gaussian lens blur, sigma px
    gain_change_frac: Annotated[float, Range(ge=0, lt=0.9)] = 0.0   # auto-gain: std of the slowly varying gain around 1
    gain_period_s: Positive = 4.0          # its correlation time
    vignetting_frac: Below1 = 0.0          # brightness lost at the image corners
    shadow_strength_frac: Below1 = 0.0     # darkening under each robot's soft shadow
    floor_texture_grey: NonNegative = 0.0  # std of the floor's low-frequency texture, grey levels
    tape_width_std_m: NonNegative = 0.0    # per-line variation of the tape's width
    tape_wear_frac: Below1 = 0.0           # fraction of tape length faded

    def validate(self) -> None:
        if not abs(self.pitch_deg) + self.pitch_draw_deg < 60:
            raise ValueError(f"|pitch_deg| + pitch_draw_deg must be < 60, got |{self.pitch_deg}| + "
                             f"{self.pitch_draw_deg}")


@dataclass(frozen=True)
class KarelTruth:
    """Karel's true wheels and body."""
    wheel_radius_m: Positive = 0.05
    wheel_radius_right_frac: Annotated[float, Range(gt=-0.2, lt=0.2)] = 0.0   # fixed error of the right wheel's radius (fraction)
    wheel_radius_left_frac: Annotated[float, Range(gt=-0.2, lt=0.2)] = 0.0
    wheel_radius_draw_frac: Annotated[float, Range(ge=0, lt=0.2)] = 0.0      # ± seeded, each wheel
    wheel_separation_m: Positive = 0.30
    wheel_separation_draw_frac: Annotated[float, Range(ge=0, lt=0.2)] = 0.0
    slip_per_step_frac: NonNegative = 0.0      # white slip per physics step, fraction of the increment
    slip_frac_of_distance: NonNegative = 0.0   # random-walk slip: σ after 1 m driven, fraction of it
    motor_lag_s: Annotated[float, Range(ge=0, lt=5)] = 0.0   # first-order lag from set point to wheel speed
    stop_speed_radps: NonNegative = 0.0    # a wheel set to 0 stops dead below this speed (friction; 0: coasts on)
    ticks_per_rev: PositiveInt = 4096      # the true encoders' resolution
    footprint_radius_m: NonNegative = 0.15
    max_wheel_speed_radps: NonNegative = 12.0


@dataclass(frozen=True)
class HumanoidTruth:
    """The true Robosapien: its gait, its IR receiver and its body."""
    walk_speed_mps: Positive = 0.08
    turn_rate_radps: Positive = 0.5
    speed_gain_draw_frac: Annotated[float, Range(ge=0, lt=0.9)] = 0.0   # ± per-run speed gain
    turn_gain_draw_frac: Annotated[float, Range(ge=0, lt=0.9)] = 0.0    # ± per-run turn-rate error
    command_gain_std_frac: NonNegative = 0.05   # gain drawn at every new command
    step_std_frac: NonNegative = 0.10      # per-step jitter of speed and turn rate
    drift_draw_deg_per_m: NonNegative = 0.0    # ± per-run turning bias while walking straight
    turn_displacement_m: NonNegative = 0.0     # std of the sideways shuffle during a turn in place (per turn)
    start_delay_s: NonNegative = 0.0       # a new gait starts this long after its code
    stop_delay_s: NonNegative = 0.0        # ... and a stop takes this long to settle
    ir_code_ms: NonNegative = 0.0          # one code's transmission time
    ir_loss_frac: Below1 = 0.0             # codes lost facing the transmitter at short range
    ir_loss_wide_frac: Below1 = 0.0        # extra loss at 60° off the receiver's axis (the two add up to < 1)
    ir_loss_range_m: Positive = 3.0        # range at which the loss doubles
    sway_m: Annotated[float, Range(ge=0, lt=0.2)] = 0.0    # lateral body sway amplitude while walking
    roll_deg: Annotated[float, Range(ge=0, lt=45)] = 0.0   # marker roll amplitude while walking
    gait_hz: Positive = 1.5                # the sway's frequency
    footprint_radius_m: NonNegative = 0.12
    body_width_m: NonNegative = 0.22
    body_depth_m: NonNegative = 0.10
    body_height_m: NonNegative = 0.38

    def validate(self) -> None:
        if not self.ir_loss_frac + self.ir_loss_wide_frac < 1:
            raise ValueError(f"ir_loss_frac + ir_loss_wide_frac must be < 1, got {self.ir_loss_frac} + "
                             f"{self.ir_loss_wide_frac}")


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
