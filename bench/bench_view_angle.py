"""How obliquely the deployed vision still finds the marker: detection rate per true viewing angle.

Run: ``python bench/bench_view_angle.py [--per-bin 40] [--seed 3]``. The viewing angle is the angle between
the marker's outward normal and the line of sight to the camera (``services.vision.features.viewing_angle``,
the planner's ``view_angle_max_deg``). For each 5° bin it renders frames of the realistic profile's true
camera (deploy/profiles/realistic.toml: distortion, exposure and rolling shutter while Karel drives at 0.2 m/s
and turns at 0.5 rad/s, noise, shadows, worn tape) with the humanoid 0.25-0.55 m ahead at a bearing within
±40°, runs the deployed per-frame path (``services.vision.pipeline.process_frame``) and counts the frames in
which the marker is found. The *demonstrated limit* it prints is the largest angle up to which every bin finds
the marker in at least 95 % of its frames; the planner service plans inside it
(``[services.planner] view_angle_max_deg``, docs/planner.md §11).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.camera.config import CameraConfig  # noqa: E402
from services.camera.exposure import Exposure, ScenePoses  # noqa: E402
from services.vision.features import relative_from_poses, viewing_angle  # noqa: E402
from services.vision.pipeline import process_frame  # noqa: E402
from services.world.truth import load_truth, realize  # noqa: E402
from shared.geometry import compose  # noqa: E402
from shared.models import Models  # noqa: E402

BIN_DEG = 5
RATE = 0.95


def pose_at_angle(angle_rad: float, models: Models, rng: np.random.Generator):
    """Karel in the open middle of the grid and the humanoid ahead, seen at ``angle_rad`` off its normal."""
    karel = (rng.uniform(4.0, 6.0), rng.uniform(3.4, 4.4), rng.uniform(-math.pi, math.pi))
    r, b = rng.uniform(0.25, 0.55), rng.uniform(-math.radians(40), math.radians(40))
    psi = rng.choice([-1.0, 1.0]) * angle_rad - b          # |bearing + ψ| = the viewing angle
    cam = models.camera
    return karel, compose(karel, (cam.offset_m + r * math.cos(b), -r * math.sin(b), psi))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-bin", type=int, default=40)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--max-deg", type=int, default=85)
    args = ap.parse_args()
    models = Models()
    real = realize(load_truth({"profile": "realistic"}), args.seed)
    cfg = CameraConfig()
    exposure = Exposure(models, real.camera, real.truth.camera, args.seed, [], cfg.exposure_samples,
                        cfg.exposure_supersample)
    lens = real.truth.camera
    calibrated = replace(models, camera=replace(models.camera, k1=lens.k1, k2=lens.k2, p1=lens.p1, p2=lens.p2,
                                                k3=lens.k3))
    rng = np.random.default_rng(args.seed)
    print(f"marker found per viewing angle ({args.per_bin} realistic frames a bin, seed {args.seed})")
    print(f"{'angle':>9s} {'found':>7s}")
    limit, rates = None, []
    for lo in range(0, args.max_deg, BIN_DEG):
        found = 0
        for _ in range(args.per_bin):
            karel, hp = pose_at_angle(math.radians(rng.uniform(lo, lo + BIN_DEG)), models, rng)
            assert abs(math.degrees(viewing_angle(*relative_from_poses(karel, hp, models.camera))) - lo) <= BIN_DEG

            def moving(t_ns: int, karel=karel, hp=hp) -> ScenePoses:
                dt = t_ns * 1e-9
                return ScenePoses((karel[0] + 0.2 * dt * math.cos(karel[2]), karel[1] + 0.2 * dt * math.sin(karel[2]),
                                   karel[2] + 0.5 * dt), hp, 0.01, 0.05)
            found += process_frame(exposure.frame(moving, -int(50e6), rng), calibrated).marker is not None
        rate = found / args.per_bin
        rates.append((lo, rate))
        if limit is None and rate < RATE:
            limit = lo
        print(f"{lo:3d}-{lo + BIN_DEG:2d}°  {rate:6.0%}")
    shown = limit if limit is not None else args.max_deg
    print(f"demonstrated limit: {shown}° (every bin below it finds the marker in ≥ {RATE:.0%} of its frames)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
