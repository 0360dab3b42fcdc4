"""tandem calibrate: the lens (intrinsics) and the camera's mount on Karel (floor).

This module is the command line's own output, so it prints. See docs/calibration.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from calibration import CalibrationError
from shared.cliparse import Parser


def _grid(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"grid must be COLSxROWS (e.g. 9x6), not {text!r}") from None
    return cols, rows


def _pose(text: str) -> tuple[float, float, float]:
    try:
        x, y, th = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"pose must be X,Y,THETA_DEG (e.g. 0.5,0.5,45), not {text!r}") from None
    return x, y, math.radians(th)


def _write(out: str | None, snippet: str) -> None:
    print("\n" + snippet, end="")
    if out:
        Path(out).write_text(snippet)
        print(f"(written to {out}; paste it into your deploy file's [model.camera])")


def cmd_intrinsics(args: argparse.Namespace) -> int:
    from calibration.intrinsics import Target, calibrate

    target = Target(args.pattern, *args.grid, args.spacing_m, marker_m=args.marker_m, dictionary=args.dictionary)
    res = calibrate([Path(p) for p in args.images], target, names=list(args.images), k3=args.k3,
                    min_views=args.min_views)
    if res.missing:
        print(f"target not found in {len(res.missing)} image(s), skipped: {', '.join(res.missing)}",
              file=sys.stderr)
    print(res.report())
    _write(args.out, res.snippet())
    return 0


def cmd_floor(args: argparse.Namespace) -> int:
    from calibration.floor import calibrate_floor
    from calibration.intrinsics import read_gray
    from shared.runtime import Deployment

    dep = Deployment.load(args.deploy)
    poses = args.pose or []
    if not poses:
        raise CalibrationError("give Karel's pose with --pose X,Y,THETA_DEG (once for all frames, or per frame)")
    images = [read_gray(p) for p in args.images]
    if not images:
        raise CalibrationError("no floor frames given")
    if len(poses) == 1:
        poses = poses * len(images)
    res = calibrate_floor(images, poses, dep.model.camera, dep.model.floor, names=list(args.images),
                          max_rms_px=args.max_rms_px)
    print(res.report())
    _write(args.out, res.snippet(dep.model.camera.offset_m))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="tandem calibrate", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)

    sp = sub.add_parser("intrinsics", help="focal length, principal point and distortion from target photos")
    sp.add_argument("images", nargs="+", help="photos of the target (15-25, varied angles)")
    sp.add_argument("--pattern", choices=("chessboard", "acircles", "charuco"), default="chessboard",
                    help="the printed target's kind")
    sp.add_argument("--grid", type=_grid, required=True,
                    help="COLSxROWS: inner corners (chessboard), circles per row x rows (acircles), "
                         "squares (charuco)")
    sp.add_argument("--spacing-m", type=float, required=True,
                    help="square side (chessboard, charuco); half the centre distance in a row (acircles)")
    sp.add_argument("--marker-m", type=float, default=0.0, help="ChArUco marker side (default 0.75 x spacing)")
    sp.add_argument("--dictionary", default="DICT_5X5_100", help="ChArUco ArUco dictionary")
    sp.add_argument("--k3", action="store_true", help="estimate k3 too (strong wide-angle lenses)")
    sp.add_argument("--min-views", type=int, default=5, help="photos in which the target must be found, at least")
    sp.add_argument("--out", default=None, help="write the [model.camera] snippet to this file")
    sp.set_defaults(func=cmd_intrinsics)

    sp = sub.add_parser("floor", help="camera height, pitch, roll, yaw and lateral offset from floor-grid frames")
    sp.add_argument("images", nargs="+", help="frames of the floor grid from Karel's camera")
    sp.add_argument("--pose", type=_pose, action="append",
                    help="Karel's world pose X,Y,THETA_DEG (m, m, deg); once for all frames or once per frame")
    sp.add_argument("--deploy", default="deploy/hardware.toml",
                    help="deploy file: [model.camera] (lens + initial mount) and [model.floor] (grid)")
    sp.add_argument("--max-rms-px", type=float, default=1.0, help="reject a fit with a larger residual")
    sp.add_argument("--out", default=None, help="write the [model.camera] snippet to this file")
    sp.set_defaults(func=cmd_floor)
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    if args.what == "floor" and args.pose and len(args.pose) not in (1, len(args.images)):
        print(f"tandem calibrate: {len(args.pose)} poses for {len(args.images)} frames "
              "(give one for all, or one per frame)", file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except CalibrationError as exc:
        print(f"tandem calibrate: {exc}", file=sys.stderr)
        return 2
