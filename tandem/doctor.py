"""``tandem doctor DEPLOY``: is a hardware deployment ready for a mission? One row per check, with the fix.

Each check opens what its driver opens, with the driver's own code: the motor board through
:class:`~services.wheels.hardware.SerialWheels` (its open, zero speeds and wait for the first ``E`` report),
the IR transmitter through :class:`~services.ir.protocol.IrTransmitter` (its ``PING``/``PONG`` handshake),
the camera through :class:`~services.camera.backends.CvCamera`, a live frame through vision's pipeline
(:func:`services.vision.pipeline.process_frame`). The rows (docs/hardware.md §6):

==================  ==============================  ==========================================================
check               target                          ok when
==================  ==============================  ==========================================================
wheels              ``[services.wheels.hardware]``  the port opens, ``E`` reports come at 50 Hz (±10 %), no
                    ``port``                        ``ERR`` and no bad line; the firmware's name when its
                                                    ``HELLO`` is seen (the board sends it only at boot)
clock: motor board  the same port                   the board's timer (``mcu_time_us``) runs at the host
                                                    clock's rate within 5 %: it counts microseconds
ir                  ``[services.ir] port``          ``PING`` answered with ``PONG <firmware>`` (the
                                                    handshake), and a second ``PING`` too
camera              ``[services.camera] source``    it opens and gives a second's frames at >= 90 % of
                                                    ``rate_hz``, at ``[model.camera]``'s width x height
calibration         ``[model.camera]`` of DEPLOY    both calibrations' keys are there and plausible
                                                    (:func:`calibration_problems`)
floor lines         the camera's source             vision finds a floor line in a live frame
clock: hosts        the bus endpoint                one host; or a deployment running on several hosts,
                                                    each service's status stamped within 50 ms of this
                                                    host's clock
==================  ==============================  ==========================================================

A driver on its ``sim`` backend is reported as ``sim (not checked)``; a row that does not apply says
``n/a`` and why. Exit code 0 when no row is a problem, 1 otherwise (2: a bad deploy file or option).

**It never hangs.** The serial checks end by the drivers' own timeouts, cut to ``--timeout``; every check
runs in a thread of its own (all at once), and one still busy at ``--timeout`` (a camera URL that does not
answer) is a problem naming what it tried; its thread is left behind.

**It moves nothing.** The motor board hears zero speeds only (``S 0 0``, as at every open), the IR
transmitter only ``PING``.

**It shares no device.** It first asks the bus (``[bus]`` of DEPLOY, ``--port``): a driver service alive
in a running deployment holds its port or camera, and its row is ``n/a`` (stop the deployment to check
the device). The same survey compares the clocks (the hosts' row): a status is stamped with its service's
clock when it is published (every second), so arrival minus stamp is the offset between the two clocks
plus the bus latency (a millisecond or two on a LAN); the smallest over 1.2 s is taken per service. On one
host (every endpoint of ``[bus]`` on loopback) all processes share one clock and the row is ``n/a``. The
IR protocol carries no time; the motor board's ``E`` reports do, hence its clock row (a timer in other
units would make every encoder stamp wrong; the driver itself follows a slow drift, ``clock_drift_ppm``,
which a one-second window cannot measure).

This module is the command line's own output, so it prints.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import threading
import time
from collections.abc import Callable, Collection, Iterable
from dataclasses import asdict, dataclass

import cv2
import numpy as np
import zenoh

from calibration.floor import PARAMS as MOUNT_KEYS
from calibration.intrinsics import LENS_KEYS
from services.camera.backends import CameraError, CvCamera
from services.camera.config import CameraConfig
from services.ir.config import IrConfig
from services.ir.protocol import IrDeviceError, IrTransmitter
from services.vision.config import VisionConfig
from services.vision.pipeline import process_frame
from services.wheels.config import WheelsConfig
from services.wheels.hardware import SerialWheels, WheelsDeviceError
from shared import codec
from shared.bus import Bus, BusConfig
from shared.errors import DecodeError
from shared.models import Models
from shared.runtime import Deployment, read_deploy
from tandem.introspect import NothingRunning, connected, endpoint_of, survey

OK, PROBLEM, NA, SIM = "ok", "problem", "n/a", "sim (not checked)"
E_RATE_HZ = 50.0               # the motor board's report rate (docs/protocols.md §2.3)
E_RATE_TOLERANCE = 0.10
MCU_CLOCK_TOLERANCE = 0.05     # its timer against the host clock: catches other units, not a slow drift
CAMERA_RATE_FRACTION = 0.9
HOST_CLOCK_LIMIT_S = 0.05      # a service's status stamps against this host's clock
HOST_CLOCK_WINDOW_S = 1.2      # statuses go out every second
GRACE_S = 1.0                  # a check's own timeouts end it within --timeout; it is cut off after this more

# plausible [model.camera] values (calibration_problems)
FOV_DEG = (30.0, 150.0)        # horizontal field of view: a telephoto below, a fisheye above
CENTRE_FRACTION = 0.10         # the principal point within this fraction of the image's size of its centre
HEIGHT_M = (0.05, 1.5)         # the lens above the floor
MIN_FLOOR_FRACTION = 0.25      # of the image's rows below the horizon (the floor lines are there)
MAX_MOUNT_DEG = {"roll_deg": 10.0, "yaw_deg": 15.0}    # mounted roughly level and looking forward
MAX_TANGENTIAL = 0.02          # |p1|, |p2|: a webcam's are ~1e-3; more is a fit gone wrong

LENS_FIX = ("tandem calibrate intrinsics photos/*.png --pattern chessboard --grid 9x6 --spacing-m 0.025 "
            "--out lens.toml, then paste it into [model.camera] (docs/calibration.md §1)")
MOUNT_FIX = ("tandem calibrate floor f1.png --pose X,Y,THETA_DEG --deploy {deploy} --out mount.toml, then "
             "paste it into [model.camera] (docs/calibration.md §2)")
WHEELS_FIX = ("plug the motor board in, check [services.wheels.hardware] port and baud (ls /dev/serial/by-id), "
              "flash its firmware (docs/hardware.md §4)")
IR_FIX = ("plug the IR transmitter in, check [services.ir] port and baud (ls /dev/serial/by-id), "
          "flash its firmware (docs/hardware.md §4)")

log = logging.getLogger("doctor")


@dataclass(frozen=True)
class Finding:
    """One row: what was checked, on what (the port, source, file or endpoint tried), the result, what was
    seen and, for a problem, the fix."""
    check: str
    target: str
    result: str
    detail: str
    fix: str = ""


def verdict(check: str, target: str, problems: list[tuple[str, str]], seen: str) -> Finding:
    """A problem row with every (problem, fix) of ``problems``, or an ok row saying what was ``seen``."""
    if not problems:
        return Finding(check, target, OK, seen)
    return Finding(check, target, PROBLEM, "; ".join(p for p, _ in problems),
                   "; ".join(dict.fromkeys(f for _, f in problems)))


# -- the serial devices ---------------------------------------------------------------------------------


def check_wheels(cfg: WheelsConfig, models: Models, timeout_s: float) -> list[Finding]:
    """The motor board: its ``E`` reports (rate, errors, bad lines) and its timer against the host clock."""
    hw, port = cfg.hardware, cfg.hardware.port
    ready_s = min(hw.ready_timeout_ms / 1000.0 or math.inf, 0.6 * timeout_s)
    try:
        board = SerialWheels(port, models.karel, stamps="mcu", **{**hw.driver_kwargs(), "ready_timeout_s": ready_s})
    except WheelsDeviceError as exc:
        return [Finding("wheels", port, PROBLEM, str(exc), WHEELS_FIX),
                Finding("clock: motor board", port, NA, "no encoder report to time")]
    mcu_s: list[float] = []
    host_s: list[float] = []
    try:
        end = time.monotonic() + min(1.0, max(0.3, 0.3 * timeout_s))
        while time.monotonic() < end:
            got = board.poll()
            now = time.monotonic()
            mcu_s += [s.stamp_ns * 1e-9 for s in got]
            host_s += [now] * len(got)
            time.sleep(0.005)
        status = board.status()
    finally:
        board.close()
    if len(mcu_s) < 3:
        return [Finding("wheels", port, PROBLEM, f"only {len(mcu_s)} encoder reports in {host_s[-1] - host_s[0]:.1f} s"
                        if len(host_s) > 1 else f"only {len(mcu_s)} encoder report(s)", WHEELS_FIX),
                Finding("clock: motor board", port, NA, "too few encoder reports to time")]
    ratio = float(np.polyfit(np.subtract(host_s, host_s[0]), np.subtract(mcu_s, mcu_s[0]), 1)[0])
    span_s = (mcu_s[-1] - mcu_s[0]) / ratio if ratio > 0 else host_s[-1] - host_s[0]
    rate = (len(mcu_s) - 1) / span_s if span_s > 0 else math.inf
    problems = []
    if abs(rate / E_RATE_HZ - 1) > E_RATE_TOLERANCE:
        problems.append((f"E reports at {rate:.1f} Hz, the protocol's are {E_RATE_HZ:g} Hz",
                         "reflash the motor board (docs/hardware.md §4); watch its lines with miniterm"))
    if status["mcu_errors"]:
        problems.append((f"the board sent {status['mcu_errors']} ERR line(s), the last 'ERR {status['last_error']}'",
                         "see docs/protocols.md §2.2 for the reason; 'fault': the H-bridge's supply and wiring"))
    bad = status["parser_bad_checksum"] + status["parser_malformed"] + status["parser_overlong"]
    if bad:
        problems.append((f"{bad} line(s) with a bad checksum, malformed or too long",
                         "check [services.wheels.hardware] baud (115200) and the cable"))
    firmware = (f"firmware {board.firmware!r}" if board.firmware else
                "firmware not seen (the board says HELLO only at boot: replug it just before to see it)")
    wheels = verdict("wheels", port, problems, f"{len(mcu_s)} E reports at {rate:.1f} Hz, {firmware}")
    clock_seen = (f"its timer runs at {ratio:.4f} x the host clock over {span_s:.1f} s (the driver follows a drift "
                  f"up to {hw.clock_drift_ppm:g} ppm)")
    clock_problems = [] if abs(ratio - 1) <= MCU_CLOCK_TOLERANCE else [
        (f"its timer runs at {ratio:.4f} x the host clock: mcu_time_us is not in microseconds",
         "the firmware must report its microsecond timer (docs/protocols.md §2.2)")]
    return [wheels, verdict("clock: motor board", port, clock_problems, clock_seen)]


def check_ir(cfg: IrConfig, timeout_s: float) -> list[Finding]:
    """The IR transmitter: the handshake (``PING`` until ``PONG <firmware>``), then one more ``PING``."""
    kwargs = {**cfg.transmitter_kwargs(), "handshake_timeout_s": min(cfg.handshake_timeout_ms / 1000.0,
                                                                     0.8 * timeout_s)}
    try:
        tx = IrTransmitter(cfg.port, **kwargs)
    except IrDeviceError as exc:
        return [Finding("ir", cfg.port, PROBLEM, str(exc), IR_FIX)]
    try:
        t0 = time.monotonic()
        again = tx.ping(timeout_s=max(0.1, min(0.5, 0.1 * timeout_s)))
        answer_ms = (time.monotonic() - t0) * 1e3
    finally:
        tx.close()
    firmware = repr(tx.firmware) if tx.firmware else "(no firmware name)"
    problems = [] if again is not None else [("it answered the handshake, then not a second PING",
                                              "a loose cable or a busy firmware: replug it, reflash it")]
    return [verdict("ir", cfg.port, problems, f"PONG {firmware}, a PING answered in {answer_ms:.0f} ms")]


# -- the camera ------------------------------------------------------------------------------------------


def check_camera(cfg: CameraConfig, models: Models, vision: VisionConfig, timeout_s: float) -> list[Finding]:
    """A second of frames at ``rate_hz``: how many, how fast, what size; then floor lines in the last one."""
    source = cfg.source
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)     # its own warnings repeat our row
    try:
        cam = CvCamera(cfg, models)
    except CameraError as exc:
        return [Finding("camera", source, PROBLEM, str(exc),
                        "plug the camera in, check [services.camera] source (v4l2-ctl --list-devices; a file "
                        "path or stream URL)"),
                Finding("floor lines", source, NA, "no frame: the camera did not open")]
    want = max(3, min(round(cfg.rate_hz), int(0.5 * timeout_s * cfg.rate_hz)))
    arrivals: list[float] = []
    frame = None
    try:
        t0 = time.monotonic()
        for i in range(want):
            time.sleep(max(0.0, t0 + i / cfg.rate_hz - time.monotonic()))
            got = cam.grab(time.time_ns())
            if got is None:
                break
            arrivals.append(time.monotonic())
            frame = got[1]
        size = cam.frame_size
    finally:
        cam.close()
    if frame is None or size is None:
        return [Finding("camera", source, PROBLEM, "it opened but gave no frame",
                        "is another program using it (fuser /dev/video*)? An empty file?"),
                Finding("floor lines", source, NA, "no frame from the camera")]
    rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) if len(arrivals) > 1 else 0.0
    problems = []
    if len(arrivals) < want:
        problems.append((f"it gave {len(arrivals)} of {want} frames, then none",
                         "a file too short, or a source that drops out: check the cable and USB power"))
    elif rate < CAMERA_RATE_FRACTION * cfg.rate_hz:
        problems.append((f"{rate:.1f} frames/s, [services.camera] rate_hz is {cfg.rate_hz:g}",
                         "more light (a long auto exposure slows the frames), a USB port of its own, or a "
                         "lower rate_hz"))
    width, height = models.camera.width_px, models.camera.height_px
    if size != (width, height):
        problems.append((f"it delivers {size[0]}x{size[1]}, [model.camera] is {width}x{height} (the driver "
                         f"resizes, and the calibration no longer fits)",
                         f"calibrate at {size[0]}x{size[1]} (tandem calibrate intrinsics), or use a camera "
                         f"mode of {width}x{height}"))
    seen = f"{len(arrivals)} frames at {rate:.1f} Hz, {size[0]}x{size[1]}"
    return [verdict("camera", source, problems, seen), check_floor_lines(frame, models, vision, source)]


def check_floor_lines(frame: np.ndarray, models: Models, vision: VisionConfig, source: str) -> Finding:
    """Vision's floor-line detector on one live frame (undistorted first, as the vision service does)."""
    lines = process_frame(frame, models, max_range_m=vision.max_range_m).lines
    if not lines:
        return Finding("floor lines", source, PROBLEM,
                       f"no floor line in a live frame (vision looks up to {vision.max_range_m:g} m ahead)",
                       "point Karel at the taped grid, light the floor evenly; check [model.camera] height_m "
                       "and pitch_deg and [model.floor] line_width_m")
    nearest = min(line.rho_m for line in lines)
    return Finding("floor lines", source, OK, f"{len(lines)} floor line(s) in a live frame, the nearest "
                                              f"{nearest:.2f} m from Karel")


# -- the calibration -------------------------------------------------------------------------------------


def calibration_problems(models: Models, given: Collection[str], deploy: str = "DEPLOY") -> list[tuple[str, str]]:
    """What is missing or implausible in ``[model.camera]`` (``given``: the keys the deploy file sets), each
    with its fix.

    Present: every key the two calibrations write (``tandem calibrate intrinsics``: the lens, ``tandem
    calibrate floor``: the mount); without them the defaults describe the simulated camera. Plausible:
    a horizontal field of view in :data:`FOV_DEG`; the principal point near the image's centre
    (:data:`CENTRE_FRACTION`: a lens calibrated at another resolution puts it elsewhere); the lens
    :data:`HEIGHT_M` above the floor; at least :data:`MIN_FLOOR_FRACTION` of the image below the horizon;
    roll and yaw below :data:`MAX_MOUNT_DEG`; the camera within Karel's footprint plus 0.15 m; a radial
    distortion that grows monotonically out to the image's corners (a fit that folds back inside the
    image undistorts it into nonsense) and small tangential terms (:data:`MAX_TANGENTIAL`).
    """
    cam = models.camera
    lens_fix, mount_fix = LENS_FIX, MOUNT_FIX.format(deploy=deploy)
    out: list[tuple[str, str]] = []
    for keys, fix, what in ((LENS_KEYS, lens_fix, "the lens"), (MOUNT_KEYS, mount_fix, "the mount")):
        missing = [k for k in keys if k not in given]
        if missing:
            out.append((f"[model.camera] has no {', '.join(missing)} ({what}: the defaults are the simulated "
                        f"camera's)", fix))
    w, h, f = cam.width_px, cam.height_px, cam.focal_px
    fov = math.degrees(2 * math.atan(w / (2 * f)))
    if not FOV_DEG[0] <= fov <= FOV_DEG[1]:
        out.append((f"focal_px {f:g} gives a {fov:.0f} deg field of view across {w} px (plausible: "
                    f"{FOV_DEG[0]:g}-{FOV_DEG[1]:g}): a lens calibrated at another size?", lens_fix))
    du, dv = cam.cu_px - w / 2, cam.cv_px - h / 2
    if abs(du) > CENTRE_FRACTION * w or abs(dv) > CENTRE_FRACTION * h:
        out.append((f"the principal point ({cam.cu_px:g}, {cam.cv_px:g}) is {du:+.0f}, {dv:+.0f} px off the "
                    f"centre of the {w}x{h} image: it fits a {2 * cam.cu_px:.0f}x{2 * cam.cv_px:.0f} one (the "
                    f"lens calibrated at another size?)", lens_fix))
    if not HEIGHT_M[0] <= cam.height_m <= HEIGHT_M[1]:
        out.append((f"height_m {cam.height_m:g} (plausible: {HEIGHT_M[0]:g}-{HEIGHT_M[1]:g} m above the floor)",
                    mount_fix))
    floor_rows = h - max(0.0, cam.horizon_v_max_px)
    if floor_rows < MIN_FLOOR_FRACTION * h:
        out.append((f"pitch_deg {cam.pitch_deg:g}: only {max(0.0, floor_rows):.0f} of {h} rows show the floor "
                    f"(the horizon at row {cam.horizon_v_max_px:.0f})", mount_fix))
    for key, limit in MAX_MOUNT_DEG.items():
        if abs(getattr(cam, key)) > limit:
            out.append((f"{key} {getattr(cam, key):g} (plausible: within {limit:g}): mounted crooked, or a "
                        f"fit gone wrong", mount_fix))
    reach = models.karel.footprint_radius_m + 0.15
    if math.hypot(cam.offset_m, cam.lateral_m) > reach:
        out.append((f"offset_m {cam.offset_m:g}, lateral_m {cam.lateral_m:g}: the camera {reach:g} m or more "
                    f"from Karel's centre", mount_fix))
    fold_px = distortion_fold_px(models)
    if fold_px is not None:
        out.append((f"the distortion (k1 {cam.k1:g}, k2 {cam.k2:g}, k3 {cam.k3:g}) folds back {fold_px:.0f} px "
                    f"from the principal point, inside the image", "with photos covering the corners too: " + lens_fix))
    if max(abs(cam.p1), abs(cam.p2)) > MAX_TANGENTIAL:
        out.append((f"tangential distortion p1 {cam.p1:g}, p2 {cam.p2:g} (plausible: within {MAX_TANGENTIAL:g})",
                    lens_fix))
    return out


def distortion_fold_px(models: Models) -> float | None:
    """Where the radial distortion r (1 + k1 r² + k2 r⁴ + k3 r⁶) stops growing inside the image (px from the
    principal point), or None when it grows out to the farthest corner."""
    cam = models.camera
    corners = [(u, v) for u in (0, cam.width_px) for v in (0, cam.height_px)]
    r_max = max(math.hypot(u - cam.cu_px, v - cam.cv_px) for u, v in corners) / cam.focal_px
    r = np.linspace(0.0, r_max, 400)
    slope = 1 + 3 * cam.k1 * r**2 + 5 * cam.k2 * r**4 + 7 * cam.k3 * r**6
    bad = np.flatnonzero(slope <= 0)
    return float(r[bad[0]] * cam.focal_px) if bad.size else None


def check_calibration(dep: Deployment, sim: bool) -> Finding:
    target = f"[model.camera] of {dep.path}"
    if sim:
        return Finding("calibration", target, SIM, "the camera is simulated: the world has its own optics")
    given = read_deploy(dep.path).get("model", {}).get("camera", {})
    cam = dep.model.camera
    seen = (f"f {cam.focal_px:g} px, centre ({cam.cu_px:g}, {cam.cv_px:g}), {cam.width_px}x{cam.height_px}, "
            f"{cam.height_m:g} m high, pitch {cam.pitch_deg:g} deg")
    return verdict("calibration", target, calibration_problems(dep.model, given, str(dep.path)), seen)


# -- the bus: who runs, and their clocks -------------------------------------------------------------------


def on_loopback(endpoint: str) -> bool:
    """Is a Zenoh endpoint (``tcp/127.0.0.1:7447``, ``tls/localhost:7448``) on this host's loopback?"""
    host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


def one_host(bus: BusConfig) -> bool:
    return all(on_loopback(ep) for ep in [*bus.listen, *bus.connect])


def clock_offsets(samples: Iterable[tuple[str, int, int]]) -> dict[str, float]:
    """Per service, the smallest arrival − stamp (s) of its statuses ``(service, stamp_ns, arrival_ns)``: the
    offset of this host's clock from the service's, plus the bus latency."""
    out: dict[str, float] = {}
    for service, stamp_ns, arrival_ns in samples:
        offset = (arrival_ns - stamp_ns) * 1e-9
        out[service] = min(offset, out.get(service, math.inf))
    return out


def host_clocks(offsets: dict[str, float], endpoint: str) -> Finding:
    if not offsets:
        return Finding("clock: hosts", endpoint, NA, "no service status arrived to compare clocks with")
    worst = max(offsets, key=lambda s: abs(offsets[s]))
    far = {s: o for s, o in offsets.items() if abs(o) > HOST_CLOCK_LIMIT_S}
    problems = [(", ".join(f"{s}'s clock {o * 1e3:+.0f} ms from this host's" for s, o in sorted(far.items())),
                 "synchronise the hosts' clocks (chrony or systemd-timesyncd, one NTP server for all)")] if far else []
    return verdict("clock: hosts", endpoint, problems, f"{len(offsets)} services within {HOST_CLOCK_LIMIT_S * 1e3:g} "
                                                       f"ms of this host's clock (farthest: {worst}, "
                                                       f"{offsets[worst] * 1e3:+.1f} ms)")


def status_stamps(bus: Bus, seconds: float) -> list[tuple[str, int, int]]:
    """``(service, stamp_ns, arrival_ns)`` of every status published within ``seconds``."""
    samples: list[tuple[str, int, int]] = []

    def on_status(sample: zenoh.Sample) -> None:        # Zenoh's thread: decode and append
        try:
            msg = codec.decode(sample.payload.to_bytes(), "status")
        except DecodeError:
            return
        samples.append((str(sample.key_expr).split("/")[-2], msg.stamp_ns, time.time_ns()))

    assert bus.session is not None
    sub = bus.session.declare_subscriber(bus.keys.status_of("*"), on_status)
    time.sleep(seconds)
    sub.undeclare()
    return samples


def survey_bus(args: argparse.Namespace, dep: Deployment) -> tuple[set[str], Finding]:
    """The services running on the deployment's bus (none when nothing runs) and the hosts' clock row."""
    endpoint = endpoint_of(args, dep)
    single = one_host(dep.bus) and (not args.connect or on_loopback(args.connect))
    one_clock = Finding("clock: hosts", endpoint, NA, "one host: every endpoint of [bus] is on loopback, so "
                                                      "one clock stamps everything")
    try:
        with connected(args, dep) as bus:
            statuses, alive = survey(bus)
            samples = [] if single else status_stamps(bus, HOST_CLOCK_WINDOW_S)
    except NothingRunning:
        return set(), one_clock if single else Finding(
            "clock: hosts", endpoint, NA, "no deployment is running there to compare the hosts' clocks with: "
                                          "launch it, then run tandem doctor again")
    running = (set(statuses) | alive) - {"launcher"}
    return running, one_clock if single else host_clocks(clock_offsets(samples), endpoint)


# -- running the checks -------------------------------------------------------------------------------------


class Job(threading.Thread):
    """One check in a thread of its own: ``rows`` names the rows it gives (the first one's target is what it
    tries); :meth:`findings` waits for them until ``deadline`` (monotonic), and reports a check still busy
    then as a problem naming its target. A check that raises is a problem row too, never a crash."""

    def __init__(self, rows: list[tuple[str, str]], check: Callable[[], list[Finding]]):
        super().__init__(name=f"doctor-{rows[0][0]}", daemon=True)
        self.rows, self.check = rows, check
        self.out: list[Finding] | None = None
        self.start()

    def run(self) -> None:
        try:
            self.out = self.check()
        except Exception as exc:        # a bug, or a device error no driver expected: one row says it
            log.debug("check %s failed", self.rows[0][0], exc_info=True)
            (name, target), *rest = self.rows
            self.out = [Finding(name, target, PROBLEM, f"the check failed: {type(exc).__name__}: {exc}",
                                "an error no check expects: report this line"), *(Finding(n, t, NA, f"not checked: {name} failed")
                                                              for n, t in rest)]

    def findings(self, deadline: float, timeout_s: float) -> list[Finding]:
        self.join(max(0.0, deadline - time.monotonic()))
        if self.out is not None:
            return self.out
        (name, target), *rest = self.rows
        return [Finding(name, target, PROBLEM, f"no answer within {timeout_s:g} s from {target}",
                        "is it the right device? Unplug and replug it; a stream URL: is its server up?"),
                *(Finding(n, t, NA, f"not checked: {name} did not finish") for n, t in rest)]


def run_checks(dep: Deployment, timeout_s: float, args: argparse.Namespace) -> list[Finding]:
    """Every row, in the table's order: the bus first (who holds a device), then the checks all at once."""
    wheels = dep.service_config("wheels", WheelsConfig)        # a bad section is a ConfigError (exit 2) here,
    ir = dep.service_config("ir", IrConfig)                    # before anything opens
    camera = dep.service_config("camera", CameraConfig)
    vision = dep.service_config("vision", VisionConfig)
    running, clocks = survey_bus(args, dep)
    drivers = (("wheels", wheels.backend, wheels.hardware.port, lambda: check_wheels(wheels, dep.model, timeout_s),
                ["clock: motor board"]),
               ("ir", ir.backend, ir.port, lambda: check_ir(ir, timeout_s), []),
               ("camera", camera.backend, camera.source,
                lambda: check_camera(camera, dep.model, vision, timeout_s), ["floor lines"]))
    start = time.monotonic()
    jobs: list[Job | list[Finding]] = []
    for name, backend, target, check, more in drivers:
        if backend != "hardware":
            jobs.append([Finding(n, "-", SIM, f"[services.{name}] backend = {backend!r}") for n in [name, *more]])
        elif name in running:
            jobs.append([Finding(n, target, NA, f"the running deployment's {name} service holds {target}: stop "
                                                f"it to check the device") for n in [name, *more]])
        else:
            jobs.append(Job([(name, target), *((n, target) for n in more)], check))
    deadline = start + timeout_s + GRACE_S
    rows = [f for job in jobs for f in (job.findings(deadline, timeout_s) if isinstance(job, Job) else job)]
    floor = next(i for i, f in enumerate(rows) if f.check == "floor lines")
    rows.insert(floor, check_calibration(dep, camera.backend != "hardware"))
    return [*rows, clocks]


def format_table(rows: list[Finding]) -> str:
    """The rows as a table: check, target, result, what was seen; a problem's fix on the line below."""
    head = ("check", "target", "result", "what was seen")
    widths = [max(len(r) for r in col) for col in zip(head, *((f.check, f.target, f.result) for f in rows))]
    out = []
    for cells, fix in [(head, ""), *(((f.check, f.target, f.result, f.detail), f.fix) for f in rows)]:
        out.append("  ".join(c.ljust(w) for c, w in zip(cells[:3], widths)) + "  " + cells[3])
        if fix:
            out.append(" " * (sum(widths) + 6) + "fix: " + fix)
    return "\n".join(out)


def main(args: argparse.Namespace) -> int:
    """``tandem doctor``: the table (or JSON), exit 0 when no row is a problem, 1 otherwise."""
    logging.getLogger().setLevel(logging.ERROR)          # the table says what the drivers would log
    dep = Deployment.load(args.deploy)
    rows = run_checks(dep, args.timeout, args)
    problems = sum(f.result == PROBLEM for f in rows)
    if args.json:
        print(json.dumps({"deploy": str(dep.path), "ok": not problems, "checks": [asdict(f) for f in rows]}))
    else:
        print(format_table(rows))
        print(f"\n{len(rows)} checks, {problems} problem(s)")
    return 1 if problems else 0
