"""Per-call cost of the filter cores: median µs of Karel EKF predict and line update
(association over the whole default grid), humanoid KF predict and update.

    python bench/bench_filters.py [--n 5000]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from services.humanoid_kf.kf import HumanoidKF  # noqa: E402
from services.humanoid_kf.model import MarkerMeasurement, relative_pose  # noqa: E402
from services.karel_ekf.ekf import KarelEKF  # noqa: E402
from services.karel_ekf.lines import predict_line  # noqa: E402
from shared.geometry import compose  # noqa: E402
from shared.models import FloorGrid  # noqa: E402


def median_us(fn, n: int) -> float:
    samples = []
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(i)
        samples.append(time.perf_counter_ns() - t0)
    return statistics.median(samples) / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5000)
    n = ap.parse_args().n
    grid = FloorGrid()
    dt = 20_000_000

    ekf = KarelEKF(None, grid)
    ekf.reset(0, [5.0, 3.5, 0.3], np.diag([1e-3, 1e-3, 1e-3]))
    t_pred = median_us(lambda i: ekf.predict((i + 1) * dt, 0.12, 0.10), n)
    stamp = (n + 1) * dt
    pose = ekf.mu
    z1 = predict_line(pose, 0.0, 6.0)[0]
    z2 = predict_line(pose, math.pi / 2, 4.0)[0]
    ekf.reset(stamp, pose, np.diag([1e-3, 1e-3, 1e-3]))
    t_upd1 = median_us(lambda i: ekf.update_lines(stamp + i + 1, [z1]), n)
    t_upd2 = median_us(lambda i: ekf.update_lines(stamp + n + i + 1, [z1, z2]), n)
    # a line 100 ms late: rollback over ~5 wheel samples and replay
    ekf2 = KarelEKF(None, grid)
    ekf2.reset(0, pose, np.diag([1e-3, 1e-3, 1e-3]))
    k = [0]

    def late(i):
        base = (k[0] + 1) * 5 * dt
        for j in range(5):
            ekf2.predict(base + j * dt, 0.0, 0.0)
        t0 = time.perf_counter_ns()
        ekf2.update_lines(base - 1, [z1])
        k[0] += 1
        return time.perf_counter_ns() - t0
    late_samples = [late(i) for i in range(n // 5)]
    t_late = statistics.median(late_samples) / 1e3

    mm = MarkerMeasurement()
    karel = np.array([1.0, 1.0, 0.2])
    human = compose(karel, (0.5, 0.03, 0.1))
    feat = mm.features(relative_pose(human, karel, mm.D_C))
    kcov = np.diag([1e-4, 1e-4, 1e-4])
    hkf = HumanoidKF()
    hkf.update(0, feat, karel, kcov)
    hdt = 50_000_000
    t_hpred = median_us(lambda i: hkf.predict((i + 1) * hdt, 0.0, 0.0), n)
    s0 = (n + 1) * hdt
    t_hupd = median_us(lambda i: hkf.update(s0 + (i + 1) * hdt, feat, karel, kcov), n)

    print(f"calls per figure: {n}; grid lines: {len(grid.lines())}")
    print(f"karel_ekf predict                 {t_pred:8.1f} us")
    print(f"karel_ekf update_lines (1 line)   {t_upd1:8.1f} us")
    print(f"karel_ekf update_lines (2 lines)  {t_upd2:8.1f} us")
    print(f"karel_ekf late line (5 replayed)  {t_late:8.1f} us")
    print(f"humanoid_kf predict (50 ms step)  {t_hpred:8.1f} us")
    print(f"humanoid_kf update (incl. 50 ms)  {t_hupd:8.1f} us")


if __name__ == "__main__":
    main()
