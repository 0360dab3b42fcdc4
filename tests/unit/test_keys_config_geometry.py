import math
from pathlib import Path

import numpy as np
import pytest

from services.camera.config import CameraConfig
from services.wheels.config import WheelsConfig
from shared.config import dump_toml, from_dict, load, read_toml
from shared.errors import ConfigError, UnknownKeyError
from shared.geometry import compose, compose_jacobians, inverse, relative, wrap
from shared.keys import KEYS, Keys
from shared.runtime import Deployment
from tandem.launcher import validate_services


# --- keys -------------------------------------------------------------------
def test_keys_live_under_the_namespace():
    k = Keys("lab2")
    assert k.karel_pose == "lab2/karel/pose"
    assert k.ticks == "lab2/karel/wheels/ticks"
    assert k.alive("wheels") == "lab2/alive/wheels"
    assert k.everything == "lab2/**"
    assert all(getattr(k, name).startswith("lab2/") for name in KEYS)


def test_key_inverse_lookup_and_unknown_names():
    k = Keys()
    assert k.name_of(k.humanoid_pose) == "humanoid_pose"
    assert k.schema_of(k.ticks) == "karel.ticks"
    assert k.name_of("tandem/nothing/here") is None
    with pytest.raises(AttributeError):
        _ = k.no_such_key


@pytest.mark.parametrize("ns", ["", "/tandem", "tandem/", "a*b"])
def test_bad_namespace_rejected(ns):
    with pytest.raises(ValueError):
        Keys(ns)


def test_keys_are_unique():
    paths = [p for p, _, _ in KEYS.values()]
    assert len(paths) == len(set(paths))


# --- config -----------------------------------------------------------------
def test_unknown_key_names_file_and_key(tmp_path):
    f = tmp_path / "d.toml"
    f.write_text("[services.wheels]\nrate_hzz = 50.0\n")
    with pytest.raises(ConfigError, match=r"d\.toml: services\.wheels: unknown key 'rate_hzz'"):
        load(WheelsConfig, f, "services.wheels")


def test_mistyped_value_names_the_key(tmp_path):
    f = tmp_path / "d.toml"
    f.write_text('[services.wheels]\nrate_hz = "fast"\n')
    with pytest.raises(ConfigError, match=r"services\.wheels\.rate_hz: expected float, got str"):
        load(WheelsConfig, f, "services.wheels")


def test_literal_and_range_errors_name_the_key():
    with pytest.raises(ConfigError, match="backend: expected one of"):
        from_dict(WheelsConfig, {"backend": "usb"}, "x.toml:")
    with pytest.raises(ConfigError, match=r"x\.toml: rate_hz: must be > 0, got -1\.0"):
        from_dict(WheelsConfig, {"rate_hz": -1.0}, "x.toml:")
    with pytest.raises(ConfigError, match=r"services\.camera\.latency_offset_ms: must be >= 0 and < 2000"):
        from_dict(CameraConfig, {"latency_offset_ms": 2500.0}, "d.toml: services.camera")
    with pytest.raises(ConfigError, match="must be > 0, got nan"):
        from_dict(WheelsConfig, {"rate_hz": float("nan")}, "x.toml:")


# (section class, where, table, key the error names, its message, the boundary value accepted before and now)
RANGE_CASES = [
    ("models", "model", {"camera": {"height_m": 0.0}}, "model.camera.height_m", "must be > 0, got 0.0",
     {"camera": {"height_m": 1e-9}}),
    ("models", "model", {"camera": {"roll_deg": -45.01}}, "model.camera.roll_deg", "must be >= -45 and <= 45",
     {"camera": {"roll_deg": -45.0, "yaw_deg": 45.0}}),
    ("models", "model", {"camera": {"pitch_deg": 60.0}}, "model.camera.pitch_deg", "must be > -60 and < 60",
     {"camera": {"pitch_deg": -59.99}}),
    ("models", "model", {"camera": {"width_px": 0}}, "model.camera.width_px", "must be > 0, got 0",
     {"camera": {"width_px": 1}}),
    ("models", "model", {"karel": {"ticks_per_rev": 0}}, "model.karel.ticks_per_rev", "must be > 0, got 0",
     {"karel": {"ticks_per_rev": 1}}),
    ("models", "model", {"marker": {"diag_h_m": -0.01}}, "model.marker.diag_h_m", "must be > 0",
     {"marker": {"diag_h_m": 0.001}}),
    ("models", "model", {"humanoid": {"turn_rate_radps": 0}}, "model.humanoid.turn_rate_radps", "must be > 0",
     {"humanoid": {"turn_rate_radps": 1e-6}}),
    ("models", "model", {"floor": {"spacing_m": 0.0}}, "model.floor.spacing_m", "must be > 0",
     {"floor": {"spacing_m": 0.001}}),
    ("truth", "world", {"camera": {"focal_draw_frac": 0.5}}, "world.camera.focal_draw_frac",
     "must be >= 0 and < 0.5, got 0.5", {"camera": {"focal_draw_frac": 0.0}}),
    ("truth", "world", {"camera": {"cu_px": -1.0}}, "world.camera.cu_px", "must be >= 0", {"camera": {"cu_px": 0.0}}),
    ("truth", "world", {"camera": {"latency_ms": 2000.0}}, "world.camera.latency_ms", "must be >= 0 and < 2000",
     {"camera": {"latency_ms": 1999.9}}),
    ("truth", "world", {"karel": {"wheel_radius_left_frac": -0.2}}, "world.karel.wheel_radius_left_frac",
     "must be > -0.2 and < 0.2", {"karel": {"wheel_radius_left_frac": -0.199, "wheel_radius_right_frac": 0.199}}),
    ("truth", "world", {"karel": {"ticks_per_rev": 0}}, "world.karel.ticks_per_rev", "must be > 0",
     {"karel": {"ticks_per_rev": 1, "motor_lag_s": 0.0}}),
    ("truth", "world", {"humanoid": {"roll_deg": 45.0}}, "world.humanoid.roll_deg", "must be >= 0 and < 45",
     {"humanoid": {"roll_deg": 0.0, "sway_m": 0.0}}),
    ("truth", "world", {"humanoid": {"body_width_m": float("inf")}}, "world.humanoid.body_width_m",
     "must be >= 0, got inf", {"humanoid": {"body_width_m": 0.0}}),
]


def _section_class(name):
    from services.world.truth import WorldTruth
    from shared.models import Models

    return {"models": Models, "truth": WorldTruth}[name]


@pytest.mark.parametrize("name, where, bad, key, message, boundary", RANGE_CASES)
def test_model_and_truth_ranges_name_the_key_and_keep_their_boundaries(name, where, bad, key, message, boundary):
    cls = _section_class(name)
    with pytest.raises(ConfigError) as err:
        from_dict(cls, bad, f"d.toml: {where}")
    assert str(err.value).startswith(f"d.toml: {key}: {message}")
    from_dict(cls, boundary, f"d.toml: {where}")                   # accepted before, accepted now


def test_rules_between_fields_stay_and_name_their_section():
    from services.world.truth import WorldTruth
    from shared.models import Models

    with pytest.raises(ConfigError, match=r"d\.toml: model\.marker: the light patch must be larger"):
        from_dict(Models, {"marker": {"patch_width_m": 0.08}}, "d.toml: model")
    with pytest.raises(ConfigError, match=r"d\.toml: model\.floor: bad floor grid extent"):
        from_dict(Models, {"floor": {"x_max_m": 0.0}}, "d.toml: model")
    with pytest.raises(ConfigError, match=r"world\.camera: \|pitch_deg\| \+ pitch_draw_deg must be < 60"):
        from_dict(WorldTruth, {"camera": {"pitch_deg": -59.0, "pitch_draw_deg": 1.0}}, "d.toml: world")
    from_dict(WorldTruth, {"camera": {"pitch_deg": -58.9, "pitch_draw_deg": 1.0}}, "d.toml: world")
    with pytest.raises(ConfigError, match=r"world\.humanoid: ir_loss_frac \+ ir_loss_wide_frac must be < 1"):
        from_dict(WorldTruth, {"humanoid": {"ir_loss_frac": 0.6, "ir_loss_wide_frac": 0.4}}, "d.toml: world")
    from_dict(WorldTruth, {"humanoid": {"ir_loss_frac": 0.6, "ir_loss_wide_frac": 0.39}}, "d.toml: world")


def test_map_and_bus_rules_still_name_the_key(tmp_path):
    from shared.bus import BusConfig
    from shared.maps import load_map

    f = tmp_path / "m.toml"
    f.write_text("x_min_m = 0.0\nx_max_m = 4.0\ny_min_m = 0.0\ny_max_m = 3.0\n"
                 '[[obstacles]]\nname = "box"\nx_min_m = 1.0\nx_max_m = 1.0\ny_min_m = 1.0\ny_max_m = 2.0\n')
    with pytest.raises(ConfigError, match=r"m\.toml: obstacles\[0\]: obstacle 'box': x_max_m \(1\.0\) must exceed"):
        load_map(f)
    f.write_text(f.read_text().replace("x_max_m = 1.0", "x_max_m = 1.5"))
    assert load_map(f).obstacles[0].x_max_m == 1.5
    with pytest.raises(ConfigError, match=r"d\.toml: bus: endpoint 'localhost' must look like"):
        from_dict(BusConfig, {"connect": ["localhost"]}, "d.toml: bus")


def test_models_built_in_code_are_checked_where_they_are_used():
    from services.executor.config import ExecutorConfig
    from services.executor.core import Executor
    from shared.models import HumanoidModel, KarelModel, Models

    with pytest.raises(ConfigError, match=r"^model\.karel\.ticks_per_rev: must be > 0, got 0$"):
        Executor(ExecutorConfig(), Models(karel=KarelModel(ticks_per_rev=0)))
    with pytest.raises(ConfigError, match=r"^model\.humanoid\.walk_speed_mps: must be > 0"):
        Executor(ExecutorConfig(), Models(humanoid=HumanoidModel(walk_speed_mps=-0.1)))
    Executor(ExecutorConfig(), Models(karel=KarelModel(ticks_per_rev=1)))

    from services.wheels.hardware import SerialWheels

    with pytest.raises(ConfigError, match=r"^model\.karel\.wheel_separation_m: must be > 0"):
        SerialWheels("/dev/nonexistent-tandem-port", KarelModel(wheel_separation_m=0.0))   # before the port opens


def test_every_config_default_is_inside_its_declared_range():
    import importlib
    import pkgutil

    import services

    checked = 0
    for mod in pkgutil.iter_modules(services.__path__):
        try:
            cls = importlib.import_module(f"services.{mod.name}.config").CONFIG
        except ModuleNotFoundError:
            continue
        from_dict(cls, {}, f"services.{mod.name}:")           # raises when a default breaks its own range
        checked += 1
    assert checked >= 10
    from_dict(_section_class("models"), {}, "model:")
    from_dict(_section_class("truth"), {}, "world:")


def test_int_accepted_as_float_but_bool_is_not():
    assert from_dict(WheelsConfig, {"rate_hz": 50}, "x:").rate_hz == 50.0
    with pytest.raises(ConfigError):
        from_dict(WheelsConfig, {"rate_hz": True}, "x:")


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        read_toml(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[x\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        read_toml(bad)


def test_deploy_file_validated_whole(tmp_path):
    f = tmp_path / "d.toml"
    f.write_text("[services.world]\nrate_hz = 100.0\nbogus = 1\n")
    with pytest.raises(ConfigError, match="services.world: unknown key 'bogus'"):
        validate_services(Deployment.load(f))
    f.write_text("[sevices.world]\n")
    with pytest.raises(ConfigError, match=r"unknown section \[sevices\]"):
        Deployment.load(f)
    f.write_text("[model.camera]\nfocal_px = 0.0\n")
    with pytest.raises(ConfigError, match="model.camera"):
        Deployment.load(f)


@pytest.mark.parametrize("path", sorted(str(p) for p in Path("deploy").glob("*.toml")))
def test_shipped_deploy_files_validate(path):
    assert validate_services(Deployment.load(path))


def test_dump_toml_round_trips(tmp_path):
    data = read_toml("deploy/sim.toml")
    f = tmp_path / "r.toml"
    f.write_text(dump_toml(data))
    assert read_toml(f) == data


# --- geometry ---------------------------------------------------------------
def test_wrap_range():
    a = wrap(np.linspace(-20, 20, 401))
    assert np.all(a >= -math.pi) and np.all(a < math.pi)
    assert math.isclose(float(wrap(3 * math.pi / 2)), -math.pi / 2)


def test_compose_inverse_identity():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform([-5, -5, -4], [5, 5, 4])
        b = rng.uniform([-5, -5, -4], [5, 5, 4])
        np.testing.assert_allclose(compose(a, inverse(a)), [0, 0, 0], atol=1e-12)
        np.testing.assert_allclose(compose(a, relative(a, b))[:2], b[:2], atol=1e-12)
        assert abs(float(wrap(compose(a, relative(a, b))[2] - b[2]))) < 1e-12


def test_compose_known_value():
    np.testing.assert_allclose(compose([1, 2, math.pi / 2], [1, 0, 0]), [1, 3, math.pi / 2 - 2 * math.pi * 0], atol=1e-12)


def test_compose_jacobians_match_finite_differences():
    a, b, h = np.array([0.3, -1.2, 0.7]), np.array([0.5, 0.2, -0.4]), 1e-6
    ja, jb = compose_jacobians(a, b)
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        np.testing.assert_allclose((compose(a + d, b) - compose(a - d, b)) / (2 * h), ja[:, i], atol=1e-6)
        np.testing.assert_allclose((compose(a, b + d) - compose(a, b - d)) / (2 * h), jb[:, i], atol=1e-6)


def test_a_typed_key_resolves_from_a_name_a_path_or_a_full_key_and_an_unknown_one_names_close_matches():
    k = Keys("lab")
    assert k.resolve("ticks") == k.resolve("karel/wheels/ticks") == k.resolve("lab/karel/wheels/ticks") == k.ticks
    assert k.resolve("karel/**") == "lab/karel/**" and k.resolve("service/vision/status") == k.status_of("vision")
    with pytest.raises(UnknownKeyError, match=r"did you mean karel/pose"):
        k.resolve("karel/poze")
    with pytest.raises(UnknownKeyError, match="tandem keys"):
        k.resolve("nosuchkey")


def test_echo_of_an_unknown_key_is_one_line_with_the_fix_not_a_traceback(capsys):
    from tandem.cli import main

    assert main(["echo", "humanoid/pos", "--seconds", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tandem: no bus key 'humanoid/pos'; did you mean humanoid/pose"), err
