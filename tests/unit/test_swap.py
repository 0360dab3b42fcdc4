"""``tandem swap``'s pure parts: the settings from the command line, the new section and its check before anything
stops; and what the estimators say while a driver is swapped (a gap in their inputs)."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.deployed import build, deployment
from shared import topics
from shared.config import read_toml
from shared.errors import ConfigError
from shared.localbus import LocalBus
from shared.messages import Lines, Marker, Ticks
from tandem.swap import check_swap, parse_settings, swapped_section
from tests.integration.harness import ROOT

SIM = read_toml(ROOT / "deploy/sim.toml")["services"]


def test_settings_are_toml_values_or_else_text():
    assert parse_settings(["hardware.port=/dev/ttyACM1", "rate_hz=30", "replay.loop=true", 'sources=["teleop"]',
                           "replay.recording = recordings/a b"]) == {
        "hardware.port": "/dev/ttyACM1", "rate_hz": 30, "replay.loop": True, "sources": ["teleop"],
        "replay.recording": "recordings/a b"}
    with pytest.raises(ConfigError, match=r"--set 'rate_hz': expected KEY=VALUE"):
        parse_settings(["rate_hz"])


def test_the_new_section_changes_the_backend_and_the_dotted_keys_only():
    wheels = SIM["wheels"]
    section = swapped_section(wheels, "hardware", {"hardware.port": "/dev/pts/9", "rate_hz": 40.0})
    assert section == {**wheels, "backend": "hardware", "rate_hz": 40.0, "hardware": {"port": "/dev/pts/9"}}
    assert wheels["backend"] == "sim" and "hardware" not in wheels         # the running section is left alone
    cfg = check_swap("wheels", "services.wheels", section)
    assert (cfg.backend, cfg.hardware.port, cfg.hardware.baud, cfg.rate_hz) == ("hardware", "/dev/pts/9", 115200, 40.0)
    camera = check_swap("camera", "services.camera", swapped_section(
        SIM["camera"], "replay", {"replay.recording": "recordings/run-1"}))
    assert (camera.backend, camera.replay.recording, camera.replay.loop, camera.rate_hz) == (
        "replay", "recordings/run-1", False, 15.0)


@pytest.mark.parametrize("name, backend, settings, error", [
    ("wheels", "usb", {}, r"^services\.wheels\.backend: expected one of \['sim', 'hardware', 'replay'\], got 'usb'$"),
    ("wheels", "hardware", {"hardware.prot": "/dev/x"}, r"^services\.wheels\.hardware: unknown key 'prot' \(known: "),
    ("camera", "sim", {"rate_hz": "fast"}, r"^services\.camera\.rate_hz: expected float, got str$"),
    ("ir", "replay", {}, r"^services\.ir: replay\.recording must name a run folder or its bus\.mcap"),
    ("ir", "hardware", {"backend": "sim"}, r"^--set backend: give the backend as --backend$"),
    ("camera", "sim", {"launch.nice": 0}, r"^--set launch\.nice: a swap does not change how the launcher runs"),
])
def test_a_swap_that_cannot_run_is_refused_naming_the_key(name, backend, settings, error):
    with pytest.raises(ConfigError, match=error):
        check_swap(name, f"services.{name}", swapped_section(SIM[name], backend, settings))


def test_the_estimators_say_which_input_went_silent():
    """A driver swap is a gap in an estimator's inputs: Karel's EKF says odometry only (no lines) or no wheels,
    the humanoid's filter how old its newest frame is (a silent camera, not a hidden marker)."""
    dep = deployment(ROOT / "deploy/sim.toml")
    bus = LocalBus()
    ekf, hkf = bus.add(build("karel_ekf", dep)), bus.add(build("humanoid_kf", dep))
    ekf_status, hkf_status = [], []
    bus.tap(topics.KAREL_EKF_STATUS, ekf_status.append)
    bus.tap(topics.HUMANOID_KF_STATUS, hkf_status.append)
    t0 = bus.now_ns

    def feed(seconds: float, lines: bool, ticks: bool) -> None:
        end = bus.now_ns + int(seconds * 1e9)
        while bus.now_ns < end:
            if ticks:
                bus.publish(topics.TICKS, Ticks(stamp_ns=bus.now_ns, right=0, left=0, ticks_per_rev=4096))
            if lines and (bus.now_ns - t0) % 60_000_000 == 0:
                bus.publish(topics.LINES, Lines(stamp_ns=bus.now_ns, lines=_empty(2), segments=_empty(4)))
                bus.publish(topics.MARKER, Marker(stamp_ns=bus.now_ns, found=False, points=_empty(2),
                                                  features=_empty()))
            bus.run_for(0.02)

    feed(2.5, lines=True, ticks=True)
    assert ekf_status[-1].state == "running" and ekf_status[-1].fields["lines_age_s"] < 0.1
    assert hkf_status[-1].fields["frame_age_s"] < 0.1
    feed(2.0, lines=False, ticks=True)                     # the camera swapped out: no frames, no lines
    last = ekf_status[-1]
    assert last.state == "odometry only" and last.fields["lines_age_s"] > 1.0 and last.fields["ticks_age_s"] < 0.1
    assert hkf_status[-1].fields["frame_age_s"] > 1.0 and hkf_status[-1].fields["marker_lost"]
    feed(2.0, lines=False, ticks=False)                    # and the wheels too
    assert ekf_status[-1].state == "no wheels" and ekf_status[-1].fields["ticks_age_s"] > 1.0
    feed(1.5, lines=True, ticks=True)                      # both back
    assert ekf_status[-1].state == "running"
    assert ekf.counters.get("handler_errors", 0) == 0 and hkf.counters.get("handler_errors", 0) == 0


def _empty(*cols: int) -> np.ndarray:
    return np.zeros((0, *cols))
