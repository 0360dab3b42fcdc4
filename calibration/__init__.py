"""Calibration of Karel's webcam: the lens (intrinsics) and the mount on Karel (floor).

:mod:`calibration.intrinsics` finds focal length, principal point and the
OpenCV distortion (k1, k2, p1, p2, k3) from photos of a planar target;
:mod:`calibration.floor` finds the mount (height, pitch, roll, yaw, lateral
offset) from frames of the floor grid taken at a known pose of Karel.
Both are pure functions raising :class:`CalibrationError` on bad input;
:mod:`calibration.cli` is the thin ``tandem calibrate`` layer.
"""

from shared.errors import TandemError


class CalibrationError(TandemError):
    """Input that would give no calibration, or a silently bad one."""


def toml_snippet(values: dict, comment: str = "") -> str:
    """A ``[model.camera]`` TOML snippet with ``values`` (floats printed with enough digits)."""
    lines = [f"# {c}" for c in comment.splitlines() if c] + ["[model.camera]"]
    for k, v in values.items():
        if isinstance(v, bool) or isinstance(v, int):
            lines.append(f"{k} = {v}")
        else:
            lines.append(f"{k} = {float(v):.8g}")
    return "\n".join(lines) + "\n"
