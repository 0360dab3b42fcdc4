"""Config of the vision process (``[services.vision]``); the optics are ``[model.camera]``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from shared.config import PositiveInt, Range


@dataclass(frozen=True)
class VisionConfig:
    queue_frames: PositiveInt = 4    # frames waiting beyond this are dropped (oldest first), counted
    max_range_m: Annotated[float, Range(gt=0.3)] = 2.0    # floor lines are searched this far ahead (near floor only)
    # on the simulation clock, how long finding a frame's marker (decoding it included) and then its lines are
    # taken to last (shared.node.Node.work; docs/clock.md §2); on the wall clock they last what they last. On
    # this machine the marker takes 3-5 ms and the lines 4-6 ms (bench/bench_vision.py; a frame's humanoid pose
    # arrives 15 ms after it at p99, bench/bench_pipeline.py): the model errs slow. A multiple of the world's
    # 10 ms step adds no rounds.
    sim_marker_ms: Annotated[float, Range(ge=0, le=1000)] = 10.0
    sim_lines_ms: Annotated[float, Range(ge=0, le=1000)] = 20.0


CONFIG = VisionConfig
