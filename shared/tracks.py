"""Pose histories by stamp."""

from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np


class PoseTrack:
    """Recent poses by stamp, interpolated between samples (truth for scoring, Karel for the humanoid filter)."""

    def __init__(self, horizon: int = 2000):
        self.stamps: deque[int] = deque(maxlen=horizon)
        self.poses: deque[np.ndarray] = deque(maxlen=horizon)
        self.covs: deque[np.ndarray | None] = deque(maxlen=horizon)

    def add(self, stamp_ns: int, pose: np.ndarray, cov: np.ndarray | None = None) -> None:
        if self.stamps and stamp_ns <= self.stamps[-1]:
            return
        self.stamps.append(stamp_ns)
        self.poses.append(np.asarray(pose, float))
        self.covs.append(cov)

    def at(self, stamp_ns: int, max_extrapolation_ns: int = 50_000_000) -> np.ndarray | None:
        """The pose at ``stamp_ns``: interpolated, or the newest if at most ``max_extrapolation_ns`` older."""
        if not self.stamps or stamp_ns < self.stamps[0] or stamp_ns > self.stamps[-1] + max_extrapolation_ns:
            return None
        i = bisect.bisect_left(self.stamps, stamp_ns)
        if i >= len(self.stamps):
            return self.poses[-1]
        if self.stamps[i] == stamp_ns or i == 0:
            return self.poses[i]
        t0, t1 = self.stamps[i - 1], self.stamps[i]
        a = (stamp_ns - t0) / (t1 - t0)
        p0, p1 = self.poses[i - 1], self.poses[i]
        dth = math.atan2(math.sin(p1[2] - p0[2]), math.cos(p1[2] - p0[2]))
        return np.array([p0[0] + a * (p1[0] - p0[0]), p0[1] + a * (p1[1] - p0[1]), p0[2] + a * dth])



    def cov_at(self, stamp_ns: int) -> np.ndarray | None:
        """The covariance of the sample nearest ``stamp_ns`` at or before it."""
        i = bisect.bisect_right(self.stamps, stamp_ns) - 1
        return self.covs[max(i, 0)] if self.stamps else None
