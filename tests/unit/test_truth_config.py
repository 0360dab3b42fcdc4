"""The simulated world's truth: profiles, overrides, errors naming file and key, seeded draws."""

from __future__ import annotations

import math

import pytest

from services.world.truth import PROFILES_DIR, WorldTruth, load_truth, realize, resolved_section
from shared.config import read_toml
from shared.errors import ConfigError
from shared.runtime import Deployment


def test_both_profiles_load_and_differ():
    ideal = load_truth({"profile": "ideal"}, "d.toml")
    real = load_truth({"profile": "realistic"}, "d.toml")
    assert ideal.camera.distortion_residual_px == 0 and ideal.camera.latency_jitter_ms == 0
    assert ideal.camera.exposure_ms == 0 and ideal.camera.pitch_draw_deg == 0 and ideal.karel.motor_lag_s == 0
    assert real.camera.k1 < -0.2 and 50 <= real.camera.latency_ms <= 150
    assert real.karel.motor_lag_s > 0 and real.humanoid.ir_loss_frac > 0
    assert load_truth({}, "d.toml") == ideal             # no profile: ideal


def test_override_replaces_one_key_only():
    base = load_truth({"profile": "realistic"}, "d.toml")
    t = load_truth({"profile": "realistic", "camera": {"pitch_deg": 1.0}}, "d.toml")
    assert t.camera.pitch_deg == 1.0 and t.camera.k1 == base.camera.k1 and t.karel == base.karel


@pytest.mark.parametrize("section, needle", [
    ({"profile": "realistic", "camera": {"pitch_degg": 1.0}}, "world.camera: unknown key 'pitch_degg'"),
    ({"profile": "realistic", "karel": {"motor_lag_s": "slow"}}, "world.karel.motor_lag_s: expected float"),
    ({"profile": "realistic", "camera": {"drop_fraction": 1.5}},
     "world.camera.drop_fraction: must be >= 0 and < 1, got 1.5"),
    ({"profile": "realistic", "humanoid": {"ir_loss_frac": -0.1}}, "world.humanoid.ir_loss_frac: must be >= 0"),
    ({"profile": "realistic", "humanoid": {"ir_loss_frac": 0.5, "ir_loss_wide_frac": 0.5}},
     "world.humanoid: ir_loss_frac + ir_loss_wide_frac must be < 1"),
    ({"profile": "realistic", "camera": {"pitch_deg": 59.5}}, "world.camera: |pitch_deg| + pitch_draw_deg must be < 60"),
    ({"profile": "nosuch"}, "world.profile: no profile 'nosuch'"),
    ({"profile": 3}, "world.profile: expected str"),
    ({"profile": "ideal", "lidar": {}}, "world: unknown key 'lidar'"),
])
def test_bad_keys_name_file_and_key(section, needle):
    with pytest.raises(ConfigError) as err:
        load_truth(section, "deploy/x.toml")
    assert str(err.value).startswith("deploy/x.toml: ") and needle in str(err.value)


def test_deploy_file_world_section(tmp_path):
    p = tmp_path / "d.toml"
    p.write_text('[world]\nprofile = "realistic"\n[world.camera]\nheight_m = 0.31\n')
    dep = Deployment.load(p)
    assert load_truth(dep.world, dep.path).camera.height_m == 0.31
    p.write_text('world = 3\n')
    with pytest.raises(ConfigError, match=r"\[world\] must be a table"):
        Deployment.load(p)


def test_launch_stops_on_a_bad_world_key(tmp_path):
    from tandem.launcher import Launcher

    text = (PROFILES_DIR.parents[0] / "sim.toml").read_text()
    p = tmp_path / "d.toml"
    p.write_text(text + '\n[world.karel]\nwheel_radius_mm = 50.0\n')
    with pytest.raises(ConfigError, match=r"world.karel: unknown key 'wheel_radius_mm'"):
        Launcher(p)


def test_resolved_section_needs_no_profile_file():
    sec = resolved_section({"profile": "realistic", "camera": {"pitch_deg": 0.5}}, "d.toml")
    assert sec["profile"] == ""
    assert load_truth(sec, "run/config.toml") == load_truth({"profile": "realistic", "camera": {"pitch_deg": 0.5}})


def test_draws_are_seeded_and_within_their_bounds():
    t = load_truth({"profile": "realistic"})
    a, b, c = realize(t, 7), realize(t, 7), realize(t, 8)
    assert a == b and a.camera != c.camera
    draws = [realize(t, s) for s in range(40)]
    pitches = [d.camera.pitch_deg for d in draws]
    assert max(abs(p) for p in pitches) <= 1.0 and max(pitches) - min(pitches) > 1.0
    assert all(abs(d.camera.height_m - 0.30) <= 0.01 for d in draws)
    assert all(abs(d.camera.fx / 200.0 - 1) <= 0.02 for d in draws)
    assert all(abs(d.karel.separation_m / 0.30 - 1) <= 0.02 for d in draws)
    assert all(50 <= d.camera_latency_ms <= 150 for d in draws)
    assert all(abs(d.humanoid.speed_gain - 1) <= 0.15 for d in draws)
    assert all(abs(math.degrees(d.humanoid.drift_rad_per_m)) <= 5 for d in draws)


def test_calibration_residual_is_the_configured_rms():
    from dataclasses import replace

    t = load_truth({"profile": "realistic"})
    for seed in (1, 2, 3):
        cam = realize(t, seed).camera
        nominal = replace(cam, k1=t.camera.k1, k2=t.camera.k2, p1=t.camera.p1, p2=t.camera.p2, k3=t.camera.k3)
        assert cam.distortion_rms_px(nominal) == pytest.approx(0.3, rel=0.05)


def test_ideal_profile_matches_the_assumed_models():
    """The ideal world is the nominal one of deploy/sim.toml's [model.*]."""
    model = read_toml(PROFILES_DIR.parents[0] / "sim.toml")["model"]["camera"]
    cam = realize(load_truth({"profile": "ideal"}), 7).camera
    assert (cam.fx, cam.height_m, cam.forward_m, cam.pitch_deg) == (
        model["focal_px"], model["height_m"], model["offset_m"], model["pitch_deg"])
    assert (cam.k1, cam.k2, cam.p1, cam.p2, cam.k3) == (model.get("k1", 0), model.get("k2", 0), 0, 0, 0)
    assert WorldTruth().camera.latency_ms == 0
