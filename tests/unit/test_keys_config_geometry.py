import math
from pathlib import Path

import numpy as np
import pytest

from services.camera.config import CameraConfig
from services.wheels.config import WheelsConfig
from shared.config import dump_toml, from_dict, load, read_toml
from shared.errors import ConfigError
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
