"""The planner service's default viewing-angle limit is one the deployed vision demonstrably sees: realistic
frames (the realistic profile's true camera, rendered and exposed while Karel moves) with the marker seen at
the planner's limit are found by the deployed per-frame path; bench/bench_view_angle.py measures the whole
curve."""

import math
from dataclasses import replace

import numpy as np

from services.camera.config import CameraConfig
from services.camera.exposure import Exposure, ScenePoses
from services.planner.config import PlannerServiceConfig
from services.vision.features import relative_from_poses, viewing_angle
from services.vision.pipeline import process_frame
from services.world.truth import load_truth, realize
from shared.geometry import compose
from shared.models import Models


def frames_at(angle_deg: float, n: int, seed: int):
    models = Models()
    real = realize(load_truth({"profile": "realistic"}), seed)
    cfg = CameraConfig()
    exposure = Exposure(models, real.camera, real.truth.camera, seed, [], cfg.exposure_samples,
                        cfg.exposure_supersample)
    lens = real.truth.camera
    calibrated = replace(models, camera=replace(models.camera, k1=lens.k1, k2=lens.k2, p1=lens.p1, p2=lens.p2,
                                                k3=lens.k3))
    rng = np.random.default_rng(seed)
    for i in range(n):
        karel = (rng.uniform(4.0, 6.0), rng.uniform(3.4, 4.4), rng.uniform(-math.pi, math.pi))
        r, b = rng.uniform(0.25, 0.55), rng.uniform(-math.radians(40), math.radians(40))
        psi = (1 if i % 2 else -1) * math.radians(angle_deg) - b
        hp = compose(karel, (models.camera.offset_m + r * math.cos(b), -r * math.sin(b), psi))
        assert math.isclose(math.degrees(viewing_angle(*relative_from_poses(karel, hp, models.camera))), angle_deg,
                            abs_tol=1e-6)

        def moving(t_ns: int, karel=karel, hp=hp) -> ScenePoses:
            dt = t_ns * 1e-9
            return ScenePoses((karel[0] + 0.2 * dt * math.cos(karel[2]), karel[1] + 0.2 * dt * math.sin(karel[2]),
                               karel[2] + 0.5 * dt), hp, 0.01, 0.05)
        yield process_frame(exposure.frame(moving, -int(50e6), rng), calibrated).marker


def test_the_marker_is_found_at_the_planners_viewing_angle_limit():
    limit = PlannerServiceConfig().view_angle_max_deg
    found = [m is not None for m in frames_at(limit, 16, seed=21)]
    assert sum(found) >= 15, found


def test_square_on_it_is_always_found_and_edge_on_it_is_not():
    assert all(m is not None for m in frames_at(10.0, 6, seed=22))
    assert not any(m is not None for m in frames_at(88.0, 6, seed=23))    # the test can tell the two apart
