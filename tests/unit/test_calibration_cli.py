"""``tandem calibrate``: the thin command-line layer (exit codes, snippets)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from tandem.cli import main
from tests.unit.test_calibration_floor import TRUE_MOUNT, frames


def test_floor_command_writes_a_snippet(tmp_path, capsys):
    pose = (0.45, 0.5, 45.0)
    img = frames(TRUE_MOUNT, [(pose[0], pose[1], math.radians(pose[2]))], seed=9)[0]
    path = tmp_path / "floor.png"
    cv2.imwrite(str(path), img)
    out = tmp_path / "camera.toml"
    deploy = tmp_path / "deploy.toml"          # the frames' lens: no distortion
    deploy.write_text("\n".join(line for line in open("deploy/sim.toml").read().splitlines()
                                if not line.startswith(("k1 =", "k2 ="))))
    rc = main(["calibrate", "floor", str(path), "--pose", "0.45,0.5,45", "--deploy", str(deploy),
               "--out", str(out)])
    assert rc == 0
    text = out.read_text()
    assert text.count("[model.camera]") == 1
    vals = dict(line.split(" = ") for line in text.splitlines() if " = " in line)
    assert abs(float(vals["height_m"]) - TRUE_MOUNT["height_m"]) < 0.002
    assert abs(float(vals["pitch_deg"]) - TRUE_MOUNT["pitch_deg"]) < 0.1
    assert "residual" in capsys.readouterr().out


def test_bad_input_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"nope")
    assert main(["calibrate", "intrinsics", str(bad), "--grid", "9x6", "--spacing-m", "0.025"]) == 2
    assert "not a readable image" in capsys.readouterr().err
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    assert main(["calibrate", "intrinsics", *[str(blank)] * 5, "--grid", "9x6", "--spacing-m", "0.025"]) == 2
    assert "only 0 usable" in capsys.readouterr().err
    assert main(["calibrate", "floor", str(blank), "--pose", "0.5,0.5,45", "--deploy", "deploy/sim.toml"]) == 2
    assert "too few floor tapes" in capsys.readouterr().err
