"""Bus messages -> Rerun entities. Pure translation: no bus inside.

Everything is drawn at its full rate unless a decimation is asked for
(``pose_hz``, ``image_hz``; 0 = every message): every pose and estimate with
its covariance and its error against the truth, every camera frame (JPEG bytes
as they came; raw frames are encoded) with the lines and marker found in it,
the marker's features, the wheel ticks, every wheel and IR command (per source, and the IR codes
emitted), the relative humanoid pose, the plan, the executor's state,
every service's health and the launcher's events (a driver swapped: a text
line on ``events/launcher``). Poses, numbers and commands are gathered per entity
and sent as columns on :meth:`RerunLogger.flush` (``columns.py``); frames,
overlays and plans are logged as they come.

Map view entities (``map/...``) are drawn with y flipped (Rerun's 2D views
point y down; the world's y points up). Every row is placed on the ``stamp``
timeline at the message's source stamp.
"""

from __future__ import annotations

import math
from collections import deque

import cv2
import numpy as np
import rerun as rr

from services.recorder.columns import Columns, Series, images, point_sets, strip_sets, strips, texts
from shared.arena import Arena
from shared.codec import Message
from shared.images import file_size
from shared.keys import Keys
from shared.models import Models
from shared.topics import IR_CMDS, WHEEL_CMDS
from shared.tracks import PoseTrack

GREEN, BLUE, RED, ORANGE, GREY, PURPLE = (40, 180, 60), (50, 110, 230), (220, 50, 50), (240, 150, 20), (120, 120, 120), (150, 60, 200)

# key name -> (entity path, colour, truth key name to score it against)
ESTIMATES = {
    "truth_karel": ("map/karel/truth", GREEN, None),
    "karel_pose": ("map/karel/ekf", BLUE, "truth_karel"),
    "karel_pose_odom": ("map/karel/odometry", RED, "truth_karel"),
    "karel_pose_geometric": ("map/karel/geometric", ORANGE, "truth_karel"),
    "truth_humanoid": ("map/humanoid/truth", GREEN, None),
    "humanoid_pose": ("map/humanoid/kf", PURPLE, "truth_humanoid"),
    "humanoid_pose_geometric": ("map/humanoid/geometric", ORANGE, "truth_humanoid"),
}
# key name -> (series entity, the body's numeric fields drawn as its series)
NUMBERS = {
    "ticks": ("sensors/ticks", ("right", "left")),
    **{t.name: (f"commands/karel/wheels/{source}", ("right_radps", "left_radps"))    # one per command source
       for source, t in WHEEL_CMDS.items()},
    "sim_karel_drive": ("sim/actuator/karel", ("right_radps", "left_radps")),
}
# key name -> text log entity of the IR commands
COMMANDS = {**{t.name: f"commands/humanoid/ir/{source}" for source, t in IR_CMDS.items()},
            "ir_sent": "commands/humanoid/ir_sent", "sim_humanoid_drive": "sim/actuator/humanoid"}
ARROW_M = 0.15


def flip(xy) -> np.ndarray:
    xy = np.asarray(xy, float).reshape(-1, 2).copy()
    xy[:, 1] *= -1
    return xy


def ellipses(means: np.ndarray, covs: np.ndarray, n_sigma: float = 2.0, n: int = 36) -> np.ndarray:
    """(k, n, 2) points of the n-sigma ellipses of k (mean, 2x2 covariance) pairs."""
    vals, vecs = np.linalg.eigh(0.5 * (covs + np.swapaxes(covs, 1, 2)))
    radii = np.sqrt(np.clip(vals, 0.0, None)) * n_sigma                         # (k, 2)
    t = np.linspace(0, 2 * math.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1)                          # (n, 2)
    return means[:, None, :] + np.einsum("nj,kj,kij->kni", circle, radii, vecs)


def arrows(poses):
    """One heading arrow per row (x, y, θ), in the flipped map view."""
    p = np.asarray(poses, float).reshape(-1, 3)
    vectors = ARROW_M * np.stack([np.cos(p[:, 2]), -np.sin(p[:, 2])], axis=1)
    return rr.Arrows2D.columns(vectors=vectors, origins=flip(p[:, :2]))


def cov_strips(rows):
    means = np.array([m for m, _ in rows], float)
    covs = np.array([c for _, c in rows], float)
    return strips([flip(e) for e in ellipses(means, covs)])


class RerunLogger:
    """Turn decoded bus messages into Rerun rows on one recording; :meth:`flush` sends the gathered ones."""

    def __init__(self, rec: rr.RecordingStream, keys: Keys, models: Models, arena: Arena, jpeg_quality: int = 60,
                 image_hz: float = 0.0, pose_hz: float = 0.0):
        """``image_hz``, ``pose_hz``: draw frames (with their detections) and every other stream at most
        this often per entity, by stamp; 0 draws every message."""
        self.rec, self.keys, self.models, self.jpeg_quality = rec, keys, models, jpeg_quality
        self.image_period_ns = int(1e9 / image_hz) if image_hz > 0 else 0
        self.pose_period_ns = int(1e9 / pose_hz) if pose_hz > 0 else 0
        self._shown: deque[int] = deque(maxlen=64)     # stamps of the frames drawn: their overlays go with them
        self._drawn: dict[str, int] = {}
        self._columns: dict[str, Columns] = {}
        self.truth = {"truth_karel": PoseTrack(), "truth_humanoid": PoseTrack()}
        self.paths: dict[str, deque] = {}
        self.logged = 0
        self.skipped_images = 0             # frames whose pixels are not what their header says (not drawn)
        self._log_static_map(arena)
        for entity, colour, _ in ESTIMATES.values():      # the styles once: each pose then logs only its numbers
            self.rec.log(entity, rr.Arrows2D.from_fields(colors=[colour], radii=0.02), static=True)
            self.rec.log(f"{entity}/path", rr.LineStrips2D.from_fields(colors=[colour], radii=0.008), static=True)
            self.rec.log(f"{entity}/cov", rr.LineStrips2D.from_fields(colors=[colour], radii=0.005), static=True)
        self.rec.log("map/karel/camera_cone", rr.LineStrips2D.from_fields(colors=[(90, 160, 255)], radii=0.005),
                     static=True)
        self.rec.log("camera/lines", rr.LineStrips2D.from_fields(colors=[(0, 200, 255)], radii=1.5), static=True)
        self.rec.log("camera/marker", rr.Points2D.from_fields(colors=[(255, 40, 40)], radii=3.0,
                                                              labels=["top", "bottom", "left", "right", "centre"]),
                     static=True)

    def _log_static_map(self, arena: Arena) -> None:
        b = arena.border
        border = [[b.x0, b.y0], [b.x1, b.y0], [b.x1, b.y1], [b.x0, b.y1], [b.x0, b.y0]]
        self.rec.log("map/arena/border", rr.LineStrips2D([flip(border)], colors=[GREY]), static=True)
        if arena.obstacles:
            rects = [flip([[o.x0, o.y0], [o.x1, o.y0], [o.x1, o.y1], [o.x0, o.y1], [o.x0, o.y0]]) for o in arena.obstacles]
            self.rec.log("map/arena/obstacles", rr.LineStrips2D(rects, colors=[(60, 60, 60)], radii=0.02,
                                                                labels=[o.name for o in arena.obstacles]), static=True)
        f = self.models.floor
        grid = []
        for beta, c in f.lines():
            if beta == 0.0:
                grid.append(flip([[c, f.y_min_m], [c, f.y_max_m]]))
            else:
                grid.append(flip([[f.x_min_m, c], [f.x_max_m, c]]))
        self.rec.log("map/floor_lines", rr.LineStrips2D(grid, colors=[(200, 200, 200)], radii=0.005), static=True)

    def wants(self, key: str, stamp_ns: int) -> bool:
        """Would :meth:`handle` draw (or keep) this message? False for one that a decimation leaves out
        or that nothing draws, so the caller need not decode it."""
        name = self.keys.name_of(key)
        if name in self.truth:
            return True                      # the truth tracks score every estimate drawn
        if name == "image":
            return self._is_due("camera/image", stamp_ns, self.image_period_ns)
        if name == "lines":
            return stamp_ns in self._shown
        if name == "marker":
            return stamp_ns in self._shown or self._is_due("vision/marker", stamp_ns)
        if name in ESTIMATES:
            return self._is_due(ESTIMATES[name][0], stamp_ns)
        if name in NUMBERS or name in COMMANDS:
            return self._is_due(name, stamp_ns)
        return name == "service_status" or (name is not None and hasattr(self, f"_on_{name}"))

    def handle(self, key: str, msg: Message) -> None:
        name = self.keys.name_of(key)
        if name is None:
            return
        if name in ESTIMATES:
            self._pose(name, msg)
        elif name in NUMBERS:
            entity, fields = NUMBERS[name]
            if self._due(name, msg.stamp_ns):
                self._series(entity, msg.stamp_ns, {k: float(msg[k]) for k in fields})
        elif name in COMMANDS:
            if self._due(name, msg.stamp_ns):
                self._rows(COMMANDS[name], texts).add(msg.stamp_ns, msg["command"])
        elif name == "service_status":
            self._status("status/services/" + key.split("/")[-2], msg)
        elif hasattr(self, f"_on_{name}"):
            self.rec.set_time("stamp", timestamp=msg.stamp_ns * 1e-9)
            getattr(self, f"_on_{name}")(msg)
        else:
            return
        self.logged += 1

    def flush(self) -> int:
        """Send every entity's gathered rows to the recording; the number of rows sent."""
        return sum(c.flush(self.rec) for c in self._columns.values())

    def _rows(self, entity: str, build) -> Columns:
        if entity not in self._columns:
            self._columns[entity] = Columns(entity, build)
        return self._columns[entity]

    def _series(self, entity: str, stamp_ns: int, values: dict[str, float]) -> None:
        """Named numbers as the series of one entity (see :class:`~services.recorder.columns.Series`)."""
        if entity not in self._columns:
            self._columns[entity] = Series(entity)
        self._columns[entity].add(stamp_ns, values)

    # --- poses -----------------------------------------------------------
    def _pose(self, name: str, msg: Message) -> None:
        entity, _, truth_name = ESTIMATES[name]
        pose, t = msg["pose"], msg.stamp_ns
        if name in self.truth:
            self.truth[name].add(t, pose)
        if not self._due(entity, t):
            return
        self._rows(entity, arrows).add(t, pose)
        path = self.paths.setdefault(entity, deque(maxlen=20000))
        if not path or math.hypot(*(np.asarray(path[-1]) - pose[:2])) > 0.02:
            path.append(pose[:2].copy())
            if len(path) % 10 == 0:
                self.rec.set_time("stamp", timestamp=t * 1e-9)
                self.rec.log(f"{entity}/path", rr.LineStrips2D.from_fields(strips=[flip(np.array(path))]))
        if name == "karel_pose":
            self._rows("map/karel/camera_cone", strips).add(t, flip(self._cone(pose)))
        cov = msg.body.get("cov")
        if cov is not None and np.any(cov[:2, :2]):        # the baselines' all-zero covariance: none to draw
            self._rows(f"{entity}/cov", cov_strips).add(t, (pose[:2], cov[:2, :2]))
        if truth_name is not None:
            truth = self.truth[truth_name].at(t)
            if truth is not None:                    # both errors as the two series of one entity
                dth = math.atan2(math.sin(pose[2] - truth[2]), math.cos(pose[2] - truth[2]))
                self._series("errors/" + "/".join(entity.split("/")[1:3]), t,
                             {"position_m": float(np.hypot(*(pose[:2] - truth[:2]))),
                              "heading_deg": math.degrees(abs(dth))})

    def _on_humanoid_pose_rel(self, msg: Message) -> None:
        d, e, psi = (float(v) for v in msg["pose"])
        self._series("relative/humanoid", msg.stamp_ns, {"d_m": d, "e_m": e, "psi_deg": math.degrees(psi)})

    def _is_due(self, entity: str, stamp_ns: int, period_ns: int | None = None) -> bool:
        period_ns = self.pose_period_ns if period_ns is None else period_ns
        return period_ns == 0 or entity not in self._drawn or stamp_ns - self._drawn[entity] >= period_ns

    def _due(self, entity: str, stamp_ns: int, period_ns: int | None = None) -> bool:
        """At most one drawing per ``period_ns`` (default: the pose period; 0: all) of stamps per entity
        (the bus log keeps every message)."""
        if not self._is_due(entity, stamp_ns, period_ns):
            return False
        self._drawn[entity] = stamp_ns
        return True

    def _cone(self, pose, fov_deg: float = 45.0, near_m: float = 0.2, far_m: float = 0.6) -> np.ndarray:
        """The planner's visibility region: ±fov from the camera, between near and far (docs/thesis.md §7)."""
        x, y, th = pose
        off = self.models.camera.offset_m
        cx, cy = x + off * math.cos(th), y + off * math.sin(th)
        angles = np.radians(np.linspace(-fov_deg, fov_deg, 13)) + th
        far = np.stack([cx + far_m * np.cos(angles), cy + far_m * np.sin(angles)], axis=1)
        near = np.stack([cx + near_m * np.cos(angles[::-1]), cy + near_m * np.sin(angles[::-1])], axis=1)
        return np.vstack([far, near, far[:1]])

    # --- camera and vision ----------------------------------------------
    def _on_image(self, msg: Message) -> None:
        if not self._due("camera/image", msg.stamp_ns, self.image_period_ns):
            return
        self._shown.append(msg.stamp_ns)
        enc = msg["encoding"]
        if enc in ("jpeg", "png"):
            if file_size(msg["data"], enc) != (msg["width"], msg["height"]):   # not what it says: not drawn
                self.skipped_images += 1
                return
            data, media = msg["data"], f"image/{enc}"          # as the camera sent it
        else:
            channels = 1 if enc == "mono8" else 3
            if len(msg["data"]) != msg["width"] * msg["height"] * channels:
                self.skipped_images += 1
                return
            img = np.frombuffer(msg["data"], np.uint8).reshape(msg["height"], msg["width"], channels)
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if not ok:
                return
            data, media = buf.tobytes(), "image/jpeg"
        self._rows("camera/image", images).add(msg.stamp_ns, (data, media))

    def _on_lines(self, msg: Message) -> None:
        if msg.stamp_ns not in self._shown:
            return
        self._rows("camera/lines", strip_sets).add(msg.stamp_ns, msg["segments"].reshape(-1, 2, 2))

    def _on_marker(self, msg: Message) -> None:
        if self._due("vision/marker", msg.stamp_ns) and len(msg["features"]) == 4:
            self._series("vision/marker_px", msg.stamp_ns, dict(zip(("h_I", "u_I", "l1", "l2"), map(float, msg["features"]))))
        if msg.stamp_ns not in self._shown:
            return
        self._rows("camera/marker", point_sets).add(msg.stamp_ns, msg["points"] if msg["found"] else np.zeros((0, 2)))

    # --- plan and status ------------------------------------------------
    def _on_plan(self, msg: Message) -> None:
        if not len(msg["actions"]):
            self.rec.log("map/plan", rr.Clear(recursive=True))
            return
        hum, kar = msg["humanoid_path"][:, :2], msg["karel_path"][:, :2]
        self.rec.log("map/plan/humanoid", rr.LineStrips2D([flip(hum)], colors=[PURPLE], radii=0.01))
        self.rec.log("map/plan/karel", rr.LineStrips2D([flip(kar)], colors=[BLUE], radii=0.01))

    def _status(self, prefix: str, msg: Message) -> None:
        fields = msg["fields"] if isinstance(msg["fields"], dict) else {}
        numbers = {k: float(v) for k, v in fields.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
        if numbers:
            self._series(prefix, msg.stamp_ns, numbers)

    def _on_executor_status(self, msg: Message) -> None:
        self._status("status/executor", msg)
        self.rec.log("status/executor/log", rr.TextLog(f"{msg['state']}: {msg['fields']}"))

    def _on_mission_status(self, msg: Message) -> None:
        self._status("status/mission", msg)

    def _on_launcher_event(self, msg: Message) -> None:
        """A driver swapped (or a swap rolled back): a line of the run's log, at the instant it happened."""
        self.rec.log("events/launcher", rr.TextLog(f"{msg['service']} {msg['event']}: {msg['previous']} -> "
                                                   f"{msg['backend']} ({msg['detail']})"))

    def _on_karel_ekf_status(self, msg: Message) -> None:
        self._status("status/karel_ekf", msg)

    def _on_humanoid_kf_status(self, msg: Message) -> None:
        self._status("status/humanoid_kf", msg)
