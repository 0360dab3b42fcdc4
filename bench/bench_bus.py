"""Publish-to-receive latency of a pose message between two processes on loopback.

Two OS processes, the codec and the bus of tandem, a pose2d message at 200 Hz:
the receiver measures receive time minus the header's source stamp and prints
p50/p99/max, the message rate and the payload size.

    .venv/bin/python bench/bench_bus.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.bus import Bus, BusConfig  # noqa: E402


def config(port: int, hub: bool) -> BusConfig:
    ep = f"tcp/127.0.0.1:{port}"
    return BusConfig(listen=[ep] if hub else ["tcp/127.0.0.1:0"], connect=[] if hub else [ep])


def publisher(port: int, seconds: float, rate: float) -> None:
    with Bus(config(port, hub=True), "bench-pub") as bus:
        pub = bus.publisher(bus.keys.karel_pose, "pose2d", "world")
        t_wait = time.monotonic() + 10
        while not pub.matched and time.monotonic() < t_wait:
            time.sleep(0.01)
        time.sleep(0.5)
        pose, cov = np.zeros(3), np.eye(3)
        n = int(seconds * rate)
        for i in range(n):
            pose[0] = i
            pub.put({"pose": pose, "cov": cov}, time.time_ns())
            time.sleep(1.0 / rate)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--role", default="recv")
    ap.add_argument("--port", type=int, default=0)
    args = ap.parse_args()
    if args.role == "pub":
        publisher(args.port, args.seconds, args.rate)
        return
    from tandem.launcher import free_port

    port = free_port()
    proc = subprocess.Popen([sys.executable, __file__, "--role", "pub", "--port", str(port),
                             "--seconds", str(args.seconds), "--rate", str(args.rate)])
    time.sleep(0.5)
    lat, sizes = [], []
    with Bus(config(port, hub=False), "bench-recv") as bus:
        inbox = bus.subscribe(bus.keys.karel_pose, "pose2d", raw=True)
        t0 = time.monotonic()
        while proc.poll() is None or inbox.wait(0.2):
            inbox.wait(0.05)
            for _, payload, recv_ns in inbox.drain():
                from shared import codec
                msg = codec.decode(payload)
                lat.append((recv_ns - msg.stamp_ns) * 1e-6)
                sizes.append(len(payload))
        elapsed = time.monotonic() - t0
    lat = np.array(lat)
    print(f"pose2d messages received: {len(lat)} ({len(lat) / max(elapsed, 1e-9):.0f}/s over {elapsed:.1f} s), "
          f"payload {sizes[0] if sizes else 0} B")
    if len(lat):
        print(f"publish-to-receive latency: p50 {np.percentile(lat, 50):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms, "
              f"max {lat.max():.3f} ms")


if __name__ == "__main__":
    main()
