"""Per-frame cost of the camera renderer and the vision detectors at 640×480.

Run: ``python bench/bench_vision.py [--frames 200] [--seed 1]``; with
``--sample docs/camera-sample.png`` it also writes the docs' sample frame with
the detections drawn on it. Frames show
Karel at random places on the 10 m × 7 m grid with the humanoid ahead inside
the planner's constraints (distance 0.2–0.6 m, bearing and relative heading
within ±45°) and the three planner-map obstacles. Prints the median and p95
time of each stage; targets: marker ≤ 5 ms, lines ≤ 10 ms (median).
"render" is one ideal frame (the ideal profile: one instant, pinhole);
"render (realistic)" is a frame of the realistic profile's true camera
(deploy/profiles/realistic.toml: distortion, exposure and rolling shutter
over ``exposure_samples`` renders while Karel drives at 0.2 m/s and turns at
0.5 rad/s, shadows, texture, worn tape, vignetting, gain, noise);
target ≤ 30 ms. "process_frame (realistic)" is the deployed vision's whole
per-frame path (:func:`services.vision.pipeline.process_frame`: undistortion,
marker, lines with the humanoid masked) on that realistic frame, with the
camera model of deploy/sim.toml (the profile's nominal lens coefficients).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.camera.config import CameraConfig  # noqa: E402
from services.camera.exposure import Exposure, ScenePoses  # noqa: E402
from services.camera.render import render  # noqa: E402
from services.vision.draw import draw_detections  # noqa: E402
from services.vision.features import relative_from_poses, viewing_angle  # noqa: E402
from services.vision.lines import detect_floor_lines  # noqa: E402
from services.vision.marker import detect_marker, exclusion_box  # noqa: E402
from services.vision.pipeline import process_frame  # noqa: E402
from services.world.truth import load_truth, realize  # noqa: E402
from shared.geometry import compose  # noqa: E402
from shared.models import Models  # noqa: E402

OBSTACLES = [(2.0, 2.6, 0.0, 3.5), (3.8, 7.5, 2.4, 3.0), (1.0, 5.0, 4.8, 5.4)]
TARGETS_MS = {"marker": 5.0, "lines": 10.0, "render (realistic)": 30.0}


def poses(n: int, rng: np.random.Generator):
    cam = Models().camera
    out = []
    while len(out) < n:
        karel = (rng.uniform(0.3, 9.7), rng.uniform(0.3, 6.7), rng.uniform(-math.pi, math.pi))
        if any(o[0] - 0.3 <= karel[0] <= o[1] + 0.3 and o[2] - 0.3 <= karel[1] <= o[3] + 0.3 for o in OBSTACLES):
            continue
        r, b, psi = rng.uniform(0.2, 0.6), rng.uniform(-0.78, 0.78), rng.uniform(-0.78, 0.78)
        out.append((karel, compose(karel, (cam.offset_m + r * math.cos(b), -r * math.sin(b), psi))))
    return out


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    result = fn(*args, **kwargs)
    return result, (time.perf_counter() - t0) * 1e3


def write_sample(path: str) -> None:
    """The frame of docs/vision.md: Karel at (3.05, 1.35, 62°), the humanoid 0.5 m ahead."""
    models = Models()
    karel = (3.05, 1.35, math.radians(62))
    hp = compose(karel, (models.camera.offset_m + 0.42, -0.06, math.radians(15)))
    ideal = realize(load_truth({}), 1).truth.camera       # the ideal profile's noise and lens blur
    img = render(karel, hp, OBSTACLES, models, rng=1, noise_std=ideal.noise_std, blur_px=ideal.blur_px)
    found = process_frame(img, models)
    cv2.imwrite(path, draw_detections(img, found.lines, found.marker))
    print(f"wrote {path}: {len(found.lines)} lines, marker {'found' if found.marker else 'not found'}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--supersample", type=int, default=3)
    ap.add_argument("--sample", metavar="PNG", help="also write the docs' sample frame here")
    args = ap.parse_args()
    if args.sample:
        write_sample(args.sample)
    models = Models()
    cam = models.camera
    sim = realize(load_truth({}), args.seed).truth.camera    # the ideal profile's noise and lens blur
    real = realize(load_truth({"profile": "realistic"}), args.seed)
    cfg = CameraConfig()
    exposure = Exposure(models, real.camera, real.truth.camera, args.seed, OBSTACLES, cfg.exposure_samples,
                        cfg.exposure_supersample)
    calibrated = replace(models, camera=replace(cam, k1=real.truth.camera.k1, k2=real.truth.camera.k2,
                                                p1=real.truth.camera.p1, p2=real.truth.camera.p2,
                                                k3=real.truth.camera.k3))
    rng = np.random.default_rng(args.seed)
    times: dict[str, list[float]] = {"render": [], "render (realistic)": [], "marker": [], "lines": [],
                                     "lines (humanoid masked)": [], "process_frame (realistic)": []}
    detected = oblique = 0
    for karel, hp in poses(args.frames, rng):
        oblique += viewing_angle(*relative_from_poses(karel, hp, cam)) > math.radians(60)
        img, t = timed(render, karel, hp, OBSTACLES, models, rng=rng, supersample=args.supersample,
                       noise_std=sim.noise_std, blur_px=sim.blur_px)
        times["render"].append(t)

        def moving(t_ns: int, karel=karel, hp=hp) -> ScenePoses:     # 0.2 m/s, 0.5 rad/s about the frame
            dt = t_ns * 1e-9
            return ScenePoses((karel[0] + 0.2 * dt * math.cos(karel[2]), karel[1] + 0.2 * dt * math.sin(karel[2]),
                               karel[2] + 0.5 * dt), hp, 0.01, 0.05)
        real_img, t = timed(exposure.frame, moving, -int(50e6), rng)
        times["render (realistic)"].append(t)
        det, t = timed(detect_marker, img, cam, models.marker)
        times["marker"].append(t)
        detected += det is not None
        _, t = timed(detect_floor_lines, img, cam, line_width_m=models.floor.line_width_m)
        times["lines"].append(t)
        exclude = [exclusion_box(det, cam, models.marker, models.humanoid)] if det is not None else []
        _, t = timed(detect_floor_lines, img, cam, line_width_m=models.floor.line_width_m, exclude=exclude)
        times["lines (humanoid masked)"].append(t)
        _, t = timed(process_frame, real_img, calibrated)
        times["process_frame (realistic)"].append(t)
    print(f"{args.frames} frames {cam.width_px}x{cam.height_px}, supersample {args.supersample}, "
          f"marker found in {detected} ({oblique} seen > 60° off its normal; obstacles may hide others)")
    print(f"{'stage':26s} {'median ms':>10s} {'p95 ms':>8s}  target")
    ok = True
    for name, ts in times.items():
        med, p95 = float(np.median(ts)), float(np.percentile(ts, 95))
        target = TARGETS_MS.get(name if name in TARGETS_MS else name.split()[0])
        ok &= target is None or med <= target
        print(f"{name:26s} {med:10.2f} {p95:8.2f}  {'' if target is None else f'<= {target:.0f} ms'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
