"""``tandem doctor`` against devices: the motor board's and the IR transmitter's firmware on pseudo-terminals
(tests/contract/conftest.py), a camera that is a video file of the floor grid written here, a missing port, a
port that never answers, a missing camera, and a running deployment's driver holding its port."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import cv2
import zenoh

from services.camera.render import render
from shared.models import Models
from tandem.cli import main
from tests.integration.harness import ROOT, write_deploy

CALIBRATED = {"width_px": 640, "height_px": 480, "focal_px": 200.0, "cu_px": 320.0, "cv_px": 240.0, "k1": 0.0,
              "k2": 0.0, "p1": 0.0, "p2": 0.0, "k3": 0.0, "height_m": 0.30, "pitch_deg": 0.0, "roll_deg": 0.0,
              "yaw_deg": 0.0, "lateral_m": 0.0}      # the simulated camera's, as both calibrations would write it


def floor_video(tmp_path, frames: int = 20) -> str:
    """A video of Karel's view of the floor grid (at (0.45, 0.5) facing 45°: four tapes) at 15 Hz."""
    path = str(tmp_path / "floor.avi")
    image = render((0.45, 0.5, math.radians(45)), None, None, Models(), rng=0)
    out = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 15, (640, 480), False)
    for _ in range(frames):
        out.write(image)
    out.release()
    return path


def hardware_deploy(tmp_path, wheels: str, ir: str, camera: str):
    """deploy/hardware.toml with these devices, the calibration and a hub port of its own."""
    return write_deploy(tmp_path, {"services": {"wheels": {"hardware": {"port": wheels}}, "ir": {"port": ir},
                                                "camera": {"source": camera}},
                                   "model": {"camera": CALIBRATED}}, source="deploy/hardware.toml")


def rows_of(text: str) -> dict[str, dict]:
    return {row["check"]: row for row in json.loads(text)["checks"]}


def test_doctor_finds_the_boards_and_a_camera_on_the_grid_ready_and_moves_nothing(pty_device, tmp_path, capsys):
    motor, ir = pty_device(firmware="motor"), pty_device(firmware="ir")
    video = floor_video(tmp_path)
    deploy, _ = hardware_deploy(tmp_path, motor.port, ir.port, video)
    assert main(["doctor", str(deploy), "--json"]) == 0
    rows = rows_of(capsys.readouterr().out)
    assert {c: r["result"] for c, r in rows.items()} == {
        "wheels": "ok", "clock: motor board": "ok", "ir": "ok", "camera": "ok", "calibration": "ok",
        "floor lines": "ok", "clock: hosts": "n/a"}, rows
    assert rows["wheels"]["target"] == motor.port and "E reports at" in rows["wheels"]["detail"]
    assert rows["ir"]["target"] == ir.port and rows["ir"]["detail"].startswith("PONG 'ir-tx 1.0'")
    assert rows["camera"]["target"] == video and rows["camera"]["detail"].endswith("640x480")
    assert "floor line(s) in a live frame" in rows["floor lines"]["detail"]
    assert rows["clock: hosts"]["detail"].startswith("one host")
    # nothing moved: the motor board heard zero speeds only, the transmitter PINGs only
    assert motor.lines() and set(motor.lines()) == {b"S 0 0*53\n"}
    assert ir.lines() and set(ir.lines()) == {b"PING\n"}


def test_doctor_names_the_missing_port_the_silent_one_and_the_missing_camera_and_exits_1(pty_device, tmp_path):
    silent = pty_device()                          # a port that opens and never answers
    missing, no_camera = str(tmp_path / "ttyNOTHERE"), str(tmp_path / "no-such-camera.avi")
    deploy, _ = hardware_deploy(tmp_path, missing, silent.port, no_camera)
    out = subprocess.run([sys.executable, "-m", "tandem", "doctor", str(deploy), "--timeout", "1", "--json"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 1, out.stderr
    rows = rows_of(out.stdout)
    assert {c: r["result"] for c, r in rows.items()} == {
        "wheels": "problem", "clock: motor board": "n/a", "ir": "problem", "camera": "problem",
        "calibration": "ok", "floor lines": "n/a", "clock: hosts": "n/a"}, rows
    assert rows["wheels"]["target"] == missing and f"{missing}: cannot open the port" in rows["wheels"]["detail"]
    assert rows["ir"]["target"] == silent.port
    assert f"on {silent.port}: no 'PONG' answer to 'PING' within 0.8 s" in rows["ir"]["detail"]
    assert rows["camera"]["target"] == no_camera and repr(no_camera) in rows["camera"]["detail"]
    assert all(rows[c]["fix"] for c in ("wheels", "ir", "camera"))
    assert silent.lines() and set(silent.lines()) == {b"PING\n"}      # the handshake was tried, again and again


def test_doctor_leaves_alone_the_port_of_a_running_driver(tmp_path, capsys):
    deploy, port = hardware_deploy(tmp_path, str(tmp_path / "ttyHELD"), str(tmp_path / "ttyIR"),
                                   str(tmp_path / "none.avi"))
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    with zenoh.open(cfg) as hub:                   # a deployment whose wheels driver is alive
        token = hub.liveliness().declare_token("tandem/alive/wheels")
        assert main(["doctor", str(deploy), "--json"]) == 1
        token.undeclare()
    rows = rows_of(capsys.readouterr().out)
    assert rows["wheels"]["result"] == "n/a" and "the running deployment's wheels service holds" in rows["wheels"]["detail"]
    assert rows["ir"]["result"] == "problem"       # the others are checked as ever
